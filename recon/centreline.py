"""Laser centreline extraction: grey-level centre of gravity and Steger (1998).

Both methods return one sub-pixel point per *scan line*. For a near-vertical
stripe (the rig's vertical laser sheet) the scan lines are image rows and each
point is ``(u, v)`` with ``v`` the integer row; for a near-horizontal stripe
they are columns and ``u`` is the integer column. Pixel coordinates follow
the project convention: ``(u, v)`` = (column, row), the centre of the top-left
pixel is (0, 0).

Pipeline (everything is vectorised over all scan lines; nothing is computed
on the full image except one pixel-wise minimum and an ``argmax``):

1. **Coarse location.** ``m = min(I[v], I[v + 1])`` (the two-line minimum
   along the stripe) is computed once; per line ``v`` the coarse column is
   the ``argmax`` of ``m[v - 1]`` or ``m[v]``, whichever is brighter. An
   isolated bright pixel ("firefly", a one-line-tall outlier) never survives
   the minimum, so it cannot capture the line. With several peaks on a line
   the **brightest** (in raw intensity, after that minimum) is kept; the
   others are not reported.
2. **Local window.** Only a small window around the coarse column is read,
   from the ``median_lines`` neighbouring lines, and a median across those
   lines (along the stripe) removes fireflies near the stripe. For a straight
   stripe of any tilt the median keeps the profile symmetric, so it adds no
   bias.
3. **Local background.** A straight line through the medians of two flanks
   (``background_px`` pixels each, just outside the window) is subtracted.
   It absorbs the black level and a smooth back-scatter glow, including its
   slope. If the flanks differ by more than ``max(threshold, fraction *
   peak)`` one of them is taken to be contaminated (a second stripe) and the
   smaller one is used as a constant.
4. **Noise.** ``sigma`` is the MAD of differences between neighbouring raw
   flank pixels of all lines, ``1.4826 * median(|d|) / sqrt(2)`` (floored at
   0.5 DN for integer images: quantisation), unless ``noise_sigma`` is given.
5. **Sub-pixel position**, per method (below), then the rejection rules and
   a continuity check along the stripe.

Grey-level centroid (``method="gray_centroid"``)
    Peak height ``h`` (background-subtracted, at the brightest pixel within
    +-2 px of the coarse column) must exceed ``threshold = max(threshold_sigma
    * sigma, min_height)``. The stripe extent is where the signal stays above
    ``fraction * h`` on both sides (the crossings are interpolated linearly);
    if it does not fall below that level within ``half_window_px`` the line is
    rejected (stripe too wide / glow peak). The centroid is then taken over a
    window *symmetric about the current estimate*, of half-width ``(left +
    right crossing distance) / 2 + window_margin_px``, with fractional weights
    for the pixels cut by the window edges, iterated ``iterations`` times from
    the mid-point of the crossings. A window cut at the ``fraction`` level
    itself (the textbook variant) is asymmetric whenever the centre is not on
    a pixel and biases the result by up to 0.1 px for a 1 px Gaussian; the
    symmetric window brings that below 0.01 px. ``quality`` is ``h``.

Steger (``method="steger"``)
    The image is smoothed with Gaussian derivative kernels of scale
    ``sigma_px`` (sampled continuous kernels, radius ``ceil(4 sigma)``) in a
    band of ``+-(radius + 2)`` columns around the coarse column, i.e. exactly
    what ``scipy.ndimage.gaussian_filter(I, sigma, order=...)`` gives at those
    pixels, on the median-filtered, background-subtracted band. For each of
    the 5 pixels within +-2 of the coarse column: Hessian ``H`` and gradient
    ``g``, normal ``n`` = eigenvector of the eigenvalue ``lambda`` of largest
    magnitude, ``t = -(n . g) / (n^T H n)``. A pixel is a line pixel if
    ``|t n_x| <= 0.5`` and ``|t n_y| <= 0.5`` (the centre lies in the pixel),
    ``lambda < -threshold_sigma * sigma * ||k_nn||`` (bright line; ``k_nn``
    is the second-derivative kernel, so this is a threshold in noise sigmas
    of the filter response) and the other eigenvalue is at most
    ``max_eigen_ratio * |lambda|`` (a line, not a blob). Per line the
    accepted pixel with the largest ``|lambda|`` is kept and its line point
    ``p + t n`` is moved along the local line direction onto the scan line
    (``u = c + t / n_x``), so the output has the same form as the centroid.
    ``steger_iterations`` Newton steps then re-evaluate ``g`` and ``H`` at
    that sub-pixel position with shifted kernels: one Steger step on a
    Gaussian profile is off by up to ~0.03 px depending on the sub-pixel
    phase (the profile is not quadratic), the re-evaluation removes that.
    ``quality`` is ``|lambda|``. Rule of thumb for the scale: ``sigma_px >=
    w / sqrt(3)`` for a line of half-width ``w``; any scale works for a
    Gaussian profile, larger ones average more noise.

Rejection rules (both methods; rejected lines produce no point)
    * peak height (centroid) or ``|lambda|`` (Steger) at or below its threshold;
    * ``width_px`` outside ``[min_width_px, max_width_px]``; ``width_px`` is the
      *equivalent width* (area / peak height, ``sqrt(2 pi) sigma`` for a
      Gaussian profile; for Steger estimated from the smoothed value and
      ``lambda``). A single hot pixel has width ~1;
    * the window or band leaves the image;
    * the point differs by more than ``max_jump_px`` from the median of its
      4 nearest accepted neighbours along the stripe (``None`` disables);
    * saturation: a point whose brightest raw pixel is at or above
      ``saturation_level`` is *flagged* (``Centreline.saturated``), and only
      dropped with ``reject_saturated=True``. ``saturation_level=None`` means
      the dtype maximum for integer images and no check for float images
      (pass ``2**bit_depth - 1`` for a 12-bit sensor stored in 16 bits).

Scan direction (``axis``)
    ``"rows"``: one point per row (near-vertical stripe); ``"columns"``: one
    per column. ``None`` compares the gradient energies ``E_u = sum (dI/du)^2``
    and ``E_v = sum (dI/dv)^2`` of the whole image (forward differences):
    a stripe is bright across and uniform along itself, so ``E_u >= E_v``
    means near-vertical -> rows, otherwise columns. Noise, fireflies and a
    smooth glow contribute equally to both (in expectation), so only the
    stripe decides. Pass the axis when the rig is known: it is faster and
    cannot flip at 45 degrees.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np

__all__ = ["Centreline", "CentrelineParams", "extract_centreline", "detect_axis"]

_METHODS = ("gray_centroid", "steger")
_AXES = ("rows", "columns")
_SEARCH = 2          # the peak pixel / Steger candidates lie within +-2 px of the coarse column
_T_MAX = 1.0         # Steger: pixel-level |t n| limit (px), see the module docstring
_MAD_TO_SIGMA = 1.482602218505602
_NOISE_BLOCK = 32      # lines per block of the noise estimate


@dataclass(frozen=True)
class CentrelineParams:
    """Settings of :func:`extract_centreline` (see the module docstring for the rules).

    Parameters
    ----------
    threshold_sigma : float
        Detection threshold in noise sigmas (peak height for the centroid,
        filter response for Steger).
    min_height : float
        Absolute floor of the peak-height threshold, image units (DN). The
        Steger threshold is floored at ``min_height`` times the kernel norm.
    noise_sigma : float or None
        Known background noise sigma (image units); None: estimated (MAD).
    median_lines : int
        Odd number of scan lines in the median along the stripe; 1 disables.
    half_window_px : int
        The centroid's signal must fall below ``fraction * peak`` within this
        many pixels of the peak pixel.
    background_px : int
        Pixels per flank for the local background (and the noise estimate).
    fraction : float
        Level (of the peak height) that delimits the stripe, in (0, 1).
    window_margin_px : float
        Added to the half-width at ``fraction`` to get the centroid window.
    iterations : int
        Symmetric-window centroid iterations (>= 1).
    min_width_px, max_width_px : float
        Accepted equivalent width range (px).
    saturation_level : float or None
        Raw value at or above which a pixel is saturated (None: dtype maximum
        for integer images, no check for float images).
    reject_saturated : bool
        Drop saturated points instead of only flagging them.
    max_jump_px : float or None
        Continuity check along the stripe (px); None disables.
    sigma_px : float
        Steger scale (px), >= 0.5.
    max_eigen_ratio : float
        Steger: largest accepted ``|lambda_along| / |lambda_across|`` in [0, 1].
    steger_refine : bool
        Steger: refine the one-step position (cubic Hermite interpolation of
        ``n . grad r`` between the two pixels bracketing the line).
    """

    threshold_sigma: float = 6.0
    min_height: float = 0.0
    noise_sigma: float | None = None
    median_lines: int = 3
    half_window_px: int = 8
    background_px: int = 3
    fraction: float = 0.2
    window_margin_px: float = 2.0
    iterations: int = 2
    min_width_px: float = 1.2
    max_width_px: float = 12.0
    saturation_level: float | None = None
    reject_saturated: bool = False
    max_jump_px: float | None = 2.0
    sigma_px: float = 1.5
    max_eigen_ratio: float = 0.5
    steger_refine: bool = True

    def __post_init__(self) -> None:
        def real(name, lo=None, hi=None, lo_open=False, optional=False):
            value = getattr(self, name)
            if optional and value is None:
                return
            ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
            if ok and lo is not None:
                ok = value > lo if lo_open else value >= lo
            if ok and hi is not None:
                ok = value <= hi
            if not ok:
                rng = f"{'(' if lo_open else '['}{lo}, {hi if hi is not None else 'inf'}]"
                raise ValueError(f"CentrelineParams.{name}: expected a finite number in {rng}"
                                 f"{' or None' if optional else ''}, got {value!r}")

        def integer(name, lo):
            value = getattr(self, name)
            if not (isinstance(value, Integral) and not isinstance(value, bool) and value >= lo):
                raise ValueError(f"CentrelineParams.{name}: expected an integer >= {lo}, got {value!r}")

        real("threshold_sigma", 0.0)
        real("min_height", 0.0)
        real("noise_sigma", 0.0, optional=True)
        integer("median_lines", 1)
        if self.median_lines % 2 == 0:
            raise ValueError(f"CentrelineParams.median_lines: expected an odd integer, got {self.median_lines}")
        integer("half_window_px", 2)
        integer("background_px", 1)
        real("fraction", 0.0, 1.0, lo_open=True)
        if self.fraction >= 1.0:
            raise ValueError(f"CentrelineParams.fraction: expected a number in (0, 1), got {self.fraction!r}")
        real("window_margin_px", 0.0)
        integer("iterations", 1)
        real("min_width_px", 0.0)
        real("max_width_px", 0.0, lo_open=True)
        if self.max_width_px < self.min_width_px:
            raise ValueError(f"CentrelineParams: max_width_px ({self.max_width_px}) < min_width_px "
                             f"({self.min_width_px})")
        real("saturation_level", optional=True)
        if not isinstance(self.reject_saturated, bool):
            raise ValueError(f"CentrelineParams.reject_saturated: expected a bool, got {self.reject_saturated!r}")
        real("max_jump_px", 0.0, lo_open=True, optional=True)
        real("sigma_px", 0.5, 20.0)
        real("max_eigen_ratio", 0.0, 1.0)
        if not isinstance(self.steger_refine, bool):
            raise ValueError(f"CentrelineParams.steger_refine: expected a bool, got {self.steger_refine!r}")


@dataclass(frozen=True)
class Centreline:
    """Sub-pixel stripe centre points, one per accepted scan line, in line order.

    Attributes
    ----------
    uv : numpy.ndarray, shape (N, 2), float64
        ``(u, v)`` pixel coordinates; the scan-line coordinate is an integer.
    quality : numpy.ndarray, shape (N,), float64
        Peak height above the local background (gray_centroid, image units) or
        ``|second derivative|`` across the line (steger, image units / px^2).
    width_px : numpy.ndarray, shape (N,), float64
        Equivalent stripe width (area / peak height), px.
    line_index : numpy.ndarray, shape (N,), int64
        Row (``axis="rows"``) or column (``axis="columns"``) of each point.
    saturated : numpy.ndarray, shape (N,), bool
        The brightest raw pixel of the point reached the saturation level.
    axis : str
        ``"rows"`` or ``"columns"``: the scan direction actually used.
    method : str
        ``"gray_centroid"`` or ``"steger"``.
    """

    uv: np.ndarray
    quality: np.ndarray
    width_px: np.ndarray
    line_index: np.ndarray
    saturated: np.ndarray
    axis: str
    method: str

    def __post_init__(self) -> None:
        n = len(self.line_index)
        fields = {"uv": (np.float64, (n, 2)), "quality": (np.float64, (n,)), "width_px": (np.float64, (n,)),
                  "line_index": (np.int64, (n,)), "saturated": (np.bool_, (n,))}
        for name, (dtype, shape) in fields.items():
            arr = np.array(getattr(self, name), dtype=dtype).reshape(shape)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        if self.axis not in _AXES:
            raise ValueError(f"Centreline.axis: expected one of {_AXES}, got {self.axis!r}")

    def __len__(self) -> int:
        return len(self.line_index)

    @classmethod
    def empty(cls, axis: str = "rows", method: str = "gray_centroid") -> "Centreline":
        """A centreline with no points."""
        z = np.zeros(0)
        return cls(uv=np.zeros((0, 2)), quality=z, width_px=z, line_index=np.zeros(0, np.int64),
                   saturated=np.zeros(0, bool), axis=axis, method=method)


_DEFAULT_PARAMS = CentrelineParams()


# ----------------------------------------------------------------------------- input

def _check_image(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"image: expected a 2-D (H, W) array, got shape {img.shape}")
    if img.dtype == np.bool_ or not (np.issubdtype(img.dtype, np.integer) or np.issubdtype(img.dtype, np.floating)):
        raise ValueError(f"image: expected an integer or float array, got dtype {img.dtype}")
    if img.size and np.issubdtype(img.dtype, np.floating):
        lo, hi = img.min(), img.max()          # NaN and inf propagate into min/max
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError("image: contains NaN or inf; replace them (e.g. np.nan_to_num) before extraction")
    return img


def detect_axis(image, step: int = 4) -> str:
    """Scan direction for a stripe image: ``"rows"`` (near-vertical stripe) or ``"columns"``.

    Rule: ``E_u``, the sum of squared horizontal differences ``I[v, u+1] - I[v, u]``
    over every ``step``-th row, against ``E_v``, the sum of squared vertical
    differences over every ``step``-th column; ``E_u >= E_v`` -> ``"rows"``.
    A stripe varies across itself and hardly along, so its energy lands in one
    of the two; noise, isolated fireflies and a smooth glow add about equally
    to both. The sampling is the same in both directions, so neither is favoured.

    Parameters
    ----------
    image : array_like, shape (H, W)
    step : int
        Subsampling of the lines used (1: all).

    Returns
    -------
    str
    """
    img = _check_image(image)
    H, W = img.shape
    if H < 2 or W < 2:
        return "rows" if W >= H else "columns"
    a = img[::step].astype(np.float32)
    du = (a[:, 1:] - a[:, :-1]).ravel()
    b = img[:, ::step].astype(np.float32)
    dv = (b[1:] - b[:-1]).ravel()
    return "rows" if float(np.dot(du, du)) >= float(np.dot(dv, dv)) else "columns"


# ----------------------------------------------------------------------------- shared stages

def _coarse_columns(img: np.ndarray, probe_px: int = 10) -> np.ndarray:
    """Per row, the column of the brightest pixel supported by a neighbouring row, shape (H,) int64.

    "Supported": the brighter of the two vertical neighbours rises above the
    local level (the darker of the pixels ``probe_px`` to the left and right)
    by at least half as much as the pixel itself. That holds on a stripe of
    any slope below 1 px/row and width >= 1 px, and fails for a single-row
    firefly. Rows whose brightest pixel is not supported fall back to the
    column of the brightest two-row minimum ``min(I[v], max(I[v-1], I[v+1]))``
    (computed for those rows only), which a firefly cannot win.
    """
    H, W = img.shape
    a = np.argmax(img, axis=1)
    if H < 2:
        return a
    rows = np.arange(H)
    up = np.where(rows == 0, 1, rows - 1)
    down = np.where(rows == H - 1, H - 2, rows + 1)
    peak = img[rows, a].astype(np.float64)
    neighbour = np.maximum(img[up, a], img[down, a]).astype(np.float64)
    level = np.minimum(img[rows, np.maximum(a - probe_px, 0)], img[rows, np.minimum(a + probe_px, W - 1)])
    level = level.astype(np.float64)
    bad = np.flatnonzero(2.0 * (neighbour - level) < peak - level)
    if bad.size:
        m = np.minimum(img[bad], np.maximum(img[up[bad]], img[down[bad]]))
        a[bad] = np.argmax(m, axis=1)
    return a


def _band(img: np.ndarray, c0: np.ndarray, half: int, half_rows: int):
    """Windows ``img[v + j, c0[v] + i]``, ``|j| <= half_rows`` (rows clipped), ``|i| <= half``.

    Requires ``W >= 2 half + 1``. A window that would leave the image is
    shifted inside; ``fits`` is False for those lines.

    Returns
    -------
    win : (H, 2 half_rows + 1, 2 half + 1) array in the image dtype
    fits : (H,) bool
    """
    from numpy.lib.stride_tricks import sliding_window_view

    H, W = img.shape
    K = 2 * half + 1
    start = c0 - half
    fits = (start >= 0) & (start <= W - K)
    start = np.clip(start, 0, W - K)
    rows = np.clip(np.arange(H)[:, None] + np.arange(-half_rows, half_rows + 1)[None, :], 0, H - 1)
    win = sliding_window_view(img, K, axis=1)[rows, start[:, None]]
    return win, fits


def _median_lines(win: np.ndarray, n: int) -> np.ndarray:
    """Median across ``n`` neighbouring lines of (H, J, K) windows -> (H, J - n + 1, K)."""
    if n == 1:
        return win
    if n == 3:
        a, b, c = win[:, :-2], win[:, 1:-1], win[:, 2:]
        return np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c))
    from numpy.lib.stride_tricks import sliding_window_view

    return np.median(sliding_window_view(win, n, axis=1), axis=-1)


def _median_last(a: np.ndarray) -> np.ndarray:
    """Median over the last axis."""
    k = a.shape[-1]
    if k == 1:
        return a[..., 0]
    if k == 2:
        return 0.5 * (a[..., 0] + a[..., 1])
    if k == 3:
        x, y, z = a[..., 0], a[..., 1], a[..., 2]
        return np.maximum(np.minimum(x, y), np.minimum(np.maximum(x, y), z))
    return np.median(a, axis=-1)


def _noise_sigma(raw: np.ndarray, nb: int, is_int: bool, params: CentrelineParams) -> np.ndarray:
    """Background noise sigma per line, shape (H,), from the raw flank pixels of (H, K) lines.

    ``1.4826 * median(|d|) / sqrt(2)`` over the differences ``d`` between
    neighbouring pixels inside the flanks, per block of ``_NOISE_BLOCK``
    lines (shot noise makes it vary across the image, e.g. under a glow),
    floored at 0.5 for integer images (quantisation).
    """
    H, K = raw.shape
    if params.noise_sigma is not None:
        return np.full(H, float(params.noise_sigma))
    floor = 0.5 if is_int else 0.0
    n = max(nb, 2)
    f = raw[:, np.r_[0:n, K - n:K]].astype(np.float64)
    d = np.abs(np.diff(f, axis=1))
    d = np.concatenate([d[:, :n - 1], d[:, n:]], axis=1)     # drop the jump from the left to the right flank
    nblk = max(H // _NOISE_BLOCK, 1)
    size = H // nblk                                        # >= _NOISE_BLOCK lines per block (one block if fewer)
    blocks = d[:nblk * size].reshape(nblk, -1)
    kth = blocks.shape[1] // 2
    med = np.partition(blocks, kth, axis=1)[:, kth]
    sigma = np.maximum(_MAD_TO_SIGMA / math.sqrt(2.0) * med, floor)
    return sigma[np.minimum(np.arange(H) // size, nblk - 1)]


def _flank_background(left, right, half: int, nb: int, peak, threshold: float, fraction: float):
    """Straight-line background ``base + slope * i`` (i: offset from the window centre).

    ``left`` / ``right`` are the flank levels, centred at ``-(half - (nb - 1) / 2)``
    and ``+(half - (nb - 1) / 2)``. Where they differ by more than
    ``max(threshold, fraction * (peak - min flank))`` the smaller one is used as
    a constant (one flank is taken to be contaminated by another stripe).

    Returns
    -------
    base, slope : arrays shaped like ``left``
    """
    span = 2.0 * half - (nb - 1)
    diff = right - left
    lo = np.minimum(left, right)
    limit = np.maximum(threshold, fraction * (peak - lo))
    contaminated = np.abs(diff) > limit
    slope = np.where(contaminated, 0.0, diff / span)
    base = np.where(contaminated, lo, 0.5 * (left + right))
    return base, slope


def _continuity(u: np.ndarray, max_jump: float | None) -> np.ndarray:
    """Keep-mask: ``|u - median(u of itself and its 4 nearest accepted neighbours)| <= max_jump``."""
    n = len(u)
    if max_jump is None or n < 3:
        return np.ones(n, bool)
    q = np.pad(u, 2, mode="reflect")
    a, b, c, d, e = q[:-4], q[1:-3], q[3:-1], q[4:], q[2:-2]
    # median of 5 = median3(e, max(min(a, b), min(c, d)), min(max(a, b), max(c, d)))
    f = np.maximum(np.minimum(a, b), np.minimum(c, d))
    g = np.minimum(np.maximum(a, b), np.maximum(c, d))
    med = np.maximum(np.minimum(e, f), np.minimum(np.maximum(e, f), g))
    return np.abs(u - med) <= max_jump


def _max_columns(a: np.ndarray, start: int, stop: int) -> np.ndarray:
    """``a[:, start:stop].max(axis=1)`` for few columns (numpy reduces short rows slowly)."""
    out = a[:, start].copy()
    for k in range(start + 1, stop):
        np.maximum(out, a[:, k], out=out)
    return out


@functools.lru_cache(maxsize=8)
def _lower_ones(n: int) -> np.ndarray:
    """(n + 1, n) matrix with ones strictly below the diagonal: row i sums the first i entries."""
    out = np.tril(np.ones((n + 1, n)), -1)
    out.flags.writeable = False
    return out


def _saturation_level(img: np.ndarray, params: CentrelineParams):
    if params.saturation_level is not None:
        return float(params.saturation_level)
    if np.issubdtype(img.dtype, np.integer):
        return float(np.iinfo(img.dtype).max)
    return None


# ----------------------------------------------------------------------------- gray centroid

def _gray_centroid(img: np.ndarray, c0: np.ndarray, p: CentrelineParams):
    # Arrays are (offset, line): per-line quantities broadcast along the long axis (fast in numpy).
    H, W = img.shape
    R, nb, S = p.half_window_px, p.background_px, _SEARCH
    Rw = R + int(math.ceil(p.window_margin_px)) + 1        # largest centroid half-window around the peak pixel
    half = Rw + S + nb                                     # gathered half-width around the coarse column
    K, L = 2 * half + 1, 2 * Rw + 1
    if W < K:
        return None
    hm = p.median_lines // 2
    win, ok = _band(img, c0, half, hm)                     # (H, 2hm+1, K)
    c_ref = np.clip(c0, half, W - 1 - half)
    raw = win[:, hm]                                       # the line's own raw pixels (H, K)
    y = np.ascontiguousarray(_median_lines(win, p.median_lines)[:, 0].T, dtype=np.float64)   # (K, H)
    lines = np.arange(H)
    sigma = _noise_sigma(raw, nb, np.issubdtype(img.dtype, np.integer), p)
    threshold = np.maximum(p.threshold_sigma * sigma, p.min_height)                # (H,)

    # peak pixel within +-S of the coarse column; the segment of +-Rw pixels around it
    k1 = np.argmax(y[half - S:half + S + 1], axis=0) + (half - S)
    x = np.arange(-Rw, Rw + 1, dtype=np.float64)           # offsets from the peak pixel
    seg = y.ravel().take((k1 - Rw)[None, :] * H + (np.arange(L) * H)[:, None] + lines[None, :])   # (L, H)
    # local background: straight line through the flank medians, evaluated on the segment
    base, slope = _flank_background(_median_last(y[:nb].T), _median_last(y[K - nb:].T), half, nb,
                                    seg[Rw], threshold, p.fraction)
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
    # covered fraction; iterated. Cumulative sums give area and moment of any window in O(1).
    # (np.cumsum along a short axis is slow; a strictly lower-triangular matmul is not)
    cum = _lower_ones(L) @ np.concatenate([seg, seg * x[:, None]], axis=1)      # (L + 1, 2H)
    c_area, c_mom, seg_flat = cum[:, :H].ravel(), cum[:, H:].ravel(), seg.ravel()

    def cumulative(pos):
        """Area and moment of the segment left of ``pos`` (offset from the peak pixel)."""
        i = np.clip(np.floor(pos + 0.5).astype(np.int64) + Rw, 0, L - 1)
        f = np.clip(pos + 0.5 - (i - Rw), 0.0, 1.0)
        flat = i * H + lines
        yi = seg_flat[flat] * f
        return c_area[flat] + yi, c_mom[flat] + yi * (i - Rw)

    m = 0.5 * (dr - dl)
    hw = 0.5 * (dl + dr) + p.window_margin_px
    area = np.zeros(H)
    for _ in range(p.iterations):
        a_lo, m_lo = cumulative(m - hw)
        a_hi, m_hi = cumulative(m + hw)
        area = a_hi - a_lo
        good = area > 0
        m = np.where(good, (m_hi - m_lo) / np.where(good, area, 1.0), m)
        ok &= good
    ok &= (m - hw >= -Rw - 0.5) & (m + hw <= Rw + 0.5) & (np.abs(m) <= 1.0)
    width = np.divide(area, h, out=np.zeros_like(area), where=h > 0)
    peak_pix = _max_columns(raw, half - S, half + S + 1)
    return c_ref + (k1 - half) + m, h, width, peak_pix, ok


# ----------------------------------------------------------------------------- Steger

def _gauss_derivs(x: np.ndarray, sigma: float):
    """Continuous Gaussian ``G``, ``G'``, ``G''`` at ``x``."""
    g = np.exp(-0.5 * (x / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)
    return g, -x / sigma ** 2 * g, (x * x / sigma ** 4 - 1.0 / sigma ** 2) * g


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


def _steger(img: np.ndarray, c0: np.ndarray, p: CentrelineParams):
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
    c_ref = np.clip(c0, half, W - 1 - half)
    raw = win[:, r + hm]
    P = _median_lines(win, p.median_lines).astype(np.float32)          # (H, 2r+1, K)
    idx = np.arange(K, dtype=np.float64) - half
    rows = np.arange(H)
    sigma_n = _noise_sigma(raw, nb, np.issubdtype(img.dtype, np.integer), p)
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
    left0, right0 = _median_last(S0[:, :nb]), _median_last(S0[:, K - nb:])
    peak0 = _max_columns(S0, half - S, half + S + 1)
    contaminated = np.abs(right0 - left0) > np.maximum(threshold_h, p.fraction * (peak0 - np.minimum(left0, right0)))
    use_right = right0 < left0
    span = 2.0 * half - (nb - 1)

    def response(Sd, kd, left=None, right=None):
        """Sd filtered with kd at the offsets, minus the filtered background, (H, 2E+1)."""
        if left is None:
            left, right = _median_last(Sd[:, :nb]), _median_last(Sd[:, K - nb:])
        slope = np.where(contaminated, 0.0, (right - left) / span)
        base = np.where(contaminated, np.where(use_right, right, left), 0.5 * (left + right))
        return Sd @ kd.T - np.stack([base, slope], axis=1) @ np.stack([kd.sum(axis=1), kd @ idx])

    r0_all = response(S0, gx[0], left0, right0)
    rx, rxx = response(S0, gx[1], left0, right0), response(S0, gx[2], left0, right0)
    ry, rxy = response(S1, gx[0]), response(S1, gx[1])
    ryy = response(S2, gx[0])
    threshold = threshold_h * float(np.sqrt(np.sum(gx[2][E] ** 2) * np.sum(Gy[0] ** 2)))  # x ||k_xx (x) k_0||

    # Steger at the candidate pixels +-S
    c = slice(E - S, E + S + 1)
    nx, ny, lam, lam2 = _hessian_eig(rx[:, c], ry[:, c], rxx[:, c], rxy[:, c], ryy[:, c])
    t = -(nx * rx[:, c] + ny * ry[:, c]) / np.where(lam != 0, lam, np.inf)
    line_px = ((np.abs(t * nx) <= _T_MAX) & (np.abs(t * ny) <= _T_MAX) & (lam < -threshold[:, None])
               & (np.abs(lam2) <= p.max_eigen_ratio * np.abs(lam)) & (nx >= math.sqrt(0.5)))
    best = np.argmax(np.where(line_px, -lam, -np.inf), axis=1)
    ok &= line_px[rows, best]
    nxb, nyb, lam_b = nx[rows, best], ny[rows, best], lam[rows, best]
    # the line point p + t n, moved along the line onto the scan line: u = c + t / n_x
    step = np.where(ok, t[rows, best] / nxb, 0.0)
    kb = best + (E - S)                                      # column of the best pixel in the response arrays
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
    # width: for a Gaussian line r0 / |r_nn| = s^2 = sigma_line^2 + sigma_f^2 (r0 interpolated linearly)
    wa = np.clip(u_rel - e_off[ka], 0.0, 1.0)
    r0 = (1.0 - wa) * r0_all[rows, ka] + wa * r0_all[rows, ka + 1]
    s2 = np.divide(r0, -lam_b, out=np.zeros_like(r0), where=lam_b < 0)
    width = math.sqrt(2.0 * math.pi) * np.sqrt(np.clip(s2 - sigma_f ** 2, 0.0, None))
    peak_pix = _max_columns(raw, half - S, half + S + 1)
    return c_ref + u_rel, -lam_b, width, peak_pix, ok


# ----------------------------------------------------------------------------- API

def extract_centreline(image, method: str = "gray_centroid", params: CentrelineParams | None = None,
                       axis: str | None = None) -> Centreline:
    """Sub-pixel laser centreline, one point per scan line.

    Parameters
    ----------
    image : array_like, shape (H, W)
        Integer (raw DN, any black level) or float image; a smooth background
        is estimated locally, so neither the black level nor the glow needs
        subtracting.
    method : {"gray_centroid", "steger"}
    params : CentrelineParams, optional
    axis : {"rows", "columns"} or None
        Scan direction: ``"rows"`` for a near-vertical stripe (one point per
        row), ``"columns"`` for a near-horizontal one; None: :func:`detect_axis`.

    Returns
    -------
    Centreline
        N points (N = 0 when no stripe is found), ordered by line index.

    Raises
    ------
    ValueError
        Wrong ``ndim`` or dtype, NaN/inf pixels, unknown method or axis,
        params not a :class:`CentrelineParams`.
    """
    if method not in _METHODS:
        raise ValueError(f"method: expected one of {_METHODS}, got {method!r}")
    if params is None:
        params = _DEFAULT_PARAMS
    elif not isinstance(params, CentrelineParams):
        raise ValueError(f"params: expected a CentrelineParams, got {type(params).__name__}")
    if axis is not None and axis not in _AXES:
        raise ValueError(f"axis: expected one of {_AXES} or None, got {axis!r}")
    img = _check_image(image)
    if axis is None:
        axis = detect_axis(img)
    if img.size == 0:
        return Centreline.empty(axis, method)
    work = img if axis == "rows" else np.ascontiguousarray(img.T)
    sat_level = _saturation_level(img, params)

    run = _gray_centroid if method == "gray_centroid" else _steger
    out = run(work, _coarse_columns(work), params)
    if out is None:                                         # image narrower than one window
        return Centreline.empty(axis, method)
    u, quality, width, peak_pix, ok = out
    ok &= np.isfinite(u) & (width >= params.min_width_px) & (width <= params.max_width_px)
    saturated = peak_pix >= sat_level if sat_level is not None else np.zeros(len(u), bool)
    if params.reject_saturated:
        ok &= ~saturated
    sel = np.flatnonzero(ok)
    keep = _continuity(u[sel], params.max_jump_px)
    sel = sel[keep]
    line = sel.astype(np.int64)
    uu = u[sel].astype(np.float64)
    uv = np.stack([uu, line.astype(np.float64)], axis=1) if axis == "rows" else \
        np.stack([line.astype(np.float64), uu], axis=1)
    return Centreline(uv=uv, quality=quality[sel], width_px=width[sel], line_index=line,
                      saturated=saturated[sel], axis=axis, method=method)
