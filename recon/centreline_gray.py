"""Grey-level centre of gravity of a laser stripe, one point per scan line
(``method="gray_centroid"`` of :func:`recon.centreline.extract_centreline`).

Peak height ``h`` (background-subtracted, at the brightest pixel within +-2 px
of the coarse column) must exceed ``threshold = max(threshold_sigma * sigma,
min_height)``. The stripe extent is where the signal stays above ``fraction *
h`` on each side (crossings interpolated linearly); if it does not drop below
that level within ``half_window_px`` the line is rejected (too wide, or a glow
peak). The centroid is then taken over a window *symmetric about the
estimate*, starting from the mid-point of the crossings, of half-width ``(left
+ right crossing distance) / 2 + window_margin_px``, with the two pixels cut by
the window edges weighted by their covered fraction, iterated ``iterations``
times. The textbook variant, a window cut at the ``fraction`` level itself, is
asymmetric whenever the centre is off a pixel centre and is biased by up to
0.1 px for a 1 px Gaussian (0.05 px RMS over sub-pixel phases); the symmetric
window brings this below 0.003 px. ``quality`` is ``h``; ``width_px`` the
equivalent width, area / ``h``.

The background is the straight line of
:func:`recon.centreline_profile._flank_background`, the noise
:func:`recon.centreline_profile._noise_sigma`; ``p`` is a
:class:`recon.centreline.CentrelineParams`.
"""

from __future__ import annotations

import math

import numpy as np

from recon.centreline_profile import (_SEARCH, _edge_median, _flank_background, _max_columns, _median_lines,
                                      _noise_sigma, _windows)


def _gray_centroid(img: np.ndarray, c0: np.ndarray, p, is_int: bool | None = None):
    """Grey centroid of every line of ``img`` (H, W) about the coarse columns ``c0`` (H,) (module docstring).

    ``is_int``: the noise floor of integer images (None: from the dtype). Returns ``(u, h, width,
    peak_pix, ok)``, each (H,): the sub-pixel column, the peak height above the background (image
    units), the equivalent width (px), the brightest raw pixel near the peak, and whether the line
    passed the method's own rules; None when the image is narrower than one window."""
    # Arrays are (offset, line): per-line quantities broadcast along the long axis (fast in numpy).
    H, W = img.shape
    R, nb, S = p.half_window_px, p.background_px, _SEARCH
    Rw = R + int(math.ceil(p.window_margin_px)) + 1        # largest centroid half-window around the peak pixel
    half = Rw + S + nb                                     # gathered half-width around the coarse column
    K, L = 2 * half + 1, 2 * Rw + 1
    if W < K:
        return None
    hm = p.median_lines // 2
    view, start, ok = _windows(img, c0, half)
    lines = np.arange(H)
    raw = view[lines, start]                               # the line's own raw pixels (H, K)
    if hm == 0:
        y = raw
    elif hm == 1:
        a, b = view[np.maximum(lines - 1, 0), start], view[np.minimum(lines + 1, H - 1), start]
        y = np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), raw))
    else:
        y = _median_lines(view[np.clip(lines[:, None] + np.arange(-hm, hm + 1), 0, H - 1), start[:, None]],
                          p.median_lines)[:, 0]
    y = np.ascontiguousarray(y.T, dtype=np.float64)       # (K, H)
    if hm and H >= 3:
        y[:, 0] = _edge_median(view, start[:1], True)[0]
        y[:, H - 1] = _edge_median(view, start[H - 1:], False)[0]
    c_ref = np.clip(c0, half, W - 1 - half)
    sigma = _noise_sigma(raw, nb, np.issubdtype(img.dtype, np.integer) if is_int is None else is_int, p)
    threshold = np.maximum(p.threshold_sigma * sigma, p.min_height)                # (H,)

    # peak pixel within +-S of the coarse column; the segment of +-Rw pixels around it
    k1 = np.argmax(y[half - S:half + S + 1], axis=0) + (half - S)
    x = np.arange(-Rw, Rw + 1, dtype=np.float64)           # offsets from the peak pixel
    seg = y.ravel().take(((k1 - Rw) * H + lines)[None, :] + (np.arange(L) * H)[:, None])     # (L, H)
    # local background: straight line through the flank medians, evaluated on the segment
    base, slope, _ = _flank_background(y[:nb], y[K - nb:], half, seg[Rw], threshold, p.fraction)
    seg -= base + slope * (k1 - half)
    seg -= x[:, None] * slope
    h = seg[Rw].copy()
    ok &= h > threshold

    # crossings of the fraction level left and right of the peak pixel (linear interpolation)
    level = p.fraction * h
    offs = np.arange(1, R + 1)
    sides = np.concatenate([seg[Rw - offs], seg[Rw + offs]], axis=1)    # (R, 2H): left lines, then right
    lev2, h2, cols2 = np.concatenate([level, level]), np.concatenate([h, h]), np.arange(2 * H)
    below = sides < lev2
    j = np.argmax(below, axis=0)
    found = below[j, cols2]
    cur = sides[j, cols2]
    prev = np.where(j == 0, h2, sides[np.maximum(j - 1, 0), cols2])
    denom = prev - cur
    dist = j + np.clip(np.divide(prev - lev2, denom, out=np.zeros_like(prev), where=denom > 0), 0.0, 1.0)
    dl, dr = dist[:H], dist[H:]
    ok &= found[:H] & found[H:]

    # centroid over a window symmetric about the estimate, pixels cut by its edges weighted by the
    # covered fraction, iterated
    m = m0 = 0.5 * (dr - dl)
    hw = 0.5 * (dl + dr) + p.window_margin_px
    xc = x[:, None]
    area = np.zeros(H)
    for _ in range(p.iterations):
        w = np.minimum(xc + 0.5, m + hw)
        w -= np.maximum(xc - 0.5, m - hw)
        np.clip(w, 0.0, 1.0, out=w)
        w *= seg
        area = w.sum(axis=0)
        good = area > 0
        m = np.where(good, np.einsum("l,lh->h", x, w) / np.where(good, area, 1.0), m)   # (no BLAS)
        ok &= good
    ok &= (m - hw >= -Rw - 0.5) & (m + hw <= Rw + 0.5) & (np.abs(m - m0) <= 1.0)
    width = np.divide(area, h, out=np.zeros_like(area), where=h > 0)
    peak_pix = _max_columns(raw, half - S, half + S + 1)
    return c_ref + (k1 - half) + m, h, width, peak_pix, ok
