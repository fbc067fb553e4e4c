"""Kalibr round trip: a camera-IMU dataset as Kalibr's inputs, beside the true values.

``export_kalibr(DATASET, DIR)`` writes

* ``DIR/target.yaml``: the dataset's board as a Kalibr target. Kalibr knows
  checkerboards and aprilgrids, not ChArUco: render a checkerboard sequence
  (``scenes/calib_imu_checkerboard.yaml``, a moving rig in front of a static
  8x6-corner checkerboard, with the rig's IMU) for Kalibr;
* ``DIR/kalibr.bag``: a ROS 1 bag (rosbags) with ``/cam0/image_raw``,
  ``/cam1/image_raw`` (``sensor_msgs/Image`` mono8: the top 8 bits of the
  DN, which is what Kalibr's 16-bit path (``/256``) would keep of a full-range
  16-bit image and all it detects corners on) and ``/imu0`` (``sensor_msgs/Imu``, in I);
* ``DIR/camchain_truth.yaml`` and ``DIR/imu_truth.yaml``: the rendered
  cameras, ``T_cn_cnm1``, ``T_cam_imu`` and the IMU noise in Kalibr's own
  format (:func:`calib.rig_files.kalibr_camchain_dict`, :func:`calib.rig_files.kalibr_imu_dict`),
  to compare with what ``kalibr_calibrate_imu_camera`` returns.

Run Kalibr on them, e.g.::

    kalibr_calibrate_imu_camera --bag DIR/kalibr.bag --target DIR/target.yaml \\
        --cam DIR/camchain_truth.yaml --imu DIR/imu_truth.yaml

Stamps: ``epoch_ns + t * 1e9`` of the camera-clock time. The files appear
together or not at all.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import yaml

from bsl_base.atomic import replace_outputs
from bsl_dataset.reader import open_dataset
from bsl_export.common import ExportError, refuse_foreign_outputs, rendered_stereo, stamps_ns
from bsl_export.euroc import to_8bit
from recon.tum import DEFAULT_EPOCH_NS
from scenes.schema import BoardTarget

__all__ = ["KALIBR_OUTPUTS", "KALIBR_TOPICS", "export_kalibr", "kalibr_target_dict"]

KALIBR_TOPICS = {"left": "/cam0/image_raw", "right": "/cam1/image_raw", "imu": "/imu0"}
KALIBR_OUTPUTS = ("target.yaml", "kalibr.bag", "camchain_truth.yaml", "imu_truth.yaml")


def kalibr_target_dict(board: BoardTarget) -> dict:
    """Kalibr's checkerboard target YAML of a board target (inner corners, square size in m).

    Raises
    ------
    ExportError
        For a ChArUco board (Kalibr has no such target).
    """
    if board.pattern != "checkerboard":
        raise ExportError(f"board {board.name or ''!r} is {board.pattern}: Kalibr supports checkerboards and "
                          "aprilgrids, not ChArUco; render scenes/calib_imu_checkerboard.yaml (a checkerboard "
                          "camera-IMU sequence) for Kalibr")
    cols, rows = board.squares
    return {"target_type": "checkerboard", "targetCols": int(cols) - 1, "targetRows": int(rows) - 1,
            "rowSpacingMeters": float(board.square_m), "colSpacingMeters": float(board.square_m)}


def _board(ds) -> BoardTarget:
    boards = [t for t in ds.scene.targets if isinstance(t, BoardTarget)]
    if len(boards) != 1:
        raise ExportError(f"{ds.root}: a Kalibr export needs exactly one board target in the scene, found "
                          f"{len(boards)}")
    return boards[0]


def _camchain(ds) -> dict:
    from calib.rig_files import kalibr_camchain_dict

    return kalibr_camchain_dict(rendered_stereo(ds), ds.T_L_I, rostopics=(KALIBR_TOPICS["left"], KALIBR_TOPICS["right"]))


def _imu_yaml(ds) -> dict:
    from calib.rig_files import kalibr_imu_dict

    nav = ds.scene.navigation
    if not nav.noise:
        raise ExportError(f"{ds.root}: the IMU is noise-free (navigation.noise: false); Kalibr needs non-zero "
                          "noise densities")
    n = nav.imu
    return kalibr_imu_dict(accelerometer_noise_density=n.accel_noise_density,
                           accelerometer_random_walk=n.accel_random_walk, gyroscope_noise_density=n.gyro_noise_density,
                           gyroscope_random_walk=n.gyro_random_walk, update_rate_hz=nav.rates_hz.imu,
                           rostopic=KALIBR_TOPICS["imu"])


def _write_bag(path: Path, ds, imu, epoch_ns: int, progress: bool) -> dict:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore
    from bsl_base.progress import tqdm  # tqdm on a terminal, a few plain lines in a log

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types

    def header(seq, stamp, frame_id):
        sec, nsec = divmod(int(stamp), 10 ** 9)
        return T["std_msgs/msg/Header"](seq=seq, stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                        frame_id=frame_id)

    def vec3(v):
        return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    frames = list(ds.frames)
    st_f = stamps_ns([ds.time_s(i) for i in frames], epoch_ns)
    st_i = stamps_ns(imu.t_s, epoch_ns)
    events = sorted([(int(s), 0, k) for k, s in enumerate(st_i)]
                    + [(int(s), 1, k) for k, s in enumerate(st_f)])
    counts = {t: 0 for t in KALIBR_TOPICS.values()}
    with Writer(path) as w:
        conns = {n: w.add_connection(KALIBR_TOPICS[n], "sensor_msgs/msg/Image" if n != "imu" else "sensor_msgs/msg/Imu",
                                     typestore=ts, callerid=CALLERID) for n in ("left", "right", "imu")}
        for s, kind, k in tqdm(events, desc=f"kalibr {path.name}", unit="msg", disable=not progress, file=sys.stderr):
            if kind == 0:
                msg = T["sensor_msgs/msg/Imu"](
                    header=header(k, s, "imu"),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=np.array([-1.0] + [0.0] * 8), angular_velocity=vec3(imu.gyro_rad_s[k]),
                    angular_velocity_covariance=np.zeros(9), linear_acceleration=vec3(imu.accel_m_s2[k]),
                    linear_acceleration_covariance=np.zeros(9))
                w.write(conns["imu"], s, ts.serialize_ros1(msg, msg.__msgtype__))
                counts[KALIBR_TOPICS["imu"]] += 1
                continue
            for name in ("left", "right"):
                img = to_8bit(ds.image(name, frames[k]), ds.bit_depth(name))
                h, wd = img.shape
                msg = T["sensor_msgs/msg/Image"](header=header(k, s, f"cam{0 if name == 'left' else 1}"), height=h,
                                                 width=wd, encoding="mono8", is_bigendian=0, step=wd,
                                                 data=np.ascontiguousarray(img).reshape(-1))
                w.write(conns[name], s, ts.serialize_ros1(msg, msg.__msgtype__))
                counts[KALIBR_TOPICS[name]] += 1
    return counts


CALLERID = "/bsl_workbench_export"
"""The caller id of every connection in ``kalibr.bag``: how a later export knows the bag is its own."""

_HEADS = {"target.yaml": b"# Kalibr target of ", "camchain_truth.yaml": b"# the TRUE rendered cameras",
          "imu_truth.yaml": b"# the TRUE IMU noise model"}


def _bag_is_ours(path: Path) -> bool:
    """True if ``path`` is a ROS 1 bag whose connections carry :data:`CALLERID` (read from the bag
    header's index position: the connection records after the chunks)."""
    import struct

    try:
        with open(path, "rb") as f:
            if f.read(13) != b"#ROSBAG V2.0\n":
                return False
            (hlen,) = struct.unpack("<I", f.read(4))
            head, fields = f.read(hlen), {}
            i = 0
            while i + 4 <= len(head):
                (n,) = struct.unpack("<I", head[i:i + 4])
                name, _, value = head[i + 4:i + 4 + n].partition(b"=")
                fields[name] = value
                i += 4 + n
            if len(fields.get(b"index_pos", b"")) != 8:
                return False
            f.seek(struct.unpack("<Q", fields[b"index_pos"])[0])
            return b"callerid=" + CALLERID.encode() in f.read(1 << 20)
    except (OSError, struct.error):
        return False


def _refuse_foreign_outputs(out: Path) -> None:
    """Refuse to replace any of :data:`KALIBR_OUTPUTS` in ``out`` that this export did not write (one
    ExportError line): its YAML files start with its own comment line, its bag's connections carry
    :data:`CALLERID`."""
    refuse_foreign_outputs(out, KALIBR_OUTPUTS, lambda name, p: _bag_is_ours(p) if name == "kalibr.bag"
                           else p.read_bytes()[:128].startswith(_HEADS[name]), "kalibr")


def export_kalibr(dataset, out, epoch_ns: int = DEFAULT_EPOCH_NS, progress: bool = True,
                  force: bool = False) -> dict:
    """Write Kalibr's inputs for a camera-IMU dataset into ``out`` (see the module docstring).

    Parameters
    ----------
    dataset : str or os.PathLike
        A rendered dataset with one checkerboard target and ``imu.csv`` (a moving rig with an IMU).
    out : str or os.PathLike
        Output folder; the files of :data:`KALIBR_OUTPUTS` there are replaced together, if an
        earlier export wrote them; one it did not write (e.g. your own ``target.yaml``) is
        refused, nothing deleted, unless ``force``.
    epoch_ns : int
        ns since the Unix epoch of the camera clock's time 0 (> 0).

    Returns
    -------
    dict
        ``{topic: message count}`` of the bag and ``"files"``: the paths written.
    """
    ds = open_dataset(dataset)
    stamps_ns([0.0], epoch_ns)
    target = kalibr_target_dict(_board(ds))
    imu = ds.imu()
    if imu is None or ds.T_L_I is None:
        raise ExportError(f"{ds.root}: no imu.csv: a Kalibr camera-IMU export needs a moving rig with an IMU "
                          "(rig T_L_I and a motion section)")
    camchain, imu_yaml = _camchain(ds), _imu_yaml(ds)
    out = Path(out)
    if not force:
        _refuse_foreign_outputs(out)
    with replace_outputs(out, KALIBR_OUTPUTS) as stage:
        dump = lambda d: yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=120)  # noqa: E731
        (stage / "target.yaml").write_text(f"# Kalibr target of {ds.scene.name} (inner corners; square size, m)\n"
                                           + dump(target))
        (stage / "camchain_truth.yaml").write_text("# the TRUE rendered cameras (Kalibr camchain conventions)\n"
                                                   + dump(camchain))
        (stage / "imu_truth.yaml").write_text("# the TRUE IMU noise model (Kalibr units)\n" + dump(imu_yaml))
        counts = _write_bag(stage / "kalibr.bag", ds, imu, epoch_ns, progress)
    return {**counts, "files": [out / n for n in KALIBR_OUTPUTS]}
