"""Brown-Conrady lens distortion, OpenCV's model, on normalized image coordinates.

Coefficients follow OpenCV's order ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``
(4, 5 or 8 numbers). For normalized (undistorted) coordinates ``x, y``
(``x = X/Z``, ``y = Y/Z`` in the OpenCV camera frame) and ``s = x^2 + y^2``::

    L(s) = (1 + k1 s + k2 s^2 + k3 s^3) / (1 + k4 s + k5 s^2 + k6 s^3)
    x_d  = x L(s) + 2 p1 x y + p2 (s + 2 x^2)
    y_d  = y L(s) + p1 (s + 2 y^2) + 2 p2 x y

exactly as ``cv2.projectPoints`` applies it before ``K``. The pixel is
``K [x_d, y_d, 1]^T``.

Domain. A real lens maps its field of view one-to-one; the polynomial does so
only up to the first radius where the radial map ``r -> r L(r^2)`` stops
increasing (or the rational denominator reaches zero). :func:`max_radius_sq`
gives that limit ``s_max`` (exact: the smallest positive root of a polynomial
in ``s``; ``inf`` when there is none). :func:`distort` is OpenCV's formula
everywhere (so it matches ``cv2.projectPoints`` even beyond the fold, where
points far outside the field fold back into the image); the cameras use
:func:`in_domain` to return NaN there instead. :func:`undistort` returns the
one preimage inside the domain, NaN where there is none.

All functions take ``dist`` as such a tuple (or ``None`` = no distortion) and
arrays of shape ``(N, 2)`` (any leading shape); they never modify their input.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial import polynomial as P

UNDISTORT_TOL = 1e-14
""":func:`undistort` stops when its last correction is below ``UNDISTORT_TOL * max(1, |x_d|)`` (normalized units)."""

_MAX_NEWTON_ITERATIONS = 50  # typically 1-2; a point still moving after this is not converged (NaN)
_STALL_AFTER = 8  # from this iteration on, a point whose error estimate stops shrinking is dropped (NaN)
_R_TABLE, _N_TABLE = 4.0, 16385  # inverse radial table for Newton's start: radii up to 76 deg off-axis
_BLOCK = 8192  # points per block in undistort
_RESIDUAL_CHECK = 1e-12  # final |distort(x) - x_d| accepted, relative to max(1, |x_d|)


def check_distortion(dist, name: str = "dist") -> tuple[float, ...] | None:
    """Validate distortion coefficients; return them as a tuple of floats (``None`` stays ``None``).

    Parameters
    ----------
    dist : None or sequence of 4, 5 or 8 finite numbers
        OpenCV order ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``. All zeros is
        allowed and behaves exactly like ``None``.

    Raises
    ------
    ValueError
        Naming ``name`` and what is expected.
    """
    if dist is None:
        return None
    try:
        d = np.asarray(dist, dtype=np.float64)
    except (TypeError, ValueError):
        d = np.full((1, 1), np.nan)
    if d.ndim != 1 or d.size not in (4, 5, 8):
        raise ValueError(
            f"{name}: expected 4, 5 or 8 OpenCV distortion coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]]), got {dist!r}"
        )
    if not np.all(np.isfinite(d)):
        raise ValueError(f"{name}: distortion coefficients must be finite, got {dist!r}")
    return tuple(float(x) for x in d)


def radtan_coefficients(dist) -> list[float] | None:
    """``[k1, k2, p1, p2]`` of OpenCV coefficients ``dist`` (any shape, read flat; fewer than four padded
    with zeros): the radial-tangential model of Kalibr, EuRoC and OpenVINS, which has no k3..k6. None if one
    of k3..k6 is non-zero (the model cannot hold them)."""
    d = np.asarray(dist, dtype=np.float64).reshape(-1)
    if np.any(d[4:] != 0):
        return None
    return [float(v) for v in np.pad(d, (0, max(0, 4 - d.size)))[:4]]


@dataclass(frozen=True)
class _Lens:
    k1: float
    k2: float
    k3: float
    k4: float
    k5: float
    k6: float
    p1: float
    p2: float
    identity: bool
    rational: bool
    s_max: float  # squared radius of the one-to-one domain
    # inverse of the radial map g(r) = r L(r^2) at g = i / g_step, r in [0, min(sqrt(s_max), _R_TABLE)]
    r_of_g: np.ndarray = None
    g_step: float = 0.0


@lru_cache(maxsize=256)
def _lens_cached(dist: tuple[float, ...]) -> _Lens:
    k = list(dist) + [0.0] * (8 - len(dist))
    k1, k2, p1, p2, k3, k4, k5, k6 = k
    identity = all(c == 0.0 for c in k)
    rational = any(c != 0.0 for c in (k4, k5, k6))
    s_max = _s_max(k1, k2, k3, k4, k5, k6)
    lens = _Lens(k1, k2, k3, k4, k5, k6, p1, p2, identity, rational, s_max)
    if identity:
        return lens
    r_of_g, g_step = _inverse_radial_table(lens)
    return _Lens(k1, k2, k3, k4, k5, k6, p1, p2, identity, rational, s_max, r_of_g, g_step)


def _inverse_radial_table(L: _Lens):
    """``r(g)`` on a uniform grid of ``g`` (so a lookup is an index computation), polished by 1-D Newton.

    Returns ``(None, 0.0)`` if the radial map is not strictly increasing on the table's range.
    """
    r_cap = min(np.sqrt(L.s_max), _R_TABLE)
    r_fine = np.linspace(0.0, r_cap, 4 * _N_TABLE)
    g_fine = r_fine * _radial_tangential(L, r_fine, np.zeros_like(r_fine))[0]
    if not np.all(np.diff(g_fine) > 0.0):
        return None, 0.0
    g = np.linspace(0.0, g_fine[-1], _N_TABLE)
    r = np.interp(g, g_fine, r_fine)
    for _ in range(8):
        Ls, dLs = _radial_factor(L, r * r)
        gr, dg = r * Ls, Ls + 2.0 * r * r * dLs
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(dg > 0.0, (gr - g) / dg, 0.0)
        r = np.clip(r - step, 0.0, r_cap)
    r.flags.writeable = False
    return r, (_N_TABLE - 1) / g_fine[-1]


def _lens(dist) -> _Lens:
    if isinstance(dist, _Lens):
        return dist
    d = check_distortion(dist)
    return _lens_cached(d if d is not None else (0.0, 0.0, 0.0, 0.0))


def _s_max(k1, k2, k3, k4, k5, k6) -> float:
    """Smallest s > 0 where ``d/dr [r L(r^2)] = 0`` or the denominator vanishes; inf if none.

    With ``L = N / D``: ``d/dr (r L) = L + 2 s L'(s)``, whose sign is that of
    the polynomial ``N D + 2 s (N' D - N D')``.
    """
    N = np.array([1.0, k1, k2, k3])
    D = np.array([1.0, k4, k5, k6])
    s = np.array([0.0, 1.0])
    dLs_num = P.polysub(P.polymul(P.polyder(N), D), P.polymul(N, P.polyder(D)))  # (N' D - N D')
    G = P.polyadd(P.polymul(N, D), 2.0 * P.polymul(s, dLs_num))
    limit = np.inf
    for poly in (G, D):
        poly = P.polytrim(poly, 0.0)
        if poly.size < 2:
            continue  # a non-zero constant (1 at s = 0): never vanishes
        roots = P.polyroots(poly)
        real = roots[np.abs(roots.imag) <= 1e-9 * np.maximum(1.0, np.abs(roots))].real
        real = real[real > 0.0]
        if real.size:
            limit = min(limit, float(real.min()))
    return limit


def is_identity(dist) -> bool:
    """True for ``None`` and for all-zero coefficients (no distortion)."""
    return dist is None or _lens(dist).identity


def max_radius_sq(dist) -> float:
    """``s_max``: squared normalized radius up to which the radial distortion is one-to-one (``inf`` if always).

    Points with ``x^2 + y^2 >= s_max`` lie beyond the fold of the polynomial
    (or a pole of the rational model) and are outside the lens model's domain.
    """
    return _lens(dist).s_max


def in_domain(xy, dist) -> np.ndarray:
    """True where undistorted normalized points (N, 2) lie inside the one-to-one domain (False for NaN)."""
    xy = _as_xy(xy, "xy")
    s = np.sum(xy * xy, axis=-1)
    return s < _lens(dist).s_max


def _as_xy(xy, name: str) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim < 2 or xy.shape[-1] != 2:
        raise ValueError(f"{name}: expected shape (N, 2), got {xy.shape}")
    return xy


def _radial_tangential(L: _Lens, x: np.ndarray, y: np.ndarray):
    """The radial factor ``L(s)`` and the tangential terms ``(t_x, t_y)``: ``x_d = x L + t_x``."""
    s = x * x + y * y
    cdist = 1.0 + s * (L.k1 + s * (L.k2 + s * L.k3))
    if L.rational:
        cdist = cdist / (1.0 + s * (L.k4 + s * (L.k5 + s * L.k6)))
    xy2 = 2.0 * x * y
    return cdist, L.p1 * xy2 + L.p2 * (s + 2.0 * x * x), L.p1 * (s + 2.0 * y * y) + L.p2 * xy2


def _distort_xy(L: _Lens, x: np.ndarray, y: np.ndarray):
    """Distorted coordinates, OpenCV's evaluation order (cv::projectPoints)."""
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    a1 = 2.0 * x * y
    a2 = r2 + 2.0 * x * x
    a3 = r2 + 2.0 * y * y
    cdist = 1.0 + L.k1 * r2 + L.k2 * r4 + L.k3 * r6
    if L.rational:
        cdist = cdist / (1.0 + L.k4 * r2 + L.k5 * r4 + L.k6 * r6)
    return x * cdist + L.p1 * a1 + L.p2 * a2, y * cdist + L.p1 * a3 + L.p2 * a1


def _radial_factor(L: _Lens, s: np.ndarray):
    """``L(s)`` and ``dL/ds`` at squared radii ``s``."""
    num = 1.0 + s * (L.k1 + s * (L.k2 + s * L.k3))
    dnum = L.k1 + s * (2.0 * L.k2 + s * 3.0 * L.k3)
    if not L.rational:
        return num, dnum
    den = 1.0 + s * (L.k4 + s * (L.k5 + s * L.k6))
    dden = L.k4 + s * (2.0 * L.k5 + s * 3.0 * L.k6)
    Ls = num / den
    return Ls, (dnum - Ls * dden) / den


def _distort_and_jacobian(L: _Lens, x: np.ndarray, y: np.ndarray):
    """``x_d, y_d`` and the Jacobian entries ``j11 = dx_d/dx, j12 = dx_d/dy (= dy_d/dx), j22 = dy_d/dy``."""
    s = x * x + y * y
    Ls, dLs = _radial_factor(L, s)
    xy2 = 2.0 * x * y
    xd = x * Ls + L.p1 * xy2 + L.p2 * (s + 2.0 * x * x)
    yd = y * Ls + L.p1 * (s + 2.0 * y * y) + L.p2 * xy2
    t = 2.0 * dLs
    j11 = Ls + t * x * x + 2.0 * L.p1 * y + 6.0 * L.p2 * x
    j12 = t * x * y + 2.0 * (L.p1 * x + L.p2 * y)
    j22 = Ls + t * y * y + 6.0 * L.p1 * y + 2.0 * L.p2 * x
    return xd, yd, j11, j12, j22


def distort(xy, dist) -> np.ndarray:
    """Apply the distortion to normalized points: OpenCV's model exactly (no domain masking).

    Parameters
    ----------
    xy : array_like, shape (N, 2)
        Undistorted normalized coordinates ``(X/Z, Y/Z)``.
    dist : None or tuple
        OpenCV coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``.

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        Distorted normalized coordinates (pixel = ``K [x_d, y_d, 1]``). Beyond
        :func:`max_radius_sq` the values are OpenCV's but not invertible.
    """
    xy = _as_xy(xy, "xy")
    L = _lens(dist)
    if L.identity:
        return xy.copy()
    with np.errstate(over="ignore", invalid="ignore"):
        xd, yd = _distort_xy(L, xy[..., 0], xy[..., 1])
    return np.stack([xd, yd], axis=-1)


def distort_components(x: np.ndarray, y: np.ndarray, dist):
    """:func:`distort` on separate coordinate arrays, with the domain mask (the cameras' fast path).

    Returns
    -------
    x_d, y_d : numpy.ndarray
        Distorted normalized coordinates (OpenCV's formula everywhere).
    inside : numpy.ndarray of bool
        ``x^2 + y^2 < max_radius_sq(dist)`` (False for NaN).
    """
    L = _lens(dist)
    with np.errstate(over="ignore", invalid="ignore"):
        if L.identity:
            return x.copy(), y.copy(), np.isfinite(x) & np.isfinite(y)
        xd, yd = _distort_xy(L, x, y)
        return xd, yd, x * x + y * y < L.s_max


def distortion_jacobian(xy, dist) -> np.ndarray:
    """``d x_d / d x`` of :func:`distort` at normalized points (N, 2): shape (N, 2, 2) (symmetric)."""
    xy = _as_xy(xy, "xy")
    L = _lens(dist)
    _, _, j11, j12, j22 = _distort_and_jacobian(L, xy[..., 0], xy[..., 1])
    return np.stack([np.stack([j11, j12], axis=-1), np.stack([j12, j22], axis=-1)], axis=-2)


def _start(L: _Lens, ud: np.ndarray, vd: np.ndarray):
    """Newton's starting point: the radial map inverted by table, the tangential part by fixed-point steps.

    ``x = rho(|q|) q / |q|`` with ``q = x_d - t(x)`` (``t`` the tangential
    terms, at ``x = x_d`` first) and ``rho`` the linearly interpolated inverse
    of ``r -> r L(r^2)``: within ~1e-8 of the root without tangential terms,
    ~1e-6 with realistic ones. Without a table, ``x_d`` itself.
    """
    if L.r_of_g is None:
        return ud.copy(), vd.copy()
    x, y = ud, vd
    last = L.r_of_g.size - 2
    for _ in range(2 if (L.p1 or L.p2) else 1):
        xy2 = 2.0 * x * y
        s = x * x + y * y
        qx = ud - (L.p1 * xy2 + L.p2 * (s + 2.0 * x * x))
        qy = vd - (L.p1 * (s + 2.0 * y * y) + L.p2 * xy2)
        q = np.sqrt(qx * qx + qy * qy)
        t = q * L.g_step
        i = np.where(t < last, t, last).astype(np.intp)  # NaN and overflow: the last interval
        t -= i
        r0 = L.r_of_g[i]
        rho = r0 + t * (L.r_of_g[i + 1] - r0)  # beyond the table: extrapolated from its last interval
        ratio = np.where(q > 0.0, rho / np.where(q > 0.0, q, 1.0), 1.0)  # q = 0: x = 0 whatever the ratio
        x, y = qx * ratio, qy * ratio
    return x, y


def undistort(xy_d, dist, tol: float = UNDISTORT_TOL) -> np.ndarray:
    """Invert :func:`distort`: the normalized point inside the domain that distorts to ``xy_d``.

    Vectorised Newton on the 2x2 Jacobian (in cache-sized blocks, iterating
    only the points still moving), started from a tabulated inverse of the
    radial map. After each Newton step the residual there gives, with the same
    Jacobian, a further (chord) correction; it is applied, and the point has
    converged when it is below ``tol * max(1, |x_d|)`` (so the error left is
    far below ``tol``; usually after one or two iterations). Steps that would
    leave the domain are halved; points that stop converging are dropped. A
    result is accepted only if it lies inside the domain (``|x|^2 < s_max``),
    the Jacobian there is orientation-preserving (``det > 0``) and
    ``|distort(x) - x_d| <= 1e-12 max(1, |x_d|)``.

    Parameters
    ----------
    xy_d : array_like, shape (N, 2)
        Distorted normalized coordinates (``K^-1 [u, v, 1]``).
    dist : None or tuple
        OpenCV coefficients.
    tol : float
        Convergence tolerance on the last correction (normalized units,
        relative to ``max(1, |x_d|)``).

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        Undistorted normalized coordinates; NaN where ``xy_d`` is non-finite,
        has no preimage in the domain (e.g. beyond the fold of a strong barrel
        distortion) or Newton did not converge.
    """
    xy_d = _as_xy(xy_d, "xy_d")
    L = _lens(dist)
    if L.identity:
        return xy_d.copy()
    shape = xy_d.shape
    xd = xy_d.reshape(-1, 2)
    out = np.full_like(xd, np.nan)
    todo = np.flatnonzero(np.isfinite(xd).all(axis=1))
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for i in range(0, todo.size, _BLOCK):  # blocks that stay in cache: ~2x faster than whole arrays
            t = todo[i:i + _BLOCK]
            X, Y, ok = _undistort_block(L, xd[t, 0], xd[t, 1], tol)
            out[t[ok], 0] = X[ok]
            out[t[ok], 1] = Y[ok]
    return out.reshape(shape)


def _undistort_block(L: _Lens, ud_t: np.ndarray, vd_t: np.ndarray, tol: float):
    """Newton on finite points ``(ud_t, vd_t)``: returns ``X, Y`` and the mask of accepted results."""
    x, y = _start(L, ud_t, vd_t)
    n = ud_t.size
    scale_t = tol * np.maximum(1.0, np.maximum(np.abs(ud_t), np.abs(vd_t)))
    folds = bool(np.isfinite(L.s_max))
    X, Y = x, y  # the results; x, y below hold the points still iterated (indices idx)
    det_at = np.full(n, np.nan)  # det J and residual where each point converged
    res_at = np.full(n, np.inf)
    converged = np.zeros(n, dtype=bool)
    idx = None  # all points
    xd_i, yd_i, scale = ud_t, vd_t, scale_t
    prev_err = np.full(n, np.inf)
    for it in range(_MAX_NEWTON_ITERATIONS):
        fxd, fyd, j11, j12, j22 = _distort_and_jacobian(L, x, y)
        rx, ry = fxd - xd_i, fyd - yd_i
        det = j11 * j22 - j12 * j12
        inv = 1.0 / det
        dx = (j12 * ry - j22 * rx) * inv
        dy = (j12 * rx - j11 * ry) * inv
        nx, ny = x + dx, y + dy
        if folds:  # halve steps that would leave the domain
            out_of = ~(nx * nx + ny * ny < L.s_max) & np.isfinite(dx) & np.isfinite(dy)
            for _ in range(40):
                if not out_of.any():
                    break
                dx[out_of] *= 0.5
                dy[out_of] *= 0.5
                nx, ny = x + dx, y + dy
                out_of &= ~(nx * nx + ny * ny < L.s_max)
        # the residual there, and the chord step it gives with this Jacobian: the error estimate
        qx, qy = _distort_xy(L, nx, ny)
        qx -= xd_i
        qy -= yd_i
        ex = (j12 * qy - j22 * qx) * inv
        ey = (j12 * qx - j11 * qy) * inv
        err = np.maximum(np.abs(ex), np.abs(ey))
        x, y = nx + ex, ny + ey
        done = err <= scale
        moving = ~done & np.isfinite(err)
        if it >= _STALL_AFTER:  # no longer converging (e.g. no preimage: beyond the fold): give up
            moving &= err < 0.9 * prev_err
        prev_err = err
        sel = np.flatnonzero(done) if idx is None else idx[done]
        converged[sel] = True
        det_at[sel] = det[done]
        res_at[sel] = np.maximum(np.abs(qx[done]), np.abs(qy[done]))
        if idx is None:
            X, Y = x, y
            idx = np.flatnonzero(moving)
        else:
            X[idx], Y[idx] = x, y
            idx = idx[moving]
        if idx.size == 0:
            break
        x, y, prev_err = x[moving], y[moving], prev_err[moving]
        xd_i, yd_i, scale = ud_t[idx], vd_t[idx], scale_t[idx]

    ok = (
        converged
        & (X * X + Y * Y < L.s_max)
        & (det_at > 0.0)
        & (res_at <= _RESIDUAL_CHECK * np.maximum(1.0, np.maximum(np.abs(ud_t), np.abs(vd_t))))
    )
    return X, Y, ok
