"""Calibration commands on rendered datasets: stereo (air), port (water),
camera-IMU (a rendered board sequence along a trajectory with a synthetic
IMU), exports, and the whole air-water study with error propagation.

Every estimate is reported against the truth the renderer used.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bsl_base.atomic import atomic_write_bytes
from bsl_base.fmt import fmt_num
from bsl_base.jsonio import dumps_strict
from bsl_dataset.reader import Dataset, open_dataset
from calib.detect import detect_board
from calib.errors import CalibrationError
from calib.port import reject_outlier_corners  # noqa: F401  (moved to calib.port; re-exported)
from scenes.loader import RIGS_DIR
from scenes.schema import BoardTarget

PACKAGE_RIG = RIGS_DIR / "rov_scanner.yaml"


def board_of(ds: Dataset):
    """The dataset's calibration board (its first board target)."""
    for t in ds.scene.targets:
        if isinstance(t, BoardTarget):
            return t.board()
    raise CalibrationError(f"{ds.root}: the scene has no board target; render a calibration scene "
                           f"(e.g. scenes/calib_air.yaml)")


def detect_all(ds: Dataset, cams=("left", "right"), progress: bool = True) -> dict:
    """Board detections per camera and frame: {cam: [Detection, ...]}."""
    from bsl_base.progress import tqdm  # tqdm on a terminal, a few plain lines in a log

    board = board_of(ds)
    out = {c: [] for c in cams}
    for i in tqdm(ds.frames, desc="detect board", unit="frame", disable=not progress, file=sys.stderr):
        for c in cams:
            out[c].append(detect_board(ds.image(c, i), board, black_level=ds.black_level(c)))
    return out


def detection_accuracy(ds: Dataset, dets: dict) -> dict:
    """RMS (px) of detected corners against the exact ground-truth pixels."""
    out = {}
    for cam, lst in dets.items():
        err = []
        for i, d in zip(ds.frames, lst):
            if not d:
                continue
            gt = ds.truth(i)
            uv_t = gt[f"corners_uv_{cam}"]
            ids_t = {int(k): j for j, k in enumerate(gt["corner_ids"])}
            for k, uv in zip(d.ids, d.uv):
                j = ids_t.get(int(k))
                if j is not None and np.all(np.isfinite(uv_t[j])):
                    err.append(uv - uv_t[j])
        e = np.array(err).reshape(-1, 2)
        out[cam] = {"corners": len(e), "rms_px": float(np.sqrt((e ** 2).sum(axis=1).mean())) if len(e) else None,
                    "views_detected": int(sum(bool(d) for d in lst)), "views": len(lst)}
    return out


# ------------------------------------------------------------------ stereo
@dataclass
class StereoResult:
    calibration: object
    errors: dict
    detection: dict
    seconds: float


def calibrate_stereo_dataset(ds: Dataset, progress: bool = True, **kw) -> StereoResult:
    """Air stage on a rendered board dataset; errors against the rendering rig."""
    from calib.stereo import calibrate_stereo, stereo_errors
    from recon.rig import rig_from_spec

    t0 = time.perf_counter()
    dets = detect_all(ds, progress=progress)
    cam = ds.rig.left
    calib = calibrate_stereo(dets["left"], dets["right"], board_of(ds), (cam.width, cam.height), **kw)
    truth = rig_from_spec(ds.scene.rig, ds.scene.render.resolution_scale)
    return StereoResult(calib, stereo_errors(calib, truth), detection_accuracy(ds, dets), time.perf_counter() - t0)


# -------------------------------------------------------------------- port
@dataclass
class PortResult:
    """``calibrations``: per camera the PortCalibration with the air intrinsics
    fixed (what ``bsl calibrate port`` writes); ``errors``: its errors against the truth.
    ``joint`` / ``joint_errors`` (when an air dataset was given): the
    JointPortCalibration of port + intrinsics from the air and water views and
    its errors (port and intrinsics): a check of how much of the port error is
    the air stage's lens error, with a 1-sigma that includes it. ``stereo`` /
    ``stereo_errors``: the StereoPortCalibration (both ports, both lenses and
    T_L_R in one bundle over the air and water views; the study's calibrated
    rig) and its errors per camera."""

    calibrations: dict
    errors: dict
    detection: dict
    seconds: float
    joint: dict | None = None
    joint_errors: dict | None = None
    stereo: object = None
    stereo_errors: dict | None = None


def _intrinsic_errors(K, dist, cam) -> dict:
    """Signed intrinsics errors (px; k1, k2) of an estimate against a true camera."""
    Kt = cam.K
    Dt = np.zeros(5) if getattr(cam, "dist", None) is None else np.asarray(cam.dist, float).reshape(-1)
    D = np.zeros(5) if dist is None else np.asarray(dist, float).reshape(-1)
    return {"fx_px": float(K[0, 0] - Kt[0, 0]), "fy_px": float(K[1, 1] - Kt[1, 1]),
            "cx_px": float(K[0, 2] - Kt[0, 2]), "cy_px": float(K[1, 2] - Kt[1, 2]),
            "k1": float(D[0] - Dt[0]), "k2": float(D[1] - Dt[1])}


def calibrate_port_dataset(ds: Dataset, air=None, progress: bool = True, air_dataset: Dataset | None = None) -> PortResult:
    """Underwater stage per camera. ``air`` is a StereoCalibration (its K and
    distortion) or None for the rendering rig's (true) intrinsics. The port
    with those intrinsics fixed (outlier corners dropped and refitted); when
    ``air_dataset`` (the air-stage board images) is given, also the port and
    each camera's intrinsics (fx, fy, cx, cy, k1, k2) jointly from the air
    and water views (:func:`calib.port.calibrate_port_joint`): the air stage's
    lens error maps into the port distance (docs/notes.md); and, when ``air``
    also has ``T_L_R`` (a StereoCalibration), both ports, lenses and T_L_R in
    one stereo bundle (:func:`calib.port.calibrate_port_stereo`): the procedure is
    :func:`calib.port_stages.calibrate_ports`; here the detections and the errors
    against the rendering rig."""
    from calib.port import port_errors
    from calib.port_stages import calibrate_ports

    t0 = time.perf_counter()
    if air_dataset is not None:
        wa = (air_dataset.rig.left.width, air_dataset.rig.left.height)
        ww = (ds.rig.left.width, ds.rig.left.height)
        if wa != ww:
            raise CalibrationError(f"the air dataset's images are {wa[0]}x{wa[1]} px but the water dataset's "
                                   f"{ww[0]}x{ww[1]}: render both at the same resolution")
    dets = detect_all(ds, progress=progress)
    air_dets = detect_all(air_dataset, progress=progress) if air_dataset is not None else None
    cams = ("left", "right")
    intrinsics = {}
    for cam in cams:
        c = ds.rig.camera(cam)
        if air is not None:
            intrinsics[cam] = (air.K_L, air.dist_L) if cam == "left" else (air.K_R, air.dist_R)
        else:
            intrinsics[cam] = (c.K, getattr(c, "dist", None))
    st = calibrate_ports(dets, board_of(ds), intrinsics, {cam: getattr(ds.scene.rig, cam).port for cam in cams},
                         air_dets, board_of(air_dataset) if air_dataset is not None else None,
                         getattr(air, "T_L_R", None) if air_dets is not None else None)
    errs, joint_errs = {}, {}
    for cam in cams:
        c = ds.rig.camera(cam)
        errs[cam] = {**port_errors(st.fits[cam], c.port), "outlier_corners": st.n_outliers[cam],
                     "std_distance_mm": st.fits[cam].diagnostics.std["distance_mm"]}
        if st.joint is not None:
            j, (K, dist) = st.joint[cam], intrinsics[cam]
            joint_errs[cam] = {**port_errors(j.port, c.port), "outlier_corners": st.n_outliers[cam],
                               "std_distance_mm": j.std["distance_mm"], "intrinsics": _intrinsic_errors(j.K, j.dist, c),
                               "air_intrinsics": _intrinsic_errors(K, dist, c)}
    stereo, stereo_errs = st.stereo, None
    if stereo is not None:
        stereo_errs = {}
        for cam, port, K_e, D_e in (("left", stereo.ports[0], stereo.K_L, stereo.dist_L),
                                    ("right", stereo.ports[1], stereo.K_R, stereo.dist_R)):
            stereo_errs[cam] = {**port_errors(port, ds.rig.camera(cam).port), "outlier_corners": errs[cam]["outlier_corners"],
                                "std_distance_mm": stereo.std[cam]["distance_mm"],
                                "intrinsics": _intrinsic_errors(K_e, D_e, ds.rig.camera(cam))}
    return PortResult(st.fits, errs, detection_accuracy(ds, dets), time.perf_counter() - t0,
                      st.joint, joint_errs if st.joint is not None else None, stereo, stereo_errs)


def bundle_calibration(air, bundle):
    """The air-stage :class:`calib.stereo.StereoCalibration` ``air`` with the
    stereo bundle's lenses and ``T_L_R`` (``bundle``: the
    :class:`calib.port.StereoPortCalibration` of
    :func:`calibrate_port_dataset`), for the calibrated rig and its exports;
    the bundle's ports go in as ``ports=bundle.ports``."""
    from dataclasses import replace

    return replace(air, K_L=bundle.K_L, dist_L=bundle.dist_L, K_R=bundle.K_R, dist_R=bundle.dist_R,
                   T_L_R=bundle.T_L_R)


def air_intrinsics_from_rig(rig_spec, resolution_scale: float = 1.0, image_sizes: dict | None = None):
    """K and distortion of both cameras of a (calibrated) rig, as the port
    stage wants them (attributes K_L, dist_L, K_R, dist_R): at
    ``resolution_scale``, or mapped onto images of ``image_sizes``
    (``{"left": (w, h), "right": (w, h)}``, :func:`recon.rig.rig_for_images`;
    a rig calibrated on a 0.5-scale dataset is 640x512 already)."""
    from types import SimpleNamespace

    from recon.rig import rig_for_images, rig_from_spec

    r = rig_from_spec(rig_spec, resolution_scale) if image_sizes is None else rig_for_images(rig_spec, image_sizes)
    return SimpleNamespace(K_L=r.left.K, dist_L=getattr(r.left, "dist", None),
                           K_R=r.right.K, dist_R=getattr(r.right, "dist", None))


def write_stereo_outputs(out, stereo, template_rig, ports=None, T_L_I=None, timeshift_cam_imu_s=None) -> dict:
    """Calibration YAML (rig format, with ``T_L_I`` when given) + OpenCV FileStorage + Kalibr camchain
    (``T_cam_imu`` and ``timeshift_cam_imu``, t_imu = t_cam + shift, when given)."""
    from calib.rig_files import export_kalibr_camchain, export_opencv_stereo, export_rig_yaml

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = export_rig_yaml(out / "rig_calibrated.yaml", stereo, template_rig, ports=ports, T_L_I=T_L_I)
    export_opencv_stereo(out / "stereo_opencv.yaml", stereo)
    export_kalibr_camchain(out / "camchain_kalibr.yaml", stereo, T_L_I=T_L_I, timeshift_cam_imu_s=timeshift_cam_imu_s)
    return {"rig": out / "rig_calibrated.yaml", "spec": spec}


@dataclass
class DatasetCalibrationRun:
    """What :func:`calibrate_dataset_command` did: ``tables`` (text, in print order),
    ``rig`` (the calibration file written, None: tables only), ``heading`` and ``also``
    (how the command names it and what else it wrote)."""

    tables: list
    rig: Path | None
    heading: str = "calibration"
    also: str = ""


def calibrate_dataset_command(what: str, dataset, out, air=None, air_dataset=None, tangential: bool = False,
                              progress: bool = True) -> DatasetCalibrationRun:
    """``bsl calibrate stereo|port DATASET``: the air stage (``stereo``), or the underwater stage
    (``port``) with the air intrinsics of the rig file ``air`` (mapped onto the dataset's images;
    its ports replaced by the fitted ones in ``rig_calibrated.yaml``), of the air-stage images
    ``air_dataset`` (stereo calibration, fixed, joint and stereo bundle fits; the bundle's rig
    and exports), or of the rendering rig (tables only)."""
    from scenes.loader import load_rig

    if what not in ("stereo", "port"):
        raise CalibrationError(f"calibrate {what!r}: expected 'stereo' or 'port' for a dataset")
    ds = open_dataset(dataset)
    out = Path(out)
    if what == "stereo":
        r = calibrate_stereo_dataset(ds, progress=progress, zero_tangent=not tangential)
        written = write_stereo_outputs(out, r.calibration, ds.scene.rig)
        return DatasetCalibrationRun([stereo_table(r)], written["rig"], also=" (+ stereo_opencv.yaml, camchain_kalibr.yaml)")
    if air_dataset is not None:  # air stage from its images, then fixed, joint and stereo bundle fits
        if air:
            raise CalibrationError("bsl calibrate port: give --air (a rig from the air stage) or --air-dataset "
                                   "(the air-stage board images), not both")
        air_ds = open_dataset(air_dataset)
        st = calibrate_stereo_dataset(air_ds, progress=progress, zero_tangent=not tangential)
        r = calibrate_port_dataset(ds, air=st.calibration, progress=progress, air_dataset=air_ds)
        written = write_stereo_outputs(out, bundle_calibration(st.calibration, r.stereo), air_ds.scene.rig,
                                       ports=r.stereo.ports)
        return DatasetCalibrationRun([stereo_table(st), port_table(r)], written["rig"], "calibration (stereo bundle)",
                                     " (+ stereo_opencv.yaml, camchain_kalibr.yaml)")
    air_spec = load_rig(air) if air else None
    intr = None if air_spec is None else air_intrinsics_from_rig(air_spec, image_sizes={
        n: (ds.rig.camera(n).width, ds.rig.camera(n).height) for n in ("left", "right")})
    r = calibrate_port_dataset(ds, air=intr, progress=progress)
    if air_spec is None:
        return DatasetCalibrationRun([port_table(r)], None)
    from calib.rig_files import write_rig_with_ports

    path = write_rig_with_ports(out / "rig_calibrated.yaml", air_spec,
                                {cam: r.calibrations[cam].port for cam in ("left", "right")})
    return DatasetCalibrationRun([port_table(r)], path)


def _json(path, obj) -> None:
    atomic_write_bytes(Path(path), dumps_strict(obj, indent=1).encode())


# -------------------------------------------------------------- camera-IMU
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


def board_sequence_scene(base_scene_path, traj, t_cam, T_W_B, scale: float, spp: int):
    """The in-air board scene with the board moving as seen from a camera on ``traj``."""
    from recon.se3 import invert_transform
    from scenes.loader import load_scene, scene_from_dict

    base = load_scene(base_scene_path)
    d = base.model_dump(mode="json")
    poses = [{"matrix": (invert_transform(T) @ T_W_B).tolist()} for T in traj.pose(t_cam)]
    rate = 1.0 / float(np.median(np.diff(t_cam)))
    d["sequence"] = {"board_poses": {"board": d["sequence"]["board_poses"].get("board"), "poses": poses,
                                     "frame_rate_hz": rate}}
    d["render"]["resolution_scale"] = scale
    d["render"]["spp"] = spp
    return scene_from_dict(d, Path(base_scene_path), base_dir=Path(base_scene_path).parent)


@dataclass
class ImuStudyResult:
    errors: list            # per IMU noise seed: rotation_deg, translation_mm, time_offset_ms
    summary: dict
    n_poses: int
    pnp_errors: dict
    seconds: float
    T_L_I: np.ndarray = None   # the estimate of the first seed
    time_offset_s: float = None  # its t_d (t_imu = t_cam + t_d; Kalibr's timeshift_cam_imu)
    image_size: tuple = None  # (width, height) of the rendered images (the camchain's resolution)


def imu_study(out, base_scene_path, K, dist, seeds=(0, 1, 2, 3, 4), duration_s: float = 20.0,
              camera_rate_hz: float = 20.0, scale: float = 0.5, spp: int = 16, time_offset_s: float = 0.004,
              rotation_amplitude_deg: float = 15.0, knot_spacing_s: float = 0.25,
              progress: bool = True) -> ImuStudyResult:
    """Camera-IMU calibration on a rendered board sequence.

    A camera on a smooth exciting trajectory looks down at the board (W z-up,
    board in z = 0); the sequence is rendered, the board detected, and each
    camera pose recovered by PnP with the calibrated intrinsics ``K``, ``dist``
    (full-resolution values; scaled to the render). A 400 Hz IMU with the
    default datasheet noise is synthesised on the same trajectory with the true
    ``T_L_I`` and a time offset, once per seed; the estimate is compared with
    the truth.
    """
    import cv2

    from bsl_sensors.imu import ImuNoise, imu_timestamps, synthesize_imu
    from calib.imu import calibrate_camera_imu
    from calib.stereo import T_from_opencv_rt
    from recon.rig import scale_intrinsic_matrix
    from recon.se3 import invert_transform
    from recon.trajectory import exciting_trajectory
    from renderer.render_dataset import render_dataset

    t0 = time.perf_counter()
    out = Path(out)
    traj = exciting_trajectory(duration_s, 1000, rotation_amplitude_deg=rotation_amplitude_deg, translation_amplitude_m=0.05,
                               standoff_m=0.6)
    t_cam = np.arange(0.0, duration_s, 1.0 / camera_rate_hz)
    from scenes.loader import load_scene

    board = next(t for t in load_scene(base_scene_path).targets if isinstance(t, BoardTarget)).board()
    W, H = board.size_m
    T_W_B = np.eye(4)  # board face up (-z_B = +z_W), centred at the W origin
    T_W_B[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T_W_B[:3, 3] = (-W / 2, H / 2, 0.0)
    scene = board_sequence_scene(base_scene_path, traj, t_cam, T_W_B, scale, spp)
    render_dataset(scene, out / "dataset", progress=progress)
    ds = open_dataset(out / "dataset")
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


def calibrate_imu_command(out, air_rig=None, progress: bool = True) -> tuple[ImuStudyResult, dict]:
    """``bsl calibrate imu``: the camera-IMU study on the in-air board scene with the intrinsics of
    ``air_rig`` (a rig YAML path or spec, any resolution; default: the rendering rig), then
    :func:`write_imu_outputs` into ``out/calibration``. Returns (result, written files)."""
    from scenes.loader import PACKAGE_DIR, load_rig, load_scene

    base = PACKAGE_DIR / "calib_air.yaml"
    from scenes.schema import RigSpec

    rig = air_rig if isinstance(air_rig, RigSpec) else load_rig(PACKAGE_RIG if air_rig is None else air_rig)
    full = load_scene(base).rig  # imu_study wants full-resolution intrinsics (it scales them to the render)
    air = air_intrinsics_from_rig(rig, image_sizes={n: (getattr(full, n).width, getattr(full, n).height)
                                                    for n in ("left", "right")})
    r = imu_study(out, base, air.K_L, air.dist_L, progress=progress)
    return r, write_imu_outputs(Path(out) / "calibration", r, rig)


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


# ------------------------------------------------------------------- study
def _scene_with(path, **changes):
    """A bundled scene with top-level or render changes (``render__spp=..``)."""
    from scenes.loader import load_scene, scene_from_dict

    d = load_scene(path).model_dump(mode="json")
    for k, v in changes.items():
        if v is None:
            continue
        if k == "views":
            bp = d["sequence"]["board_poses"]
            if bp.get("poses") is not None:  # a listed pose sequence: its first ``v`` poses
                bp["poses"] = bp["poses"][:v]
            else:
                bp["random"]["count"] = v
        elif k.startswith("render__"):
            d["render"][k[8:]] = v
        else:
            d[k] = v
    return scene_from_dict(d, Path(path), base_dir=Path(path).parent)


def stereo_table(r: StereoResult) -> str:
    e = r.errors
    rows = [f"| reprojection RMS | {fmt_num(r.calibration.rms_px, '.3f')} px | <= 0.1 px |",
            f"| baseline | {fmt_num(e['baseline_mm'], '+.4f')} mm | <= 0.1 mm |",
            f"| translation (vector) | {fmt_num(e['translation_mm'], '.4f')} mm | |",
            f"| rotation | {fmt_num(e['rotation_deg'], '.4f')} deg | <= 0.01 deg |"]
    for cam in ("left", "right"):
        c = e[cam]
        rows.append(f"| {cam} fx, fy | {fmt_num(c['fx_pct'], '+.4f')} %, {fmt_num(c['fy_pct'], '+.4f')} % "
                    f"({fmt_num(c['fx_px'], '+.3f')}, {fmt_num(c['fy_px'], '+.3f')} px) | <= 0.05 % |")
        rows.append(f"| {cam} cx, cy | {fmt_num(c['cx_px'], '+.3f')}, {fmt_num(c['cy_px'], '+.3f')} px | |")
    det = ", ".join(f"{k} {fmt_num(v['rms_px'], '.3f')} px ({v['views_detected']}/{v['views']} views)"
                    for k, v in r.detection.items())
    rows.append(f"| detected corners vs true pixels | {det} | |")
    return "| stereo (air) | error vs truth | target |\n|---|---|---|\n" + "\n".join(rows)


def port_table(r: PortResult) -> str:
    def row(cam, how, e, rms, views):
        return (f"| {cam} | {how} | {fmt_num(e['distance_mm'], '+.3f')} mm "
                f"(1-sigma {fmt_num(e['std_distance_mm'], '.3f')}) | {fmt_num(e['normal_deg'], '.4f')} deg | "
                f"{fmt_num(e['n_water'], '+.5f')} | {fmt_num(rms, '.3f')} px | {views} | {e.get('outlier_corners', 0)} |")

    rows = []
    for cam, e in r.errors.items():
        c = r.calibrations[cam]
        rows.append(row(cam, "air intrinsics fixed", e, c.rms_px, c.n_views))
        if r.joint:
            j = r.joint[cam]
            rows.append(row(cam, "joint with intrinsics", r.joint_errors[cam], j.rms_px,
                            f"{j.n_views} + {j.n_air_views} air"))
        if r.stereo_errors:
            st = r.stereo
            rows.append(row(cam, "stereo bundle with intrinsics", r.stereo_errors[cam], st.rms_px,
                            f"{st.n_views} + {st.n_air_views} air"))
    head = ("| port (water) | model | distance error (<= 0.2 mm) | normal error (<= 0.1 deg) | water index error "
            "(<= 1e-3) | RMS | views | outlier corners dropped |\n|---|---|---|---|---|---|---|---|\n")
    text = head + "\n".join(rows)
    if r.joint_errors:
        text += ("\n\n| intrinsics error | fx, fy [px] | cx, cy [px] | k1, k2 |\n|---|---|---|---|\n" + "\n".join(
            f"| {cam} {which} | {fmt_num(i['fx_px'], '+.3f')}, {fmt_num(i['fy_px'], '+.3f')} | "
            f"{fmt_num(i['cx_px'], '+.3f')}, {fmt_num(i['cy_px'], '+.3f')} | "
            f"{fmt_num(i['k1'], '+.2e')}, {fmt_num(i['k2'], '+.2e')} |"
            for cam, e in r.joint_errors.items()
            for which, i in (("air stage", e["air_intrinsics"]), ("joint", e["intrinsics"]))
            + ((("stereo bundle", r.stereo_errors[cam]["intrinsics"]),) if r.stereo_errors else ())))
    return text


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


def propagation(tank_ds: Dataset, est_rig_spec) -> tuple[str, dict]:
    """Plane accuracy with the true rig, the estimated rig, and the estimated
    rig without the port correction (pinhole models)."""
    from bsl.pipeline import evaluate_planes, reconstruct_dataset
    from recon.reconstruct import ReconstructionParams
    from recon.scan import merge_scans

    est_ds = open_dataset(tank_ds.root, rig=est_rig_spec)
    cases = [("(a) true rig, refractive", tank_ds, "refractive"),
             ("(b) estimated rig, refractive", est_ds, "refractive"),
             ("(c) estimated rig, no port: pinhole in water", est_ds, "pinhole_water"),
             ("(c') estimated rig, no port: pinhole in air", est_ds, "pinhole_air")]
    rows, summary = [], {}
    for name, ds, model in cases:
        P = merge_scans(reconstruct_dataset(ds, ReconstructionParams(model=model), progress=False))
        ev = evaluate_planes(ds, P, model=model)  # RANSAC inlier band of bsl.pipeline.RANSAC_THRESHOLD_M
        e = ev.errors
        rms = ", ".join(fmt_num(v, ".3f", missing="none found") for v in ev.ransac_plane_rms_mm().values())
        ang = ev.max_ransac_angle_error_deg()
        rows.append(f"| {name} | {ev.n_points} | {fmt_num(e.bias_m * 1e3, '+.3f')} | {fmt_num(e.rms_m * 1e3, '.3f')} | "
                    f"{rms} | {fmt_num(ang, '.3f', missing='-')} |")
        summary[name] = {"points": ev.n_points, "bias_mm": e.bias_m * 1e3, "rms_mm": e.rms_m * 1e3,
                         "ransac_plane_rms_mm": ev.ransac_plane_rms_mm(), "max_ransac_angle_error_deg": ang}
    head = ("| reconstruction of the tank planes | points | bias vs truth [mm] | RMS vs truth [mm] "
            "| RANSAC plane RMS alpha, beta, gamma [mm] | worst RANSAC-plane angle error [deg] |\n"
            "|---|---:|---:|---:|---|---:|")
    return head + "\n" + "\n".join(rows), summary


def run_study(out, views_air: int | None = None, views_water: int | None = None, imu_seeds=(0, 1, 2, 3, 4),
              tangential: bool = False, progress: bool = True) -> Path:
    """The whole air-water pipeline, from rendering to error tables (study.md).

    The lens model is radial (k1, k2) unless ``tangential`` (k1, k2, p1, p2):
    with p1, p2 free the principal points carry ~0.4 px more uncertainty
    (measured: rotation 0.014 instead of 0.004 deg), which also feeds the port
    distance."""
    from bsl_sensors.imu import ImuNoise
    from calib.rig_files import export_kalibr_imu
    from renderer.render_dataset import render_dataset
    from scenes.loader import PACKAGE_DIR

    out = Path(out)
    times = {}
    air_scene = _scene_with(PACKAGE_DIR / "calib_air.yaml", views=views_air)
    render_dataset(air_scene, out / "air", progress=progress)
    stereo = calibrate_stereo_dataset(open_dataset(out / "air"), progress=progress, zero_tangent=not tangential)
    times["stereo_s"] = stereo.seconds
    water_scene = _scene_with(PACKAGE_DIR / "calib_water.yaml", views=views_water)
    render_dataset(water_scene, out / "water", progress=progress)
    port = calibrate_port_dataset(open_dataset(out / "water"), air=stereo.calibration, progress=progress,
                                  air_dataset=open_dataset(out / "air"))
    times["port_s"] = port.seconds
    imu = imu_study(out / "imu", PACKAGE_DIR / "calib_air.yaml", stereo.calibration.K_L, stereo.calibration.dist_L,
                    seeds=imu_seeds, progress=progress)
    times["imu_s"] = imu.seconds
    # the estimated rig: the stereo bundle of air + water views (both lenses, T_L_R and ports, consistent
    # with each other), + T_L_I in the Kalibr export
    T_L_I_est = imu.T_L_I
    written = write_stereo_outputs(out / "calibration", bundle_calibration(stereo.calibration, port.stereo),
                                   air_scene.rig, ports=port.stereo.ports, T_L_I=T_L_I_est,
                                   timeshift_cam_imu_s=imu.time_offset_s)
    n = ImuNoise()
    export_kalibr_imu(out / "calibration" / "imu_kalibr.yaml", accelerometer_noise_density=n.accel_noise_density,
                      accelerometer_random_walk=n.accel_random_walk, gyroscope_noise_density=n.gyro_noise_density,
                      gyroscope_random_walk=n.gyro_random_walk, update_rate_hz=400.0)
    # error propagation on the demo plane scene
    from bsl.demo import DEMO_SCENE
    from scenes.loader import load_scene

    render_dataset(load_scene(DEMO_SCENE), out / "tank", progress=progress)
    prop_md, prop = propagation(open_dataset(out / "tank"), written["spec"])
    md = ["# Air-water calibration study", "",
          "Every figure is the estimate minus the truth the renderer used.", "",
          "## Air stage: stereo", "",
          f"Lens model: {'radial + tangential (k1 k2 p1 p2)' if tangential else 'radial (k1 k2), tangential fixed at 0'}.",
          "", stereo_table(stereo), "",
          "## Underwater stage: flat ports", "",
          "With the air intrinsics fixed; jointly with each camera's intrinsics (fx, fy, cx, cy, k1, k2) from "
          "its air and water views; and as one stereo bundle of both lenses, T_L_R, both ports and every board "
          "pose over the air and water views (the calibrated rig's). The joint fits' 1-sigma includes the air "
          "stage's lens error, which the fixed fit's 1-sigma leaves out.", "",
          port_table(port), "",
          "## Camera-IMU", "", imu_table(imu), "",
          "## What calibration error costs", "", prop_md, "",
          "Wall time: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()), "",
          f"Calibrated rig: {written['rig']}; OpenCV: stereo_opencv.yaml; Kalibr: camchain_kalibr.yaml, imu_kalibr.yaml."]
    atomic_write_bytes(out / "study.md", "\n".join(md).encode())
    _json(out / "study.json", {"stereo": stereo.errors, "stereo_rms_px": stereo.calibration.rms_px,
                               "detection": stereo.detection, "port": port.errors, "port_joint": port.joint_errors,
                               "port_stereo_bundle": port.stereo_errors,
                               "port_detection": port.detection, "imu": imu.errors,
                               "imu_summary": imu.summary, "pnp": imu.pnp_errors, "propagation": prop,
                               "times": times})
    return out / "study.md"
