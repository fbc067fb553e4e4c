"""Left-right correspondence of laser centreline points under refraction.

Behind flat ports the epipolar "line" of a left pixel is a curve in the right
image: the image, through the right port, of the left pixel's straight ray in
water. :func:`match_stripe` finds, for every left centreline point, where that
curve crosses the right centreline (a polyline), using the exact
:meth:`~recon.refraction.RefractiveCamera.project`:

1. The left water ray ``o + s d`` is sampled at ``samples`` distances ``s`` in
   ``depth_range_m`` (evenly in ``1/s``, i.e. roughly evenly in disparity) and
   the samples are projected into the right image: a polyline approximation of
   the epipolar curve, for all left points at once.
2. The right centreline points are sorted by row and joined into segments
   between consecutive points at most ``max_row_gap_px`` rows (and
   ``max_col_gap_px`` columns) apart; larger jumps leave a hole, so left points
   whose match falls in a hole stay unmatched instead of being matched to an
   interpolated bridge.
3. Every crossing of an epipolar chord with a right segment is a candidate. A
   candidate is refined by re-sampling the curve finely around it
   (``refine_levels`` times, each ``refine_samples`` samples over two current
   steps, so the step shrinks ``refine_samples / 2``-fold per level) and
   intersecting again; the chord then coincides with the curve to far below a
   micro-pixel, and the match ``uv_R`` is the crossing point *on the right
   centreline polyline*.
4. Each candidate is triangulated (:func:`recon.triangulate.triangulate`);
   per left point the candidate with the smallest gap is kept. Crossings less
   than half a coarse step apart (in ``1/s``) count as one.

Left points without a crossing (ray leaves the depth range, the curve misses
the stripe, the stripe has a hole there, NaN input, no path through the right
port) are dropped: the result lists only matched left points, with their
indices into the input.

Note on the quality figure: ``uv_R`` lies on the left point's epipolar curve by
construction, so the triangulation gap of a match is only the residual of the
refinement (~1e-9 m), not a measure of noise. Pixel noise shows up as depth
error along the ray, which the gap cannot reveal. ``crossing_sin`` (the sine
of the angle between the epipolar curve and the stripe; small = ill-posed) and
``n_candidates`` (several distinct crossings = ambiguous) are the informative
quality figures; with several genuine crossings, "smallest gap" picks between
exact solutions arbitrarily, so use ``ambiguous="drop"`` when a wrong match is
worse than a missing one.

Requirements on the right stripe: one centreline, roughly one point per row
(a near-vertical stripe, as from a per-row centre-of-gravity extractor).
Several points in one row are joined in order of column, which only makes
sense for short horizontal runs of the same stripe.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from recon.camera import as_array_last
from recon.se3 import check_transform, invert_transform
from recon.triangulate import _rotate, triangulate


_EDGE_TOL = 1e-9
"""Relative tolerance on the ends of chords and segments when intersecting them."""


@dataclass(frozen=True, eq=False)
class StereoMatches:
    """Matched left/right centreline points, ``K`` pairs, sorted by ``index_L``.

    Attributes
    ----------
    uv_L : numpy.ndarray, shape (K, 2)
        Left pixels (copied from the input).
    uv_R : numpy.ndarray, shape (K, 2)
        Matching right pixels, on the right centreline polyline.
    index_L : numpy.ndarray of int, shape (K,)
        Row of each pair in the input ``uv_L``.
    index_R : numpy.ndarray of int, shape (K, 2)
        Rows in the input ``uv_R`` of the two right points whose segment holds ``uv_R``.
    gap_m : numpy.ndarray, shape (K,)
        Closest-approach distance of the two water rays (refinement residual), m.
    depth_m : numpy.ndarray, shape (K,)
        Distance of the match along the left water ray from its origin on the outer port face, m.
    crossing_sin : numpy.ndarray, shape (K,)
        ``|sin|`` of the angle between the epipolar curve and the right stripe at the match.
    n_candidates : numpy.ndarray of int, shape (K,)
        Number of distinct crossings found for the left point (1 = unambiguous).
    """

    uv_L: np.ndarray
    uv_R: np.ndarray
    index_L: np.ndarray
    index_R: np.ndarray
    gap_m: np.ndarray
    depth_m: np.ndarray
    crossing_sin: np.ndarray
    n_candidates: np.ndarray

    def __len__(self) -> int:
        return int(self.index_L.shape[0])


@dataclass(frozen=True, eq=False)
class _Polyline:
    """Right centreline as consecutive segments ``p0 -> p1`` sorted by row (``v_start``, ``v_end`` non-decreasing)."""

    p0: np.ndarray  # (J, 2)
    p1: np.ndarray  # (J, 2)
    valid: np.ndarray  # (J,) bool: joined (row and column gaps small enough)
    index: np.ndarray  # (J, 2) rows in the caller's uv_R
    box: tuple[float, float, float, float]  # u_min, u_max, v_min, v_max of the valid segments

    @property
    def v_start(self) -> np.ndarray:
        return self.p0[:, 1]

    @property
    def v_end(self) -> np.ndarray:
        return self.p1[:, 1]


def _joined(P: np.ndarray, max_row_gap_px: float, max_col_gap_px: float) -> np.ndarray:
    """(N-1,) bool: consecutive points of ``P`` (sorted by row) that belong to one stripe:
    at most ``max_row_gap_px`` rows and ``max_col_gap_px`` columns apart, and not the same point."""
    du, dv = np.abs(np.diff(P[:, 0])), np.diff(P[:, 1])
    return (dv <= max_row_gap_px) & (du <= max_col_gap_px) & ((du > 0) | (dv > 0))


def _in_short_runs(uv: np.ndarray, max_row_gap_px: float, max_col_gap_px: float, min_run: int) -> np.ndarray:
    """(N,) bool: finite points of a centreline whose run (consecutive points by row, joined
    under the :func:`_polyline` rule) has fewer than ``min_run`` points."""
    short = np.zeros(len(uv), dtype=bool)
    rows = np.flatnonzero(np.isfinite(uv).all(axis=1))
    if rows.size == 0 or min_run <= 1:
        return short
    order = rows[np.lexsort((uv[rows, 0], uv[rows, 1]))]
    run = np.concatenate([[0], np.cumsum(~_joined(uv[order], max_row_gap_px, max_col_gap_px))])
    short[order] = np.bincount(run)[run] < min_run
    return short


def _row_step(uv: np.ndarray) -> float:
    """Typical row spacing of a centreline (>= 1): the left one may be thinned (``line_step``),
    so its runs are joined over gaps scaled by this."""
    v = np.unique(np.round(uv[np.isfinite(uv).all(axis=1), 1]))
    return float(max(1.0, np.median(np.diff(v)))) if v.size > 1 else 1.0


def _polyline(uv_R: np.ndarray, max_row_gap_px: float, max_col_gap_px: float) -> _Polyline | None:
    rows = np.flatnonzero(np.isfinite(uv_R).all(axis=1))
    order = rows[np.lexsort((uv_R[rows, 0], uv_R[rows, 1]))]
    if order.size < 2:
        return None
    P = uv_R[order]
    p0, p1 = P[:-1], P[1:]
    valid = _joined(P, max_row_gap_px, max_col_gap_px)
    if not valid.any():
        return None
    pv = np.concatenate([p0[valid], p1[valid]])
    box = (pv[:, 0].min(), pv[:, 0].max(), pv[:, 1].min(), pv[:, 1].max())
    return _Polyline(p0, p1, valid, np.stack([order[:-1], order[1:]], axis=1), box)


@dataclass(frozen=True, eq=False)
class _Crossings:
    q: np.ndarray  # curve index
    k: np.ndarray  # chord index along the curve
    a: np.ndarray  # position along the chord, [0, 1]
    j: np.ndarray  # segment index
    b: np.ndarray  # position along the segment, [0, 1]
    sin: np.ndarray  # |sin| of the crossing angle


def _crossings(C: np.ndarray, poly: _Polyline) -> _Crossings:
    """All crossings of the chords of curves ``C`` (Q, S, 2) with the valid segments of ``poly``.

    Chords and segments are closed with a small tolerance, so a crossing through
    a shared vertex is found (possibly twice: duplicates are merged later)
    whatever the rounding.
    """
    Q, S, _ = C.shape
    c0 = C[:, :-1].reshape(-1, 2)
    c1 = C[:, 1:].reshape(-1, 2)
    u_lo, u_hi = np.minimum(c0[:, 0], c1[:, 0]), np.maximum(c0[:, 0], c1[:, 0])
    v_lo, v_hi = np.minimum(c0[:, 1], c1[:, 1]), np.maximum(c0[:, 1], c1[:, 1])
    bu0, bu1, bv0, bv1 = poly.box
    with np.errstate(invalid="ignore"):  # NaN chords (no path through the port) fail every test
        near = (u_hi >= bu0) & (u_lo <= bu1) & (v_hi >= bv0) & (v_lo <= bv1)
    idx = np.flatnonzero(near)
    # Segments overlapping a chord's row range: v_end >= v_lo and v_start <= v_hi, a contiguous run.
    lo = np.searchsorted(poly.v_end, v_lo[idx], side="left")
    hi = np.searchsorted(poly.v_start, v_hi[idx], side="right")
    cnt = np.maximum(hi - lo, 0)
    chord = np.repeat(idx, cnt)
    j = np.repeat(lo - (np.cumsum(cnt) - cnt), cnt) + np.arange(cnt.sum())
    keep = poly.valid[j]
    chord, j = chord[keep], j[keep]

    e = c1[chord] - c0[chord]
    f = poly.p1[j] - poly.p0[j]
    w = poly.p0[j] - c0[chord]
    D = e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (w[:, 0] * f[:, 1] - w[:, 1] * f[:, 0]) / D
        b = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / D
        hit = (D != 0.0) & (a >= -_EDGE_TOL) & (a <= 1.0 + _EDGE_TOL) & (b >= -_EDGE_TOL) & (b <= 1.0 + _EDGE_TOL)
        sin = np.abs(D) / (np.hypot(e[:, 0], e[:, 1]) * np.hypot(f[:, 0], f[:, 1]))
    chord = chord[hit]
    return _Crossings(chord // (S - 1), chord % (S - 1), np.clip(a[hit], 0.0, 1.0), j[hit], np.clip(b[hit], 0.0, 1.0),
                      sin[hit])


def _first_per_group(group: np.ndarray, key: np.ndarray) -> np.ndarray:
    """Indices of the smallest ``key`` in each ``group`` value, ordered by group."""
    order = np.lexsort((key, group))
    if order.size == 0:
        return order
    return order[np.r_[True, group[order][1:] != group[order][:-1]]]


def _curves(cam_R, R_R_L, t_R_L, o, d, w) -> np.ndarray:
    """Right-image curves of the left rays ``o + d / w``: (Q, S, 2) for ``o, d`` (Q, 3) and ``w`` (Q, S)."""
    X_L = o[:, None, :] + d[:, None, :] / w[..., None]
    X_R = _rotate(R_R_L, X_L.reshape(-1, 3)) + t_R_L
    return cam_R.project(X_R).reshape(w.shape + (2,))


def _check_depth_range(depth_range_m) -> tuple[float, float]:
    try:
        z_min, z_max = (float(z) for z in depth_range_m)
    except (TypeError, ValueError):
        z_min = z_max = float("nan")
    if not (np.isfinite(z_min) and np.isfinite(z_max) and 0.0 < z_min < z_max):
        raise ValueError(f"depth_range_m: expected (z_min, z_max) with 0 < z_min < z_max, m; got {depth_range_m!r}")
    return z_min, z_max


def _check_count(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _empty() -> StereoMatches:
    z2, zi = np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    return StereoMatches(z2, z2.copy(), zi, np.zeros((0, 2), dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros(0),
                         zi.copy())


def match_stripe(
    cam_L,
    cam_R,
    T_L_R,
    uv_L,
    uv_R,
    depth_range_m: tuple[float, float] = (0.2, 3.0),
    samples: int = 128,
    max_row_gap_px: float = 2.0,
    max_col_gap_px: float = 4.0,
    refine_levels: int = 2,
    refine_samples: int = 16,
    ambiguous: Literal["best", "drop"] = "best",
    min_run: int = 5,
) -> StereoMatches:
    """Match left centreline points to the right centreline along refracted epipolar curves.

    Parameters
    ----------
    cam_L, cam_R : camera
        Cameras with ``backproject`` and ``project`` (refractive or pinhole).
    T_L_R : array_like, shape (4, 4)
        Right camera frame -> left camera frame.
    uv_L : array_like, shape (N, 2)
        Left centreline points ``(u, v)``.
    uv_R : array_like, shape (M, 2)
        Right centreline points, any order (sorted by row here), roughly one per row.
    depth_range_m : (float, float)
        ``(z_min, z_max)``: search range along the left water ray, measured from
        the ray's origin (the outer port face for a refractive camera), m.
    samples : int
        Samples of each epipolar curve over the depth range (>= 2); the curve
        must not cross the stripe twice within one step.
    max_row_gap_px : float
        Consecutive right points (by row) more than this many rows apart are not joined.
    max_col_gap_px : float
        Consecutive right points more than this many columns apart are not
        joined (a jump of the stripe, e.g. at a depth edge); ``numpy.inf`` to join always.
    refine_levels, refine_samples : int
        Refinement: levels of re-sampling and samples per level (see module docstring).
    ambiguous : {"best", "drop"}
        With several distinct crossings for one left point: keep the one with
        the smallest triangulation gap, or drop the left point.
    min_run : int
        Points of either centreline in a run (consecutive points joined by the
        two gap rules) of fewer than this many points are not matched: a few
        noise picks where the stripe has left one camera's image would
        otherwise match the other camera's stripe (a 29 mm outlier in the demo).
        On the left side the gaps scale with its row spacing (thinned scans).

    Returns
    -------
    StereoMatches
        Only matched left points (unmatched ones are dropped), sorted by ``index_L``.

    Raises
    ------
    ValueError
        For malformed arrays or parameters.
    """
    uv_L = as_array_last(uv_L, 2, "uv_L")
    uv_R = as_array_last(uv_R, 2, "uv_R")
    if uv_L.ndim != 2 or uv_R.ndim != 2:
        raise ValueError(f"uv_L, uv_R: expected shapes (N, 2) and (M, 2), got {uv_L.shape} and {uv_R.shape}")
    T_L_R = check_transform(T_L_R, "T_L_R")
    z_min, z_max = _check_depth_range(depth_range_m)
    samples = _check_count(samples, "samples", 2)
    refine_levels = _check_count(refine_levels, "refine_levels", 0)
    refine_samples = _check_count(refine_samples, "refine_samples", 3)
    for name, value in (("max_row_gap_px", max_row_gap_px), ("max_col_gap_px", max_col_gap_px)):
        if not (isinstance(value, (int, float, np.number)) and value > 0):
            raise ValueError(f"{name}: expected a number > 0 (pixels), got {value!r}")
    if ambiguous not in ("best", "drop"):
        raise ValueError(f"ambiguous: expected 'best' or 'drop', got {ambiguous!r}")

    min_run = _check_count(min_run, "min_run", 1)
    gaps = (float(max_row_gap_px), float(max_col_gap_px))
    uv_R_runs = np.where(_in_short_runs(uv_R, *gaps, min_run)[:, None], np.nan, uv_R)
    poly = _polyline(uv_R_runs, *gaps)
    o, d = cam_L.backproject(uv_L)
    live = np.flatnonzero(np.isfinite(o).all(axis=1) & np.isfinite(d).all(axis=1)
                          & ~_in_short_runs(uv_L, *(g * _row_step(uv_L) for g in gaps), min_run))
    if poly is None or live.size == 0:
        return _empty()
    o, d = o[live], d[live]
    T_R_L = invert_transform(T_L_R)
    R_R_L, t_R_L = T_R_L[:3, :3], T_R_L[:3, 3]

    # 1. Coarse curves, evenly in inverse distance w = 1/s (far -> near).
    w_lo, w_hi = 1.0 / z_max, 1.0 / z_min
    grid = np.linspace(w_lo, w_hi, samples)
    step = (w_hi - w_lo) / (samples - 1)
    C = _curves(cam_R, R_R_L, t_R_L, o, d, np.broadcast_to(grid, (live.size, samples)))
    x = _crossings(C, poly)
    q = x.q
    w = grid[x.k] + x.a * step

    # 2. Refinement: re-sample +-1 step around each candidate, keep the crossing nearest to it.
    j, b, sin = x.j, x.b, x.sin
    offsets = np.linspace(-1.0, 1.0, refine_samples + 1)
    h = step
    for _ in range(refine_levels):
        if q.size == 0:
            break
        wg = np.clip(w[:, None] + h * offsets, w_lo, w_hi)
        Cr = _curves(cam_R, R_R_L, t_R_L, o[q], d[q], wg)
        xr = _crossings(Cr, poly)
        wr = wg[xr.q, xr.k] + xr.a * (wg[xr.q, xr.k + 1] - wg[xr.q, xr.k])
        first = _first_per_group(xr.q, np.abs(wr - w[xr.q]))
        q, w = q[xr.q[first]], wr[first]
        j, b, sin = xr.j[first], xr.b[first], xr.sin[first]
        h = h * 2.0 / refine_samples

    if q.size == 0:
        return _empty()
    uv_match = poly.p0[j] + b[:, None] * (poly.p1[j] - poly.p0[j])
    rows_L = live[q]
    _, gap = triangulate(cam_L, cam_R, T_L_R, uv_L[rows_L], uv_match)
    ok = np.isfinite(gap)
    q, w, j, sin, uv_match, rows_L, gap = q[ok], w[ok], j[ok], sin[ok], uv_match[ok], rows_L[ok], gap[ok]
    if q.size == 0:
        return _empty()

    # 3. Per left point: count distinct crossings (further apart than half a coarse step), keep the smallest gap.
    by_w = np.lexsort((w, q))
    new_point = np.r_[True, q[by_w][1:] != q[by_w][:-1]]
    distinct = new_point | np.r_[False, np.diff(w[by_w]) > 0.5 * step]
    n_cand = np.add.reduceat(distinct.astype(np.int64), np.flatnonzero(new_point))
    best = _first_per_group(q, gap)  # sorted by q, one per left point
    if ambiguous == "drop":
        best, n_cand = best[n_cand == 1], n_cand[n_cand == 1]
    return StereoMatches(
        uv_L=uv_L[rows_L[best]].copy(),
        uv_R=uv_match[best],
        index_L=rows_L[best].astype(np.int64),
        index_R=poly.index[j[best]].astype(np.int64),
        gap_m=gap[best],
        depth_m=1.0 / w[best],
        crossing_sin=sin[best],
        n_candidates=n_cand,
    )
