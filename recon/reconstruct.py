"""One stereo laser frame -> one Scan: centrelines, matching under
refraction, triangulation (paper Eq. 5-9), gap filter.

The stripe's scan direction follows the rig: a sheet whose fan runs along the
camera's y axis (a vertical sheet) is scanned row by row.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from recon.centreline import CentrelineParams, extract_centreline
from recon.rig import StereoRig
from recon.scan import Scan
from recon.stereo_match import match_stripe
from recon.triangulate import camera_model, triangulate


@dataclass(frozen=True)
class ReconstructionParams:
    """Settings of :func:`reconstruct_frame`.

    model : camera model for matching and triangulation ('refractive', or the
        baselines 'pinhole_air', 'pinhole_water').
    method : centreline method ('gray_centroid' or 'steger').
    depth_range_m : search range along the left water ray, m.
    max_gap_m : pairs whose rays pass further apart than this are dropped, m.
    """

    model: str = "refractive"
    method: str = "gray_centroid"
    centreline: CentrelineParams | None = None
    depth_range_m: tuple[float, float] = (0.1, 3.0)
    max_gap_m: float = 0.002
    samples: int = 128


def stripe_axis(rig: StereoRig) -> str:
    """'rows' if the laser fan runs along the left camera's y axis, else 'columns'."""
    fan = rig.laser.T_L_G[:3, 1]
    return "rows" if abs(fan[1]) >= abs(fan[0]) else "columns"


def reconstruct_frame(img_left: np.ndarray, img_right: np.ndarray, rig: StereoRig,
                      params: ReconstructionParams = ReconstructionParams(), frame: int = 0,
                      timestamp_s: float = 0.0) -> Scan:
    """Triangulate the laser stripe of one stereo pair.

    Parameters
    ----------
    img_left, img_right : (H, W) raw DN (or radiance) images.
    rig : the cameras (their frames), ``T_L_R`` and the laser (for the stripe direction).

    Returns
    -------
    Scan with points in L; empty (0 points) when either image has no stripe.
    """
    axis = stripe_axis(rig)
    cl_l = extract_centreline(img_left, params.method, params.centreline, axis=axis)
    cl_r = extract_centreline(img_right, params.method, params.centreline, axis=axis)
    return scan_from_centrelines(rig, cl_l.uv, cl_r.uv, params, frame=frame, timestamp_s=timestamp_s)


def scan_from_centrelines(rig: StereoRig, uv_left, uv_right,
                          params: ReconstructionParams = ReconstructionParams(), frame: int = 0,
                          timestamp_s: float = 0.0) -> Scan:
    """Match and triangulate centreline points of both cameras: the part of
    :func:`reconstruct_frame` after the extraction (stereo matching under
    refraction, Eq. 9 triangulation, gap filter).

    Parameters
    ----------
    uv_left, uv_right : (N, 2) and (M, 2) centreline pixels of the left and
        right image (one per scan line, as :func:`recon.centreline.extract_centreline`
        or :mod:`renderer.fast_scan` give them); objects with a ``uv``
        attribute are accepted.
    rig, params, frame, timestamp_s : as for :func:`reconstruct_frame`.

    Returns
    -------
    Scan with points in L; empty when either side has no point or nothing matches.
    """
    uv_l = np.asarray(getattr(uv_left, "uv", uv_left), dtype=float).reshape(-1, 2)
    uv_r = np.asarray(getattr(uv_right, "uv", uv_right), dtype=float).reshape(-1, 2)
    cam_l = camera_model(rig.left, params.model)
    cam_r = camera_model(rig.right, params.model)
    empty = Scan(points_L=np.zeros((0, 3)), timestamp_s=timestamp_s, uv_L=np.zeros((0, 2)),
                 uv_R=np.zeros((0, 2)), gap_m=np.zeros(0), frame=frame)
    if len(uv_l) == 0 or len(uv_r) == 0:
        return empty
    m = match_stripe(cam_l, cam_r, rig.T_L_R, uv_l, uv_r, depth_range_m=params.depth_range_m,
                     samples=params.samples)
    if len(m.uv_L) == 0:
        return empty
    P, gap = triangulate(cam_l, cam_r, rig.T_L_R, m.uv_L, m.uv_R)
    ok = np.all(np.isfinite(P), axis=1) & (gap <= params.max_gap_m)
    return Scan(points_L=P[ok], timestamp_s=timestamp_s, uv_L=m.uv_L[ok], uv_R=m.uv_R[ok], gap_m=gap[ok], frame=frame)
