"""Physical camera sensor model: radiance images -> digital numbers (DN).

Chain (per pixel): radiance L [W m^-2 sr^-1] -> image-plane irradiance
E = L * pi * T / (4 N^2) [W m^-2] -> pixel power E * p^2 [W] -> photons
(power * t / (h c / lambda)) -> electrons (QE * photons + dark current * t)
-> Poisson shot noise -> full-well clip -> Gaussian read noise ->
DN = round(gain * e) + black level, clipped to [0, 2**bits - 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral

import numpy as np

from bsl_base.rng import as_generator as _as_rng
from scipy.constants import c as SPEED_OF_LIGHT_M_PER_S  # exact SI value
from scipy.constants import h as PLANCK_J_S  # exact SI value

__all__ = ["SensorModel"]


def _check(name: str, value, ok: bool, expected: str) -> None:
    if not ok:
        raise ValueError(f"sensor {name}={value!r}: expected {expected}")


def _finite_pos(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def _finite_nonneg(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x >= 0


@dataclass(frozen=True)
class SensorModel:
    """Linear CMOS/CCD sensor behind a lens, at one (laser) wavelength.

    Parameters
    ----------
    exposure_s : float
        Exposure time [s], > 0.
    f_number : float
        Working f-number N of the lens, > 0.
    pixel_pitch_m : float
        Pixel pitch p [m], > 0 (square pixels, 100 % fill factor).
    quantum_efficiency : float
        Electrons per incident photon at `wavelength_m`, in (0, 1].
    read_noise_e : float
        Read noise [electrons rms], >= 0.
    dark_current_e_per_s : float
        Dark current [electrons / s], >= 0.
    full_well_e : float
        Full-well capacity [electrons], > 0.
    bit_depth : int
        ADC bits, 8..16; DN range is [0, 2**bit_depth - 1].
    gain_dn_per_e : float or None
        Conversion gain [DN / electron], > 0. None -> full well maps to
        2**bit_depth - 1 (see `gain`).
    black_level_dn : int
        Offset added to every pixel [DN], 0 <= black < 2**bit_depth - 1.
    wavelength_m : float
        Wavelength used for the photon energy [m], > 0 (default 450 nm).
    optics_transmission : float
        Lens transmission T, in (0, 1].
    """

    exposure_s: float
    f_number: float
    pixel_pitch_m: float
    quantum_efficiency: float
    read_noise_e: float
    dark_current_e_per_s: float
    full_well_e: float
    bit_depth: int
    gain_dn_per_e: float | None = None
    black_level_dn: int = 0
    wavelength_m: float = 450e-9
    optics_transmission: float = 1.0

    def __post_init__(self) -> None:
        _check("exposure_s", self.exposure_s, _finite_pos(self.exposure_s), "a finite number > 0 (seconds)")
        _check("f_number", self.f_number, _finite_pos(self.f_number), "a finite number > 0")
        _check("pixel_pitch_m", self.pixel_pitch_m, _finite_pos(self.pixel_pitch_m),
               "a finite number > 0 (metres, e.g. 3.45e-6)")
        _check("quantum_efficiency", self.quantum_efficiency,
               _finite_pos(self.quantum_efficiency) and self.quantum_efficiency <= 1, "a number in (0, 1]")
        _check("read_noise_e", self.read_noise_e, _finite_nonneg(self.read_noise_e),
               "a finite number >= 0 (electrons rms)")
        _check("dark_current_e_per_s", self.dark_current_e_per_s, _finite_nonneg(self.dark_current_e_per_s),
               "a finite number >= 0 (electrons per second)")
        _check("full_well_e", self.full_well_e, _finite_pos(self.full_well_e), "a finite number > 0 (electrons)")
        _check("bit_depth", self.bit_depth,
               isinstance(self.bit_depth, Integral) and not isinstance(self.bit_depth, bool)
               and 8 <= self.bit_depth <= 16, "an integer in [8, 16]")
        _check("gain_dn_per_e", self.gain_dn_per_e,
               self.gain_dn_per_e is None or _finite_pos(self.gain_dn_per_e), "None or a finite number > 0 (DN/e-)")
        max_dn = (1 << int(self.bit_depth)) - 1
        _check("black_level_dn", self.black_level_dn,
               isinstance(self.black_level_dn, Integral) and not isinstance(self.black_level_dn, bool)
               and 0 <= self.black_level_dn < max_dn, f"an integer in [0, {max_dn - 1}]")
        _check("wavelength_m", self.wavelength_m, _finite_pos(self.wavelength_m),
               "a finite number > 0 (metres, e.g. 450e-9)")
        _check("optics_transmission", self.optics_transmission,
               _finite_pos(self.optics_transmission) and self.optics_transmission <= 1, "a number in (0, 1]")

    # ------------------------------------------------------------------ derived constants
    @property
    def max_dn(self) -> int:
        """Largest DN the ADC outputs, 2**bit_depth - 1."""
        return (1 << int(self.bit_depth)) - 1

    @property
    def gain(self) -> float:
        """Effective conversion gain [DN / electron] (resolves ``gain_dn_per_e=None``)."""
        if self.gain_dn_per_e is None:
            return self.max_dn / float(self.full_well_e)
        return float(self.gain_dn_per_e)

    @property
    def photon_energy_j(self) -> float:
        """Photon energy h c / lambda [J]."""
        return PLANCK_J_S * SPEED_OF_LIGHT_M_PER_S / self.wavelength_m

    @property
    def electrons_per_radiance(self) -> float:
        """Photo-electrons per unit radiance, [e- / (W m^-2 sr^-1)] (dark current excluded)."""
        irradiance_per_radiance = math.pi * self.optics_transmission / (4.0 * self.f_number**2)
        energy_j = irradiance_per_radiance * self.pixel_pitch_m**2 * self.exposure_s
        return self.quantum_efficiency * energy_j / self.photon_energy_j

    @property
    def dark_electrons(self) -> float:
        """Mean dark electrons per pixel per exposure, dark_current * t."""
        return self.dark_current_e_per_s * self.exposure_s

    # ------------------------------------------------------------------ forward model
    def mean_electrons(self, radiance) -> np.ndarray:
        """Mean collected electrons per pixel (no noise, no clipping).

        Camera equation for the on-axis image-plane irradiance
        ``E = L * pi * T / (4 N^2)``; pixel power ``E * p^2``; photons
        ``power * t / (h c / lambda)``; electrons
        ``QE * photons + dark_current * t``.

        The cos^4 (natural vignetting) fall-off is deliberately NOT applied:
        the renderer's pinhole film already integrates the radiance arriving
        at each pixel, so applying cos^4 here would count the off-axis
        fall-off twice.

        Parameters
        ----------
        radiance : array_like, shape (H, W)
            Radiance [W m^-2 sr^-1], i.e. spectral radiance integrated over
            the laser line; finite and >= 0.

        Returns
        -------
        numpy.ndarray, shape (H, W), float64
            Mean electrons [e-] (may exceed the full well).

        Raises
        ------
        ValueError
            If the image is not 2-D or has NaN, infinite or negative pixels.
        """
        L = _check_radiance(radiance)
        return L * self.electrons_per_radiance + self.dark_electrons

    def expose(self, radiance, rng, noise: bool = True, pattern=None) -> np.ndarray:
        """Simulate one exposure: radiance -> DN.

        Poisson shot noise on the mean electrons (photo + dark), clip at the
        full well, add Gaussian read noise, then
        ``DN = round(gain * e) + black_level`` clipped to [0, 2**bits - 1].
        With ``noise=False`` the mean electrons go through the same clipping
        and quantisation without Poisson or read noise (``rng`` is unused).

        Parameters
        ----------
        radiance : array_like, shape (H, W)
            Radiance [W m^-2 sr^-1], finite and >= 0.
        rng : numpy.random.Generator or int
            Generator or seed; the same seed gives identical output.
        noise : bool
            Apply shot and read noise.
        pattern : :class:`renderer.fixed_pattern.FixedPattern` or None
            The sensor's fixed pattern (PRNU, DSNU, hot pixels), applied to the mean electrons
            before the shot noise.

        Returns
        -------
        numpy.ndarray, shape (H, W), uint16
            Digital numbers [DN].
        """
        if pattern is None:
            mean_e = self.mean_electrons(radiance)
        else:
            mean_e = pattern.apply(_check_radiance(radiance) * self.electrons_per_radiance, self.dark_electrons)
        if noise:
            gen = _as_rng(rng)
            # Any mean far above the full well saturates anyway; capping keeps
            # numpy's Poisson sampler inside its valid range.
            lam = np.minimum(mean_e, 100.0 * self.full_well_e + 1e6)
            e = gen.poisson(lam).astype(np.float64)
            np.minimum(e, self.full_well_e, out=e)
            if self.read_noise_e > 0:
                e += gen.normal(0.0, self.read_noise_e, size=e.shape)
        else:
            e = np.minimum(mean_e, self.full_well_e)
        if pattern is not None:
            e = e + pattern.offset_e  # DSNU: after the shot noise, kept by a black level above 0
        dn = np.rint(self.gain * e) + self.black_level_dn
        return np.clip(dn, 0, self.max_dn).astype(np.uint16)

    # ------------------------------------------------------------------ inverse / analysis
    def electrons_from_dn(self, dn) -> np.ndarray:
        """Invert the mean path: DN -> electrons, ``(dn - black) / gain``.

        Parameters
        ----------
        dn : array_like, shape (H, W) (any shape works)
            Digital numbers [DN].

        Returns
        -------
        numpy.ndarray, float64, same shape
            Electrons [e-] (quantisation and clipping are not undone).
        """
        return (np.asarray(dn, dtype=np.float64) - self.black_level_dn) / self.gain

    def radiance_from_dn(self, dn) -> np.ndarray:
        """Invert the mean path: DN -> radiance [W m^-2 sr^-1].

        ``L = (electrons_from_dn(dn) - dark_current * t) / electrons_per_radiance``.
        Valid below saturation; results can be slightly negative in the dark.

        Parameters
        ----------
        dn : array_like, shape (H, W)
            Digital numbers [DN].

        Returns
        -------
        numpy.ndarray, float64, same shape
            Radiance [W m^-2 sr^-1].
        """
        return (self.electrons_from_dn(dn) - self.dark_electrons) / self.electrons_per_radiance

    def noise_variance_dn(self, mean_dn) -> np.ndarray:
        """Model-predicted DN variance for a mean signal below saturation.

        ``var = gain^2 * mean_e + gain^2 * read_noise^2 + 1/12`` with
        ``mean_e = (mean_dn - black) / gain`` (photo + dark electrons):
        Poisson shot noise, Gaussian read noise, and uniform quantisation
        noise of one DN step. The 1/12 term is accurate when the total noise
        before quantisation is >~ 0.5 DN; clipping at 0, at the full well or
        at 2**bits - 1 is not modelled.

        Parameters
        ----------
        mean_dn : array_like
            Mean signal [DN], including the black level.

        Returns
        -------
        numpy.ndarray, float64, same shape
            Variance [DN^2].
        """
        mean_e = self.electrons_from_dn(mean_dn)
        g2 = self.gain**2
        return g2 * mean_e + g2 * self.read_noise_e**2 + 1.0 / 12.0


def _check_radiance(radiance) -> np.ndarray:
    L = np.asarray(radiance, dtype=np.float64)
    if L.ndim != 2:
        raise ValueError(f"radiance image must be 2-D (H, W), got shape {L.shape}")
    for what, mask in (("NaN", np.isnan(L)), ("infinite", np.isinf(L))):
        n = int(np.count_nonzero(mask))
        if n:
            raise ValueError(f"radiance image has {n} {what} pixels")
    n = int(np.count_nonzero(L < 0))
    if n:
        raise ValueError(f"radiance image has {n} negative pixels")
    return L
