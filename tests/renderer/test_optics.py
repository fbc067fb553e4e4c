"""The lens (:mod:`renderer.optics`) against optics the code does not produce: the Airy pattern's
edge spread function by numerical quadrature of ``[2 J1(x)/x]^2`` (the blurred image of a
pixel-aligned edge is that ESF at the pixel centres, within 0.005), and the thin-lens blur circle
``f^2 |d - s| / (N d (s - f))`` as a uniform disk's second moment (``b^2 / 16`` per axis)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate
from scipy.special import j1

from renderer.optics import (airy_kernel, apparent_distance_m, apply_lens, defocus_diameter_m, disk_kernel,
                             lens_kernel)

LAM, PITCH = 450e-9, 4.8e-6


def _airy_lsf(x_m, lam_n):
    """Line spread function of the Airy pattern at x (m): the PSF integrated along y (quadrature)."""
    def psf(y):
        r = np.hypot(x_m, y)
        v = np.pi * r / lam_n
        return 1.0 if v < 1e-12 else (2 * j1(v) / v) ** 2
    val, _ = integrate.quad(psf, 0, 10 * lam_n, limit=400)
    return 2 * val


@pytest.mark.parametrize("N", [4.0, 8.0, 16.0])
def test_edge_spread_matches_the_airy_integral(N):
    lam_n = LAM * N
    xs = np.linspace(-10 * lam_n, 10 * lam_n, 2001)
    lsf = np.array([_airy_lsf(x, lam_n) for x in xs])
    esf = integrate.cumulative_trapezoid(lsf, xs, initial=0.0)
    esf /= esf[-1]
    W = 64
    img = np.zeros((32, W))
    img[:, W // 2:] = 1.0  # the edge at pixel boundary u = W/2 - 0.5
    out = apply_lens(img, PITCH, LAM, N)[16]
    edge_m = (W // 2 - 0.5) * PITCH
    for j in range(W // 2 - 6, W // 2 + 6):
        # each rendered pixel's light spreads as from the pixel's centre into pixel-integrated PSF
        # values: a pixel-aligned edge gives the ESF at each pixel's centre
        expected = np.interp(j * PITCH - edge_m, xs, esf, left=0.0, right=1.0)
        assert out[j] == pytest.approx(expected, abs=5e-3), (j, out[j], expected)


def test_airy_kernel_shape():
    k = airy_kernel(PITCH, LAM, 8.0)
    assert k.shape[0] == k.shape[1] and k.shape[0] % 2 == 1 and k.sum() == pytest.approx(1.0)
    assert np.allclose(k, k.T) and np.allclose(k, k[::-1])


@pytest.mark.parametrize("d_m", [0.3, 0.5, 0.7, 1.2, 2.0])
def test_defocus_disk_follows_the_thin_lens(d_m):
    f, s, N = 6.0e-3, 0.85, 2.0
    b = defocus_diameter_m(f, s, d_m, N)
    assert b == pytest.approx(f ** 2 * abs(d_m - s) / (N * d_m * (s - f)), rel=1e-12)
    pitch = 1.0e-6  # disks of 4-40 px: their second moment is resolved
    k = disk_kernel(b / pitch, supersample=16)
    y, x = np.mgrid[: k.shape[0], : k.shape[1]] - k.shape[0] // 2
    var_x = float((k * x ** 2).sum()) - 1.0 / 12.0  # minus the pixel's own box
    b_measured = 4.0 * np.sqrt(max(var_x, 0.0)) * pitch  # a uniform disk: var per axis = b^2 / 16
    print(f"d {d_m} m: thin lens {b * 1e6:.2f} um, kernel {b_measured * 1e6:.2f} um")
    assert b_measured == pytest.approx(b, rel=0.05)


def test_lens_kernel_in_focus_is_the_airy_and_blur_grows():
    a = airy_kernel(PITCH, LAM, 8.0)
    assert np.allclose(lens_kernel(PITCH, LAM, 8.0, 0.0), a)
    k = lens_kernel(PITCH, LAM, 8.0, 10 * PITCH)
    assert k.shape[0] > a.shape[0] and k.sum() == pytest.approx(1.0)


def test_apparent_distance_and_bad_input():
    assert apparent_distance_m(1.02, 0.02, 1.337) == pytest.approx(0.02 + 1.0 / 1.337)
    with pytest.raises(ValueError):
        defocus_diameter_m(6e-3, 5e-3, 1.0, 8.0)


def test_tiles_with_their_own_defocus():
    img = np.zeros((128, 128))
    img[:, 64] = 1.0
    dm = np.array([[0.0, 0.0], [20 * PITCH, 20 * PITCH]])
    out = apply_lens(img, PITCH, LAM, 8.0, defocus_map_m=dm, tile_px=64)
    top, bottom = out[32], out[96]
    assert top.sum() == pytest.approx(1.0, rel=1e-3) and bottom.sum() == pytest.approx(1.0, rel=1e-3)
    assert bottom.max() < 0.3 * top.max()  # the defocused tile spreads the line over ~20 px
