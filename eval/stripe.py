"""Rendered stripe against the true stripe pixels (ground-truth metric).

The measurement is deliberately simple and independent of the reconstruction
stage: per image row, the intensity-weighted centroid of the image in a
window around the true stripe. ``median_rows=3`` first takes a running median
over 3 rows along the stripe, which removes isolated Monte-Carlo fireflies
(single bright pixels from scattering paths) without touching the profile
across a near-vertical stripe.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bsl_base.fmt import fmt_num


@dataclass(frozen=True)
class StripeErrors:
    """Per-row centroid error (px, rendered - true) and summary figures."""

    rows: np.ndarray
    errors_px: np.ndarray

    @property
    def mean_px(self) -> float:
        return float(np.mean(self.errors_px))

    @property
    def mae_px(self) -> float:
        return float(np.mean(np.abs(self.errors_px)))

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(np.mean(self.errors_px ** 2)))

    @property
    def max_px(self) -> float:
        return float(np.max(np.abs(self.errors_px)))

    def summary(self) -> str:
        return (f"{len(self.rows)} rows: mean {fmt_num(self.mean_px, '+.4f')}, MAE {fmt_num(self.mae_px, '.4f')}, "
                f"RMS {fmt_num(self.rms_px, '.4f')}, max {fmt_num(self.max_px, '.4f')} px")


def true_u_per_row(uv_true: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate a true stripe polyline (N,2) to the u at each integer row it spans.

    Points are ordered by fan angle in the ground truth; NaN (hidden) points
    split the polyline, and rows are only taken inside a visible run."""
    ok = np.all(np.isfinite(uv_true), axis=1)
    rows, us = [], []
    start = None
    for i in range(len(ok) + 1):
        if i < len(ok) and ok[i]:
            start = i if start is None else start
            continue
        if start is not None and i - start >= 2:
            seg = uv_true[start:i]
            order = np.argsort(seg[:, 1])
            v, u = seg[order, 1], seg[order, 0]
            r = np.arange(int(np.ceil(v[0])), int(np.floor(v[-1])) + 1)
            r = r[(r >= 0) & (r < height)]
            rows.append(r)
            us.append(np.interp(r, v, u))
        start = None
    if not rows:
        return np.zeros(0, int), np.zeros(0)
    return np.concatenate(rows), np.concatenate(us)


def row_centroid_errors(image: np.ndarray, uv_true: np.ndarray, half_window_px: int = 5,
                        median_rows: int = 1, margin_rows: int = 2) -> StripeErrors:
    """Centroid error per row of a (near-vertical) stripe.

    Parameters
    ----------
    image : (H, W) radiance or DN (background must be ~0: subtract the black level).
    uv_true : (N, 2) true stripe pixels in fan order (NaN: hidden).
    half_window_px : the centroid window is true u +- this many pixels.
    median_rows : running median over this many rows first (1: none).
    margin_rows : rows this close to the ends of a visible run are skipped.
    """
    img = np.asarray(image, dtype=np.float64)
    if median_rows > 1:
        from scipy.ndimage import median_filter

        img = median_filter(img, size=(median_rows, 1), mode="nearest")
    H, W = img.shape
    rows, u_true = true_u_per_row(uv_true, H)
    keep = (rows >= margin_rows) & (rows < H - margin_rows)
    if margin_rows and len(rows):
        # drop rows near the ends of the stripe (partial coverage of the row)
        lo, hi = rows.min() + margin_rows, rows.max() - margin_rows
        keep &= (rows >= lo) & (rows <= hi)
    rows, u_true = rows[keep], u_true[keep]
    k = np.round(u_true).astype(int)
    offs = np.arange(-half_window_px, half_window_px + 1)
    cols = k[:, None] + offs[None, :]
    inside = np.all((cols >= 0) & (cols < W), axis=1)
    rows, u_true, cols = rows[inside], u_true[inside], cols[inside]
    w = img[rows[:, None], cols]
    s = w.sum(axis=1)
    good = s > 0
    cen = (w[good] * cols[good]).sum(axis=1) / s[good]
    return StripeErrors(rows=rows[good], errors_px=cen - u_true[good])
