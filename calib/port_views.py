"""View planner of the underwater stage: seeded board poses that make the port observable
(close, partly visible boards reaching the image corners, lit and clear of the housing).

Poses are ``T_L_B`` (board in the left camera frame, or in camera C through ``T_L_C``), m.
The fits are :mod:`calib.port` (single camera) and :mod:`calib.port_bundles`.
"""
from __future__ import annotations

import numpy as np

from recon.camera import check_intrinsic_matrix
from recon.refraction import FlatPort, RefractiveCamera
from scenes.boards import Board

__all__ = ["port_board_poses"]


def port_board_poses(board: Board, K, width: int, height: int, port: FlatPort | None, count: int, seed, *,
                     T_L_C=None, distance_range_m=(0.2, 0.6), tilt_range_deg=(10.0, 45.0),
                     min_visible: float = 0.4, margin_px: float = 10.0, min_clearance_m: float = 0.08,
                     lights_m=None) -> np.ndarray:
    """Seeded board poses for the underwater stage: close, partly visible
    views whose corners reach the image corners, where the port bends most.

    The port distance shows only in the off-axis, depth-dependent part of the
    refraction (module docstring), so unlike
    :func:`scenes.boards.random_board_poses` (whole board in view) the board
    centre is placed at a uniformly random pixel of the *whole* image at a
    uniformly random distance, tilted by a uniform angle about a random
    in-plane axis and spun by up to 22.5 deg, and a pose is kept when at least
    ``min_visible`` of its inner corners project (exact refraction) at least
    ``margin_px`` inside the image.

    Parameters
    ----------
    board : the board.
    K : (3, 3) intrinsics of the camera C the views are planned for.
    width, height : its image size, px.
    port : its flat port (in C), or None for a camera in air (pinhole): the
        air stage's close, partly visible views (``scenes/calib_air.yaml``),
        which pin the lens distortion down where the port fit needs it.
    count : poses to return.
    seed : int or numpy Generator.
    T_L_C : (4, 4) camera C in the left camera frame (default identity: C = L).
    distance_range_m : range of the board centre's depth in C, m.
    tilt_range_deg : range of the tilt against the fronto-parallel pose, deg.
    min_visible : fraction of the inner corners that must be seen.
    margin_px : distance of a seen corner from the image border, px.
    min_clearance_m : every board corner at least this far in front of C (clear of the port housing).
    lights_m : optional (M, 3) points in L (point lights) that must lie in front of the printed face.

    Returns
    -------
    (count, 4, 4) ``T_L_B``.

    Raises
    ------
    ValueError
        If no such pose is found in ``1000 * count`` tries.
    """
    from scipy.spatial.transform import Rotation

    from bsl_base.rng import as_generator
    from recon.se3 import invert_transform

    K = check_intrinsic_matrix(K)
    if not 0.0 < min_visible <= 1.0:
        raise ValueError(f"min_visible must be in (0, 1], got {min_visible}")
    lo, hi = (float(x) for x in distance_range_m)
    if not 0.0 < lo < hi:
        raise ValueError(f"distance_range_m must be [min, max] with 0 < min < max, got {list(distance_range_m)}")
    T_L_C = np.eye(4) if T_L_C is None else np.asarray(T_L_C, dtype=np.float64)
    T_C_L = invert_transform(T_L_C)
    lights_C = None if lights_m is None else np.asarray(lights_m, float).reshape(-1, 3) @ T_C_L[:3, :3].T + T_C_L[:3, 3]
    rng = as_generator(seed)
    if port is None:
        from recon.camera import PinholeCamera

        cam, f = PinholeCamera(K, width, height), K[0, 0]
    else:
        cam, f = RefractiveCamera(K, port, width, height), K[0, 0] * port.n_water
    C = board.corners_B()
    W, H = board.size_m
    outline = np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0]], float)
    out, tries = [], 0
    while len(out) < count:
        tries += 1
        if tries > 1000 * count:
            raise ValueError("port_board_poses: cannot place the board; relax min_visible or the distance range")
        z = rng.uniform(lo, hi)
        u, v = rng.uniform(0.0, width), rng.uniform(0.0, height)
        c = np.array([(u - K[0, 2]) / f * z, (v - K[1, 2]) / f * z, z])
        axis = np.r_[rng.normal(size=2), 0.0]
        axis /= np.linalg.norm(axis)
        tilt = np.radians(rng.uniform(*tilt_range_deg))
        spin = rng.uniform(-np.pi / 8, np.pi / 8)
        R = Rotation.from_rotvec(axis * tilt).as_matrix() @ Rotation.from_rotvec([0.0, 0.0, spin]).as_matrix()
        t = c - R @ np.array([W / 2, H / 2, 0.0])
        if np.min(outline @ R.T[:, 2] + t[2]) < min_clearance_m:
            continue
        if lights_C is not None and np.any((lights_C - t) @ R[:, 2] >= 0.0):  # printed face looks along -z_B
            continue
        uv = cam.project(C @ R.T + t)
        seen = np.all(np.isfinite(uv), axis=1)
        seen &= (uv[:, 0] >= margin_px) & (uv[:, 0] <= width - 1 - margin_px)
        seen &= (uv[:, 1] >= margin_px) & (uv[:, 1] <= height - 1 - margin_px)
        if seen.sum() < min_visible * len(C):
            continue
        T_C_B = np.eye(4)
        T_C_B[:3, :3], T_C_B[:3, 3] = R, t
        out.append(T_L_C @ T_C_B)
    return np.array(out)
