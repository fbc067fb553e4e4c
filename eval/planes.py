"""Plane fitting, plane segmentation and plane angles (the paper's Tables III and IV).

Conventions
-----------
A plane is ``{p : n . p = offset_m}`` with ``n`` a unit normal (3,).

Normal sign: the normal points towards a *viewpoint*, by default the origin of
the frame the points are in (the sensor origin when the cloud is in the scan
frame S = L). That is ``n . (viewpoint - centroid) > 0``; for the default
viewpoint at the origin this means ``offset_m < 0`` and ``-offset_m`` is the
distance of the origin from the plane. This is the paper's convention too
(its Table III normals point back at the scanner: alpha ~ -z, the back wall).
If the viewpoint lies on the plane (``|n . (viewpoint - centroid)|`` below
1e-12 of the cloud's size) the sign is chosen so that the normal's
largest-magnitude component is negative.

Signed distance of a point: ``n . p - offset_m``, positive on the side the
normal points to (towards the viewpoint).

Angles between planes are orientation-free: ``plane_angle_deg`` is the acute
angle in [0, 90] deg between the two planes (the paper's 84.15 deg etc.).

Bad input (wrong shape, non-finite values, too few points for
:func:`fit_plane`) raises ``ValueError``. :func:`segment_planes` is an
estimator that can fail: it returns a :class:`PlaneSegmentation` that is
falsy and says why in ``reason``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from bsl_base.fmt import fmt_num

__all__ = [
    "Plane",
    "SegmentationDiagnostics",
    "PlaneSegmentation",
    "PlaneMatch",
    "PlaneMatching",
    "fit_plane",
    "segment_planes",
    "plane_angle_deg",
    "pairwise_angles_deg",
    "match_planes",
]

_PLANE_LABELS = ("alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta",
                 "iota", "kappa", "lambda", "mu")


def _readonly(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def check_points(points, name: str = "points", allow_empty: bool = False) -> np.ndarray:
    """``points`` as a float64 (N, 3) array; ValueError naming what to fix otherwise."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a numeric (N, 3) array") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name}: expected a (N, 3) array, got shape {p.shape}")
    if p.shape[0] == 0 and not allow_empty:
        raise ValueError(f"{name}: empty point cloud (0 points)")
    bad = ~np.all(np.isfinite(p), axis=1)
    if bad.any():
        raise ValueError(f"{name}: {int(bad.sum())} of {len(p)} points are not finite (NaN/inf); "
                         f"drop them first, e.g. points[np.isfinite(points).all(axis=1)]")
    return p


def _unit(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: expected a finite 3-vector, got {v!r}")
    norm = float(np.linalg.norm(v))
    if norm == 0.0:
        raise ValueError(f"{name}: zero-length normal")
    return v / norm


# --------------------------------------------------------------------------- plane


@dataclass(frozen=True, eq=False)
class Plane:
    """A plane ``n . p = offset_m`` fitted to ``n_points`` points.

    normal : (3,) unit normal, pointing towards the viewpoint (see module doc).
    offset_m : ``n . p`` for points on the plane (m); <= 0 for the default viewpoint.
    rms_m : RMS of the orthogonal residuals of the fitted points (m), ``sqrt(mean(r**2))``
        (no degrees-of-freedom correction). 0 for a plane not fitted to data.
    n_points : number of points fitted (0 for a plane given analytically).
    centroid_m : (3,) centroid of the fitted points (for an analytic plane: the
        point of the plane closest to the origin).
    singular_values : (3,) singular values of the centred points (descending;
        the last one is ``rms_m * sqrt(n_points)``), a flatness diagnostic.
    """

    normal: np.ndarray
    offset_m: float
    rms_m: float = 0.0
    n_points: int = 0
    centroid_m: np.ndarray = field(default_factory=lambda: _readonly(np.zeros(3)))
    singular_values: np.ndarray = field(default_factory=lambda: _readonly(np.zeros(3)))

    def __post_init__(self):
        object.__setattr__(self, "normal", _readonly(self.normal))
        object.__setattr__(self, "centroid_m", _readonly(self.centroid_m))
        object.__setattr__(self, "singular_values", _readonly(self.singular_values))
        object.__setattr__(self, "offset_m", float(self.offset_m))
        object.__setattr__(self, "rms_m", float(self.rms_m))
        object.__setattr__(self, "n_points", int(self.n_points))

    @classmethod
    def from_normal_offset(cls, normal, offset_m: float) -> "Plane":
        """Analytic plane ``n . p = offset_m`` (normal is normalised; its sign is kept)."""
        n = _unit(normal, "normal")
        scale = float(np.linalg.norm(np.asarray(normal, dtype=np.float64)))
        d = float(offset_m) / scale
        return cls(normal=n, offset_m=d, centroid_m=n * d)

    @classmethod
    def from_point_normal(cls, point_m, normal) -> "Plane":
        """Analytic plane through ``point_m`` with the given normal (sign kept)."""
        n = _unit(normal, "normal")
        p = np.asarray(point_m, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"point_m: expected a finite 3-vector, got {point_m!r}")
        return cls(normal=n, offset_m=float(n @ p), centroid_m=p)

    def signed_distance(self, points) -> np.ndarray:
        """(N,) signed distances ``n . p - offset_m`` (m); positive on the normal's side."""
        p = check_points(points, allow_empty=True)
        return p @ self.normal - self.offset_m

    def flipped(self) -> "Plane":
        """The same plane with the opposite normal (and offset)."""
        return Plane(-self.normal, -self.offset_m, self.rms_m, self.n_points, self.centroid_m,
                     self.singular_values)

    def summary(self) -> str:
        n = self.normal
        return (f"n=({fmt_num(n[0], '+.4f')}, {fmt_num(n[1], '+.4f')}, {fmt_num(n[2], '+.4f')}) "
                f"offset {fmt_num(self.offset_m, '+.4f')} m, "
                f"RMS {fmt_num(self.rms_m * 1e3, '.3f')} mm over {self.n_points} points")


def _orient(normal: np.ndarray, centroid: np.ndarray, viewpoint: np.ndarray, scale: float) -> np.ndarray:
    s = float(normal @ (viewpoint - centroid))
    if abs(s) > 1e-12 * max(scale, 1e-300):
        return normal if s > 0 else -normal
    k = int(np.argmax(np.abs(normal)))
    return normal if normal[k] < 0 else -normal


def fit_plane(points, viewpoint=(0.0, 0.0, 0.0)) -> Plane:
    """Total-least-squares plane through (N, 3) points (SVD of the centred points).

    The normal is the right singular vector of the smallest singular value,
    oriented towards ``viewpoint`` (see the module docstring). Minimises the
    sum of squared orthogonal distances, which is exact for noise-free
    coplanar points.

    Raises ValueError for a non-(N, 3) or non-finite array, fewer than 3
    points, or points that do not span a plane (coincident or collinear).
    """
    p = check_points(points)
    vp = np.asarray(viewpoint, dtype=np.float64)
    if vp.shape != (3,) or not np.all(np.isfinite(vp)):
        raise ValueError(f"viewpoint: expected a finite 3-vector, got {viewpoint!r}")
    if len(p) < 3:
        raise ValueError(f"points: a plane needs at least 3 points, got {len(p)}")
    centroid = p.mean(axis=0)
    q = p - centroid
    _, sv, vt = np.linalg.svd(q, full_matrices=False)
    if sv[0] == 0.0 or sv[1] <= 1e-12 * sv[0]:
        raise ValueError(f"points: the {len(p)} points are coincident or collinear; "
                         f"they do not determine a plane")
    n = _orient(vt[2], centroid, vp, float(np.linalg.norm(centroid - vp)) + float(sv[0]))
    r = q @ n
    return Plane(normal=n, offset_m=float(n @ centroid), rms_m=float(np.sqrt(np.mean(r * r))),
                 n_points=len(p), centroid_m=centroid, singular_values=sv)


# --------------------------------------------------------------------------- angles


def plane_angle_deg(n1, n2) -> float:
    """Angle between two planes given by their normals, in [0, 90] deg.

    Orientation-free (``n`` and ``-n`` are the same plane): the acute angle
    between the normal lines, ``atan2(|n1 x n2|, |n1 . n2|)`` (accurate near 0
    and 90 deg). Normals need not be unit length.
    """
    a = _unit(n1, "n1")
    b = _unit(n2, "n2")
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), abs(float(a @ b))))


def pairwise_angles_deg(planes: Sequence) -> dict[tuple[int, int], float]:
    """Angles between all pairs ``(i, j)``, ``i < j``, in order (alpha-beta, alpha-gamma, ...).

    ``planes`` are :class:`Plane` objects or normals (3,)."""
    normals = [getattr(p, "normal", p) for p in planes]
    return {(i, j): plane_angle_deg(normals[i], normals[j])
            for i in range(len(normals)) for j in range(i + 1, len(normals))}


def plane_label(i: int) -> str:
    """Greek label of the i-th plane: alpha, beta, gamma, ... (then ``plane12``, ...)."""
    return _PLANE_LABELS[i] if i < len(_PLANE_LABELS) else f"plane{i}"


# --------------------------------------------------------------------------- segmentation


@dataclass(frozen=True, eq=False)
class SegmentationDiagnostics:
    """What sequential RANSAC did, one entry per plane found (in order found).

    iterations : RANSAC hypotheses drawn for each plane.
    ransac_inliers : inlier count of the best hypothesis.
    refit_inliers : inlier count after the least-squares refit and re-selection
        (the points labelled with that plane).
    stop_reason : why the search stopped (``max_planes reached`` or why no
        further plane was accepted).
    n_points, threshold_m, min_points, max_iterations, confidence, seed : the inputs.
    """

    iterations: tuple[int, ...]
    ransac_inliers: tuple[int, ...]
    refit_inliers: tuple[int, ...]
    stop_reason: str
    n_points: int
    threshold_m: float
    min_points: int
    max_iterations: int
    confidence: float
    seed: object


@dataclass(frozen=True, eq=False)
class PlaneSegmentation:
    """Result of :func:`segment_planes`; falsy when no plane was found (see ``reason``).

    planes : planes in the order found (largest inlier set first, in practice).
    labels : (N,) int, index into ``planes`` or -1 (unassigned: outliers).
    reason : empty on success, else why it failed.
    """

    planes: tuple[Plane, ...]
    labels: np.ndarray
    diagnostics: SegmentationDiagnostics
    reason: str = ""

    def __post_init__(self):
        lab = np.array(self.labels, dtype=np.int64)
        lab.setflags(write=False)
        object.__setattr__(self, "labels", lab)
        object.__setattr__(self, "planes", tuple(self.planes))

    def __bool__(self) -> bool:
        return not self.reason

    @property
    def ok(self) -> bool:
        return not self.reason

    def points_of(self, points, k: int) -> np.ndarray:
        """The points labelled with plane ``k``."""
        return np.asarray(points)[self.labels == k]

    def summary(self) -> str:
        if not self:
            return f"segmentation failed: {self.reason}"
        lines = [f"{len(self.planes)} planes from {self.diagnostics.n_points} points "
                 f"({int(np.sum(self.labels < 0))} unassigned); stop: {self.diagnostics.stop_reason}"]
        for k, pl in enumerate(self.planes):
            lines.append(f"  plane {k}: {pl.summary()} "
                         f"[{self.diagnostics.iterations[k]} iterations]")
        return "\n".join(lines)


def _required_iterations(inlier_fraction: float, confidence: float, sample_size: int = 3) -> float:
    """Hypotheses needed to draw one all-inlier sample with probability ``confidence``."""
    w = inlier_fraction ** sample_size
    if w >= 1.0:
        return 1.0
    if w <= 0.0:
        return math.inf
    return math.log(1.0 - confidence) / math.log(1.0 - w)


def _ransac_plane(p: np.ndarray, threshold_m: float, rng: np.random.Generator, max_iterations: int,
                  confidence: float, min_points: int) -> tuple[np.ndarray | None, float, int, int]:
    """Best (normal, offset) by inlier count; returns (normal or None, offset, count, iterations)."""
    m = len(p)
    batch = int(np.clip(4_000_000 // max(m, 1), 1, 64))
    best_n, best_d, best_count = None, 0.0, 0
    needed = float(max_iterations)
    done = 0
    while done < min(needed, max_iterations):
        b = min(batch, max_iterations - done)
        idx = rng.integers(0, m, size=(b, 3))
        done += b
        a, c1, c2 = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
        nrm = np.cross(c1 - a, c2 - a)
        length = np.linalg.norm(nrm, axis=1)
        good = length > 1e-12 * (np.linalg.norm(c1 - a, axis=1) * np.linalg.norm(c2 - a, axis=1) + 1e-300)
        if not good.any():
            continue
        nrm = nrm[good] / length[good, None]
        d = np.einsum("ij,ij->i", nrm, a[good])
        counts = np.count_nonzero(np.abs(p @ nrm.T - d) < threshold_m, axis=0)
        k = int(np.argmax(counts))
        if counts[k] > best_count:
            best_count, best_n, best_d = int(counts[k]), nrm[k], float(d[k])
            if best_count >= min_points:
                needed = _required_iterations(best_count / m, confidence)
    return best_n, best_d, best_count, done


def segment_planes(points, max_planes: int = 3, threshold_m: float = 0.003, min_points: int = 50,
                   seed: int | np.random.Generator = 0, max_iterations: int = 1000,
                   confidence: float = 0.999, refine: bool = True,
                   viewpoint=(0.0, 0.0, 0.0)) -> PlaneSegmentation:
    """Sequential RANSAC: find up to ``max_planes`` planes, largest first.

    For each plane, among the points not yet assigned:

    1. RANSAC: hypotheses from 3 random points (seeded ``numpy`` Generator);
       score = number of points within ``threshold_m``. The number of
       hypotheses is adaptive: the standard ``log(1 - confidence) /
       log(1 - w**3)`` for the best inlier fraction ``w`` seen so far (drawn in
       batches of up to 64, so the count is rounded up to a batch), capped at
       ``max_iterations``. With ``confidence=0.999`` a plane holding 20 % of
       the remaining points needs ~860 hypotheses, 33 % ~190, 50 % ~52.
    2. Total-least-squares refit (:func:`fit_plane`) on the inliers.
    3. If ``refine``: re-select the inliers with the refitted plane (same
       threshold) and refit once more.
    4. Accept the plane if it keeps at least ``min_points`` inliers, label them,
       remove them, repeat.

    A point within the threshold of two planes goes to the one found first.
    Same points and seed give the same result (bit for bit).

    Returns a falsy :class:`PlaneSegmentation` with a ``reason`` when the cloud
    has fewer than ``max(min_points, 3)`` points or no plane with
    ``min_points`` inliers exists. Finding fewer than ``max_planes`` planes is
    a success; ``diagnostics.stop_reason`` says why it stopped.
    Raises ValueError for a non-(N, 3) or non-finite array and bad parameters.
    """
    p = check_points(points, allow_empty=True)
    if max_planes < 1:
        raise ValueError(f"max_planes: must be >= 1, got {max_planes}")
    if not (threshold_m > 0 and math.isfinite(threshold_m)):
        raise ValueError(f"threshold_m: must be a positive distance in metres, got {threshold_m}")
    if min_points < 3:
        raise ValueError(f"min_points: must be >= 3, got {min_points}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations: must be >= 1, got {max_iterations}")
    if not (0.0 < confidence < 1.0):
        raise ValueError(f"confidence: must be in (0, 1), got {confidence}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    seed_repr = "Generator" if isinstance(seed, np.random.Generator) else seed

    n = len(p)
    labels = np.full(n, -1, dtype=np.int64)
    planes: list[Plane] = []
    iters: list[int] = []
    ransac_counts: list[int] = []
    refit_counts: list[int] = []

    def result(stop: str, reason: str = "") -> PlaneSegmentation:
        diag = SegmentationDiagnostics(tuple(iters), tuple(ransac_counts), tuple(refit_counts), stop, n,
                                       float(threshold_m), int(min_points), int(max_iterations),
                                       float(confidence), seed_repr)
        return PlaneSegmentation(tuple(planes), labels, diag, reason)

    if n < min_points:
        msg = f"too few points: {n} < min_points={min_points}"
        return result(msg, msg)

    stop = "max_planes reached"
    while len(planes) < max_planes:
        remaining = np.flatnonzero(labels < 0)
        if len(remaining) < min_points:
            stop = f"{len(remaining)} unassigned points left < min_points={min_points}"
            break
        q = p[remaining]
        normal, d, count, it = _ransac_plane(q, threshold_m, rng, max_iterations, confidence, min_points)
        if normal is None or count < min_points:
            stop = (f"no plane with >= {min_points} inliers among {len(remaining)} unassigned points "
                    f"(best {count} within {threshold_m * 1e3:g} mm after {it} hypotheses)")
            break
        inl = np.abs(q @ normal - d) < threshold_m
        try:
            plane = fit_plane(q[inl], viewpoint)
            if refine:
                inl = np.abs(plane.signed_distance(q)) < threshold_m
                plane = fit_plane(q[inl], viewpoint)
        except ValueError as e:  # degenerate inlier set (e.g. collinear)
            stop = f"plane {len(planes)}: refit failed ({e})"
            break
        if int(inl.sum()) < min_points:
            stop = (f"plane {len(planes)}: {int(inl.sum())} inliers after the refit "
                    f"< min_points={min_points}")
            break
        labels[remaining[inl]] = len(planes)
        planes.append(plane)
        iters.append(it)
        ransac_counts.append(count)
        refit_counts.append(int(inl.sum()))

    if not planes:
        return result(stop, stop)
    return result(stop)


# --------------------------------------------------------------------------- matching


@dataclass(frozen=True)
class PlaneMatch:
    """One fitted plane against its true plane.

    normal_error_deg : :func:`plane_angle_deg` between fitted and true normals.
    offset_error_m : fitted ``offset_m`` minus the true one, with the true
        plane's normal first turned to agree with the fitted normal's sign;
        positive = the fitted plane is displaced along its normal, i.e. towards
        the viewpoint (nearer the sensor).
    rms_m, n_points : of the fitted plane.
    """

    fitted_index: int
    truth_index: int
    normal_error_deg: float
    offset_error_m: float
    rms_m: float
    n_points: int


@dataclass(frozen=True, eq=False)
class PlaneMatching:
    """Result of :func:`match_planes`; ``matches`` are sorted by ``truth_index``.

    Falsy when some true plane got no fitted plane (``unmatched_truth``).
    """

    matches: tuple[PlaneMatch, ...]
    unmatched_fitted: tuple[int, ...]
    unmatched_truth: tuple[int, ...]
    fitted: tuple[Plane, ...]

    def __bool__(self) -> bool:
        return not self.unmatched_truth

    @property
    def reason(self) -> str:
        if not self.unmatched_truth:
            return ""
        return f"no fitted plane for true plane(s) {list(self.unmatched_truth)}"

    def fitted_in_truth_order(self) -> tuple[Plane, ...]:
        """The matched fitted planes, ordered like the true planes (for the tables)."""
        return tuple(self.fitted[m.fitted_index] for m in self.matches)

    def summary(self) -> str:
        lines = []
        for m in self.matches:
            lines.append(f"{plane_label(m.truth_index)} <- fitted {m.fitted_index}: normal "
                         f"{fmt_num(m.normal_error_deg, '.4f')} deg, offset {fmt_num(m.offset_error_m * 1e3, '+.3f')} mm, "
                         f"RMS {fmt_num(m.rms_m * 1e3, '.3f')} mm ({m.n_points} points)")
        if self.unmatched_truth:
            lines.append(self.reason)
        if self.unmatched_fitted:
            lines.append(f"unmatched fitted planes: {list(self.unmatched_fitted)}")
        return "\n".join(lines)


def match_planes(fitted, truth_planes: Sequence[Plane], offset_scale_m: float = 0.01,
                 max_normal_error_deg: float = 15.0) -> PlaneMatching:
    """Assign fitted planes to true planes one to one and report their errors.

    ``fitted``: a sequence of :class:`Plane` or a :class:`PlaneSegmentation`.
    The assignment minimises the total cost ``normal angle (deg) + |offset
    error| / offset_scale_m`` (so by default 1 cm of offset weighs like 1 deg;
    the angle decides between differently oriented planes, the offset between
    parallel ones), solved exactly (Hungarian algorithm). Pairs whose normal
    angle exceeds ``max_normal_error_deg`` are never matched. Leftover planes
    are listed as unmatched.
    """
    from scipy.optimize import linear_sum_assignment

    fitted = tuple(fitted.planes) if isinstance(fitted, PlaneSegmentation) else tuple(fitted)
    truth = tuple(truth_planes)
    for name, seq in (("fitted", fitted), ("truth_planes", truth)):
        for x in seq:
            if not isinstance(x, Plane):
                raise ValueError(f"{name}: expected Plane objects, got {type(x).__name__}")
    if not (offset_scale_m > 0):
        raise ValueError(f"offset_scale_m: must be > 0, got {offset_scale_m}")
    nf, nt = len(fitted), len(truth)
    angle = np.zeros((nf, nt))
    doff = np.zeros((nf, nt))
    for i, f in enumerate(fitted):
        for j, t in enumerate(truth):
            angle[i, j] = plane_angle_deg(f.normal, t.normal)
            sign = 1.0 if float(f.normal @ t.normal) >= 0 else -1.0
            doff[i, j] = f.offset_m - sign * t.offset_m
    big = 1e12
    cost = angle + np.abs(doff) / offset_scale_m
    cost = np.where(angle <= max_normal_error_deg, cost, big)
    matches = []
    if nf and nt:
        rows, cols = linear_sum_assignment(cost)
        for i, j in zip(rows, cols):
            if cost[i, j] >= big:
                continue
            matches.append(PlaneMatch(int(i), int(j), float(angle[i, j]), float(doff[i, j]),
                                      fitted[i].rms_m, fitted[i].n_points))
    matches.sort(key=lambda m: m.truth_index)
    got_f = {m.fitted_index for m in matches}
    got_t = {m.truth_index for m in matches}
    return PlaneMatching(tuple(matches), tuple(i for i in range(nf) if i not in got_f),
                         tuple(j for j in range(nt) if j not in got_t), fitted)
