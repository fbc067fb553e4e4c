"""Camera-IMU calibration of a rendered board sequence: board detection, a PnP pose per frame with the
calibrated intrinsics, a 400 Hz IMU synthesised on the true trajectory once per noise seed,
:func:`calib.imu.calibrate_camera_imu`, and every estimate against the true ``T_L_I``; the result's
files (rig with ``T_L_I``, Kalibr camchain and IMU) and its table.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bsl_base.atomic import atomic_write_bytes
from bsl_base.fmt import fmt_num
from calib.board_dataset import detect_all
from calib.errors import CalibrationError

T_L_I_TABLE_II = np.array([[0.9959, -0.0885, 0.0195, 0.0312],
                           [0.0163, -0.0364, -0.9992, 0.0530],
                           [0.0891, 0.9954, -0.0348, -0.0479],
                           [0.0, 0.0, 0.0, 1.0]])
"""T_L_I as printed in Table II (re-orthonormalised where used)."""


def true_T_L_I(rig_spec) -> np.ndarray:
    """The rig's T_L_I (Table II when the rig file gives none)."""
    from recon.se3 import orthonormalize_rotation

    pose = getattr(rig_spec, "T_L_I", None)
    if pose is not None:
        return pose.as_matrix()
    T = T_L_I_TABLE_II.copy()
    T[:3, :3] = orthonormalize_rotation(T[:3, :3])
    return T


@dataclass
class ImuStudyResult:
    """What :func:`calibrate_imu_dataset` measured (``T_L_I``, ``time_offset_s``: the first seed's estimate)."""

    errors: list            # per IMU noise seed: rotation_deg, translation_mm, time_offset_ms
    summary: dict
    n_poses: int
    pnp_errors: dict
    seconds: float
    T_L_I: np.ndarray = None   # the estimate of the first seed
    time_offset_s: float = None  # its t_d (t_imu = t_cam + t_d; Kalibr's timeshift_cam_imu)
    image_size: tuple = None  # (width, height) of the rendered images (the camchain's resolution)


def calibrate_imu_dataset(ds, board, T_W_B, traj, t_cam, K, dist, seeds=(0, 1, 2, 3, 4), duration_s: float = 20.0,
                          scale: float = 0.5, time_offset_s: float = 0.004, knot_spacing_s: float = 0.25,
                          progress: bool = True) -> ImuStudyResult:
    """Camera-IMU calibration on the rendered board sequence ``ds``: a camera on the trajectory ``traj``
    (``T_W_L(t)``, frames at ``t_cam``) sees ``board`` at ``T_W_B``. The board is detected in the left
    images and each camera pose recovered by PnP with the calibrated intrinsics ``K``, ``dist``
    (full-resolution values; scaled by ``scale`` to the render). A 400 Hz IMU with the default datasheet
    noise is synthesised on ``traj`` with the rig's true ``T_L_I`` (:func:`true_T_L_I`) and the clock offset
    ``time_offset_s``, once per seed; each estimate is compared with the truth. ``seconds``: the time spent
    here."""
    import cv2

    from bsl_sensors.imu import ImuNoise, imu_timestamps, synthesize_imu
    from calib.imu import calibrate_camera_imu
    from calib.stereo import T_from_opencv_rt
    from recon.rig import scale_intrinsic_matrix
    from recon.se3 import invert_transform

    t0 = time.perf_counter()
    dets = detect_all(ds, cams=("left",), progress=progress)["left"]
    Ks = scale_intrinsic_matrix(K, scale)
    corners = board.corners_B()
    t_ok, T_ok, pos_err, rot_err = [], [], [], []
    for i, d in zip(ds.frames, dets):
        if not d or len(d.ids) < 8:
            continue
        ok, rvec, tvec = cv2.solvePnP(corners[d.ids].astype(np.float64), d.uv.astype(np.float64), Ks,
                                      None if dist is None else np.asarray(dist, float), flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            continue
        T_L_B = T_from_opencv_rt(cv2.Rodrigues(rvec)[0], tvec)
        T_W_L = T_W_B @ invert_transform(T_L_B)
        T_true = traj.pose(t_cam[i])
        pos_err.append(np.linalg.norm(T_W_L[:3, 3] - T_true[:3, 3]))
        c = np.clip((np.trace(T_true[:3, :3].T @ T_W_L[:3, :3]) - 1) / 2, -1, 1)
        rot_err.append(np.degrees(np.arccos(c)))
        t_ok.append(t_cam[i])
        T_ok.append(T_W_L)
    if len(T_ok) < 20:
        raise CalibrationError(f"the board was found in only {len(T_ok)} of {len(dets)} frames; need >= 20")
    pos_err, rot_err = np.array(pos_err), np.array(rot_err)
    sigma_p = max(float(np.sqrt(np.mean(pos_err ** 2)) / np.sqrt(3)), 1e-5)
    sigma_r = max(float(np.radians(np.sqrt(np.mean(rot_err ** 2)) / np.sqrt(3))), 1e-5)
    T_L_I = true_T_L_I(ds.scene.rig)
    noise = ImuNoise()
    errors, first = [], None
    for seed in seeds:
        imu = synthesize_imu(traj, T_L_I, imu_timestamps(0.0, duration_s, 400.0), noise=noise, seed=seed,
                             time_offset_s=time_offset_s)
        est = calibrate_camera_imu(np.array(t_ok), np.array(T_ok), imu.t_s, imu.gyro_rad_s, imu.accel_m_s2,
                                   gyro_noise_density=noise.gyro_noise_density,
                                   accel_noise_density=noise.accel_noise_density,
                                   sigma_position_m=sigma_p, sigma_rotation_rad=sigma_r,
                                   knot_spacing_s=knot_spacing_s)
        if first is None:
            first, first_td = est.T_L_I, float(est.time_offset_s)
        dR = est.T_L_I[:3, :3].T @ T_L_I[:3, :3]
        errors.append({"seed": seed,
                       "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))),
                       "translation_mm": float(1e3 * np.linalg.norm(est.T_L_I[:3, 3] - T_L_I[:3, 3])),
                       "time_offset_ms": float(1e3 * (est.time_offset_s - time_offset_s)),
                       "converged": bool(est.converged)})
    summary = {k: {"mean": float(np.mean([abs(e[k]) for e in errors])), "std": float(np.std([e[k] for e in errors])),
                   "max": float(np.max([abs(e[k]) for e in errors]))}
               for k in ("rotation_deg", "translation_mm", "time_offset_ms")}
    pnp = {"frames": len(dets), "poses": len(T_ok), "position_rms_mm": float(1e3 * np.sqrt(np.mean(pos_err ** 2))),
           "rotation_rms_deg": float(np.sqrt(np.mean(rot_err ** 2)))}
    return ImuStudyResult(errors, summary, len(T_ok), pnp, time.perf_counter() - t0, np.array(first), first_td,
                          image_size=(int(ds.rig.left.width), int(ds.rig.left.height)))


def write_imu_outputs(out, result: ImuStudyResult, rig_spec) -> dict:
    """The camera-IMU calibration's files in ``out``: ``rig_calibrated.yaml`` (``rig_spec`` with the
    estimated ``T_L_I``), ``camchain_kalibr.yaml`` (the rig's cameras, ``T_cam_imu`` and
    ``timeshift_cam_imu``; at ``result.image_size``, the rendered images' size, when set: K rescaled
    from the rig's) and ``imu_kalibr.yaml`` (the synthesised IMU's noise model, 400 Hz).
    Returns name -> path."""
    from bsl_sensors.imu import ImuNoise
    from calib.rig_files import export_kalibr_camchain, export_kalibr_imu, rig_yaml_text
    from scenes.schema import RigSpec

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    d = rig_spec.model_dump(mode="json", exclude_none=True)
    d["T_L_I"] = {"matrix": np.asarray(result.T_L_I, float).tolist()}
    spec = RigSpec.model_validate(d)
    files = {"rig": out / "rig_calibrated.yaml", "camchain": out / "camchain_kalibr.yaml",
             "imu": out / "imu_kalibr.yaml"}
    atomic_write_bytes(files["rig"], rig_yaml_text(spec).encode())
    export_kalibr_camchain(files["camchain"], spec, T_L_I=result.T_L_I, timeshift_cam_imu_s=result.time_offset_s,
                           image_size=result.image_size)
    n = ImuNoise()
    export_kalibr_imu(files["imu"], accelerometer_noise_density=n.accel_noise_density,
                      accelerometer_random_walk=n.accel_random_walk, gyroscope_noise_density=n.gyro_noise_density,
                      gyroscope_random_walk=n.gyro_random_walk, update_rate_hz=400.0)
    return files


def imu_table(r: ImuStudyResult) -> str:
    s = r.summary

    def row(label, key, unit, spec, target):
        m = s[key]
        return (f"| {label} | {fmt_num(m['mean'], spec)} {unit} | {fmt_num(m['std'], spec)} | "
                f"{fmt_num(m['max'], spec)} | {target} |\n")

    p = r.pnp_errors
    return ("| camera-IMU (rendered board, 5 IMU seeds) | mean abs | std | max | target |\n|---|---|---|---|---|\n"
            + row("rotation", "rotation_deg", "deg", ".4f", "<= 0.1 deg")
            + row("translation", "translation_mm", "mm", ".3f", "<= 2 mm")
            + row("time offset", "time_offset_ms", "ms", ".4f", "<= 0.5 ms")
            + f"\nPnP poses from the rendered sequence: {p['poses']}/{p['frames']} frames, position RMS "
            f"{fmt_num(p['position_rms_mm'], '.3f')} mm, rotation RMS {fmt_num(p['rotation_rms_deg'], '.4f')} deg.")

