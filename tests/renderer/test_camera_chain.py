"""Tests for renderer.camera_chain: smoke, shapes, errors, then accuracy."""

import math

import numpy as np
import pytest

from renderer.camera_chain import SensorModel

# Exact SI constants, typed in independently of the module under test.
H_PLANCK = 6.62607015e-34
C_LIGHT = 299792458.0


def make(**kw):
    base = dict(exposure_s=1e-3, f_number=2.8, pixel_pitch_m=3.45e-6, quantum_efficiency=0.6,
                read_noise_e=3.0, dark_current_e_per_s=50.0, full_well_e=20000.0, bit_depth=12,
                black_level_dn=16)
    base.update(kw)
    return SensorModel(**base)


# ---------------------------------------------------------------- smoke / shape
def test_smoke_shapes_and_dtype():
    s = make()
    L = np.full((5, 7), 0.5)
    assert s.mean_electrons(L).shape == (5, 7)
    assert s.mean_electrons(L).dtype == np.float64
    dn = s.expose(L, rng=0)
    assert dn.shape == (5, 7) and dn.dtype == np.uint16
    assert s.expose(L, rng=np.random.default_rng(1), noise=False).shape == (5, 7)


def test_default_gain_maps_full_well_to_max_dn():
    s = make(gain_dn_per_e=None)
    assert s.gain == pytest.approx(4095 / 20000.0)
    assert s.max_dn == 4095


# ---------------------------------------------------------------- exceptions
@pytest.mark.parametrize("field,value", [
    ("exposure_s", 0.0), ("f_number", -1.0), ("pixel_pitch_m", float("nan")),
    ("quantum_efficiency", 0.0), ("quantum_efficiency", 1.2), ("read_noise_e", -0.1),
    ("dark_current_e_per_s", -1.0), ("full_well_e", 0.0), ("bit_depth", 7), ("bit_depth", 17),
    ("bit_depth", 12.0), ("gain_dn_per_e", 0.0), ("black_level_dn", -1), ("black_level_dn", 4095),
    ("wavelength_m", 0.0), ("optics_transmission", 1.5),
])
def test_invalid_parameters_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        make(**{field: value})


def test_bad_radiance():
    s = make()
    L = np.ones((4, 4))
    L[0, 0] = L[1, 1] = np.nan
    with pytest.raises(ValueError, match="radiance image has 2 NaN pixels"):
        s.expose(L, rng=0)
    L = np.ones((4, 4))
    L[2, 2] = -1
    with pytest.raises(ValueError, match="1 negative pixels"):
        s.mean_electrons(L)
    with pytest.raises(ValueError, match="2-D"):
        s.mean_electrons(np.ones((2, 2, 3)))


def test_rng_must_be_seed_or_generator():
    with pytest.raises(TypeError):
        make().expose(np.ones((2, 2)), rng=None)


# ---------------------------------------------------------------- accuracy
def test_mean_electrons_matches_hand_arithmetic():
    s = make(optics_transmission=0.9, wavelength_m=450e-9)
    L = 2.0  # W m^-2 sr^-1
    irradiance = L * math.pi * 0.9 / (4 * 2.8**2)      # W m^-2 at the image plane
    power = irradiance * (3.45e-6) ** 2                # W on one pixel
    photons = power * 1e-3 / (H_PLANCK * C_LIGHT / 450e-9)
    expected = 0.6 * photons + 50.0 * 1e-3
    got = s.mean_electrons(np.full((3, 3), L))
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    # Sanity of the hand numbers: E = 0.180 W/m^2, 2.15e-15 J, 4.86e3 photons -> ~2917 e-.
    assert 2900 < expected < 2935


def test_doubling_radiance_doubles_mean_dn():
    s = make(dark_current_e_per_s=0.0, black_level_dn=0, bit_depth=16, gain_dn_per_e=1.0,
             full_well_e=60000.0)
    L = np.full((4, 4), 1.0)
    d1 = s.expose(L, rng=0, noise=False).astype(float)
    d2 = s.expose(2 * L, rng=0, noise=False).astype(float)
    np.testing.assert_allclose(d2, 2 * d1, atol=1.0)  # one DN of rounding
    # and with noise, in the mean
    n1 = s.expose(np.full((200, 200), 1.0), rng=1).mean()
    n2 = s.expose(np.full((200, 200), 2.0), rng=2).mean()
    assert n2 / n1 == pytest.approx(2.0, rel=5e-3)


@pytest.mark.parametrize("fraction", [0.02, 0.1, 0.3, 0.6])
def test_flat_patch_mean_and_variance_match_model(fraction):
    s = make(bit_depth=14, full_well_e=30000.0, read_noise_e=4.0, black_level_dn=64)
    # radiance that gives `fraction` of the full well
    L = fraction * s.full_well_e / s.electrons_per_radiance
    dn = s.expose(np.full((200, 200), L), rng=123).astype(np.float64)
    n = dn.size
    mean_e = fraction * s.full_well_e + s.dark_electrons
    mean_dn_expected = s.gain * mean_e + s.black_level_dn
    var_expected = float(s.noise_variance_dn(mean_dn_expected))
    # independent arithmetic for the predicted variance
    assert var_expected == pytest.approx(s.gain**2 * (mean_e + 4.0**2) + 1 / 12)
    # mean: within 5 standard errors (+ half a DN of rounding bias bound)
    assert abs(dn.mean() - mean_dn_expected) < 5 * math.sqrt(var_expected / n) + 0.05
    # variance: sample variance has relative sd sqrt(2/(n-1)) ~ 0.7 %; 5 % is ~7 sd
    assert dn.var(ddof=1) == pytest.approx(var_expected, rel=0.05)


def test_saturation_clips_at_max_dn_and_full_well():
    # gain maps the full well well below max DN: clipping happens at the full well
    s = make(gain_dn_per_e=0.1, full_well_e=20000.0, read_noise_e=0.0, black_level_dn=0)
    huge = np.full((50, 50), 1e6)
    dn = s.expose(huge, rng=0)
    assert np.all(dn == 2000)
    assert np.all(s.expose(huge, rng=0, noise=False) == 2000)
    # gain maps the full well above max DN: clipping happens at 2**bits - 1
    s = make(gain_dn_per_e=1.0, full_well_e=20000.0, bit_depth=12)
    assert np.all(s.expose(huge, rng=0) == 4095)
    assert np.all(s.expose(huge, rng=0, noise=False) == 4095)
    # astronomically bright input still saturates (no Poisson overflow)
    assert np.all(s.expose(np.full((2, 2), 1e30), rng=0) == 4095)


def test_same_seed_same_bytes_different_seed_differs():
    s = make()
    L = np.random.default_rng(7).uniform(0, 3, size=(64, 80))
    a = s.expose(L, rng=42)
    b = s.expose(L, rng=np.random.default_rng(42))
    c = s.expose(L, rng=43)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


def test_noise_false_is_deterministic_and_equals_rounded_mean():
    s = make()
    L = np.random.default_rng(3).uniform(0, 3, size=(16, 16))
    a = s.expose(L, rng=1, noise=False)
    b = s.expose(L, rng=2, noise=False)
    assert a.tobytes() == b.tobytes()
    expected = np.clip(np.rint(s.gain * np.minimum(s.mean_electrons(L), s.full_well_e)) + 16, 0, 4095)
    np.testing.assert_array_equal(a, expected.astype(np.uint16))


def test_dark_frame_mean():
    s = make(exposure_s=0.5, dark_current_e_per_s=2000.0, read_noise_e=2.0, black_level_dn=32,
             gain_dn_per_e=0.5)
    dn = s.expose(np.zeros((200, 200)), rng=5).astype(float)
    expected = 2000.0 * 0.5 * 0.5 + 32  # dark * t * gain + black
    sd = math.sqrt(float(s.noise_variance_dn(expected)) / dn.size)
    assert abs(dn.mean() - expected) < 5 * sd + 0.05


def test_inverse_of_mean_path():
    s = make(bit_depth=16, gain_dn_per_e=2.0, full_well_e=30000.0)
    L = np.linspace(0.1, 3.0, 30).reshape(5, 6)
    dn = s.expose(L, rng=0, noise=False)
    np.testing.assert_allclose(s.radiance_from_dn(dn), L, atol=0.5 / s.gain / s.electrons_per_radiance)
    np.testing.assert_allclose(s.electrons_from_dn(np.array([[16.0]])), 0.0)
