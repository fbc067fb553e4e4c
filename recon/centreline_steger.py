"""Steger's (1998) line detector for a laser stripe, one point per scan line
(``method="steger"`` of :func:`recon.centreline.extract_centreline`).

Gaussian derivatives of scale ``sigma_px`` (sampled continuous kernels,
radius ``ceil(4 sigma)``: what ``scipy.ndimage.gaussian_filter(I, sigma,
order=...)`` gives) are computed only in a band of ``+-(radius + 3)``
columns around the coarse column, on the line-median-filtered image, with
the flank background removed from the responses. Rows beyond the
top/bottom image edge are continued by odd reflection, ``2 I[edge] -
I[mirror]``, which continues a tilted line straight; replicating the edge
row (scipy's ``mode="nearest"``) would bend it and bias the last ~2
``sigma_px`` rows by up to ``0.6 |slope| sigma_px``. What remains there
is < 0.01 px for slopes up to 0.2 px/row and ~0.07 px at 0.5 px/row
(``sigma_px`` 1.5).

For each pixel ``c`` within +-2 of the coarse column: Hessian ``H`` and
gradient ``g``, normal ``n`` = eigenvector of the eigenvalue ``lambda``
of largest magnitude, ``t = -(n . g) / (n^T H n)``. ``c`` is a line pixel
if ``lambda < -threshold_sigma * sigma * ||k_xx||`` (a bright line;
``||k_xx||`` is the norm of the second-derivative kernel, so this is a
threshold in noise sigmas of the response), the other eigenvalue is at
most ``max_eigen_ratio * |lambda|`` (a line, not a blob), ``n`` is within
45 degrees of the scan line, the gradient along the line is small, ``|g .
d| <= max_along_gradient * sqrt(|lambda| r0)`` (``d`` the line direction,
``r0`` the smoothed intensity: the ratio is ~0 on a line and ~1 at its
end, where positions are off by up to 1 px), and ``|t n_x|, |t n_y| <=
1``. (Steger's ``<= 0.5``, "the centre lies in this pixel", loses ~5 % of
the lines: one Newton step on a Gaussian profile overshoots, so near a
pixel boundary neither pixel qualifies. One point per line is kept
anyway.) Per line the line pixel with the largest ``|lambda|`` wins; its
line point ``p + t n`` is moved along the local line direction onto the
scan line, ``u = c + t / n_x``, so the output has the same form as the
centroid's. That single step is off by up to ~0.04 px depending on the
sub-pixel phase (0.055 px at ``sigma_px`` 1; the profile is not quadratic);
with ``steger_refine`` the zero of ``f(u) = n . grad r`` along the line is
then found on the cubic Hermite interpolant of ``f`` and ``f' = n_x r_xx +
n_y r_xy`` between the two pixels bracketing it (< 0.001 px for the default
scale). ``quality`` is ``|lambda|``. Scale: ``sigma_px >= w / sqrt(3)`` for
a line of half-width ``w`` (Steger's condition for a bar profile); for a
Gaussian profile any scale works, a larger one averages more noise (and
more along the line: Steger drops ~2 lines at each stripe end).

Lines median-filtered along the stripe first (noisy and weak blocks,
:mod:`recon.centreline_blocks`) have correlated noise along the lines: the
threshold is raised by :func:`_correlation_factor`. ``p`` is a
:class:`recon.centreline.CentrelineParams`.

Reference: C. Steger, "An Unbiased Detector of Curvilinear Structures",
IEEE Trans. Pattern Analysis and Machine Intelligence 20(2), 113-125, 1998.
"""

from __future__ import annotations

import math

import numpy as np

from recon.centreline_profile import (_SEARCH, _band, _edge_median, _flank_background, _gauss_derivs, _max_columns,
                                      _median_last, _median_lines, _noise_sigma, _windows)

_T_MAX = 1.0         # Steger: pixel-level |t n| limit (px), see the module docstring


def _hessian_eig(rx, ry, rxx, rxy, ryy):
    """Unit normal (eigenvector of the largest-magnitude eigenvalue, ``n_x >= 0``), that eigenvalue, the other."""
    half_tr = 0.5 * (rxx + ryy)
    disc = np.sqrt((0.5 * (rxx - ryy)) ** 2 + rxy ** 2)
    l1, l2 = half_tr - disc, half_tr + disc
    first = np.abs(l1) >= np.abs(l2)
    big, other = np.where(first, l1, l2), np.where(first, l2, l1)
    # eigenvector for `big`: (rxy, big - rxx) or (big - ryy, rxy), whichever is better conditioned
    ax, ay = rxy, big - rxx
    bx, by = big - ryy, rxy
    use_a = ax * ax + ay * ay >= bx * bx + by * by
    nx, ny = np.where(use_a, ax, bx), np.where(use_a, ay, by)
    norm = np.hypot(nx, ny)
    degenerate = norm == 0
    norm = np.where(degenerate, 1.0, norm)
    nx = np.where(degenerate, 1.0, nx / norm)
    ny = np.where(degenerate, 0.0, ny / norm)
    sign = np.where(nx < 0, -1.0, 1.0)                      # orient n towards +u (row scan)
    return nx * sign, ny * sign, big, other


def _odd_extension(P: np.ndarray, r: int) -> None:
    """Replace rows beyond the top/bottom image edge in (H, 2r+1, K) patches, in place.

    Row ``v + j`` outside the image becomes ``2 I[edge] - I[mirror]`` (odd
    reflection about the edge row) instead of a copy of the edge row: a
    straight line of any slope then continues straight to first order, and
    at the edge row itself the smoothed gradient across the line is exactly
    that of the unbroken line.
    """
    H = P.shape[0]
    if H <= 2 * r + 1 or r == 0:
        return
    v, j = np.meshgrid(np.arange(r), np.arange(-r, 0), indexing="ij")
    top = j < -v                                            # row v + j < 0
    v, j = v[top], j[top]
    P[v, j + r] = 2.0 * P[v, r - v] - P[v, r - 2 * v - j]
    vb = H - 1 - v                                          # mirrored: row vb - j > H - 1
    P[vb, r - j] = 2.0 * P[vb, r + v] - P[vb, r + 2 * v + j]


def _correlation_factor(n: int, sigma: float) -> float:
    """Noise of a Gaussian (``sigma`` px) smoothing along the lines of an image median-filtered over
    ``n`` lines, relative to the same smoothing of independent lines: ``sqrt(sum g_j g_k rho(j - k) /
    sum g_j^2)`` with the overlap ``rho(d) = max(0, 1 - |d| / n)`` of two ``n``-line medians."""
    if n <= 1:
        return 1.0
    r = int(math.ceil(4.0 * sigma))
    g = _gauss_derivs(np.arange(-r, r + 1, dtype=np.float64), sigma)[0]
    d = np.arange(-r, r + 1)
    rho = np.clip(1.0 - np.abs(d[:, None] - d[None, :]) / n, 0.0, None)
    return float(math.sqrt(g @ rho @ g / (g @ g)))


def _steger(img: np.ndarray, c0: np.ndarray, p, is_int: bool | None = None,
            median_lines: np.ndarray | None = None):
    """Steger's line point on every line of ``img`` (H, W) about the coarse columns ``c0`` (H,) (module docstring).

    ``is_int``: the noise floor of integer images (None: from the dtype); ``median_lines`` (H,): the
    lines each line was median-filtered over along the stripe (None: ``p.median_lines`` everywhere),
    for the threshold's correlation factor. Returns ``(u, |lambda|, width, peak_pix, ok)``, each (H,),
    as the grey centroid's; None when the image is narrower than one band."""
    H, W = img.shape
    sigma_f = float(p.sigma_px)
    r = int(math.ceil(4.0 * sigma_f))                       # kernel radius (scipy's truncate=4)
    S, nb = _SEARCH, p.background_px
    E = S + 1                                               # responses at +-E (candidates +-S and their neighbours)
    half = r + E                                            # band half-width around the coarse column
    K = 2 * half + 1
    if W < K:
        return None
    hm = p.median_lines // 2
    win, ok = _band(img, c0, half, r + hm)                  # rows v-r-hm .. v+r+hm
    view, start, _ = _windows(img, c0, half)
    c_ref = np.clip(c0, half, W - 1 - half)
    raw = win[:, r + hm]
    P = _median_lines(win, p.median_lines).astype(np.float32)          # (H, 2r+1, K)
    if hm and H >= 3:
        # the first/last image row inside the patches of the lines within r of the edge
        v = np.arange(min(r + 1, H))
        P[v, r - v] = _edge_median(view, start[v], True)
        vb = H - 1 - v
        P[vb, r + v] = _edge_median(view, start[vb], False)
    _odd_extension(P, r)
    idx = np.arange(K, dtype=np.float64) - half
    rows = np.arange(H)
    sigma_n = _noise_sigma(raw, nb, np.issubdtype(img.dtype, np.integer) if is_int is None else is_int, p)
    threshold_h = np.maximum(p.threshold_sigma * sigma_n, p.min_height)            # (H,)

    # y kernels at integer offsets: weight of row v + j is G^(d)(-j); contract -> S_d (H, K)
    j = np.arange(-r, r + 1, dtype=np.float64)
    Gy = np.stack(_gauss_derivs(-j, sigma_f))               # (3, 2r+1)
    Sy = (Gy.astype(np.float32) @ P).astype(np.float64)     # (H, 3, K)
    S0, S1, S2 = Sy[:, 0], Sy[:, 1], Sy[:, 2]
    # x kernels at the offsets e = -E..E: weight of band column i is G^(d)(e - i)
    e_off = np.arange(-E, E + 1, dtype=np.float64)
    gx = _gauss_derivs(e_off[:, None] - idx[None, :], sigma_f)          # 3 x (2E+1, K)

    # local straight-line background per smoothed line from the band flanks; being linear, it is
    # removed from the filter responses: (base + slope * i) filtered = base * sum(k) + slope * (k . i)
    peak0 = _max_columns(S0, half - S, half + S + 1)
    b0, s0, contaminated = _flank_background(S0[:, :nb].T, S0[:, K - nb:].T, half, peak0, threshold_h,
                                             p.fraction)
    use_right = _median_last(S0[:, K - nb:]) < _median_last(S0[:, :nb])      # the lower flank of S0
    span = 2.0 * half - (nb - 1)

    def response(Sd, kd, base=None, slope=None):
        """Sd filtered with kd at the offsets, minus the filtered background, (H, 2E+1)."""
        if base is None:                                    # S1, S2: same flanks, same decision as S0
            left, right = _median_last(Sd[:, :nb]), _median_last(Sd[:, K - nb:])
            slope = np.where(contaminated, 0.0, (right - left) / span)
            base = np.where(contaminated, np.where(use_right, right, left), 0.5 * (left + right))
        return Sd @ kd.T - np.stack([base, slope], axis=1) @ np.stack([kd.sum(axis=1), kd @ idx])

    r0_all = response(S0, gx[0], b0, s0)
    rx, rxx = response(S0, gx[1], b0, s0), response(S0, gx[2], b0, s0)
    ry, rxy = response(S1, gx[0]), response(S1, gx[1])
    ryy = response(S2, gx[0])
    threshold = threshold_h * float(np.sqrt(np.sum(gx[2][E] ** 2) * np.sum(Gy[0] ** 2)))  # x ||k_xx (x) k_0||
    if median_lines is not None:                            # lines median-filtered along the stripe first
        for n in np.unique(median_lines[median_lines > p.median_lines]):
            threshold = np.where(median_lines == n, threshold * _correlation_factor(int(n), sigma_f), threshold)

    # Steger at the candidate pixels +-S
    c = slice(E - S, E + S + 1)
    nx, ny, lam, lam2 = _hessian_eig(rx[:, c], ry[:, c], rxx[:, c], rxy[:, c], ryy[:, c])
    t = -(nx * rx[:, c] + ny * ry[:, c]) / np.where(lam != 0, lam, np.inf)
    line_px = ((np.abs(t * nx) <= _T_MAX) & (np.abs(t * ny) <= _T_MAX) & (lam < -threshold[:, None])
               & (np.abs(lam2) <= p.max_eigen_ratio * np.abs(lam)) & (nx >= math.sqrt(0.5)))
    best = np.argmax(np.where(line_px, -lam, -np.inf), axis=1)
    ok &= line_px[rows, best]
    nxb, nyb, lam_b = nx[rows, best], ny[rows, best], lam[rows, best]
    kb = best + (E - S)                                      # column of the best pixel in the response arrays
    # stripe end: the gradient along the line, relative to sqrt(|lambda| r0) (~ r0 / s for a line of
    # smoothed width s), is ~0 on a line and ~1 at its end
    along = np.abs(nxb * ry[rows, kb] - nyb * rx[rows, kb])
    curv = -lam_b * r0_all[rows, kb]
    ok &= (curv > 0) & (along <= p.max_along_gradient * np.sqrt(np.maximum(curv, 0.0)))
    # the line point p + t n, moved along the line onto the scan line: u = c + t / n_x
    step = np.where(ok, t[rows, best] / nxb, 0.0)
    u_rel = e_off[kb] + step
    # sub-pixel refinement: f(u) = n . grad r along the scan line, cubic Hermite between the two
    # pixels bracketing the line (values f and f' = n_x r_xx + n_y r_xy at both), Newton on it
    ka = np.where(step >= 0, kb, kb - 1)                     # left end of the bracketing interval
    fa = nxb * rx[rows, ka] + nyb * ry[rows, ka]
    fb = nxb * rx[rows, ka + 1] + nyb * ry[rows, ka + 1]
    da = nxb * rxx[rows, ka] + nyb * rxy[rows, ka]
    db = nxb * rxx[rows, ka + 1] + nyb * rxy[rows, ka + 1]
    if p.steger_refine:
        bracket = (fa * fb <= 0) & (da < 0) & (db < 0)
        tt = np.clip(u_rel - e_off[ka], 0.0, 1.0)
        for _ in range(3):
            t2, t3 = tt * tt, tt * tt * tt
            val = ((2 * t3 - 3 * t2 + 1) * fa + (t3 - 2 * t2 + tt) * da + (3 * t2 - 2 * t3) * fb
                   + (t3 - t2) * db)
            der = (6 * t2 - 6 * tt) * (fa - fb) + (3 * t2 - 4 * tt + 1) * da + (3 * t2 - 2 * tt) * db
            tt = np.clip(tt - val / np.where(der < 0, der, -np.inf), 0.0, 1.0)
        u_rel = np.where(bracket & ok, e_off[ka] + tt, u_rel)
    ok &= np.abs(u_rel - e_off[kb]) <= 1.0
    # width: for a Gaussian line r0 / |r_nn| = s^2 = sigma_line^2 + sigma_f^2, r0 at the point from
    # the cubic Hermite interpolant of r0 (slopes r_x) between the bracketing pixels
    wa = np.clip(u_rel - e_off[ka], 0.0, 1.0)
    w2, w3 = wa * wa, wa * wa * wa
    r0 = ((2 * w3 - 3 * w2 + 1) * r0_all[rows, ka] + (w3 - 2 * w2 + wa) * rx[rows, ka]
          + (3 * w2 - 2 * w3) * r0_all[rows, ka + 1] + (w3 - w2) * rx[rows, ka + 1])
    s2 = np.divide(r0, -lam_b, out=np.zeros_like(r0), where=lam_b < 0)
    width = math.sqrt(2.0 * math.pi) * np.sqrt(np.clip(s2 - sigma_f ** 2, 0.0, None))
    peak_pix = _max_columns(raw, half - S, half + S + 1)
    return c_ref + u_rel, -lam_b, width, peak_pix, ok
