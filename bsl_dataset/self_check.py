"""A rendered frame checked against its own ground truth: where the image's stripe lies
relative to the true stripe pixels.

The check is independent of both the renderer's camera model and the reconstruction's
extractor: per image line it searches the whole line for the brightest pixel (after a running
median along the stripe), takes the intensity centroid above the local background of the
+-``half_window_px`` pixels around it, and compares it with the true stripe (``gt/<frame>.npz`` ``uv_<camera>``: the measurement model's
ray casting, :func:`renderer.groundtruth.true_stripe`) interpolated to that line. A camera
that renders the stripe elsewhere (a wrong focal length, film size or frame convention) gives
an offset of many pixels; a correct render gives a median well under 0.1 px in clear and
turbid water (docs/notes.md, "render self-check").

Lines are image rows for a near-vertical stripe and columns for a near-horizontal one.
"""
from __future__ import annotations

import warnings

import numpy as np

__all__ = ["OFFSET_WARN_PX", "stripe_offset", "true_u_per_line"]

OFFSET_WARN_PX = 1.0
"""A median offset above this many pixels between a camera's image stripe and its truth is
reported (render log, ``bsl verify``): a correct render stays far below it in any water."""


def true_u_per_line(uv: np.ndarray, n_lines: int) -> tuple[np.ndarray, np.ndarray]:
    """(lines, u) of a near-vertical stripe: the true u interpolated at every whole image row
    the stripe's finite points span (rows in [0, n_lines))."""
    ok = np.all(np.isfinite(uv), axis=1)
    u, v = uv[ok, 0], uv[ok, 1]
    if len(v) < 2:
        return np.zeros(0, int), np.zeros(0)
    order = np.argsort(v)
    u, v = u[order], v[order]
    lines = np.arange(max(0, int(np.ceil(v[0]))), min(n_lines - 1, int(np.floor(v[-1]))) + 1)
    return lines, np.interp(lines, v, u)


def stripe_offset(image: np.ndarray, uv_true: np.ndarray, half_window_px: int = 3,
                  min_snr: float = 8.0, flank_px: tuple[int, int] = (8, 20), median_lines: int = 5) -> dict:
    """Median offset of the image's stripe from its truth.

    Estimator, per image line (independent of the truth's position: the whole line is searched):
    a running median over ``median_lines`` lines along the stripe (removes Monte-Carlo fireflies;
    a straight stripe keeps a symmetric profile), the brightest pixel of the line, the line's
    background at that pixel (the mean of the medians of the two flanks ``flank_px`` pixels
    away on either side: a linear glow cancels), and the intensity centroid above it over
    +-``half_window_px`` pixels, compared with the true stripe interpolated to that line.

    Parameters
    ----------
    image : (H, W) radiance or DN with the black level subtracted.
    uv_true : (N, 2) true stripe pixels ``(u, v)``, NaN where hidden (any order).
    half_window_px : half width of the centroid window around each line's peak.
    min_snr : a line counts when its peak exceeds the background by this many robust noise
        sigmas of the line (1.4826 MAD of neighbouring-pixel differences / sqrt 2), and by a
        thousandth of the image's highest peak.
    flank_px : (inner, outer) distance of the background flanks from the peak [px].
    median_lines : lines of the running median along the stripe (1: none).

    Returns
    -------
    dict: ``median_offset_px`` (image centroid minus truth, along the line; NaN when no line
    counts), ``median_abs_offset_px``, ``lines`` (lines with a detected stripe), ``lines_true``
    (lines the truth spans), ``axis`` ("rows" or "columns").
    """
    img = np.asarray(image, np.float64)
    uv = np.asarray(uv_true, np.float64).reshape(-1, 2)
    finite = uv[np.all(np.isfinite(uv), axis=1)]
    horizontal = len(finite) > 1 and np.ptp(finite[:, 0]) > np.ptp(finite[:, 1])
    if horizontal:  # a horizontal stripe is a vertical one of the transposed image
        img, uv = img.T, uv[:, ::-1]
    H, W = img.shape
    lines, u_true = true_u_per_line(uv, H)
    out = {"median_offset_px": float("nan"), "median_abs_offset_px": float("nan"), "lines": 0,
           "lines_true": int(len(lines)), "axis": "columns" if horizontal else "rows"}
    if len(lines) == 0 or W < 2 * flank_px[1] + 1:
        return out
    raw = img[lines]
    if median_lines > 1:
        from scipy.ndimage import median_filter

        lo, hi = max(0, lines[0] - median_lines // 2), min(H, lines[-1] + median_lines // 2 + 1)
        rows = median_filter(img[lo:hi], size=(median_lines, 1), mode="nearest")[lines - lo]
    else:
        rows = raw
    n = len(lines)
    peak_at = np.argmax(rows, axis=1)
    # background: mean of the two flanks' medians (a flank cut by the image edge: the other alone)
    d_in, d_out = flank_px
    offs = np.arange(d_in, d_out + 1)
    left, right = peak_at[:, None] - offs[None, :], peak_at[:, None] + offs[None, :]
    lv = np.where(left >= 0, np.take_along_axis(rows, np.clip(left, 0, W - 1), axis=1), np.nan)
    rv = np.where(right < W, np.take_along_axis(rows, np.clip(right, 0, W - 1), axis=1), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a flank wholly outside the image
        base = np.nanmean(np.column_stack([np.nanmedian(lv, axis=1), np.nanmedian(rv, axis=1)]), axis=1)
    diffs = np.diff(raw, axis=1)
    sigma = 1.4826 * np.median(np.abs(diffs - np.median(diffs, axis=1, keepdims=True)), axis=1) / np.sqrt(2.0)
    if median_lines > 1:
        sigma = sigma / np.sqrt(median_lines)  # roughly: the median of 5 lines has ~1/sqrt(5 * 2/pi) the noise
    sig = rows - base[:, None]
    peak = sig[np.arange(n), peak_at]
    floor = 1e-3 * float(np.nanmax(peak)) if np.any(np.isfinite(peak)) else 0.0
    found = np.isfinite(peak) & (peak > min_snr * sigma) & (peak > floor) & (peak > 0)
    w_offs = np.arange(-half_window_px, half_window_px + 1)
    cols = np.clip(peak_at[:, None] + w_offs[None, :], 0, W - 1)
    w = np.clip(np.take_along_axis(sig, cols, axis=1), 0.0, None)
    sw = np.nansum(w, axis=1)
    found &= sw > 0
    if not np.any(found):
        return out
    centroid = np.nansum(w * cols, axis=1)[found] / sw[found]
    d = centroid - u_true[found]
    out.update(median_offset_px=float(np.median(d)), median_abs_offset_px=float(np.median(np.abs(d))),
               lines=int(np.count_nonzero(found)))
    return out


def frame_log(dn: dict, black_level: dict, truth: dict) -> dict:
    """The self-check of one rendered frame, as its ``log/<frame>.json`` holds it.

    Parameters
    ----------
    dn : ``{camera: (H, W) raw DN}``.
    black_level : ``{camera: black level [DN]}``.
    truth : the frame's ground truth (``uv_left`` / ``uv_right``: (N, 2) true stripe pixels);
        a frame without them (laser off) is not checked.

    Returns
    -------
    ``{"stripe_check": {camera: stripe_offset(...)} or None, "threshold_px": OFFSET_WARN_PX}``.
    """
    checks = None
    if all(f"uv_{c}" in truth for c in dn):
        checks = {c: stripe_offset(np.asarray(img, np.float64) - float(black_level[c]), truth[f"uv_{c}"])
                  for c, img in dn.items()}
    return {"stripe_check": checks, "threshold_px": OFFSET_WARN_PX}


def log_problems(log: dict, where: str) -> list[str]:
    """One line per camera of a frame log whose image stripe is not where its truth is:
    a median offset above the log's threshold, or no stripe found on 20 or more lines the
    truth covers. ``where`` names the frame (a file or a frame key)."""
    checks = (log or {}).get("stripe_check") or {}
    thr = float((log or {}).get("threshold_px", OFFSET_WARN_PX))
    lines = []
    for cam, c in sorted(checks.items()):
        off, n, n_true = c.get("median_offset_px"), int(c.get("lines", 0)), int(c.get("lines_true", 0))
        if off is not None and np.isfinite(off) and abs(off) > thr:
            lines.append(f"{where}: {cam} image stripe lies {off:+.2f} px from its ground truth (median of "
                         f"{n} lines; a correct render stays within {thr:g} px): the render disagrees with its truth")
        elif n == 0 and n_true >= 20:
            lines.append(f"{where}: {cam} image shows no stripe on the {n_true} lines its ground truth covers")
    return lines
