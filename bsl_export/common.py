"""What the exports share: the error type, ROS frame names (REP-103/105),
timestamps from an epoch, and the rig description the ROS messages cannot hold.

Frames
------
``base_link`` is the rig: its origin is the left camera's optical centre,
its axes follow REP-103 (x forward = the cameras' viewing direction, y left,
z up in the image's sense), so ``T_base_L`` is a pure rotation
(:data:`R_BASE_OPTICAL`). Camera frames are REP-103 optical frames (x right,
y down, z forward: our ``L`` and ``R``). ``imu``, ``dvl`` and ``pressure``
are the sensor frames I, D, P of the rig YAML. The world W is ``map``
(REP-105); ``odom`` coincides with ``map`` (a static identity).
"""
from __future__ import annotations

import json

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from bsl_base.errors import BslError
from recon.se3 import invert_transform

__all__ = ["ExportError", "FRAME", "R_BASE_OPTICAL", "T_W_base", "T_base_L", "quat_xyzw",
           "rendered_stereo", "rig_yaml_text",
           "scene_trajectory", "stamps_ns", "static_frames"]

FRAME = {"rig": "base_link", "left": "left_camera_optical", "right": "right_camera_optical", "imu": "imu",
         "dvl": "dvl", "pressure": "pressure", "world": "map", "odom": "odom"}
"""ROS frame id of each of our frames."""

R_BASE_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation from an optical frame (x right, y down, z forward) to REP-103 body axes (x forward, y left, z up)."""


class ExportError(BslError):
    """A dataset cannot be exported as asked."""


def T_base_L() -> np.ndarray:
    """(4, 4) the left camera L in ``base_link`` (same origin, REP-103 axes)."""
    T = np.eye(4)
    T[:3, :3] = R_BASE_OPTICAL
    return T


def quat_xyzw(T: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion x, y, z, w of the rotation of a (4, 4) transform (w >= 0)."""
    q = Rotation.from_matrix(np.asarray(T, float)[:3, :3]).as_quat()
    return -q if q[3] < 0 else q


def stamps_ns(t_s, epoch_ns: int) -> np.ndarray:
    """int64 ns stamps ``epoch_ns + round(t_s * 1e9)`` of camera-clock times ``t_s`` (s)."""
    if isinstance(epoch_ns, bool) or not isinstance(epoch_ns, (int, np.integer)) or not 0 < epoch_ns < 2 ** 62:
        raise ExportError(f"epoch: expected an integer number of ns in (0, 2**62), got {epoch_ns!r}")
    t = np.asarray(t_s, float)
    out = int(epoch_ns) + np.round(t * 1e9).astype(np.int64)
    if np.any(out <= 0):
        raise ExportError(f"epoch {epoch_ns} ns: a stamp would be <= 0 (earliest time {t.min():.9g} s)")
    return out


def static_frames(ds) -> dict[str, np.ndarray]:
    """``{child frame id: T_base_child (4, 4)}`` of the rig's sensors (those it has)."""
    T_bL = T_base_L()
    out = {FRAME["left"]: T_bL, FRAME["right"]: T_bL @ ds.rig.T_L_R}
    if ds.T_L_I is not None:
        out[FRAME["imu"]] = T_bL @ ds.T_L_I
    if ds.T_L_D is not None:
        out[FRAME["dvl"]] = T_bL @ ds.T_L_D
    out[FRAME["pressure"]] = T_bL @ ds.T_L_P
    return out


def T_W_base(T_W_L: np.ndarray) -> np.ndarray:
    """(..., 4, 4) ``base_link`` in the world from the left camera's pose."""
    return np.asarray(T_W_L, float) @ invert_transform(T_base_L())


def rendered_stereo(ds):
    """The rendered cameras of an open dataset as a :class:`calib.stereo.StereoCameras` (``K_L``,
    ``dist_L``, ``K_R``, ``dist_R``, ``T_L_R``, ``image_size`` = (width, height) of the images), what
    :func:`calib.rig_files.kalibr_camchain_dict` reads."""
    from calib.stereo import StereoCameras

    L, R = ds.rig.left, ds.rig.right
    zero = np.zeros(5)
    return StereoCameras(
        K_L=np.asarray(L.K), dist_L=zero if L.dist is None else np.asarray(L.dist), K_R=np.asarray(R.K),
        dist_R=zero if R.dist is None else np.asarray(R.dist), T_L_R=np.asarray(ds.rig.T_L_R),
        image_size=(int(L.width), int(L.height)))


def rig_yaml_text(ds) -> str:
    """The rig as one YAML document: what a ROS CameraInfo cannot hold (the flat ports,
    the extrinsics of every sensor), at full resolution (``rig``, our rig YAML) and as
    rendered (``rendered_cameras``: K, size, distortion and port per camera after
    ``resolution_scale``, and ``T_L_R``). Units SI; ``T_A_B`` maps points in B to A."""
    cams = {}
    for name in ("left", "right"):
        c = ds.rig.camera(name)
        cams[name] = {"K": np.asarray(c.K).tolist(), "width": int(c.width), "height": int(c.height),
                      "dist": None if getattr(c, "dist", None) is None else [float(v) for v in c.dist],
                      "port": c.port.as_dict(), "frame_id": FRAME[name]}
    doc = {"format": "bsl-rig/1",
           "frames": dict(FRAME),
           "T_base_link_L": T_base_L().tolist(),
           "resolution_scale": float(ds.scene.render.resolution_scale),
           "rendered_cameras": {**cams, "T_L_R": np.asarray(ds.rig.T_L_R).tolist()},
           "rig": ds.scene.rig.model_dump(mode="json", exclude_none=True)}
    doc = json.loads(json.dumps(doc))  # plain Python numbers (numpy scalars are not YAML)
    head = ("# bsl-workbench rig: flat ports (n into the water, d to the inner glass face, h glass thickness,\n"
            "# indices air/glass/water at the laser wavelength) and sensor extrinsics; T_A_B maps B to A.\n")
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120)


def scene_trajectory(ds):
    """The rig's :class:`recon.trajectory.Trajectory` rebuilt from the scene's ``motion``
    (``T_W_L(t)``), or None: a static rig, poses given to the renderer directly, or a
    ``poses_file`` that did not travel with the dataset."""
    motion = getattr(ds.scene, "motion", None)
    if motion is None or "trajectory_sha256" in ds.manifest:
        return None
    from recon.motion import trajectory_from_spec

    try:
        return trajectory_from_spec(motion, ds.scene.rig_pose.as_matrix(), ds.root)
    except (OSError, ValueError, BslError):
        return None


def refuse_foreign_outputs(out, names, is_ours, command: str) -> None:
    """Refuse (one :class:`ExportError` line) an ``out`` that is not a folder, or that holds a file of
    one of our output ``names`` that ``is_ours(name, path) -> bool`` does not recognise as written by
    ``bsl export <command>``: no command replaces what it did not write (``--force`` skips this)."""
    import os
    from pathlib import Path

    out = Path(out)
    if os.path.lexists(out) and not out.is_dir():
        raise ExportError(f"--out {out} exists and is not a folder: not replaced (nothing was written); choose "
                          "another --out, or pass --force to replace it")
    for name in names:
        p = out / name
        if not os.path.lexists(p):
            continue
        try:
            ours = p.is_file() and not p.is_symlink() and bool(is_ours(name, p))
        except OSError:
            ours = False
        if not ours:
            raise ExportError(f"{p} exists and was not written by bsl export {command}: not replaced (nothing was "
                              "written); choose another --out, or pass --force to replace it")
