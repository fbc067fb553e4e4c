"""A dataset as a ROS 2 bag (MCAP by default, sqlite3 on request), written with
the pure-Python ``rosbags`` package (message definitions of ROS 2 Humble).

Topics (frames: :mod:`bsl_export.common`; stamps ``epoch_ns + t * 1e9`` of the
camera-clock time ``t``; each message's bag time equals its header stamp):

================================  ======================================  =====================================
topic                             type                                    content
================================  ======================================  =====================================
``/left/image_raw``, ``/right/…`` ``sensor_msgs/msg/Image``               ``mono16``, MSB-aligned as the PNGs:
                                                                          ``DN << (16 - bit_depth)`` (a camera's
                                                                          Mono12-in-16; ``>> (16 - bit_depth)``
                                                                          gives the raw DN back)
``/left/camera_info``, ``/right…`` ``sensor_msgs/msg/CameraInfo``         ``plumb_bob``: K, D of the air lens; R = I,
                                                                          P = [K | 0] (images are not rectified)
``/imu/data``                     ``sensor_msgs/msg/Imu``                 gyro, specific force in ``imu``; no
                                                                          orientation (covariance[0] = -1);
                                                                          covariance diag(density^2 * rate)
``/dvl/twist``                    ``geometry_msgs/msg/TwistWith…Stamped`` valid bottom-track velocities in ``dvl``
                                                                          (drop-outs are not published);
                                                                          linear variance sigma^2, angular -1
``/pressure``                     ``sensor_msgs/msg/FluidPressure``       Pa; variance sigma^2 + resolution^2 / 12
``/scan/points``                  ``sensor_msgs/msg/PointCloud2``         ``--recon DIR``: ``scans/NNNNNN.ply``, x y z
                                                                          float32 in ``left_camera_optical``
                                                                          (``map`` for a PLY whose frame is W)
``/tf_static``                    ``tf2_msgs/msg/TFMessage``              ``base_link`` -> cameras and sensors,
                                                                          ``map`` -> ``odom`` (identity); once,
                                                                          transient-local
``/tf``                           ``tf2_msgs/msg/TFMessage``              ground truth ``odom`` -> ``base_link``
                                                                          per frame
``/ground_truth/odom``            ``nav_msgs/msg/Odometry``               the same pose; twist in ``base_link``
                                                                          (from the scene's motion; zero for a
                                                                          static rig or poses given directly)
``/rig``                          ``std_msgs/msg/String``                 :func:`bsl_export.common.rig_yaml_text`
                                                                          (flat ports, extrinsics), once
================================  ======================================  =====================================

The flat port cannot be expressed in CameraInfo: the rig YAML is on ``/rig``
and in the bag's ``custom_data`` (``bsl.rig_yaml``) of ``metadata.yaml``; so are
the sensors' bits (``bsl.bit_depth_left``, ``bsl.bit_depth_right``), by which the
``mono16`` images are shifted.
The bag folder appears whole or not at all (staged, then renamed).
``metadata.yaml`` is rosbag2 format version 8, the oldest rosbags writes; an
older ``ros2 bag`` that refuses it can rebuild it with ``ros2 bag reindex``.
"""
from __future__ import annotations

import heapq
import os
import sys
from pathlib import Path

import numpy as np

from bsl_base.atomic import replace_outputs
from bsl_dataset.reader import open_dataset, require_all_frames
from bsl_export.common import (FRAME, R_BASE_OPTICAL, ExportError, T_W_base, quat_xyzw, rig_yaml_text,
                               scene_trajectory, stamps_ns, static_frames)
from recon.tum import DEFAULT_EPOCH_NS

__all__ = ["RosbagSummary", "STORAGES", "TOPICS", "export_rosbag"]

STORAGES = ("mcap", "sqlite3")
TOPICS = {"left_image": "/left/image_raw", "right_image": "/right/image_raw", "left_info": "/left/camera_info",
          "right_info": "/right/camera_info", "imu": "/imu/data", "dvl": "/dvl/twist", "pressure": "/pressure",
          "points": "/scan/points", "tf_static": "/tf_static", "tf": "/tf", "odom": "/ground_truth/odom",
          "rig": "/rig"}
_TYPES = {"left_image": "sensor_msgs/msg/Image", "right_image": "sensor_msgs/msg/Image",
          "left_info": "sensor_msgs/msg/CameraInfo", "right_info": "sensor_msgs/msg/CameraInfo",
          "imu": "sensor_msgs/msg/Imu", "dvl": "geometry_msgs/msg/TwistWithCovarianceStamped",
          "pressure": "sensor_msgs/msg/FluidPressure", "points": "sensor_msgs/msg/PointCloud2",
          "tf_static": "tf2_msgs/msg/TFMessage", "tf": "tf2_msgs/msg/TFMessage", "odom": "nav_msgs/msg/Odometry",
          "rig": "std_msgs/msg/String"}


class RosbagSummary(dict):
    """``{topic: message count}`` of a written bag, with ``path`` and ``duration_s``."""

    path: Path
    duration_s: float
    partial: str | None = None


class _Msgs:
    """Message builders on one rosbags typestore (ROS 2)."""

    def __init__(self, ts):
        self.ts = ts
        self.T = ts.types

    def header(self, stamp_ns: int, frame_id: str):
        sec, nsec = divmod(int(stamp_ns), 10 ** 9)
        return self.T["std_msgs/msg/Header"](stamp=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                             frame_id=frame_id)

    def vec3(self, v):
        return self.T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quat(self, q):
        return self.T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    def image(self, stamp, frame_id, dn: np.ndarray, bit_depth: int = 16):
        """``mono16`` of raw DN with ``bit_depth`` bits, MSB-aligned: ``dn << (16 - bit_depth)``."""
        h, w = dn.shape
        shifted = np.asarray(dn, np.uint16) << np.uint16(16 - int(bit_depth))
        data = np.frombuffer(np.ascontiguousarray(shifted, dtype="<u2").tobytes(), dtype=np.uint8)
        return self.T["sensor_msgs/msg/Image"](header=self.header(stamp, frame_id), height=h, width=w,
                                               encoding="mono16", is_bigendian=0, step=2 * w, data=data)

    def camera_info(self, stamp, frame_id, cam):
        K = np.asarray(cam.K, float)
        d = np.zeros(5) if getattr(cam, "dist", None) is None else np.asarray(cam.dist, float)
        P = np.hstack([K, np.zeros((3, 1))])
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return self.T["sensor_msgs/msg/CameraInfo"](
            header=self.header(stamp, frame_id), height=int(cam.height), width=int(cam.width),
            distortion_model="plumb_bob", d=d, k=K.ravel(), r=np.eye(3).ravel(), p=P.ravel(), binning_x=0,
            binning_y=0, roi=roi)

    def transform(self, stamp, parent, child, T):
        tr = self.T["geometry_msgs/msg/Transform"](translation=self.vec3(T[:3, 3]), rotation=self.quat(quat_xyzw(T)))
        return self.T["geometry_msgs/msg/TransformStamped"](header=self.header(stamp, parent), child_frame_id=child,
                                                            transform=tr)

    def tf(self, transforms):
        return self.T["tf2_msgs/msg/TFMessage"](transforms=list(transforms))

    def imu(self, stamp, gyro, accel, var_g, var_a):
        cov_o = np.zeros(9)
        cov_o[0] = -1.0  # no orientation estimate (sensor_msgs/Imu convention)
        return self.T["sensor_msgs/msg/Imu"](
            header=self.header(stamp, FRAME["imu"]), orientation=self.quat((0.0, 0.0, 0.0, 1.0)),
            orientation_covariance=cov_o, angular_velocity=self.vec3(gyro),
            angular_velocity_covariance=np.diag([var_g] * 3).ravel(), linear_acceleration=self.vec3(accel),
            linear_acceleration_covariance=np.diag([var_a] * 3).ravel())

    def twist_cov(self, stamp, v, var_v):
        cov = np.zeros((6, 6))
        cov[:3, :3] = np.eye(3) * var_v
        cov[3:, 3:] = -np.eye(3)  # angular rate: not measured
        tw = self.T["geometry_msgs/msg/Twist"](linear=self.vec3(v), angular=self.vec3((0.0, 0.0, 0.0)))
        return self.T["geometry_msgs/msg/TwistWithCovarianceStamped"](
            header=self.header(stamp, FRAME["dvl"]),
            twist=self.T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=cov.ravel()))

    def pressure(self, stamp, p_pa, var):
        return self.T["sensor_msgs/msg/FluidPressure"](header=self.header(stamp, FRAME["pressure"]),
                                                       fluid_pressure=float(p_pa), variance=float(var))

    def points(self, stamp, frame_id, P: np.ndarray):
        P = np.ascontiguousarray(np.asarray(P, float)[np.all(np.isfinite(P), axis=1)], dtype="<f4")
        PF = self.T["sensor_msgs/msg/PointField"]
        fields = [PF(name=n, offset=4 * k, datatype=PF.FLOAT32, count=1) for k, n in enumerate("xyz")]
        return self.T["sensor_msgs/msg/PointCloud2"](
            header=self.header(stamp, frame_id), height=1, width=len(P), fields=fields, is_bigendian=False,
            point_step=12, row_step=12 * len(P), data=np.frombuffer(P.tobytes(), dtype=np.uint8), is_dense=True)

    def odometry(self, stamp, T_W_b, v_b, w_b):
        pose = self.T["geometry_msgs/msg/Pose"](
            position=self.T["geometry_msgs/msg/Point"](x=float(T_W_b[0, 3]), y=float(T_W_b[1, 3]),
                                                       z=float(T_W_b[2, 3])),
            orientation=self.quat(quat_xyzw(T_W_b)))
        tw = self.T["geometry_msgs/msg/Twist"](linear=self.vec3(v_b), angular=self.vec3(w_b))
        return self.T["nav_msgs/msg/Odometry"](
            header=self.header(stamp, FRAME["odom"]), child_frame_id=FRAME["rig"],
            pose=self.T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=self.T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=np.zeros(36)))

    def string(self, text):
        return self.T["std_msgs/msg/String"](data=text)


def _ground_truth_twist(ds, t_s: np.ndarray, T_W_L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3) linear and angular velocity of ``base_link`` in ``base_link`` (m/s, rad/s)."""
    zero = np.zeros((len(t_s), 3))
    traj = scene_trajectory(ds)
    if traj is None:
        return zero, zero
    v_W = np.asarray(traj.velocity_world(t_s), float).reshape(-1, 3)
    w_L = np.asarray(traj.angular_velocity_body(t_s), float).reshape(-1, 3)
    R_L_W = np.transpose(T_W_L[:, :3, :3], (0, 2, 1))
    v_b = np.einsum("ij,njk,nk->ni", R_BASE_OPTICAL, R_L_W, v_W)
    return v_b, w_L @ R_BASE_OPTICAL.T


def _imu_variances(nav) -> tuple[float, float]:
    if not nav.noise:
        return 0.0, 0.0
    rate = float(nav.rates_hz.imu)
    return nav.imu.gyro_noise_density ** 2 * rate, nav.imu.accel_noise_density ** 2 * rate


def _recon_scans(recon) -> dict[int, Path]:
    folder = Path(recon) / "scans"
    if not folder.is_dir():
        raise ExportError(f"{recon}: no scans/ folder (expected scans/NNNNNN.ply from `bsl reconstruct`)")
    out = {}
    for p in sorted(folder.glob("*.ply")):
        if p.stem.isdigit():
            out[int(p.stem)] = p
    if not out:
        raise ExportError(f"{folder}: no NNNNNN.ply scans")
    return out


def _streams(ds, m: _Msgs, epoch_ns: int, recon=None):
    """Per topic key, a list of ``(stamp_ns, message factory)`` in time order (lists, not generators:
    a generator would see the loop variables' last values)."""
    frames = list(ds.frames)
    t_f = np.array([ds.time_s(i) for i in frames])
    st_f = stamps_ns(t_f, epoch_ns)
    out = {}
    for cam in ("left", "right"):
        bits = ds.bit_depth[cam]
        out[f"{cam}_image"] = [(s, (lambda i=i, s=s, cam=cam, bits=bits: m.image(s, FRAME[cam], ds.image(cam, i),
                                                                                  bits)))
                               for i, s in zip(frames, st_f)]
        out[f"{cam}_info"] = [(s, (lambda s=s, cam=cam: m.camera_info(s, FRAME[cam], ds.rig.camera(cam))))
                              for s in st_f]
    nav = ds.scene.navigation
    imu = ds.imu()
    if imu is not None:
        vg, va = _imu_variances(nav)
        st = stamps_ns(imu.t_s, epoch_ns)
        out["imu"] = [(s, (lambda k=k, s=s: m.imu(s, imu.gyro_rad_s[k], imu.accel_m_s2[k], vg, va)))
                      for k, s in enumerate(st)]
    dvl = ds.dvl()
    if dvl is not None:
        var_v = nav.dvl.velocity_sigma_m_s ** 2 if nav.noise else 0.0
        st = stamps_ns(dvl.t_s, epoch_ns)
        out["dvl"] = [(s, (lambda k=k, s=s: m.twist_cov(s, dvl.velocity_D_m_s[k], var_v)))
                      for k, s in enumerate(st) if dvl.valid[k]]
    pr = ds.pressure()
    if pr is not None:
        var_p = ((nav.pressure.sigma_mbar * 100) ** 2 + (nav.pressure.resolution_mbar * 100) ** 2 / 12
                 if nav.noise else 0.0)
        st = stamps_ns(pr.t_s, epoch_ns)
        out["pressure"] = [(s, (lambda k=k, s=s: m.pressure(s, pr.pressure_pa[k], var_p))) for k, s in enumerate(st)]
    if recon is not None:
        from recon.scan import read_ply

        scans = _recon_scans(recon)
        unknown = sorted(set(scans) - set(frames))
        if unknown:
            raise ExportError(f"{scans[unknown[0]]}: frame {unknown[0]} is not in the dataset {ds.root}")
        def cloud(i):
            ply = read_ply(scans[i])
            if ply.frame not in (None, "L", "W"):
                raise ExportError(f"{scans[i]}: points in frame {ply.frame!r}; expected L (a scan) or W (a map)")
            frame_id = FRAME["world"] if ply.frame == "W" else FRAME["left"]
            return m.points(int(stamps_ns([ds.time_s(i)], epoch_ns)[0]), frame_id, ply.points)

        out["points"] = [(int(stamps_ns([ds.time_s(i)], epoch_ns)[0]), (lambda i=i: cloud(i))) for i in sorted(scans)]
    s0 = int(st_f[0])
    static = [m.transform(s0, FRAME["rig"], child, T) for child, T in static_frames(ds).items()]
    static.append(m.transform(s0, FRAME["world"], FRAME["odom"], np.eye(4)))
    out["tf_static"] = [(s0, lambda: m.tf(static))]
    out["rig"] = [(s0, lambda: m.string(rig_yaml_text(ds)))]
    T_W_L = np.stack([ds.T_W_L(i) for i in frames])
    T_W_b = T_W_base(T_W_L)
    v_b, w_b = _ground_truth_twist(ds, t_f, T_W_L)
    out["tf"] = [(s, (lambda k=k, s=s: m.tf([m.transform(s, FRAME["odom"], FRAME["rig"], T_W_b[k])])))
                 for k, s in enumerate(st_f)]
    out["odom"] = [(s, (lambda k=k, s=s: m.odometry(s, T_W_b[k], v_b[k], w_b[k]))) for k, s in enumerate(st_f)]
    return out


def _keyed(key: str, it):
    """``(stamp, n, key, factory)`` of one stream (n: its order within the stream)."""
    for n, (stamp, factory) in enumerate(it):
        yield stamp, n, key, factory


def _latched_qos():
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)
    return [Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, zero, zero,
                QosLiveliness.AUTOMATIC, zero, False)]


def _refuse_foreign_out(out: Path) -> None:
    """Refuse to replace an ``out`` that is not a bag this export wrote (one ExportError line): an
    earlier bag of ``export_rosbag`` is a folder holding only ``metadata.yaml`` (with the
    ``bsl.dataset`` custom data it writes) and ``.mcap`` / ``.db3`` files."""
    if not os.path.lexists(out):
        return
    why = None
    if out.is_symlink() or not out.is_dir():
        why = "is not a folder"
    else:
        meta = out / "metadata.yaml"
        try:
            text = meta.read_text(errors="replace") if meta.is_file() else ""
        except OSError:
            text = ""
        other = sorted(p.name for p in out.iterdir()
                       if not (p.name == "metadata.yaml" or p.suffix in (".mcap", ".db3")) or not p.is_file())
        if "bsl.dataset" not in text:
            why = "is not a bag bsl export rosbag wrote (no metadata.yaml with bsl.dataset)"
        elif other:
            why = f"holds {len(other)} file(s) besides the bag (e.g. {other[0]})"
    if why:
        raise ExportError(f"--out {out} exists and {why}: not replaced (nothing was written); choose another "
                          "--out, or pass --force to replace it")


def export_rosbag(dataset, out, storage: str = "mcap", recon=None, epoch_ns: int = DEFAULT_EPOCH_NS,
                  progress: bool = True, partial: bool = False, force: bool = False) -> RosbagSummary:
    """Write ``dataset`` as a ROS 2 bag folder ``out`` (topics in the module docstring).

    Parameters
    ----------
    dataset : str or os.PathLike
        A rendered dataset folder (every file is checked against its manifest).
    out : str or os.PathLike
        The bag folder to write (``metadata.yaml`` + one ``.mcap`` or ``.db3``); an
        earlier bag of this export there is replaced only once the new bag is complete;
        anything else at ``out`` is refused (nothing deleted) unless ``force``.
    storage : {"mcap", "sqlite3"}
    recon : str or os.PathLike, optional
        A reconstruction folder (``scans/NNNNNN.ply``, points in L) for ``/scan/points``.
    epoch_ns : int
        ns since the Unix epoch of the camera clock's time 0 (> 0).
    partial : bool
        Export a dataset whose render did not finish (default: refused, naming the missing frames;
        :func:`bsl_dataset.reader.require_all_frames`).
    force : bool
        Replace whatever is at ``out``.

    Returns
    -------
    RosbagSummary
        Message count per topic, the bag path, its duration and ``partial`` (the line saying how
        many frames a partial dataset gave, or None).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    from bsl_base.progress import tqdm  # tqdm on a terminal, a few plain lines in a log

    if storage not in STORAGES:
        raise ExportError(f"--storage: expected one of {', '.join(STORAGES)}, got {storage!r}")
    ds = open_dataset(dataset)
    note = require_all_frames(ds, partial)
    stamps_ns([0.0], epoch_ns)  # check the epoch before anything is written
    out = Path(out)
    if not force:
        _refuse_foreign_out(out)
    m = _Msgs(get_typestore(Stores.ROS2_HUMBLE))
    streams = _streams(ds, m, epoch_ns, recon)
    counts = {TOPICS[k]: 0 for k in streams}
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    t_lo, t_hi = None, None
    with replace_outputs(out.parent, [out.name]) as stage:
        w = Writer(stage / out.name, version=8, storage_plugin=plugin)
        w.set_custom_data("bsl.rig_yaml", rig_yaml_text(ds))
        w.set_custom_data("bsl.dataset", Path(dataset).resolve().name)
        w.set_custom_data("bsl.epoch_ns", str(int(epoch_ns)))
        for cam in ("left", "right"):
            w.set_custom_data(f"bsl.bit_depth_{cam}", str(ds.bit_depth[cam]))
        w.open()
        try:
            conns = {k: w.add_connection(TOPICS[k], _TYPES[k], typestore=m.ts,
                                         offered_qos_profiles=_latched_qos() if k in ("tf_static", "rig") else ())
                     for k in streams}
            merged = heapq.merge(*(_keyed(k, it) for k, it in streams.items()), key=lambda x: (x[0], x[2], x[1]))
            for s, _, k, factory in tqdm(merged, desc=f"rosbag {out.name}", unit="msg", disable=not progress,
                                         file=sys.stderr, total=sum(len(v) for v in streams.values())):
                msg = factory()
                w.write(conns[k], int(s), m.ts.serialize_cdr(msg, msg.__msgtype__))
                counts[TOPICS[k]] += 1
                t_lo = s if t_lo is None else min(t_lo, s)
                t_hi = s if t_hi is None else max(t_hi, s)
        finally:
            w.close()
    summary = RosbagSummary(counts)
    summary.path = out
    summary.partial = note
    summary.duration_s = 0.0 if t_lo is None else (t_hi - t_lo) * 1e-9
    return summary
