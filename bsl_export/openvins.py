"""OpenVINS configuration for a dataset's ROS 2 bag (``bsl export rosbag``).

``export_openvins(DATASET, DIR)`` writes what ``ov_msckf`` needs to run on the
bag that :func:`bsl_export.rosbag.export_rosbag` writes of the same dataset::

    DIR/estimator_config.yaml      the estimator's settings (stereo, 2 cameras, gravity, tracking rate
                                   = the camera rate); names the two files below
    DIR/kalibr_imucam_chain.yaml   cam0 = left, cam1 = right: ``T_imu_cam`` (OpenVINS' convention: the
                                   camera in the IMU, p_I = T_imu_cam p_C, the inverse of Kalibr's
                                   ``T_cam_imu``), pinhole [fu, fv, cu, cv] and radtan [k1, k2, p1, p2] as
                                   rendered, ``resolution`` of the bag's images, ``rostopic`` of the bag
    DIR/kalibr_imu_chain.yaml      ``imu0``: the dataset's IMU noise densities and random walks (continuous
                                   time, the units OpenVINS and Kalibr share: m/s^2/sqrt(Hz), m/s^3/sqrt(Hz),
                                   rad/s/sqrt(Hz), rad/s^2/sqrt(Hz)), rate, ``rostopic``; an ideal IMU
                                   (identity Tw, Ta, R_IMUtoGYRO, R_IMUtoACC; zero Tg)
    DIR/T_imu_cam0_evo.json        T_I_L for ``evo_traj --transform_right`` (x y z qx qy qz qw)

The files are OpenCV FileStorage YAML (first line ``%YAML:1.0``, what
OpenVINS' parser needs). Run::

    ros2 run ov_msckf run_subscribe_msckf --ros-args -p config_path:=DIR/estimator_config.yaml
    ros2 bag play BAG

OpenVINS estimates the IMU I; our trajectory files (TUM ``T_W_L``, the EuRoC
ground truth) hold the left camera L on the exports' epoch clock (see
:mod:`recon.tum`), so compare after moving its output to L::

    evo_traj tum ov_estimate.txt --transform_right DIR/T_imu_cam0_evo.json --save_as_tum
    evo_ape euroc EUROC/mav0/state_groundtruth_estimate0/data.csv ov_estimate.tum -a

The pinhole model ignores the flat port: underwater, refraction bends the
rays away from these (air-lens) intrinsics, which is why ``calib_cam_intrinsics``
is on. The files appear together or not at all.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from bsl_base.atomic import replace_outputs
from bsl_base.jsonio import dumps_strict
from bsl_dataset.reader import open_dataset
from bsl_export.common import ExportError, quat_xyzw, refuse_foreign_outputs, rendered_stereo
from bsl_export.rosbag import TOPICS
from recon.se3 import invert_transform

__all__ = ["OPENVINS_OUTPUTS", "OPENVINS_TOPICS", "export_openvins", "openvins_files"]

OPENVINS_OUTPUTS = ("estimator_config.yaml", "kalibr_imucam_chain.yaml", "kalibr_imu_chain.yaml",
                    "T_imu_cam0_evo.json")
OPENVINS_TOPICS = {"left": TOPICS["left_image"], "right": TOPICS["right_image"], "imu": TOPICS["imu"]}
"""The topics of our ROS 2 bag that OpenVINS subscribes to."""

_HEAD = "# bsl-workbench OpenVINS"
"""The second line of every YAML file this export writes (how it recognises its own files)."""


def _num(v) -> str:
    """A float YAML 1.1 and OpenCV both read as a number (``1.0e-05``, not ``1e-05``)."""
    s = repr(float(v))
    mant, _, exp = s.partition("e")
    if exp and "." not in mant:
        s = f"{mant}.0e{exp}"
    return s


def _val(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return _num(v)
    if isinstance(v, str):
        return dumps_strict(v)  # a quoted YAML string
    if isinstance(v, (list, tuple)) and all(not isinstance(x, (list, tuple, dict)) for x in v):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    raise TypeError(f"not a scalar or flat list: {v!r}")


def _emit(doc: dict, indent: int = 0) -> list[str]:
    """Block mappings, flat lists in flow style, matrices (lists of lists) as block rows; a value may
    be ``(value, comment)``: the comment goes on its own line above the key (OpenCV's parser keeps a
    comment after a plain scalar as part of its value: ``true # c`` reads as the string "true # c")."""
    pad = " " * indent
    lines = []
    for key, v in doc.items():
        if isinstance(v, tuple) and len(v) == 2 and isinstance(v[1], str) and v[1].startswith("#"):
            v, comment = v
            lines.append(f"{pad}{comment}")
        if isinstance(v, dict):
            lines.append(f"{pad}{key}:")
            lines += _emit(v, indent + 2)
        elif isinstance(v, (list, tuple)) and v and isinstance(v[0], (list, tuple)):
            lines.append(f"{pad}{key}:")
            lines += [f"{pad}  - {_val(list(row))}" for row in v]
        else:
            lines.append(f"{pad}{key}: {_val(v)}")
    return lines


def _yaml(doc: dict, what: str) -> str:
    return "%YAML:1.0\n" + f"{_HEAD} {what}\n\n" + "\n".join(_emit(doc)) + "\n"


def _rows(T) -> list:
    return [[float(x) for x in row] for row in np.asarray(T, float)]


def openvins_files(ds) -> dict[str, str]:
    """``{file name: text}`` of :data:`OPENVINS_OUTPUTS` for an open dataset (see the module docstring).

    Raises
    ------
    ExportError
        Without an IMU (imu.csv and the rig's ``T_L_I``) or with a noise-free one.
    """
    from bsl_sensors.imu import GRAVITY_M_S2
    from calib.errors import CalibrationError
    from calib.rig_files import kalibr_camchain_dict

    imu = ds.imu()
    if imu is None or ds.T_L_I is None:
        raise ExportError(f"{ds.root}: no imu.csv: OpenVINS needs a moving rig with an IMU (rig T_L_I and a "
                          "motion section)")
    nav = ds.scene.navigation
    if not nav.noise:
        raise ExportError(f"{ds.root}: the IMU is noise-free (navigation.noise: false); OpenVINS needs non-zero "
                          "noise densities and random walks")
    try:
        chain = kalibr_camchain_dict(rendered_stereo(ds), ds.T_L_I,
                                     rostopics=(OPENVINS_TOPICS["left"], OPENVINS_TOPICS["right"]))
    except CalibrationError as e:
        raise ExportError(f"{ds.root}: {e}") from None
    imucam = {}
    for k in ("cam0", "cam1"):
        c = chain[k]
        T_imu_cam = invert_transform(np.asarray(c["T_cam_imu"], float))
        imucam[k] = {"T_imu_cam": (_rows(T_imu_cam), "# the camera in the IMU: R_CtoI, p_CinI (inverse of "
                                                     "Kalibr's T_cam_imu)"),
                     "cam_overlaps": c["cam_overlaps"], "camera_model": c["camera_model"],
                     "distortion_coeffs": c["distortion_coeffs"], "distortion_model": c["distortion_model"],
                     "intrinsics": (c["intrinsics"], "# fu, fv, cu, cv (px, as rendered)"),
                     "resolution": (c["resolution"], "# width, height of the bag's images"),
                     "rostopic": c["rostopic"], "timeshift_cam_imu": (0.0, "# t_imu = t_cam + shift (s)")}
    n = nav.imu
    eye3 = _rows(np.eye(3))
    imu_doc = {"imu0": {
        "T_i_b": _rows(np.eye(4)),
        "accelerometer_noise_density": (float(n.accel_noise_density), "# m/s^2/sqrt(Hz)"),
        "accelerometer_random_walk": (float(n.accel_random_walk), "# m/s^3/sqrt(Hz)"),
        "gyroscope_noise_density": (float(n.gyro_noise_density), "# rad/s/sqrt(Hz)"),
        "gyroscope_random_walk": (float(n.gyro_random_walk), "# rad/s^2/sqrt(Hz)"),
        "rostopic": OPENVINS_TOPICS["imu"], "time_offset": 0.0, "update_rate": (float(nav.rates_hz.imu), "# Hz"),
        "model": ("kalibr", "# an ideal IMU: unit scale, no misalignment, no g-sensitivity"),
        "Tw": eye3, "R_IMUtoGYRO": eye3, "Ta": eye3, "R_IMUtoACC": eye3, "Tg": _rows(np.zeros((3, 3)))}}
    frames = list(ds.frames)
    t_f = np.array([ds.time_s(i) for i in frames])
    cam_rate = 1.0 / float(np.median(np.diff(t_f))) if len(t_f) > 1 else 10.0
    est = {
        "verbosity": "INFO",
        "use_fej": True, "use_imuavg": True, "use_rk4int": True,
        "use_stereo": (True, "# track stereo matches between cam0 and cam1"),
        "max_cameras": 2,
        "calib_cam_extrinsics": True, "calib_cam_intrinsics": (True, "# the pinhole ignores the flat port"),
        "calib_cam_timeoffset": True,
        "max_clones": 11, "max_slam": 50, "max_slam_in_update": 25, "max_msckf_in_update": 40, "dt_slam_delay": 1,
        "gravity_mag": (float(GRAVITY_M_S2), "# m/s^2, the simulator's gravity"),
        "feat_rep_msckf": "GLOBAL_3D", "feat_rep_slam": "ANCHORED_MSCKF_INVERSE_DEPTH",
        "feat_rep_aruco": "ANCHORED_MSCKF_INVERSE_DEPTH",
        "try_zupt": False,
        "init_window_time": 2.0, "init_imu_thresh": 1.5, "init_max_disparity": 10.0, "init_max_features": 75,
        "init_dyn_use": False,
        "record_timing_information": False, "save_total_state": False,
        "use_klt": True, "num_pts": 200, "fast_threshold": 20, "grid_x": 5, "grid_y": 5, "min_px_dist": 10,
        "knn_ratio": 0.7,
        "track_frequency": (float(cam_rate), "# Hz: every frame of the bag"),
        "downsample_cameras": False, "num_opencv_threads": 4, "histogram_method": "HISTOGRAM",
        "use_aruco": False,
        "up_msckf_sigma_px": 1, "up_msckf_chi2_multipler": 1, "up_slam_sigma_px": 1, "up_slam_chi2_multipler": 1,
        "use_mask": False,
        "relative_config_imu": "kalibr_imu_chain.yaml", "relative_config_imucam": "kalibr_imucam_chain.yaml"}
    T_I_L = invert_transform(np.asarray(ds.T_L_I, float))
    q = quat_xyzw(T_I_L)
    evo = {"x": float(T_I_L[0, 3]), "y": float(T_I_L[1, 3]), "z": float(T_I_L[2, 3]),
           "qx": float(q[0]), "qy": float(q[1]), "qz": float(q[2]), "qw": float(q[3])}
    head = (f"estimator settings for {ds.scene.name} (topics of `bsl export rosbag`: "
            f"{', '.join(OPENVINS_TOPICS.values())}; images mono16, MSB-aligned)")
    return {"estimator_config.yaml": _yaml(est, head),
            "kalibr_imucam_chain.yaml": _yaml(imucam, "camera-IMU chain (TRUE rendered cameras and extrinsics)"),
            "kalibr_imu_chain.yaml": _yaml(imu_doc, "IMU noise model (TRUE values of the dataset's IMU)"),
            "T_imu_cam0_evo.json": dumps_strict(evo, indent=1) + "\n"}


def _refuse_existing(out: Path) -> None:
    """Refuse an ``out`` that holds one of our file names not written by this export."""
    def ours(name, p):
        head = p.read_bytes()[:256]
        return (head.startswith(b"{") and b'"qw"' in head) if name.endswith(".json") else \
            head.startswith(b"%YAML:1.0\n" + _HEAD.encode())

    refuse_foreign_outputs(out, OPENVINS_OUTPUTS, ours, "openvins")


def export_openvins(dataset, out, force: bool = False) -> dict:
    """Write OpenVINS' configuration for ``dataset``'s ROS 2 bag into ``out`` (see the module docstring).

    Parameters
    ----------
    dataset : str or os.PathLike
        A rendered moving-rig dataset with an IMU.
    out : str or os.PathLike
        Output folder; the files of :data:`OPENVINS_OUTPUTS` an earlier export wrote are replaced
        together; a file of those names that it did not write is refused (nothing written) unless ``force``.

    Returns
    -------
    dict
        ``{"topics": OPENVINS_TOPICS, "resolution": (width, height), "files": [paths]}``.
    """
    ds = open_dataset(dataset)
    out = Path(out)
    files = openvins_files(ds)
    if not force:
        _refuse_existing(out)
    elif os.path.lexists(out) and not out.is_dir():
        raise ExportError(f"--out {out} exists and is not a folder; choose another --out")
    with replace_outputs(out, OPENVINS_OUTPUTS) as stage:
        for name, text in files.items():
            (stage / name).write_text(text)
    L = ds.rig.left
    return {"topics": dict(OPENVINS_TOPICS), "resolution": (int(L.width), int(L.height)),
            "files": [out / n for n in OPENVINS_OUTPUTS]}
