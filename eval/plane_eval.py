"""Plane evaluation of a static scene's reconstruction against its true planes (the paper's
Tables III and IV): true planes in L, per-point surface errors, RANSAC and truth-labelled plane fits.

``ds`` is a dataset (:class:`bsl_dataset.reader.Dataset` or anything with its ``scene`` and ``root``);
points are (N, 3) in the left camera frame L, m; angles deg.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bsl_base.errors import BslError
from eval.planes import Plane, fit_plane, match_planes, pairwise_angles_deg, segment_planes
from eval.surface import ErrorStats, distance_to_mesh
from recon.se3 import invert_transform, transform_points
from scenes.geometry import target_mesh_world
from scenes.schema import PlaneTarget

__all__ = ["LABELLED_MAX_DIST_M", "MovingRigError", "PlaneEvaluation", "RANSAC_THRESHOLD_M", "evaluate_planes",
           "gt_labelled_plane_fits", "surface_errors", "true_planes_L"]


class MovingRigError(BslError):
    """A static-scene evaluation asked of a dataset whose rig moves."""


def _static(ds) -> None:
    if getattr(ds.scene, "motion", None) is not None:
        raise MovingRigError(f"{ds.root}: the rig moves in this dataset; its scans are in different frames "
                             "(use 'bsl map' for mobile mapping and its evaluation)")


def true_planes_L(ds, names=None) -> dict[str, Plane]:
    """Plane targets of the scene as planes in L (normal towards the rig)."""
    _static(ds)
    T_L_W = invert_transform(ds.scene.rig_pose.as_matrix())
    out = {}
    for i, t in enumerate(ds.scene.targets):
        if not isinstance(t, PlaneTarget):
            continue
        name = t.name or f"targets.{i}"
        if names is not None and name not in names:
            continue
        T = T_L_W @ t.pose.as_matrix()
        p = Plane.from_point_normal(T[:3, 3], T[:3, 2])
        out[name] = p if p.offset_m <= 0 else p.flipped()
    return out


def surface_errors(ds, points_L: np.ndarray) -> np.ndarray:
    """Per point, the error against the true surface (m): signed distance to
    the nearest plane target (positive towards the rig) when every target is a
    plane, else the unsigned distance to the nearest target mesh."""
    _static(ds)
    if len(points_L) == 0:
        return np.zeros(0)
    targets = ds.scene.targets
    if all(isinstance(t, PlaneTarget) for t in targets):
        planes = list(true_planes_L(ds).values())
        d = np.stack([p.signed_distance(points_L) for p in planes], axis=1)
        return d[np.arange(len(d)), np.argmin(np.abs(d), axis=1)]
    T_W_L = ds.scene.rig_pose.as_matrix()
    P_W = transform_points(T_W_L, points_L)
    return np.min(np.stack([distance_to_mesh(P_W, target_mesh_world(t)) for t in targets], axis=1), axis=1)


RANSAC_THRESHOLD_M = {"refractive": 0.003, "pinhole_water": 0.02, "pinhole_air": 0.02}
"""RANSAC inlier distance per camera model (m): the pinhole models' clouds are centimetres off and
bent, so their planes need a wider band to be found at all (the same values everywhere: demo,
``bsl eval planes``, the calibration study)."""

LABELLED_MAX_DIST_M = 0.05
"""Truth-labelled fits take every point within this distance of its nearest true plane (m)."""


@dataclass
class PlaneEvaluation:
    """Planes fitted to a cloud and compared with the scene's true planes, two ways.

    Each figure has one definition and one name:

    * RANSAC planes (``fitted``, :meth:`ransac_plane_rms_mm`, ``ransac_angle_errors_deg``;
      the paper's Table III / IV): planes found by RANSAC (inliers within
      ``ransac_threshold_m``) and refitted by least squares to their inliers,
      matched to the true planes; their RMS is over those inliers only. A true
      plane RANSAC did not find has no figure (NaN).
    * Truth-labelled planes (``labelled``, :meth:`labelled_plane_rms_mm`,
      ``labelled_angle_errors_deg``; the camera-model table): least squares to
      every point within ``LABELLED_MAX_DIST_M`` of its nearest true plane, no
      RANSAC: outliers count, so the RMS is larger than the RANSAC one, and
      every model gets a figure on equal terms.
    """

    model: str
    n_points: int
    truth: dict
    fitted: tuple          # RANSAC planes in truth order (RANSAC + refit), None where unmatched
    matching: object
    errors: ErrorStats | None
    errors_m: np.ndarray = field(repr=False, default=None)
    ransac_angle_errors_deg: dict = field(default_factory=dict)
    ransac_threshold_m: float = 0.003
    labelled: dict = field(default_factory=dict)  # truth name -> Plane (truth-labelled least squares)
    labelled_angle_errors_deg: dict = field(default_factory=dict)

    def max_ransac_angle_error_deg(self) -> float:
        """Largest |RANSAC-plane angle error| (deg); NaN when no pair of planes was found."""
        return max((abs(v) for v in self.ransac_angle_errors_deg.values()), default=float("nan"))

    def ransac_plane_rms_mm(self) -> dict:
        """Truth name -> RMS of the RANSAC plane's inliers (mm); NaN where RANSAC found no plane."""
        return {k: (p.rms_m * 1e3 if p is not None else float("nan")) for k, p in zip(self.truth, self.fitted)}

    def labelled_plane_rms_mm(self) -> dict:
        """Truth name -> RMS of the truth-labelled plane fit (mm), for the planes with >= 10 points."""
        return {k: p.rms_m * 1e3 for k, p in self.labelled.items()}


def _angle_errors(truth: dict, planes: dict) -> dict:
    """'a-b' -> fitted angle - true angle (deg) for the pairs of true planes both fitted in ``planes``."""
    names = list(truth)
    out = {}
    for (i, j), a_true in pairwise_angles_deg(list(truth.values())).items():
        if planes.get(names[i]) is not None and planes.get(names[j]) is not None:
            a_fit = pairwise_angles_deg([planes[names[i]], planes[names[j]]])[(0, 1)]
            out[f"{names[i]}-{names[j]}"] = a_fit - a_true
    return out


def evaluate_planes(ds, points_L: np.ndarray, model: str = "refractive", names=("alpha", "beta", "gamma"),
                    threshold_m: float | None = None, seed: int = 0) -> PlaneEvaluation:
    """RANSAC + least-squares planes matched to the true planes ``names``, and truth-labelled
    least-squares planes (see :class:`PlaneEvaluation`). ``threshold_m``: the RANSAC inlier
    distance (m), default :data:`RANSAC_THRESHOLD_M` of ``model``."""
    if threshold_m is None:
        threshold_m = RANSAC_THRESHOLD_M.get(model, 0.003)
    truth = true_planes_L(ds, names)
    if not truth:
        truth = true_planes_L(ds)
    errors_m = surface_errors(ds, points_L)
    stats = ErrorStats.from_errors(errors_m) if len(errors_m) else None
    seg = segment_planes(points_L, max_planes=len(truth), threshold_m=threshold_m, seed=seed) if len(points_L) else None
    fitted = tuple([None] * len(truth))
    matching = None
    if seg:
        matching = match_planes(seg.planes, list(truth.values()))
        by_truth = {m.truth_index: matching.fitted[m.fitted_index] for m in matching.matches}
        fitted = tuple(by_truth.get(k) for k in range(len(truth)))
    labelled = gt_labelled_plane_fits(ds, points_L, names=tuple(truth))
    return PlaneEvaluation(model=model, n_points=len(points_L), truth=truth, fitted=fitted, matching=matching,
                           errors=stats, errors_m=errors_m,
                           ransac_angle_errors_deg=_angle_errors(truth, dict(zip(truth, fitted))),
                           ransac_threshold_m=float(threshold_m), labelled=labelled,
                           labelled_angle_errors_deg=_angle_errors(truth, labelled))


def gt_labelled_plane_fits(ds, points_L: np.ndarray, names=("alpha", "beta", "gamma"),
                           max_dist_m: float = LABELLED_MAX_DIST_M) -> dict:
    """Least-squares planes of the points nearest to each true plane (truth
    labels, no RANSAC): used to compare camera models on equal terms."""
    truth = true_planes_L(ds, names) or true_planes_L(ds)
    allp = true_planes_L(ds)
    if len(points_L) == 0:
        return {}
    keys = list(allp)
    d = np.stack([np.abs(allp[k].signed_distance(points_L)) for k in keys], axis=1)
    lab = np.argmin(d, axis=1)
    near = d[np.arange(len(d)), lab] < max_dist_m
    out = {}
    for k in truth:
        sel = near & (lab == keys.index(k))
        if sel.sum() >= 10:
            out[k] = fit_plane(points_L[sel])
    return out
