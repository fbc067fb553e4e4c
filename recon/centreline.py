"""Laser centreline extraction: grey-level centre of gravity and Steger (1998).

Both methods return one sub-pixel point per *scan line*. For a near-vertical
stripe (the rig's vertical laser sheet) the scan lines are image rows and each
point is ``(u, v)`` with ``v`` the integer row; for a near-horizontal stripe
they are columns and ``u`` is the integer column. Pixel coordinates follow
the project convention: ``(u, v)`` = (column, row), the centre of the top-left
pixel is (0, 0). Below, "line" is a scan line, "column" the position along it.

Pipeline (vectorised over all lines; the only full-image pass is one
``argmax`` per line, everything else reads a small window per line):

1. **Coarse location.** Per line, the brightest pixel, if a neighbouring line
   supports it (the brighter vertical neighbour rises above the local level,
   the darker of the pixels 10 px left and right, by at least half as much).
   Lines whose brightest pixel is unsupported (an isolated bright pixel, a
   Monte-Carlo "firefly") fall back to the brightest two-line minimum
   ``min(I[v], max(I[v-1], I[v+1]))``, which a firefly cannot win. With
   several peaks on a line the **brightest** is kept (in raw intensity, like
   subtracting a per-line median would); the others are not reported.
   Then, for turbid water (below: "Noisy stripes", "Weak stripes", "One-sided
   background"): blocks of lines with a jittering peak are median-filtered
   along the stripe (and the coarse location repeated), blocks without a
   per-line stripe are searched for a faint one and averaged along it, and a
   one-sided background step at the stripe is measured and subtracted.
2. **Local window.** A median across ``median_lines`` neighbouring lines
   (along the stripe) removes fireflies inside the window. For a straight
   stripe of any tilt the median keeps the profile symmetric: no bias. The
   first and last image row are only repaired where a pixel is an outlier
   against the next two rows (see ``_edge_median``): a median there would see
   the edge row twice and keep a firefly.
3. **Local background.** A straight line through the medians of two flanks
   (``background_px`` pixels each, outside the window) is subtracted. It
   absorbs the black level and a smooth back-scatter glow, including its
   slope, so neither needs subtracting beforehand. If a flank pixel lies
   more than ``threshold`` off that line, or the medians differ by more than
   ``max(threshold, fraction * peak)``, a flank is taken to be contaminated
   (the tail of a second stripe) and the lower median is used as a constant.
4. **Noise.** ``sigma`` per block of 32 lines (shot noise varies, e.g. under
   a glow): ``1.4826 * median(|d|) / sqrt(2)`` of the differences ``d``
   between neighbouring raw pixels within a flank, the smaller of the left
   and right flanks' values (a second stripe inflates one), floored at 0.5
   DN for integer images (quantisation); or the given ``noise_sigma``.
5. **Sub-pixel position** per method (below), then the rejection rules.

Grey-level centroid (``method="gray_centroid"``)
    Peak height ``h`` (background-subtracted, at the brightest pixel within
    +-2 px of the coarse column) must exceed ``threshold = max(threshold_sigma
    * sigma, min_height)``. The stripe extent is where the signal stays above
    ``fraction * h`` on each side (crossings interpolated linearly); if it
    does not drop below that level within ``half_window_px`` the line is
    rejected (too wide, or a glow peak). The centroid is then taken over a
    window *symmetric about the estimate*, starting from the mid-point of the
    crossings, of half-width ``(left + right crossing distance) / 2 +
    window_margin_px``, with the two pixels cut by the window edges weighted
    by their covered fraction, iterated ``iterations`` times. The textbook
    variant, a window cut at the ``fraction`` level itself, is asymmetric
    whenever the centre is off a pixel centre and is biased by up to 0.1 px
    for a 1 px Gaussian (0.05 px RMS over sub-pixel phases); the symmetric
    window brings this below 0.003 px. ``quality`` is ``h``.

Steger (``method="steger"``)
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
    sub-pixel phase (0.055 px at ``sigma_px`` 1; the profile is not quadratic); with ``steger_refine``
    the zero of ``f(u) = n . grad r`` along the line is then found on the
    cubic Hermite interpolant of ``f`` and ``f' = n_x r_xx + n_y r_xy``
    between the two pixels bracketing it (< 0.001 px for the default scale).
    ``quality`` is ``|lambda|``. Scale: ``sigma_px >= w / sqrt(3)`` for a
    line of half-width ``w`` (Steger's condition for a bar profile); for a
    Gaussian profile any scale works, a larger one averages more noise (and
    more along the line: Steger drops ~2 lines at each stripe end).

Rejection rules (both methods; a rejected line gives no point)
    * peak height (centroid) or ``-lambda`` (Steger) at or below its threshold;
    * ``width_px`` outside ``[min_width_px, max_width_px]``. ``width_px`` is the
      *equivalent width*, area / peak height (``sqrt(2 pi) sigma`` for a
      Gaussian profile; for Steger from the smoothed value and ``lambda``).
      A single hot pixel has width 1 (by default the centroid's lower limit
      is 1.05, Steger's 0.5);
    * the window (centroid: ``half_window_px + ceil(window_margin_px) + 3 +
      background_px`` px; Steger: ``ceil(4 sigma_px) + 3``) would leave the
      image sideways;
    * continuity: the point is more than ``max_jump_px`` from the median of
      itself and its 4 nearest accepted neighbours along the stripe (an
      isolated wrong pick; ``None`` disables);
    * isolation: fewer than ``min_neighbours`` (2) other accepted points
      within 2 lines and ``|du| <= |dline| + max_jump_px`` (noise or a
      firefly pair that passed the threshold; a stripe is a run);
    * run ends: of the last 8 points at each end of a run (lines <= 2 apart),
      the first (going outward) whose quality is below ``end_fraction`` (0.5)
      of the median quality of the 16 points inward of them, and all beyond
      it: a stripe keeps its height to its end, while past the laser fan's
      edge a line finds the water's glow, 3-8x weaker and off the sheet's
      line (a wrong 3D point);
    * saturation: a point whose brightest raw pixel is at or above
      ``saturation_level`` is *flagged* (``Centreline.saturated``) and only
      dropped with ``reject_saturated=True``; a clipped symmetric profile
      still has the right centre. ``saturation_level=None`` means the dtype
      maximum for integer images and no check for float images (pass
      ``2**bit_depth - 1`` for a 12-bit sensor stored in 16 bits).

One-sided background (``background="step"``, the default)
    In scattering water the camera sees the laser sheet's glow: every camera
    ray that crosses the sheet in front of the target picks up its single
    scattering, the rays on the other side of the stripe do not. The
    background therefore steps up at the stripe on one side (the side away
    from the laser's baseline) and rises smoothly away from it. A straight
    line through two flanks leaves the odd part of a step, ``s (H(x) - 1/2)
    - s x / span``, under the stripe; the centroid moves by ~``2.5 s / h`` px
    towards the glow (``h`` the peak; a 4 % step: 0.1 px), Steger similarly.
    Only the odd part of the background about the stripe centre biases
    either method, so it is measured from it: per line, on the 3-line median
    profile ``y`` around the coarse column, ``m`` the parabola vertex of the
    peak, ``o(x) = (y(m + x) - y(m - x)) / 2`` for ``x`` beyond the stripe
    (``x >= 1.5 w + 1``, ``w`` the equivalent width, up to 15 px) is fitted
    by ``slope x + s / 2``; a line whose fit residual exceeds half the
    detection threshold (a second stripe, an edge) gives no estimate. The
    step ``s`` of a line is the median of the estimates over ``+-step_lines``
    lines (measured on every 2nd line), kept where it exceeds 4 times its own
    standard error; ``s (Phi((u - m) / (w / sqrt(2 pi))) - 1/2)`` (the step
    with the stripe's own width: a sheet crossing at the target has the
    stripe's thickness) is subtracted within +-26 px, and the method then
    removes the straight-line background as before (level, slope, and the
    even part: a hinge or a symmetric halo does not bias a window that is
    symmetric about the centre). A position error ``d`` of the step leaves
    an even bump ``~ s d phi``: no first-order bias. Cost: about the
    centroid's own time again; the corrected copy holds only the stripe's columns.

Noisy stripes (``max_median_lines``)
    In turbid water the stripe itself is noisy from line to line (sensor
    shot noise at a weak stripe, Monte-Carlo noise of the renderer). Per
    block of 32 lines, ``r`` = robust relative line-to-line jitter of the raw
    peak height; where ``1.25 r / sqrt(n) > height_noise`` with ``n =
    median_lines``, the block is first median-filtered along the stripe over
    the smallest odd ``n`` that meets it (at most ``max_median_lines``), in a
    band of +-26 px around the stripe, and the coarse columns are found
    again. ``n`` is also at least what the grey centroid's own line-to-line
    jitter needs for ``position_noise`` (0.04 px): the centroid of the raw
    lines (``median_lines`` 1), ``r_u`` = 1.4826 median of its second
    differences' magnitude / sqrt(6) (free of the stripe's tilt), ``1.25 r_u
    / sqrt(n) <= position_noise``. A peak can be steady while the halo beside
    it is noisy and the centroid's window holds the halo (sheet_volpath with
    the first surface in expectation, turbid, 16 spp: the height rule alone
    filters 3 lines, 0.11-0.14 px of Monte-Carlo noise; with the position
    rule 0.033 px). The median over lines keeps a straight stripe's profile
    symmetric (no bias at any tilt); a line ``m < n / 2`` lines from the
    image's top or bottom edge is filtered over the ``2 m + 1`` lines centred
    on it, which stays symmetric (repeating the edge line, scipy's
    ``"nearest"``, let one firefly in the edge line win the median of the
    first ``n / 4`` lines: 2.4-2.6 px on two lines in a turbid render); where
    that window holds fewer than ``n / 6`` lines (more than ~2.4 times the
    noise the block needs) the line is dropped: 2 lines at each edge for
    ``n`` = 21 (turbid, 16 spp: the raw edge line was off by up to 2.6 px,
    the 3-line median next to it by 0.8 px). It shortens stripe ends and smooths
    depth steps by ``n / 2`` lines, which is the price of a usable point in
    such water. Blocks whose coarse columns jump about (no stripe, only
    noise) are not filtered: filtered noise forms streaks along the lines.
    Steger's threshold is raised by the noise correlation the filter adds
    along the lines (``_correlation_factor``). Clear water (``r`` of a few
    per cent) is not filtered. On the filtered lines the grey centroid
    delimits the stripe at ``noisy_fraction`` (0.5) of the peak with a
    ``noisy_margin_px`` (1 px) margin instead of 20 % and 2 px: there the
    pixels beyond the stripe's core hold glow shot noise, Monte-Carlo noise
    and the halo's lumps (10-20 % of the peak within +-5 px, mostly on the
    glow side) and add variance and bias at a long lever arm, not signal
    (turbid, 16 spp, cached renders: 0.12-0.14 -> 0.07-0.09 px RMS). The
    price: a pixel-phase bias of up to ~0.02 px on a noise-free Gaussian
    (iterations 1), below the noise of such lines.

Weak stripes (``max_mean_lines``)
    In very turbid water the stripe can be at a per-pixel SNR of ~2 (peak ~1 DN
    above a halo, ~0.6 DN of read + shot noise, Monte-Carlo fireflies): the
    per-line brightest pixel is noise and no line is kept by the passes above.
    Blocks of 32 lines whose coarse columns do not follow each other (the
    ``steady`` test of "Noisy stripes"; a frame where every block is steady
    skips this pass, so clear and turbid frames are unchanged), and in such a
    frame also the steady blocks whose per-line SNR (median of the brightest
    of the 3 raw pixels at the coarse column above the outer flanks, over the
    pixel noise) is below 6 (a faint streak, or noise made into one by the
    21-line median, gives a steady false run: turbid stripes measure 6.5-15,
    very turbid ones 2-5), are searched for a faint stripe on the raw
    image: their pixels are clipped at ``+-weak_clip`` pixel
    sigmas about the line's trimmed-mean level (fireflies), and per 32-line
    sub-block the mean profile along each slope of -0.5..0.5 px/line (steps of
    1/16), over the sub-block and 2 sub-blocks either side (160 lines, a
    straight line through them), is filtered with a zero-mean ridge kernel
    (``-G''``, 1.5 px); the largest response in robust noise sigmas (>= 6,
    and confirmed by a neighbouring sub-block) gives the stripe's column
    there. A sub-block without such a detection (a fade, a brighter
    distraction elsewhere in its 160 lines) is then searched on its own 32
    lines within +-3 px of the straight line through the accepted detections
    nearby (>= 2 within 3.5 sub-blocks): ~1/30 of the columns, so z >= 4
    has about the false-alarm rate of z >= 6 over all columns; repeated while
    the track grows, then the agreement check again. A local straight-line
    fit through those columns is the track.
    From the measured per-line SNR (peak height above the flanks over the
    pixel noise) the along-stripe window is ``n = (weak_snr / SNR)^2``
    lines (odd, at most ``max_mean_lines``); each line is replaced, in +-26 px
    around the track, by the mean of the ``n`` clipped lines around it (10 %
    trimmed at each end, per pixel: the fireflies that clipping leaves at
    +3 sigma sit mostly beside the stripe and bias a plain mean), each
    shifted (linear interpolation) by the track's offset between the two
    lines: the stripe is averaged along itself, which keeps it straight and
    symmetric (no bias from the tilt); the window shrinks symmetrically at
    the ends of a run; unsteady lines the track does not reach give no
    point. The methods then run on these lines (the coarse column is the
    track's) with their core settings: after averaging, the profile is the
    stripe's core (~2 px at half maximum) in a halo whose lumps (multiple
    scattering, the glow just in front of the target, residual noise) reach
    10-40 % of the peak within +-5 px, mostly on one side; a centroid's bias
    is the odd part of what its window holds times its lever arm, so the
    grey centroid delimits the stripe at ``weak_fraction`` (0.6) of the peak
    with a ``weak_margin_px`` (0.5 px) margin instead of 20 % and 2 px (a
    window symmetric about the estimate is unbiased on a symmetric stripe at
    any width), and Steger smooths at ``weak_sigma_px`` (1.2 px, kernel +-5
    px) instead of ``sigma_px``; Steger's threshold accounts for the
    correlation along the lines. (very_turbid, 16 spp, cached renders: grey
    0.83 -> 0.23 px RMS, Steger 0.32 -> 0.24.) The price: positions are averages over up
    to ``max_mean_lines`` lines (depth detail along the stripe is smoothed
    over that length), and the pass costs ~0.5-1 s on a 640x512 frame.

Scan direction (``axis``)
    ``"rows"``: one point per row (near-vertical stripe); ``"columns"``: one
    per column. ``None``: :func:`detect_axis`, which compares the gradient
    energies across rows and columns (a stripe varies across itself, not
    along). Pass the axis when the rig is known: it is faster and cannot flip
    for a stripe near 45 degrees.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np

__all__ = ["Centreline", "CentrelineParams", "extract_centreline", "detect_axis"]

_METHODS = ("gray_centroid", "steger")
_AXES = ("rows", "columns")
_BACKGROUNDS = ("step", "linear")
_SEARCH = 2          # the peak pixel / Steger candidates lie within +-2 px of the coarse column
_T_MAX = 1.0         # Steger: pixel-level |t n| limit (px), see the module docstring
_MAD_TO_SIGMA = 1.482602218505602
_NOISE_BLOCK = 32      # lines per block of the noise estimate
_MIN_WIDTH_CENTROID = 1.05   # default min_width_px of the centroid (a hot pixel: 1)
_MIN_WIDTH_STEGER = 0.5      # default min_width_px of Steger (a noise peak: ~0)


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
    min_width_px : float or None
        Smallest accepted equivalent width (px). None: 1.05 for the centroid
        (a single hot pixel has exactly 1, the narrowest pixel-integrated
        Gaussian profile more), 0.5 for Steger, whose width estimate of
        sub-pixel lines is low (0.55-1.2 for sigma 0.3 px) and which rejects
        a hot pixel by ``max_eigen_ratio`` (a blob) instead; a noise peak
        that passes its threshold has a width near 0.
    max_width_px : float
        Largest accepted equivalent width (px).
    saturation_level : float or None
        Raw value at or above which a pixel is saturated (None: dtype maximum
        for integer images, no check for float images).
    reject_saturated : bool
        Drop saturated points instead of only flagging them.
    max_jump_px : float or None
        Continuity check along the stripe (px); None disables.
    min_neighbours : int
        A point needs this many other accepted points within 2 lines and
        ``|du| <= |dline| + max_jump_px`` (2 px if that is None); 0
        disables. Isolated detections are noise, a stripe is a run.
    end_fraction : float or None
        Run ends: of the last 8 points at each end of a run, the first (going
        outward) whose quality is below this fraction of the median quality of
        the 16 points inward of them, and all beyond it, are dropped (the glow
        past the laser fan's edge); None disables.
    sigma_px : float
        Steger scale (px), >= 0.5.
    max_eigen_ratio : float
        Steger: largest accepted ``|lambda_along| / |lambda_across|`` in [0, 1].
    max_along_gradient : float
        Steger: largest accepted ``|gradient along the line| / sqrt(|lambda| r0)``
        (``r0`` the smoothed intensity): ~0 on a line, ~1 at its end.
    steger_refine : bool
        Steger: refine the one-step position (cubic Hermite interpolation of
        ``n . grad r`` between the two pixels bracketing the line).
    background : {"step", "linear"}
        ``"step"``: before either method, a one-sided background (the laser
        sheet's glow in scattering water: a step at the stripe, see "One-sided
        background" in the module docstring) is measured and removed, then
        the straight-line flank background as for ``"linear"``; ``"linear"``:
        the straight line only.
    step_lines : int
        ``"step"``: the step height is the median of the per-line estimates
        over ``2 step_lines + 1`` lines along the stripe (>= 0).
    max_median_lines : int
        Odd, >= ``median_lines``: where the stripe's peak height jumps from
        line to line by more than ``height_noise`` (relative; sensor or
        Monte-Carlo noise in turbid water), blocks of 32 lines are first
        median-filtered along the stripe over up to this many lines (see
        "Noisy stripes" in the module docstring); ``median_lines`` disables.
    height_noise : float
        Target relative line-to-line noise of the peak height, > 0.
    position_noise : float or None
        Target line-to-line noise (px) of the grey centroid of the raw lines:
        noisier blocks are median-filtered as for ``height_noise`` (a steady
        peak in a noisy halo), > 0; None: the peak height alone decides.
    max_mean_lines : int
        Weak stripes (per-pixel SNR of a few, see "Weak stripes" in the module
        docstring): the longest window, in lines, of the mean along the
        stripe; 1 disables the pass.
    weak_snr : float
        Weak stripes: the window is ``(weak_snr / per-line SNR)^2`` lines.
    weak_clip : float
        Weak stripes: pixels are clipped at this many pixel-noise sigmas about
        their line's level before averaging (fireflies).
    noisy_fraction, noisy_margin_px : float
        Grey centroid on the lines of median-filtered noisy blocks:
        ``fraction`` and ``window_margin_px`` there (the stripe's core: see
        "Noisy stripes" in the module docstring).
    weak_fraction, weak_margin_px : float
        Grey centroid on the averaged lines of weak stripes: ``fraction`` and
        ``window_margin_px`` there (the stripe's core above the halo's lumps:
        see "Weak stripes" in the module docstring).
    weak_sigma_px : float
        Weak stripes, Steger: ``sigma_px`` on the averaged lines, >= 0.5.
    """

    threshold_sigma: float = 6.0
    min_height: float = 0.0
    noise_sigma: float | None = None
    median_lines: int = 3
    half_window_px: int = 8
    background_px: int = 3
    fraction: float = 0.2
    window_margin_px: float = 2.0
    iterations: int = 1
    min_width_px: float | None = None
    max_width_px: float = 12.0
    saturation_level: float | None = None
    reject_saturated: bool = False
    max_jump_px: float | None = 2.0
    min_neighbours: int = 2
    end_fraction: float | None = 0.5
    sigma_px: float = 1.5
    max_eigen_ratio: float = 0.5
    max_along_gradient: float = 0.3
    steger_refine: bool = True
    background: str = "step"
    step_lines: int = 16
    max_median_lines: int = 21
    height_noise: float = 0.1
    position_noise: float | None = 0.04
    max_mean_lines: int = 129
    weak_snr: float = 20.0
    weak_clip: float = 3.0
    noisy_fraction: float = 0.5
    noisy_margin_px: float = 1.0
    weak_fraction: float = 0.6
    weak_margin_px: float = 0.5
    weak_sigma_px: float = 1.2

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
        real("min_width_px", 0.0, optional=True)
        real("max_width_px", 0.0, lo_open=True)
        if self.max_width_px < (self.min_width_px or 0.0):
            raise ValueError(f"CentrelineParams: max_width_px ({self.max_width_px}) < min_width_px "
                             f"({self.min_width_px})")
        real("saturation_level", optional=True)
        if not isinstance(self.reject_saturated, bool):
            raise ValueError(f"CentrelineParams.reject_saturated: expected a bool, got {self.reject_saturated!r}")
        real("max_jump_px", 0.0, lo_open=True, optional=True)
        integer("min_neighbours", 0)
        real("end_fraction", 0.0, 1.0, lo_open=True, optional=True)
        real("sigma_px", 0.5, 20.0)
        real("max_eigen_ratio", 0.0, 1.0)
        real("max_along_gradient", 0.0, lo_open=True)
        if not isinstance(self.steger_refine, bool):
            raise ValueError(f"CentrelineParams.steger_refine: expected a bool, got {self.steger_refine!r}")
        if self.background not in _BACKGROUNDS:
            raise ValueError(f"CentrelineParams.background: expected one of {_BACKGROUNDS}, got {self.background!r}")
        integer("step_lines", 0)
        integer("max_median_lines", 1)
        if self.max_median_lines % 2 == 0 or self.max_median_lines < self.median_lines:
            raise ValueError(f"CentrelineParams.max_median_lines: expected an odd integer >= median_lines "
                             f"({self.median_lines}), got {self.max_median_lines}")
        real("height_noise", 0.0, lo_open=True)
        real("position_noise", 0.0, lo_open=True, optional=True)
        integer("max_mean_lines", 1)
        real("weak_snr", 0.0, lo_open=True)
        real("weak_clip", 0.0, lo_open=True)
        for name in ("noisy_fraction", "weak_fraction"):
            real(name, 0.0, 1.0, lo_open=True)
            if getattr(self, name) >= 1.0:
                raise ValueError(f"CentrelineParams.{name}: expected a number in (0, 1), got {getattr(self, name)!r}")
        real("noisy_margin_px", 0.0)
        real("weak_margin_px", 0.0)
        real("weak_sigma_px", 0.5, 20.0)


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
    lines : numpy.ndarray, shape (N,), int64
        Scan lines combined along the stripe into each point: the median
        length (``median_lines``, longer in noisy blocks) or the weak-stripe
        mean's; the point's resolution along the stripe. Default: 1.
    """

    uv: np.ndarray
    quality: np.ndarray
    width_px: np.ndarray
    line_index: np.ndarray
    saturated: np.ndarray
    axis: str
    method: str
    lines: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.line_index)
        if self.lines is None:
            object.__setattr__(self, "lines", np.ones(n, np.int64))
        fields = {"uv": (np.float64, (n, 2)), "quality": (np.float64, (n,)), "width_px": (np.float64, (n,)),
                  "line_index": (np.int64, (n,)), "saturated": (np.bool_, (n,)), "lines": (np.int64, (n,))}
        for name, (dtype, shape) in fields.items():
            arr = np.array(getattr(self, name), dtype=dtype).reshape(shape)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        if self.axis not in _AXES:
            raise ValueError(f"Centreline.axis: expected one of {_AXES}, got {self.axis!r}")
        if self.method not in _METHODS:
            raise ValueError(f"Centreline.method: expected one of {_METHODS}, got {self.method!r}")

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
    differences over every ``step``-th column, each difference clipped at the
    99.5th percentile of all of them (a few fireflies then cannot outweigh the
    stripe); ``E_u >= E_v`` -> ``"rows"``.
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
    du = np.abs(a[:, 1:] - a[:, :-1]).ravel()
    b = img[:, ::step].astype(np.float32)
    dv = np.abs(b[1:] - b[:-1]).ravel()
    # differences clipped at the 99.5th percentile of both: a few saturated fireflies (hit by the
    # sampled rows but not the sampled columns, or the other way) must not outweigh a stripe's
    # hundreds of lines
    both = np.concatenate([du, dv])
    k = int(0.995 * (len(both) - 1))
    cap = float(np.partition(both, k)[k]) if len(both) else 0.0
    if cap > 0:
        np.minimum(du, cap, out=du)
        np.minimum(dv, cap, out=dv)
    return "rows" if float(np.dot(du, du)) >= float(np.dot(dv, dv)) else "columns"


# ----------------------------------------------------------------------------- shared stages

def _coarse_columns(img: np.ndarray, probe_px: int = 10) -> np.ndarray:
    """Per row, the column of the brightest pixel supported by a neighbouring row, shape (H,) int64.

    "Supported": the brighter of the two vertical neighbours rises above the
    local level (the darker of the pixels ``probe_px`` to the left and right)
    by at least half as much as the pixel itself. That holds on a stripe
    (profile sigma >= ~0.8 px at slopes up to 1 px/row) and fails for a
    single-row firefly. Rows whose brightest pixel is not supported fall back
    to the column of the brightest two-row minimum ``min(I[v], max(I[v-1],
    I[v+1]))`` (computed for those rows only, so narrow or steep stripes are
    found too, just slower), which a firefly cannot win.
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


def _windows(img: np.ndarray, c0: np.ndarray, half: int):
    """A (H, W - K + 1, K) view of all K-pixel row windows, the clipped start columns, and ``fits``.

    Window ``v`` starts at ``c0[v] - half``; one that would leave the image is
    shifted inside and has ``fits`` False. Requires ``W >= K = 2 half + 1``.
    """
    H, W = img.shape
    K = 2 * half + 1
    start = c0 - half
    fits = (start >= 0) & (start <= W - K)
    start = np.clip(start, 0, W - K)
    view = np.lib.stride_tricks.as_strided(img, shape=(H, W - K + 1, K),
                                           strides=(img.strides[0], img.strides[1], img.strides[1]),
                                           writeable=False)
    return view, start, fits


def _band(img: np.ndarray, c0: np.ndarray, half: int, half_rows: int):
    """Windows ``img[v + j, c0[v] + i]``, ``|j| <= half_rows`` (rows clipped), ``|i| <= half``.

    Returns
    -------
    win : (H, 2 half_rows + 1, 2 half + 1) array in the image dtype
    fits : (H,) bool, see :func:`_windows`
    """
    H = img.shape[0]
    view, start, fits = _windows(img, c0, half)
    rows = np.clip(np.arange(H)[:, None] + np.arange(-half_rows, half_rows + 1)[None, :], 0, H - 1)
    return view[rows, start[:, None]], fits


def _median_lines(win: np.ndarray, n: int) -> np.ndarray:
    """Median across ``n`` neighbouring lines of (H, J, K) windows -> (H, J - n + 1, K)."""
    if n == 1:
        return win
    if n == 3:
        a, b, c = win[:, :-2], win[:, 1:-1], win[:, 2:]
        return np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c))
    from numpy.lib.stride_tricks import sliding_window_view

    return np.median(sliding_window_view(win, n, axis=1), axis=-1)


def _edge_median(view: np.ndarray, start: np.ndarray, top: bool) -> np.ndarray:
    """The first (``top``) or last image row at windows ``start`` (n,), fireflies removed -> (n, K).

    A line median there would see the edge row twice and keep a firefly. The
    edge row ``x0`` is kept except where it is an outlier against the next
    two rows inwards, ``x0 - m > 2 (ref - m)`` with ``ref = max(x1, 2 x1 - x2)``
    (the larger of the neighbour and the linear extrapolation) and ``m`` the
    window minimum of ``x1``; there it is replaced by ``ref``. A stripe of any
    slope passes unchanged, a firefly (several times the stripe) does not.
    """
    H = view.shape[0]
    rows = np.array([0, 1, 2] if top else [H - 1, H - 2, H - 3])
    x0, x1, x2 = view[rows[:, None], start[None, :]].astype(np.float64)
    ref = np.maximum(x1, 2.0 * x1 - x2)
    m = x1.min(axis=-1, keepdims=True)
    return np.where(x0 - m > 2.0 * (ref - m), ref, x0)


def _median_first(a: np.ndarray) -> np.ndarray:
    """Median over the first axis."""
    return _median_last(np.moveaxis(a, 0, -1))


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
    neighbouring pixels inside a flank, per block of ``_NOISE_BLOCK`` lines
    (shot noise makes it vary across the image, e.g. under a glow); the
    smaller of the left and the right flank's value (another stripe in one
    flank inflates it), floored at 0.5 for integer images (quantisation).
    """
    H, K = raw.shape
    if params.noise_sigma is not None:
        return np.full(H, float(params.noise_sigma))
    floor = 0.5 if is_int else 0.0
    n = max(nb, 2)
    nblk = max(H // _NOISE_BLOCK, 1)
    size = H // nblk                                        # >= _NOISE_BLOCK lines per block (one block if fewer)
    f = np.ascontiguousarray(raw[:nblk * size, np.r_[0:n, K - n:K]].T, dtype=np.float64)   # (2n, lines)
    d = np.abs(f[1:] - f[:-1])                               # row n-1: the jump between the flanks
    sigma = np.inf
    for side in (d[:n - 1], d[n:]):
        side = side.reshape(n - 1, nblk, size).transpose(1, 0, 2).reshape(nblk, -1)
        kth = side.shape[1] // 2
        sigma = np.minimum(sigma, np.partition(side, kth, axis=1)[:, kth])
    sigma = np.maximum(_MAD_TO_SIGMA / math.sqrt(2.0) * sigma, floor)
    return sigma[np.minimum(np.arange(H) // size, nblk - 1)]


def _flank_background(left_px, right_px, half: int, peak, threshold, fraction: float):
    """Straight-line background ``base + slope * i``, ``i`` the offset from the window centre.

    ``left_px`` / ``right_px`` (nb, ...) are the flank pixels at offsets
    ``-half .. -half + nb - 1`` and ``half - nb + 1 .. half``. The line goes
    through the two flank medians. A flank is taken to be contaminated (by
    another stripe) where a flank pixel is more than ``threshold`` off that
    line, or the medians differ by more than ``max(threshold, fraction *
    (peak - lower median))``; the lower median is then used as a constant.

    Returns
    -------
    base, slope : arrays shaped like ``left_px[0]``
    contaminated : bool array, same shape
    """
    nb = left_px.shape[0]
    ml, mr = _median_first(left_px), _median_first(right_px)
    span = 2.0 * half - (nb - 1)
    slope = (mr - ml) / span
    base = 0.5 * (ml + mr)
    lo = np.minimum(ml, mr)
    contaminated = np.abs(mr - ml) > np.maximum(threshold, fraction * (peak - lo))
    if nb > 1:
        off = np.arange(nb, dtype=np.float64).reshape((nb,) + (1,) * (left_px.ndim - 1))
        res_l = np.abs(left_px - (base + slope * (off - half))).max(axis=0)
        res_r = np.abs(right_px - (base + slope * (off + (half - nb + 1)))).max(axis=0)
        contaminated |= np.maximum(res_l, res_r) > threshold
    return np.where(contaminated, lo, base), np.where(contaminated, 0.0, slope), contaminated


def _continuity(u: np.ndarray, max_jump: float | None) -> np.ndarray:
    """Keep-mask: ``|u - median(u of itself and its 4 nearest accepted neighbours)| <= max_jump``."""
    n = len(u)
    if max_jump is None or n < 3:
        return np.ones(n, bool)
    q = np.concatenate([u[2:0:-1], u, u[-2:-4:-1]])          # reflect 2 at each end
    a, b, c, d, e = q[:-4], q[1:-3], q[3:-1], q[4:], q[2:-2]
    # median of 5 = median3(e, max(min(a, b), min(c, d)), min(max(a, b), max(c, d)))
    f = np.maximum(np.minimum(a, b), np.minimum(c, d))
    g = np.minimum(np.maximum(a, b), np.maximum(c, d))
    med = np.maximum(np.minimum(e, f), np.minimum(np.maximum(e, f), g))
    return np.abs(u - med) <= max_jump


def _run_ends(lines: np.ndarray, quality: np.ndarray, fraction: float | None, max_trim: int = 8,
              reach: int = 16, max_gap: int = 2) -> np.ndarray:
    """Keep-mask: at each end of a run of points (lines ``max_gap`` or fewer apart), the last
    ``max_trim`` points are compared with the median quality of the ``reach`` points inward of
    them; from the first of them (going outward) whose quality is below ``fraction`` times that,
    the rest of the end is dropped. A stripe that ends (the laser fan's edge, an occlusion) keeps
    its height to its last line; what a line detects past the fan's edge is the glow of the water
    beyond it, several times weaker. ``lines`` sorted; None disables."""
    n = len(lines)
    keep = np.ones(n, bool)
    if fraction is None:
        return keep
    breaks = np.flatnonzero(np.diff(lines) > max_gap) + 1
    for a, b in zip(np.concatenate([[0], breaks]), np.concatenate([breaks, [n]])):
        if b - a < max_trim + reach:
            continue
        q = quality[a:b]
        # zones ordered from the inside outward; the reference is the median of the points inward
        tail, tail_ref = q[-max_trim:], np.median(q[-(max_trim + reach):-max_trim])
        head, head_ref = q[max_trim - 1::-1], np.median(q[max_trim:max_trim + reach])
        low = np.flatnonzero(tail < fraction * tail_ref)
        if len(low):
            keep[b - (max_trim - low[0]): b] = False
        low = np.flatnonzero(head < fraction * head_ref)
        if len(low):
            keep[a: a + (max_trim - low[0])] = False
    return keep


def _has_neighbours(lines: np.ndarray, u: np.ndarray, minimum: int, slack: float, reach: int = 2) -> np.ndarray:
    """Keep-mask: at least ``minimum`` other points within ``reach`` lines and ``|du| <= |dline| + slack``.

    ``lines`` sorted and unique, so such neighbours are at most ``reach``
    positions away in the arrays. (The scan direction keeps the stripe within
    45 degrees of the line normal: at most 1 px per line.)
    """
    n = len(lines)
    if minimum == 0 or n == 0:
        return np.ones(n, bool)
    count = np.zeros(n, np.int64)
    for k in range(1, reach + 1):
        dl = lines[k:] - lines[:-k]
        near = (dl <= reach) & (np.abs(u[k:] - u[:-k]) <= dl + slack)
        count[k:] += near
        count[:-k] += near
    return count >= minimum


def _max_columns(a: np.ndarray, start: int, stop: int) -> np.ndarray:
    """``a[:, start:stop].max(axis=1)`` for few columns (numpy reduces short rows slowly)."""
    out = a[:, start].copy()
    for k in range(start + 1, stop):
        np.maximum(out, a[:, k], out=out)
    return out


def _saturation_level(img: np.ndarray, params: CentrelineParams):
    if params.saturation_level is not None:
        return float(params.saturation_level)
    if np.issubdtype(img.dtype, np.integer):
        return float(np.iinfo(img.dtype).max)
    return None


# ----------------------------------------------------------------------------- one-sided background

_STEP_HALF = 18          # pairs m +- x are sampled within +-_STEP_HALF px of the coarse column
_STEP_BAND = 26          # the step model is subtracted within +-_STEP_BAND px of the coarse column
_STEP_MIN_LINES = 5      # fewest valid per-line estimates behind a step
_STEP_STRIDE = 2         # the step is measured on every 2nd line (it is a median along the stripe)


def _peak_subpixel(y: np.ndarray, centre: int):
    """Peak pixel within +-_SEARCH of column ``centre`` of (n, K) profiles and its parabola vertex.

    Returns (k1 (n,) int64, m (n,) float64 within k1 +- 0.5, peak value y[k1] (n,))."""
    n = len(y)
    r = np.arange(n)
    k1 = np.argmax(y[:, centre - _SEARCH:centre + _SEARCH + 1], axis=1) + (centre - _SEARCH)
    yl, y0, yr = y[r, k1 - 1], y[r, k1], y[r, k1 + 1]
    curv = yl - 2.0 * y0 + yr
    m = k1 + np.clip(np.divide(0.5 * (yl - yr), curv, out=np.zeros(n), where=curv < 0), -0.5, 0.5)
    return k1, m, y0


def _median3_rows(view: np.ndarray, start: np.ndarray, lines: np.ndarray, cols: slice) -> np.ndarray:
    """Median of image lines ``lines - 1, lines, lines + 1`` (clipped) over window columns ``cols``, float64."""
    H = view.shape[0]
    st = start[lines]
    c = view[lines, st][:, cols]
    if H < 3:
        return c.astype(np.float64)
    a = view[np.maximum(lines - 1, 0), st][:, cols]
    b = view[np.minimum(lines + 1, H - 1), st][:, cols]
    return np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c)).astype(np.float64)   # (exact in any dtype)


def _adaptive_median(img: np.ndarray, c0: np.ndarray, p: CentrelineParams):
    """Median-filter noisy blocks of lines along the stripe (module docstring, "Noisy stripes").

    Per block of ``_NOISE_BLOCK`` lines: ``r = 1.4826 median|h[v+1] - h[v]| / (sqrt(2) median h)``
    with ``h`` the raw line's peak above its flank level. A median over
    ``n`` lines has ~``1.25 / sqrt(n)`` of a line's noise, so ``n`` is the
    smallest odd number with ``1.25 r / sqrt(n) <= height_noise`` and (unless
    ``position_noise`` is None) ``1.25 r_u / sqrt(n) <= position_noise``, ``r_u``
    the robust line-to-line noise (px) of the grey centroid of the raw lines from
    their second differences; clipped to
    ``[median_lines, max_median_lines]``. Blocks with ``n > median_lines``
    are filtered in a band of ``+-_STEP_BAND`` px around their coarse columns;
    a line ``m < n // 2`` lines from the image edge over the ``2 m + 1`` lines
    centred on it, and marked ``short`` where ``2 m + 1 < n / 6``.

    Returns
    -------
    image : (H, W) array (the input's dtype), or None when no block is filtered.
    lines : (H,) int64, the median length used per line (shorter at the image edges).
    short : (H,) bool, edge lines whose symmetric window holds fewer than ``n / 6`` lines (dropped).
    """
    H, W = img.shape
    n_lines = np.full(H, p.median_lines, np.int64)
    short = np.zeros(H, bool)
    K = 2 * _STEP_HALF + 1
    if p.max_median_lines <= p.median_lines or H < 2 * _NOISE_BLOCK or W < K:
        return None, n_lines, short
    view, start, fits = _windows(img, c0, _STEP_HALF)
    lines = np.arange(H)
    y = view[lines, start].astype(np.float64)                                # raw lines
    nb = p.background_px
    base = np.minimum(_median_last(y[:, :nb]), _median_last(y[:, K - nb:]))
    _, _, y0 = _peak_subpixel(y, _STEP_HALF)
    h = y0 - base
    nblk = H // _NOISE_BLOCK
    size = H // nblk
    hb = h[:nblk * size].reshape(nblk, size)
    dh = np.abs(np.diff(hb, axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = _MAD_TO_SIGMA * np.median(dh, axis=1) / (math.sqrt(2.0) * np.median(hb, axis=1))
    need = np.ceil((1.25 * np.where(np.isfinite(r) & (r > 0), r, 0.0) / p.height_noise) ** 2)
    if p.position_noise is not None:
        # and the grey centroid's own line-to-line jitter on the raw lines (second differences: free of
        # the stripe's tilt; a steady peak in a noisy halo still needs filtering)
        one = dataclasses.replace(p, median_lines=1)
        cen = _gray_centroid(img, c0, one)
        if cen is not None:
            u, ok = cen[0], cen[4]
            ub, okb = u[:nblk * size].reshape(nblk, size), ok[:nblk * size].reshape(nblk, size)
            d2 = ub[:, 2:] - 2.0 * ub[:, 1:-1] + ub[:, :-2]
            ok3 = okb[:, 2:] & okb[:, 1:-1] & okb[:, :-2]
            r_u = np.array([_MAD_TO_SIGMA * np.median(np.abs(d[o])) / math.sqrt(6.0) if o.sum() >= size // 2
                            else 0.0 for d, o in zip(d2, ok3)])
            need = np.maximum(need, np.ceil((1.25 * r_u / p.position_noise) ** 2))
    n_blk = np.clip(2 * (need // 2) + 1, p.median_lines, p.max_median_lines).astype(np.int64)
    # only where a stripe is there: coarse columns that follow each other (noise alone, filtered
    # along the lines, would become streaks that look like a stripe)
    steady = np.mean(np.abs(np.diff(c0[:nblk * size].reshape(nblk, size), axis=1)) <= 2, axis=1) >= 0.5
    n_blk = np.where(steady, n_blk, p.median_lines)
    n_lines = n_blk[np.minimum(lines // size, nblk - 1)]
    if not np.any(n_lines > p.median_lines):
        return None, np.full(H, p.median_lines, np.int64), short
    from scipy.ndimage import median_filter

    out = img.copy()
    for k in np.flatnonzero(n_blk > p.median_lines):
        v0, v1 = k * size, (H if k == nblk - 1 else (k + 1) * size)
        n = int(n_blk[k])
        c_lo = max(int(c0[v0:v1].min()) - _STEP_BAND, 0)
        c_hi = min(int(c0[v0:v1].max()) + _STEP_BAND + 1, W)
        r0, r1 = max(v0 - n // 2, 0), min(v1 + n // 2, H)
        f = median_filter(img[r0:r1, c_lo:c_hi], size=(n, 1), mode="nearest")
        out[v0:v1, c_lo:c_hi] = f[v0 - r0:v1 - r0]
        # lines closer than n // 2 to the image edge: the longest symmetric window that fits
        # (scipy's "nearest" would repeat the edge row up to n // 2 times and let it win the median);
        # dropped where that window holds fewer than n / 6 lines (over sqrt 6 times the aimed noise)
        for v in range(v0, v1):
            m = min(v, H - 1 - v)
            if m < n // 2:
                out[v, c_lo:c_hi] = _median_first(img[v - m:v + m + 1, c_lo:c_hi])
                n_lines[v] = max(2 * m + 1, p.median_lines)
                short[v] = 6 * (2 * m + 1) < n
    return out, n_lines, short


def _step_background(img: np.ndarray, c0: np.ndarray, p: CentrelineParams, is_int: bool, margin: int = 0):
    """Measure and remove a one-sided background step at the stripe (module docstring).

    ``margin``: columns kept beyond every coarse column in the returned image
    (at least the widest window of the method that follows).

    Returns
    -------
    image : (H, W') float64 copy of columns ``lo .. lo + W' - 1`` (all coarse
        columns +- ``margin``, clipped to the image) with ``s (Phi((u - m) /
        sigma) - 1/2)`` subtracted per line within ``+-_STEP_BAND`` px of
        ``c0``, or None when no line has a significant step (the input is
        then used unchanged).
    step : (H,) float64, the subtracted step height ``s`` per line (0: none).
    lo : int, the first column of ``image`` in the input.
    """
    H, W = img.shape
    X, R0 = _STEP_HALF - _SEARCH - 1, _STEP_HALF
    K = 2 * _STEP_HALF + 1
    none = (None, np.zeros(H), 0)
    if W < K or H < 3:
        return none
    view, start, fits = _windows(img, c0, _STEP_HALF)
    stride = _STEP_STRIDE if H >= 16 * _STEP_STRIDE else 1
    sub = np.arange(0, H, stride)                                            # the lines measured
    raw = view[sub, start[sub]]                                              # (n, K)
    y = _median3_rows(view, start, sub, slice(None))                         # 3-line median
    sigma = _noise_sigma(raw, p.background_px, is_int, p)
    nb = p.background_px
    base = np.minimum(_median_last(y[:, :nb]), _median_last(y[:, K - nb:]))
    k1, m, y0 = _peak_subpixel(y, R0)
    h = y0 - base
    valid = fits[sub] & (h > np.maximum(p.threshold_sigma * sigma, p.min_height))
    if not np.any(valid):
        return none
    n_sub = len(sub)
    # equivalent width (area / height) over +-6 px: where the stripe ends
    near = y[np.arange(n_sub)[:, None], k1[:, None] + np.arange(-6, 7)] - base[:, None]
    w_eq = np.clip(np.divide(near.sum(axis=1), h, out=np.ones(n_sub), where=h > 0), 1.0, 8.0)
    x_near = np.maximum(np.ceil(1.5 * w_eq) + 1.0, 3.0)
    # odd part of the profile about m: o(x) = (y(m + x) - y(m - x)) / 2 (linear interpolation), fitted
    # by o = slope x + s / 2 beyond the stripe (x >= x_near)
    x = np.arange(1, X + 1, dtype=np.float64)
    ri = np.arange(n_sub)[:, None]

    def at(q):                                                               # y at fractional (n, X) positions
        i = np.floor(q).astype(np.int64)
        f = q - i
        return (1.0 - f) * y[ri, i] + f * y[ri, i + 1]

    o = 0.5 * (at(m[:, None] + x) - at(m[:, None] - x))
    w = (x[None, :] >= x_near[:, None]).astype(np.float64)
    n, sx, sxx = w.sum(axis=1), w @ x, w @ (x * x)
    so, sxo = (w * o).sum(axis=1), (w * o) @ x
    det = n * sxx - sx * sx
    valid &= (n >= 3) & (det > 0)
    det = np.where(det > 0, det, 1.0)
    slope = (n * sxo - sx * so) / det
    c = (so - slope * sx) / np.where(n > 0, n, 1.0)
    resid = np.abs(o - (slope[:, None] * x + c[:, None])) * w
    # a second stripe or an edge in the samples: the residual of the fit exceeds noise (and 1 % of h)
    valid &= resid.max(axis=1) <= np.maximum(0.5 * p.threshold_sigma * sigma, 0.01 * h)
    s_line = np.where(valid, 2.0 * c, np.nan)

    # along the stripe: median of the valid estimates over +-step_lines lines, kept where significant
    L = -(-p.step_lines // stride)
    from numpy.lib.stride_tricks import sliding_window_view

    pad = np.concatenate([np.full(L, np.nan), s_line, np.full(L, np.nan)])
    win = np.sort(sliding_window_view(pad, 2 * L + 1), axis=1)              # (n, 2L+1), NaN sorted last
    count = np.sum(np.isfinite(win), axis=1)
    enough = valid & (count >= max(_STEP_MIN_LINES, (2 * L + 1) // 3))
    if not np.any(enough):
        return none
    rows = np.flatnonzero(enough)
    win, count = win[rows], count[rows]
    lo, hi = (count - 1) // 2, count // 2
    r = np.arange(len(rows))
    s_med = 0.5 * (win[r, lo] + win[r, hi])
    dev = np.sort(np.abs(win - s_med[:, None]), axis=1)                        # NaN stays last
    mad = 0.5 * (dev[r, lo] + dev[r, hi])
    s_err = _MAD_TO_SIGMA * mad * math.sqrt(math.pi / 2.0) / np.sqrt(count)  # sigma of a median of `count`
    keep = (np.abs(s_med) > 4.0 * s_err) & (s_med != 0)
    if not np.any(keep):
        return none
    step_sub = np.zeros(n_sub)
    step_sub[rows[keep]] = s_med[keep]
    # every line: the step of the nearest measured line, at the line's own sub-pixel peak
    nearest = np.minimum((np.arange(H) + stride // 2) // stride, n_sub - 1)
    step = step_sub[nearest]
    lines = np.flatnonzero(step != 0)
    if stride == 1:
        m_lines = m[lines]
    else:
        _, m_lines, _ = _peak_subpixel(_median3_rows(view, start, lines, slice(R0 - _SEARCH - 1, R0 + _SEARCH + 2)),
                                       _SEARCH + 1)
        m_lines = m_lines + (R0 - _SEARCH - 1)
    from scipy.special import ndtr

    Bh = _STEP_BAND
    cols = np.clip(c0[lines, None] + np.arange(-Bh, Bh + 1)[None, :], 0, W - 1)     # (n, 2Bh+1) absolute
    sig = w_eq[nearest[lines], None] / math.sqrt(2.0 * math.pi)
    reach = max(int(margin), Bh) + 1
    lo, hi = max(int(c0.min()) - reach, 0), min(int(c0.max()) + reach + 1, W)
    out = img[:, lo:hi].astype(np.float64)                                           # only the stripe's columns
    delta = step[lines, None] * (ndtr((cols - (start[lines, None] + m_lines[:, None])) / sig) - 0.5)
    uniq = np.ones(cols.shape, bool)                                                 # clipped duplicates once
    uniq[:, 1:] = cols[:, 1:] != cols[:, :-1]
    out[np.broadcast_to(lines[:, None], cols.shape)[uniq], cols[uniq] - lo] -= delta[uniq]
    return out, step, lo


# ----------------------------------------------------------------------------- weak stripes

_WEAK_SUB = 32           # lines per detection sub-block of a weak block
_WEAK_SLOPES = np.arange(-0.5, 0.5 + 1e-9, 1.0 / 16)   # stripe slopes (px per line) searched per sub-block
_WEAK_SPAN = 2          # detection: sub-blocks either side aligned with the sub-block's own
_WEAK_Z = 6.0            # detection: ridge response of a sub-block in robust noise sigmas
_WEAK_Z_TRACK = 4.0      # ... of a sub-block's own lines within +-_WEAK_CORRIDOR px of the track
_WEAK_CORRIDOR = 3.0     # px
_WEAK_RIDGE_SIGMA = 1.5  # scale (px) of the ridge filter of the detection (a matched filter for a thin stripe)
_WEAK_STEADY_SNR = 6.0  # a steady block below this per-line SNR (:func:`_block_snr`) is weak in a frame with weak blocks
_WEAK_TRIM = 0.1         # trimmed mean along the track: this share dropped at each end (fireflies)
_TRUNC_STD = 0.7897      # std of a normal distribution trimmed by 5 % at each end, in sigmas


def _trimmed_mean_last(a: np.ndarray, trim: float) -> np.ndarray:
    """Mean over the last axis after dropping ``floor(trim n)`` values at each end."""
    n = a.shape[-1]
    k = int(trim * n)
    if k == 0:
        return a.mean(axis=-1)
    s = np.sort(a, axis=-1)
    return s[..., k:n - k].mean(axis=-1)


def _trimmed_mean_axis1(a: np.ndarray, trim: float) -> np.ndarray:
    """Mean over axis 1 after dropping ``floor(trim n)`` values at each end."""
    n = a.shape[1]
    k = int(trim * n)
    if k == 0:
        return a.mean(axis=1)
    s = np.sort(a, axis=1)
    return s[:, k:n - k].mean(axis=1)


def _pixel_noise(blk: np.ndarray) -> float:
    """Pixel noise sigma of (n, W) lines from the differences of neighbouring pixels: trimmed standard
    deviation (5 % at each end, continuous for quantised data, unlike a MAD), / sqrt(2)."""
    d = np.sort(np.diff(blk, axis=1).ravel())
    k = len(d) // 20
    d = d[k:len(d) - k]
    return float(np.std(d)) / (_TRUNC_STD * math.sqrt(2.0))


def _ridge_kernel(sigma: float) -> np.ndarray:
    """Zero-mean ridge filter ``-G''`` (px offsets +-ceil(4 sigma)), unit norm."""
    r = int(math.ceil(4.0 * sigma))
    k = -_gauss_derivs(np.arange(-r, r + 1, dtype=np.float64), sigma)[2]
    k -= k.mean()
    return k / np.sqrt(np.sum(k * k))


def _ridge_pick(prof: np.ndarray, kern: np.ndarray, cols: slice | None = None):
    """Largest ridge response of the (S, W) slope-aligned mean profiles ``prof``, in robust noise sigmas
    (median and MAD of each slope's response over all columns), among the columns ``cols`` (None: all).

    Returns (slope index, column (sub-pixel), z, peak height above the flanks)."""
    S, W = prof.shape
    rk = len(kern) // 2
    r = np.apply_along_axis(np.convolve, 1, prof, kern[::-1], mode="same")
    r[:, :rk + 1] = 0.0
    r[:, W - rk - 1:] = 0.0                                                     # incomplete kernel
    med = np.median(r, axis=1, keepdims=True)
    sr = _MAD_TO_SIGMA * np.median(np.abs(r - med), axis=1, keepdims=True)
    zz = np.where(sr > 0, (r - med) / np.where(sr > 0, sr, 1.0), 0.0)
    if cols is not None:
        zc = np.full_like(zz, -np.inf)
        zc[:, cols] = zz[:, cols]
    else:
        zc = zz
    si, k = np.unravel_index(int(np.argmax(zc)), zc.shape)
    rr, pr = r[si], prof[si]
    a, bb, c = rr[max(k - 1, 0)], rr[k], rr[min(k + 1, W - 1)]
    curv = a - 2 * bb + c
    du = float(np.clip(0.5 * (a - c) / curv, -0.5, 0.5)) if curv < 0 else 0.0
    fl = np.r_[pr[max(k - 10, 0):max(k - 3, 0)], pr[k + 4:k + 11]]
    hgt = pr[k] - (np.median(fl) if fl.size else 0.0)
    return si, k + du, float(zz[si, k]), hgt


def _detect_weak(wz: np.ndarray, sig_pix: np.ndarray, v0: int, v1: int):
    """Stripe in the clipped lines ``wz[v0:v1]``, per sub-block of ``_WEAK_SUB`` lines: the slope (of
    ``_WEAK_SLOPES``) and column of the largest ridge response of the mean profile along that slope
    over the sub-block and ``_WEAK_SPAN`` sub-blocks either side (a straight line through them).

    Returns (arrays per sub-block: centre line, column (sub-pixel), slope, z (response in robust noise
    sigmas), peak height above the flanks, pixel noise sigma; and per sub-block its own (S, W)
    slope-aligned mean profiles, for the search along the track), or None."""
    H, W = wz.shape
    kern = _ridge_kernel(_WEAK_RIDGE_SIGMA)
    cols = np.arange(W)
    B = _WEAK_SUB
    starts = [s0 for s0 in range(v0, v1, B) if min(s0 + B, v1) - s0 >= B // 2]
    if not starts:
        return None
    P, centres = [], []
    for s0 in starts:                                        # slope-aligned mean profiles (S, W) per sub-block
        s1 = min(s0 + B, v1)
        n = s1 - s0
        jc = 0.5 * (n - 1)
        sh = np.rint(_WEAK_SLOPES[:, None] * (np.arange(n) - jc)[None, :]).astype(np.int64)
        idx = np.clip(cols[None, None, :] + sh[:, :, None], 0, W - 1)
        P.append(np.take_along_axis(wz[s0:s1][None], idx, axis=2).mean(axis=1))
        centres.append(s0 + jc)
    P = np.stack(P)                                          # (nb, S, W)
    nb = len(starts)
    shift_per_block = np.rint(_WEAK_SLOPES * B).astype(np.int64)                # (S,)
    out = []
    for b in range(nb):
        acc = np.zeros_like(P[0])
        cnt = 0
        for i in range(-_WEAK_SPAN, _WEAK_SPAN + 1):
            if 0 <= b + i < nb:
                idx = np.clip(cols[None, :] + (i * shift_per_block)[:, None], 0, W - 1)
                acc += np.take_along_axis(P[b + i], idx, axis=1)
                cnt += 1
        si, u, z, hgt = _ridge_pick(acc / cnt, kern)
        s0 = starts[b]
        out.append((centres[b], u, _WEAK_SLOPES[si], z, hgt, float(np.median(sig_pix[s0:min(s0 + B, v1)]))))
    return np.array(out, dtype=np.float64).T, list(P)


def _block_snr(raw: np.ndarray, c0: np.ndarray, blocks: np.ndarray, size: int) -> np.ndarray:
    """Per-line stripe SNR of the blocks ``blocks`` of ``size`` lines: median over a block's lines of
    the brightest of the 3 raw pixels at the coarse column above the median of the window's outer 8 px
    on each side, over the pixel noise (:func:`_pixel_noise` of those outer pixels)."""
    H = raw.shape[0]
    view, start, _ = _windows(raw, c0, _STEP_HALF)
    R0 = _STEP_HALF
    out = np.zeros(len(blocks))
    for i, k in enumerate(blocks):
        v = np.arange(k * size, min((k + 1) * size, H))
        y = view[v, start[v]].astype(np.float64)
        fl = np.concatenate([y[:, :8], y[:, -8:]], axis=1)
        h = y[:, R0 - 1:R0 + 2].max(axis=1) - np.median(fl, axis=1)
        sg = _pixel_noise(fl)
        out[i] = np.median(h) / sg if sg > 0 else np.inf
    return out


def _weak_stripe(img: np.ndarray, c0: np.ndarray, p: CentrelineParams, raw: np.ndarray | None = None):
    """Aggregate weak stripes along the stripe (module docstring, "Weak stripes").

    ``img``: the image so far (median-filtered blocks included), ``raw``: the input image (None: ``img``);
    the weak lines are taken from ``raw``.

    Returns (image or None, weak-line mask (H,), coarse columns (H,), lines per aggregate (H,))."""
    H, W = img.shape
    none = (None, None, None, None)
    Bh = _STEP_BAND
    if p.max_mean_lines <= 1 or H < 2 * _NOISE_BLOCK or W < 2 * Bh + 1:
        return none
    if raw is None:
        raw = img
    nblk = H // _NOISE_BLOCK
    size = H // nblk
    steady = np.mean(np.abs(np.diff(c0[:nblk * size].reshape(nblk, size), axis=1)) <= 2, axis=1) >= 0.5
    if steady.all():                                        # the cheap test: every block has a stripe per line
        return none
    # in a frame with weak blocks, a steady block whose per-line SNR is low is weak too (its run of
    # coarse columns can be a false one: the 21-line median turns noise into streaks)
    ks = np.flatnonzero(steady)
    if ks.size:
        steady[ks[_block_snr(raw, c0, ks, size) < _WEAK_STEADY_SNR]] = False
    # the unsteady lines, clipped at +-weak_clip pixel sigmas about their trimmed-mean level (fireflies)
    lines = np.arange(H)
    weak_line = ~steady[np.minimum(lines // size, nblk - 1)]
    wz = img.astype(np.float64)
    wz[weak_line] = raw[weak_line]
    wl0 = np.flatnonzero(weak_line)
    level = _trimmed_mean_last(wz[wl0], 0.25)
    sig_pix = np.zeros(H)
    for k in np.flatnonzero(~steady):
        v0, v1 = k * size, (H if k == nblk - 1 else (k + 1) * size)
        sig_pix[v0:v1] = _pixel_noise(wz[v0:v1])
    cl = p.weak_clip * sig_pix[wl0, None]
    wz[wl0] = np.clip(wz[wl0], level[:, None] - cl, level[:, None] + cl)
    # runs of unsteady blocks -> sub-block detections
    det, own = [], []
    k = 0
    while k < nblk:
        if steady[k]:
            k += 1
            continue
        k1 = k
        while k1 < nblk and not steady[k1]:
            k1 += 1
        v0, v1 = k * size, (H if k1 == nblk else k1 * size)
        d = _detect_weak(wz, sig_pix, v0, v1)
        if d is not None:
            det.append(d[0])
            own.extend(d[1])
        k = k1
    if not det:
        return none
    vc, uc, sl, z, hgt, sig = np.concatenate(det, axis=1)
    vc_all, sig_all = vc.copy(), sig.copy()
    good = z >= _WEAK_Z
    # continuity: a detection needs another within 2 sub-blocks that agrees with the slopes
    idx = np.flatnonzero(good)
    keep = np.zeros(len(vc), bool)
    for a in idx:
        for b in idx:
            dv = abs(vc[b] - vc[a])
            if b != a and dv <= 2.5 * _WEAK_SUB and abs(uc[b] - uc[a]) <= dv * max(abs(sl[a]), abs(sl[b])) + 3.0:
                keep[a] = True
                break
    if keep.sum() < 2:
        return none
    vc, uc, sl, hgt, sig = vc[keep], uc[keep], sl[keep], hgt[keep], sig[keep]
    # and one that agrees with the median of the detections within +-2 sub-blocks (a false one that
    # has a false neighbour is still off the run)
    near_det = np.abs(vc[:, None] - vc[None, :]) <= 2.5 * _WEAK_SUB
    med = np.array([np.median(uc[m]) for m in near_det])
    agree = np.abs(uc - med) <= 3.0 + 2.0 * _WEAK_SUB * np.abs(sl)
    if agree.sum() < 2:
        return none
    vc, uc, sl, hgt, sig = vc[agree], uc[agree], sl[agree], hgt[agree], sig[agree]
    # sub-blocks without an accepted detection: their own lines only, searched within +-_WEAK_CORRIDOR px
    # of the straight line through the accepted detections nearby (a search of ~1/30 of the columns: the
    # same false-alarm rate at a lower z), repeated while the track grows
    accepted = np.flatnonzero(keep)[agree]
    missing = sorted(set(range(len(vc_all))) - set(accepted.tolist()))
    kern = _ridge_kernel(_WEAK_RIDGE_SIGMA)
    vc, uc, sl, hgt, sig = list(vc), list(uc), list(sl), list(hgt), list(sig)
    grew = True
    while grew and missing:
        grew = False
        va, ua = np.array(vc), np.array(uc)
        for i in list(missing):
            dv = np.abs(va - vc_all[i])
            near = np.argsort(dv)[:4]
            near = near[dv[near] <= 3.5 * _WEAK_SUB]
            if len(near) < 2 or np.ptp(va[near]) == 0:
                continue
            b1, b0 = np.polyfit(va[near], ua[near], 1)
            pred = b0 + b1 * vc_all[i]
            lo, hi = max(int(math.floor(pred - _WEAK_CORRIDOR)), 0), min(int(math.ceil(pred + _WEAK_CORRIDOR)) + 1, W)
            if hi - lo < 3:
                continue
            si, u, zi, h = _ridge_pick(own[i], kern, slice(lo, hi))
            if zi >= _WEAK_Z_TRACK and abs(u - pred) <= _WEAK_CORRIDOR:
                vc.append(vc_all[i]), uc.append(u), sl.append(_WEAK_SLOPES[si]), hgt.append(h), sig.append(sig_all[i])
                missing.remove(i)
                grew = True
        if grew:
            order = np.argsort(vc)
            vc, uc, sl, hgt, sig = ([list(np.asarray(a)[order]) for a in (vc, uc, sl, hgt, sig)])
    vc, uc, sl, hgt, sig = (np.asarray(a, dtype=np.float64) for a in (vc, uc, sl, hgt, sig))
    if len(vc) > len(accepted):                              # the agreement check again, on the grown track
        near_det = np.abs(vc[:, None] - vc[None, :]) <= 2.5 * _WEAK_SUB
        med = np.array([np.median(uc[m]) for m in near_det])
        agree = np.abs(uc - med) <= 3.0 + 2.0 * _WEAK_SUB * np.abs(sl)
        vc, uc, sl, hgt, sig = vc[agree], uc[agree], sl[agree], hgt[agree], sig[agree]
    snr = np.median(np.maximum(hgt, 0.0) / np.maximum(sig, 1e-12))
    if not snr > 0:
        return none
    n = int(min(math.ceil((p.weak_snr / snr) ** 2), p.max_mean_lines))
    n = max(n | 1, 3)                                        # odd
    hn = n // 2
    # the track: local straight-line fit of the detections within +-reach lines
    lo_run, hi_run = vc.min() - _WEAK_SUB / 2, vc.max() + _WEAK_SUB / 2
    cover = weak_line & (lines >= lo_run) & (lines <= hi_run)
    # gaps: a line needs a detection within 2 sub-blocks
    near = np.min(np.abs(lines[:, None] - vc[None, :]), axis=1) <= 1.5 * _WEAK_SUB
    cover &= near
    if not cover.any():
        return none
    reach = max(hn, 3 * _WEAK_SUB)
    wts = np.clip(1.0 - np.abs(lines[:, None] - vc[None, :]) / (reach + 1.0), 0.0, None)      # (H, m)
    sw = wts.sum(1)
    mv = (wts @ vc) / np.where(sw > 0, sw, 1)
    mu = (wts @ uc) / np.where(sw > 0, sw, 1)
    dv = vc[None, :] - mv[:, None]
    svv = np.sum(wts * dv * dv, axis=1)
    svu = np.sum(wts * dv * (uc[None, :] - mu[:, None]), axis=1)
    slope = np.where(svv > 0, svu / np.where(svv > 0, svv, 1), 0.0)
    track = mu + slope * (lines - mv)
    cover &= (sw > 0) & (track >= Bh) & (track <= W - 1 - Bh)
    wl = np.flatnonzero(cover)
    if wl.size == 0:
        return none
    # along-track trimmed mean over n lines (symmetric, shrunk at the ends of the covered run)
    out = img.astype(np.float64)
    x = np.arange(-Bh, Bh + 1)
    cov_idx = np.flatnonzero(cover)
    # distance to the run's ends (runs of covered lines)
    starts = cov_idx[np.r_[True, np.diff(cov_idx) > 1]]
    ends = cov_idx[np.r_[np.diff(cov_idx) > 1, True]]
    run_lo = np.zeros(H, np.int64)
    run_hi = np.zeros(H, np.int64)
    for a, b in zip(starts, ends):
        run_lo[a:b + 1], run_hi[a:b + 1] = a, b
    hn_line = np.minimum(hn, np.minimum(wl - run_lo[wl], run_hi[wl] - wl))

    def aggregate(track):
        ti = np.rint(track).astype(np.int64)
        for h_eff in np.unique(hn_line):
            sel = wl[hn_line == h_eff]
            j = np.arange(-h_eff, h_eff + 1)
            vv = sel[:, None] + j[None, :]                                      # (m, 2h+1)
            pos = ti[sel, None, None] + x[None, None, :] + (track[vv] - track[sel, None])[:, :, None]
            i0 = np.floor(pos).astype(np.int64)
            f = pos - i0
            i0 = np.clip(i0, 0, W - 2)
            row = vv[:, :, None]
            vals = (1.0 - f) * wz[row, i0] + f * wz[row, i0 + 1]             # (m, 2h+1, K)
            out[sel[:, None], ti[sel, None] + x[None, :]] = _trimmed_mean_axis1(vals, _WEAK_TRIM)
        return ti

    ti = aggregate(track)
    c_new = c0.copy()
    c_new[wl] = ti[wl]
    n_lines = np.ones(H, np.int64)
    n_lines[wl] = 2 * hn_line + 1
    n_lines[weak_line & ~cover] = 0                          # unsteady lines the track does not reach: no point
    return out, cover, c_new, n_lines


# ----------------------------------------------------------------------------- gray centroid

def _gray_centroid(img: np.ndarray, c0: np.ndarray, p: CentrelineParams, is_int: bool | None = None):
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


def _steger(img: np.ndarray, c0: np.ndarray, p: CentrelineParams, is_int: bool | None = None,
            median_lines: np.ndarray | None = None):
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

    is_int = bool(np.issubdtype(work.dtype, np.integer))
    c0 = _coarse_columns(work)
    raw_work = work
    filtered, n_lines, short = _adaptive_median(work, c0, params)
    if filtered is not None:
        work = filtered
        c0_all = _coarse_columns(work)
    else:
        c0_all = c0
    weak_img, weak, c_weak, n_weak = _weak_stripe(work, c0, params, raw_work)
    if weak_img is not None:
        work, c0, is_int = weak_img, c_weak, False
        if filtered is None:
            n_lines = np.full(len(c0), params.median_lines, np.int64)
        dropped = n_weak == 0
        short &= ~weak                                      # the weak-stripe pass has its own edge rule
        n_lines = np.where(weak, n_weak, n_lines)
        c0 = np.where(weak, c_weak, c0_all)
    else:
        c0 = c0_all
        dropped = None
    lo = 0
    if params.background == "step":
        # the widest window the method gathers around a coarse column (+1): the corrected copy holds those
        # columns only, so every window fits it exactly when it fits the image
        reach = max(params.half_window_px + int(math.ceil(params.window_margin_px)) + 1 + _SEARCH
                    + params.background_px, int(math.ceil(4.0 * max(params.sigma_px, params.weak_sigma_px))) + _SEARCH + 1) + 1
        corrected, _, lo = _step_background(work, c0, params, is_int, reach)
        if corrected is not None:
            work = corrected
            c0 = c0 - lo
    if method == "steger":
        out = _steger(work, c0, params, is_int, n_lines if (filtered is not None or weak_img is not None) else None)
        if out is not None and weak_img is not None:
            # the averaged weak lines at a scale nearer the stripe's (module docstring, "Weak stripes")
            out_w = _steger(work, c0, dataclasses.replace(params, sigma_px=params.weak_sigma_px), is_int, n_lines)
            if out_w is not None:
                out = tuple(np.where(weak, b, a) for a, b in zip(out, out_w))
    else:
        out = _gray_centroid(work, c0, params, is_int)
        # aggregated lines: the stripe's core only (module docstring, "Noisy stripes", "Weak stripes")
        weak_lines = weak if weak_img is not None else np.zeros(len(c0), bool)
        for sel, frac, margin in ((~weak_lines & (n_lines > params.median_lines), params.noisy_fraction,
                                   params.noisy_margin_px),
                                  (weak_lines, params.weak_fraction, params.weak_margin_px)):
            if out is not None and sel.any():
                core = dataclasses.replace(params, fraction=frac, window_margin_px=margin)
                out_c = _gray_centroid(work, c0, core, is_int)
                out = tuple(np.where(sel, b, a) for a, b in zip(out, out_c))
    if out is None:                                         # image narrower than one window
        return Centreline.empty(axis, method)
    u, quality, width, peak_pix, ok = out
    u = u + lo
    min_width = params.min_width_px
    if min_width is None:
        min_width = _MIN_WIDTH_CENTROID if method == "gray_centroid" else _MIN_WIDTH_STEGER
    ok &= np.isfinite(u) & (width >= min_width) & (width <= params.max_width_px)
    if dropped is not None:
        ok &= ~dropped
    ok &= ~short                                            # noisy-block lines at the image edge
    saturated = peak_pix >= sat_level if sat_level is not None else np.zeros(len(u), bool)
    if params.reject_saturated:
        ok &= ~saturated
    sel = np.flatnonzero(ok)
    sel = sel[_continuity(u[sel], params.max_jump_px)]
    slack = params.max_jump_px if params.max_jump_px is not None else 2.0
    sel = sel[_has_neighbours(sel, u[sel], params.min_neighbours, slack)]
    sel = sel[_run_ends(sel, quality[sel], params.end_fraction)]
    line = sel.astype(np.int64)
    uu = u[sel].astype(np.float64)
    uv = np.stack([uu, line.astype(np.float64)], axis=1) if axis == "rows" else \
        np.stack([line.astype(np.float64), uu], axis=1)
    return Centreline(uv=uv, quality=quality[sel], width_px=width[sel], line_index=line,
                      saturated=saturated[sel], axis=axis, method=method, lines=n_lines[sel])
