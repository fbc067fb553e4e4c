"""Laser speckle (:mod:`renderer.speckle`) against the theory of Goodman (*Speckle Phenomena in Optics*,
2007) for a circular pupil, which the code does not produce:

* grain >> fine sample: intensity exponential, contrast 1 +- 0.05;
* integrated over a square pixel: contrast ``1 / sqrt(M)`` with ``M^-1 = a^-2 int int (1 - |dx|/a)
  (1 - |dy|/a) [2 J1(x)/x]^2``, ``x = pi |d| / (lambda N)`` (numerical quadrature here), within 10 % from
  f/2 to f/16 (450 nm, 4.8 um pixels);
* the intensity autocorrelation ``[2 J1(x)/x]^2``: its half-height radius within 10 %;
* a static scene gives the same pattern, two cameras and a moved surface uncorrelated ones (< 0.1).
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate
from scipy.special import j1

from renderer.speckle import SpeckleOptics, bin_pixels, coherent_intensity, oversample_for, speckle_image, surface_keys

LAM = 450e-9
PITCH = 4.8e-6


def _airy2(r, lam_n):
    x = np.pi * np.asarray(r, float) / lam_n
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.where(x == 0, 1.0, (2.0 * j1(x) / np.where(x == 0, 1.0, x)) ** 2)
    return v


def goodman_contrast(pitch, lam, N):
    """1 / sqrt(M) of a square pixel of side ``pitch`` (Goodman 2007, eq. 4.18 with the Airy |mu|^2)."""
    a = pitch

    def f(y, x):
        return (1 - abs(x) / a) * (1 - abs(y) / a) * _airy2(np.hypot(x, y), lam * N)

    val, _ = integrate.dblquad(f, 0, a, 0, a, epsabs=1e-14, epsrel=1e-6)
    return float(np.sqrt(4 * val / a ** 2))


def _keys(shape, seed=0):
    """A distinct surface cell per fine sample (a surface rougher than the wavelength)."""
    pts = np.stack(np.meshgrid(np.arange(shape[1]), np.arange(shape[0]), [seed]), axis=-1)[:, :, 0, :]
    return surface_keys(pts.astype(float) * 1e-4 + 5e-5, 1e-4)


def test_fully_developed_speckle_is_exponential():
    optics = SpeckleOptics(LAM, 8.0, PITCH, oversample=int(round(PITCH / (LAM * 8.0 / 4))))  # 4 samples per lambda N
    shape = (1024, 1024)
    I = coherent_intensity(np.ones(shape), _keys(shape), optics)
    I = I[32:-32, 32:-32] / I[32:-32, 32:-32].mean()
    assert I.std() == pytest.approx(1.0, abs=0.05)
    for t in (0.5, 1.0, 2.0, 3.0):
        assert np.mean(I > t) == pytest.approx(np.exp(-t), rel=0.1, abs=0.005)


def test_mean_irradiance_is_kept():
    optics = SpeckleOptics(LAM, 8.0, PITCH)
    shape = (128 * optics.k, 128 * optics.k)
    img = speckle_image(np.full(shape, 3.0), _keys(shape), optics)
    assert img.shape == (128, 128)
    assert img[8:-8, 8:-8].mean() == pytest.approx(3.0, rel=0.05)


@pytest.mark.parametrize("N", [2.0, 4.0, 8.0, 16.0])
def test_pixel_integrated_contrast_follows_goodman(N):
    optics = SpeckleOptics(LAM, N, PITCH)
    assert optics.dx_m <= LAM * N / 2 + 1e-15 and oversample_for(optics) == optics.k
    n_px = 96 if N < 8 else 160
    shape = (n_px * optics.k, n_px * optics.k)
    img = speckle_image(np.ones(shape), _keys(shape, seed=int(N)), optics)[4:-4, 4:-4]
    c = img.std() / img.mean()
    c_theory = goodman_contrast(PITCH, LAM, N)
    print(f"f/{N:g}: k = {optics.k}, contrast {c:.3f}, Goodman {c_theory:.3f}")
    assert c == pytest.approx(c_theory, rel=0.10)


def test_autocorrelation_width_is_the_pupils():
    N = 8.0
    optics = SpeckleOptics(LAM, N, PITCH, oversample=8)  # dx = 0.6 um, lambda N = 3.6 um
    shape = (768, 768)
    I = coherent_intensity(np.ones(shape), _keys(shape, 3), optics)[64:-64, 64:-64]
    d = I - I.mean()
    F = np.fft.fft2(d, s=(2 * d.shape[0], 2 * d.shape[1]))
    ac = np.fft.ifft2(np.abs(F) ** 2).real
    ac /= ac[0, 0]
    r_px = np.arange(0, 20)
    prof = np.array([0.5 * (ac[0, r] + ac[r, 0]) for r in r_px])
    r_half = np.interp(0.5, prof[::-1], r_px[::-1]) * optics.dx_m
    x_half = 1.6163  # [2 J1(x)/x]^2 = 1/2
    r_theory = x_half * LAM * N / np.pi
    print(f"half-height radius {r_half * 1e6:.3f} um, theory {r_theory * 1e6:.3f} um")
    assert r_half == pytest.approx(r_theory, rel=0.10)


def test_static_scene_same_speckle_cameras_and_motion_decorrelate():
    optics = SpeckleOptics(LAM, 8.0, PITCH)
    k = optics.k
    shape = (96 * k, 96 * k)
    keys = _keys(shape, 7)
    a = speckle_image(np.ones(shape), keys, optics, camera=0)
    assert np.array_equal(a, speckle_image(np.ones(shape), keys, optics, camera=0))
    b = speckle_image(np.ones(shape), keys, optics, camera=1)
    # the surface moved by 8 px (more than the 1.8 px grain): each pixel sees other cells
    moved = speckle_image(np.ones(shape), np.roll(keys, 8 * k, axis=1), optics, camera=0)

    def corr(x, y):
        x, y = x[4:-4, 12:-12].ravel(), y[4:-4, 12:-12].ravel()
        return float(np.corrcoef(x, y)[0, 1])

    print(f"left/right {corr(a, b):+.3f}, moved {corr(a, moved):+.3f}")
    assert abs(corr(a, b)) < 0.1 and abs(corr(a, moved)) < 0.1
    # and the moved pattern is the old one carried along with the surface
    assert corr(np.roll(a, 8, axis=1), moved) > 0.9


def test_a_broad_line_over_a_large_path_spread_averages_the_speckle():
    """n wavelengths whose phases over the path spread are independent add n independent patterns:
    contrast 1/sqrt(n) (grain >> sample); with no path spread the line changes nothing."""
    optics = SpeckleOptics(LAM, 8.0, PITCH, linewidth_m=2e-9, n_wavelengths=4, oversample=8)
    shape = (512, 512)
    keys = _keys(shape, 11)
    flat = coherent_intensity(np.ones(shape), keys, optics, path_m=np.zeros(shape))[32:-32, 32:-32]
    assert flat.std() / flat.mean() == pytest.approx(1.0, abs=0.05)
    spread = np.random.default_rng(0).uniform(0, 0.05, shape)  # 50 mm >> lambda^2 / 2 nm = 0.1 mm
    mixed = coherent_intensity(np.ones(shape), keys, optics, path_m=spread)[32:-32, 32:-32]
    assert mixed.std() / mixed.mean() == pytest.approx(0.5, rel=0.1)


def test_bad_optics():
    with pytest.raises(ValueError, match="f_number"):
        SpeckleOptics(LAM, 0.0, PITCH)
    with pytest.raises(ValueError, match="n_wavelengths"):
        SpeckleOptics(LAM, 8.0, PITCH, n_wavelengths=0)


@pytest.mark.parametrize("N", [4.0, 8.0, 16.0])
def test_stripe_centre_scatter_follows_dorsch(N):
    """Speckle alone (no photon noise): the per-row centroid of a vertical stripe scatters by
    ``lambda N / pi`` on the image side (Dorsch, Haeusler & Herrmann, Appl. Opt. 33, 1306 (1994), with
    C = 1 and sin u' = 1 / 2N; Baribeau & Rioux 1991) within 25 %. The stripe is the reference rig's:
    the laser sheet's 0.7 mrad rms thickness times the 6.0 mm focal length, 4.2 um rms on the sensor at
    any range. (A stripe several resolution cells wide scatters more, about as sqrt(width):
    docs/notes.md.)"""
    optics = SpeckleOptics(LAM, N, PITCH)
    k = optics.k
    H, W = (400, 48) if N < 16 else (800, 48)
    x = (np.arange(W * k) + 0.5) * optics.dx_m
    irr = np.tile(np.exp(-0.5 * ((x - W / 2 * PITCH) / 4.2e-6) ** 2), (H * k, 1))
    img = speckle_image(irr, _keys(irr.shape, seed=int(N) + 100), optics)[8:-8]
    u = (np.arange(W) + 0.5) * PITCH
    centre = (img * u).sum(axis=1) / img.sum(axis=1)
    dorsch = LAM * N / np.pi
    print(f"f/{N:g}: per-row centre std {centre.std() * 1e6:.3f} um = {centre.std() / PITCH:.3f} px, "
          f"Dorsch {dorsch * 1e6:.3f} um")
    assert centre.std() == pytest.approx(dorsch, rel=0.25)
    assert abs(centre.mean() - W / 2 * PITCH) < 3 * centre.std() / np.sqrt(H / 4)  # unbiased
