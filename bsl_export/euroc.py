"""A dataset in the ASL/EuRoC MAV folder layout, which the VIO benchmarks read
(OpenVINS, VINS-Fusion, ORB-SLAM3, Basalt; evo reads its ground truth)::

    DIR/mav0/cam0/data/<ns>.png      left images, 8-bit mono, no sBIT: the top 8 of the sensor's bits
                                     (``DN >> (bit_depth - 8)``; the full 0..255 range, as the benchmarks expect)
    DIR/mav0/cam0/data.csv           #timestamp [ns],filename
    DIR/mav0/cam0/sensor.yaml        T_BS (camera in the body frame), rate_hz, resolution, pinhole
                                     intrinsics [fu, fv, cu, cv] as rendered, radial-tangential [k1, k2, p1, p2]
    DIR/mav0/cam1/...                the right camera
    DIR/mav0/imu0/data.csv           #timestamp [ns],w_RS_S_x [rad s^-1],...,a_RS_S_z [m s^-2]  (in I)
    DIR/mav0/imu0/sensor.yaml        T_BS = I, rate_hz, the noise densities and random walks (Kalibr units)
    DIR/mav0/state_groundtruth_estimate0/data.csv
                                     #timestamp, p_RS_R_x [m], ..., q_RS_w [], q_RS_x [], ..., v_RS_R_x [m s^-1],
                                     ..., b_w_RS_S_x [rad s^-1], ..., b_a_RS_S_z [m s^-2]
    DIR/mav0/bsl_rig.yaml            what the layout cannot hold: the flat ports (:func:`bsl_export.common.rig_yaml_text`)

The body frame B of the sensors' ``T_BS`` is the IMU I when the rig has one
(as in EuRoC), else the left camera L; R is our world W. The ground truth's
S is the left camera L, the body of every trajectory file we write (the TUM
files are ``T_W_L``; ``state_groundtruth_estimate0/sensor.yaml`` states it:
``T_BS`` = L in B): the pose and velocity of L at the IMU times and the camera
times when the scene's motion can be rebuilt (else at the camera times,
velocity from the same motion or zero for a static rig); the true IMU biases
are not stored in a dataset and are written as ``nan``. Stamps:
``epoch_ns + t * 1e9`` of the camera-clock time, the clock of our TUM files
(:mod:`recon.tum`), so ``evo_ape euroc .../data.csv fusion.tum`` matches every
pose without ``--t_offset`` when both use the same (default) epoch. An
estimator that reports the IMU (OpenVINS) is compared after
``evo_traj --transform_right`` with T_I_L (``bsl export openvins`` writes it).
The ``mav0`` folder appears whole or not at all.
"""
from __future__ import annotations

import io
import os
import sys
from pathlib import Path

import cv2
import numpy as np
import yaml

from bsl_base.atomic import replace_outputs
from bsl_dataset.reader import open_dataset, require_all_frames
from bsl_export.common import ExportError, quat_xyzw, rig_yaml_text, scene_trajectory, stamps_ns
from recon.distortion import radtan_coefficients
from recon.se3 import invert_transform
from recon.tum import DEFAULT_EPOCH_NS

__all__ = ["CAM_HEADER", "GT_HEADER", "IMU_HEADER", "EurocSummary", "export_euroc", "to_8bit"]

CAM_HEADER = "#timestamp [ns],filename"
IMU_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
              "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
GT_HEADER = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
             "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
             "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]")


class EurocSummary(dict):
    """``{"cam0": n, "cam1": n, "imu0": n, "state_groundtruth_estimate0": n}`` rows written, with ``path``."""

    path: Path
    partial: str | None = None


def to_8bit(dn: np.ndarray, bit_depth: int) -> np.ndarray:
    """(H, W) uint8 of raw DN with ``bit_depth`` bits: the top 8 bits (``dn >> (bit_depth - 8)``)."""
    return (np.asarray(dn, np.uint16) >> max(0, int(bit_depth) - 8)).clip(0, 255).astype(np.uint8)


def _T_BS(T) -> dict:
    return {"cols": 4, "rows": 4, "data": [float(v) for v in np.asarray(T, float).ravel()]}


def _dump(d: dict, comment: str) -> bytes:
    return (f"# {comment}\n" + yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=120)).encode()


def _radtan(cam, name: str) -> list:
    d = np.zeros(5) if getattr(cam, "dist", None) is None else np.asarray(cam.dist, float).ravel()
    k = radtan_coefficients(d)
    if k is None:
        raise ExportError(f"EuRoC export: the {name} camera has distortion beyond k1 k2 p1 p2 ({d.tolist()}); "
                          "the layout's radial-tangential model has no k3")
    return k


def _rows(stamps, values, fmt="{:.17g}") -> str:
    buf = io.StringIO()
    for s, row in zip(stamps, values):
        buf.write(str(int(s)) + "," + ",".join(fmt.format(float(v)) for v in row) + "\n")
    return buf.getvalue()


def _refuse_foreign_mav0(out: Path) -> None:
    """Refuse to replace an ``out/mav0`` this export did not write (one ExportError line): an
    earlier export's ``mav0`` is a folder holding the ``bsl_rig.yaml`` it writes."""
    mav = out / "mav0"
    if os.path.lexists(out) and not out.is_dir():
        raise ExportError(f"--out {out} exists and is not a folder: not replaced (nothing was written); choose "
                          "another --out, or pass --force to replace it")
    if not os.path.lexists(mav):
        return
    rig = mav / "bsl_rig.yaml"
    try:
        ours = mav.is_dir() and not mav.is_symlink() and rig.is_file() and \
            rig.read_bytes()[:64].startswith(b"# bsl-workbench rig")
    except OSError:
        ours = False
    if not ours:
        raise ExportError(f"{mav} exists and is not an EuRoC export of bsl (no mav0/bsl_rig.yaml of bsl): not "
                          "replaced (nothing was written); choose another --out, or pass --force to replace it")


def export_euroc(dataset, out, epoch_ns: int = DEFAULT_EPOCH_NS, progress: bool = True, partial: bool = False,
                 force: bool = False) -> EurocSummary:
    """Write ``dataset`` in the EuRoC layout under ``out/mav0`` (see the module docstring).

    Parameters
    ----------
    dataset : str or os.PathLike
        A rendered dataset folder (every file is checked against its manifest).
    out : str or os.PathLike
        Output folder; the ``out/mav0`` of an earlier export (it holds ``bsl_rig.yaml``) is
        replaced once the new one is complete; another ``out/mav0`` is refused (nothing
        deleted) unless ``force``.
    epoch_ns : int
        ns since the Unix epoch of the camera clock's time 0 (> 0).
    partial : bool
        Export a dataset whose render did not finish (default: refused, naming the missing frames);
        the summary's ``partial`` then says how many frames were used.
    """
    from bsl_base.progress import tqdm  # tqdm on a terminal, a few plain lines in a log

    ds = open_dataset(dataset)
    note = require_all_frames(ds, partial)
    stamps_ns([0.0], epoch_ns)
    if not force:
        _refuse_foreign_mav0(Path(out))
    frames = list(ds.frames)
    t_f = np.array([ds.time_s(i) for i in frames])
    st_f = stamps_ns(t_f, epoch_ns)
    imu = ds.imu()
    T_L_B = ds.T_L_I if (imu is not None and ds.T_L_I is not None) else np.eye(4)
    T_B_L = invert_transform(T_L_B)
    rate = 1.0 / float(np.median(np.diff(t_f))) if len(t_f) > 1 else 0.0
    out = Path(out)
    counts = EurocSummary()
    with replace_outputs(out, ["mav0"]) as stage:
        mav = stage / "mav0"
        for k, name in enumerate(("left", "right")):
            cam = ds.rig.camera(name)
            folder = mav / f"cam{k}"
            (folder / "data").mkdir(parents=True)
            T_L_C = np.eye(4) if name == "left" else ds.rig.T_L_R
            (folder / "sensor.yaml").write_bytes(_dump({
                "sensor_type": "camera",
                "comment": f"bsl-workbench {name} camera behind a flat port (not modelled here: see ../bsl_rig.yaml)",
                "T_BS": _T_BS(T_B_L @ T_L_C), "rate_hz": rate, "resolution": [int(cam.width), int(cam.height)],
                "camera_model": "pinhole",
                "intrinsics": [float(cam.K[0, 0]), float(cam.K[1, 1]), float(cam.K[0, 2]), float(cam.K[1, 2])],
                "distortion_model": "radial-tangential", "distortion_coefficients": _radtan(cam, name)},
                "General sensor definitions."))
            bits = ds.bit_depth[name]
            lines = [CAM_HEADER]
            for i, s in tqdm(list(zip(frames, st_f)), desc=f"euroc cam{k}", unit="frame", disable=not progress,
                             file=sys.stderr):
                ok, buf = cv2.imencode(".png", to_8bit(ds.image(name, i), bits))
                if not ok:
                    raise ExportError(f"OpenCV failed to encode frame {i} of the {name} camera")
                (folder / "data" / f"{int(s)}.png").write_bytes(buf.tobytes())
                lines.append(f"{int(s)},{int(s)}.png")
            (folder / "data.csv").write_text("\n".join(lines) + "\n")
            counts[f"cam{k}"] = len(frames)
        if imu is not None:
            nav = ds.scene.navigation
            (mav / "imu0").mkdir()
            (mav / "imu0" / "sensor.yaml").write_bytes(_dump({
                "sensor_type": "imu", "comment": "bsl-workbench synthetic IMU (renderer.imu)", "T_BS": _T_BS(np.eye(4)),
                "rate_hz": float(nav.rates_hz.imu),
                "gyroscope_noise_density": float(nav.imu.gyro_noise_density) if nav.noise else 0.0,
                "gyroscope_random_walk": float(nav.imu.gyro_random_walk) if nav.noise else 0.0,
                "accelerometer_noise_density": float(nav.imu.accel_noise_density) if nav.noise else 0.0,
                "accelerometer_random_walk": float(nav.imu.accel_random_walk) if nav.noise else 0.0},
                "General sensor definitions."))
            (mav / "imu0" / "data.csv").write_text(
                IMU_HEADER + "\n" + _rows(stamps_ns(imu.t_s, epoch_ns), np.hstack([imu.gyro_rad_s, imu.accel_m_s2])))
            counts["imu0"] = len(imu)
        traj = scene_trajectory(ds)
        if traj is not None:  # the IMU times and the camera times (each TUM pose of the run has its row)
            t_gt = t_f if imu is None else np.unique(np.round(np.concatenate([imu.t_s, t_f]) * 1e9)) / 1e9
            t_gt = t_gt[(t_gt >= traj.t_start_s - 1e-12) & (t_gt <= traj.t_end_s + 1e-12)]
            T_W_L = np.asarray(traj.pose(np.clip(t_gt, traj.t_start_s, traj.t_end_s)), float).reshape(-1, 4, 4)
            v_W_L = np.asarray(traj.velocity_world(np.clip(t_gt, traj.t_start_s, traj.t_end_s)), float).reshape(-1, 3)
        else:
            t_gt = t_f
            T_W_L = np.stack([ds.T_W_L(i) for i in frames])
            v_W_L = np.zeros((len(t_f), 3))
        q = np.array([quat_xyzw(T) for T in T_W_L])
        gt = np.hstack([T_W_L[:, :3, 3], q[:, [3, 0, 1, 2]], v_W_L, np.full((len(t_gt), 6), np.nan)])
        (mav / "state_groundtruth_estimate0").mkdir()
        (mav / "state_groundtruth_estimate0" / "sensor.yaml").write_bytes(_dump({
            "sensor_type": "visual-inertial",
            "comment": "bsl-workbench ground truth of the LEFT CAMERA L (the body of all our trajectory files, "
                       "T_W_L); T_BS = L in the body frame B of the other sensors",
            "T_BS": _T_BS(T_B_L)}, "General sensor definitions."))
        (mav / "state_groundtruth_estimate0" / "data.csv").write_text(
            GT_HEADER + "\n" + _rows(stamps_ns(t_gt, epoch_ns), gt))
        counts["state_groundtruth_estimate0"] = len(t_gt)
        (mav / "bsl_rig.yaml").write_text(rig_yaml_text(ds))
    counts.path = out / "mav0"
    counts.partial = note
    return counts
