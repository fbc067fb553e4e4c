"""A sensor's fixed pattern (EMVA 1288, release 4.0, "spatial nonuniformity and defect pixels").

Per pixel, fixed for a camera (the same in every frame of a dataset), drawn from a seed:

* **PRNU** (photo-response nonuniformity): each pixel's gain relative to the mean,
  ``1 + (prnu_percent / 100) g`` with ``g`` standard normal; multiplies the photo-electrons.
* **DSNU** (dark-signal nonuniformity): an offset of ``dsnu_e d`` electrons, ``d`` standard normal
  (the spatial standard deviation of the dark signal, EMVA 1288's DSNU_1288 in e-).
* **Hot pixels**: a fraction ``hot_pixel_fraction`` of the pixels, uniformly placed, whose dark
  current is ``hot_dark_factor`` times the sensor's.

:meth:`FixedPattern.apply` gives the mean collected electrons with the gains and hot pixels;
:meth:`renderer.camera_chain.SensorModel.expose` adds the shot noise, then the DSNU offset and the
read noise.

Arrays ``(H, W)``; electrons e-, seconds s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FixedPattern", "draw_fixed_pattern"]


@dataclass(frozen=True)
class FixedPattern:
    """One camera's fixed pattern.

    Attributes
    ----------
    gain : (H, W) PRNU gain map, mean ~1.
    offset_e : (H, W) DSNU offset, e- (mean ~0).
    hot : (H, W) bool, hot pixels.
    hot_dark_factor : dark-current factor of a hot pixel.
    """

    gain: np.ndarray
    offset_e: np.ndarray
    hot: np.ndarray
    hot_dark_factor: float

    def apply(self, photo_e: np.ndarray, dark_e: float) -> np.ndarray:
        """Mean collected electrons ``(H, W)`` (what the shot noise acts on) of photo-electrons
        ``photo_e`` and the sensor's mean dark electrons ``dark_e`` (one exposure): the PRNU gain and
        the hot pixels' dark current. The DSNU offset ``offset_e`` is added after the shot noise
        (it may be negative: a black level above 0 keeps it, as on a real sensor)."""
        if photo_e.shape != self.gain.shape:
            raise ValueError(f"fixed pattern {self.gain.shape} does not match the image {photo_e.shape}")
        dark = np.where(self.hot, dark_e * self.hot_dark_factor, dark_e)
        return np.clip(photo_e * self.gain + dark, 0.0, None)


def draw_fixed_pattern(shape: tuple[int, int], prnu_percent: float, dsnu_e: float, hot_pixel_fraction: float,
                       hot_dark_factor: float, seed) -> FixedPattern:
    """A camera's fixed pattern of ``shape`` from ``seed`` (an int or a ``numpy.random.SeedSequence``
    entropy list: the same seed gives the same pattern)."""
    rng = np.random.default_rng(seed)
    gain = 1.0 + 0.01 * float(prnu_percent) * rng.standard_normal(shape)
    offset = float(dsnu_e) * rng.standard_normal(shape)
    hot = rng.random(shape) < float(hot_pixel_fraction)
    return FixedPattern(np.clip(gain, 0.0, None), offset, hot, float(hot_dark_factor))
