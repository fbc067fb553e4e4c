"""Pressure synthesis (bsl_sensors.pressure): Pascal's law by hand, the sensor's
lever arm, resolution, white-noise statistics, above the surface."""

import math

import numpy as np
import pytest

from bsl_sensors.pressure import PressureNoise, sensor_depth, synthesize_pressure
from recon.motion import RotationInPlaceTrajectory, StraightTrajectory
from recon.navdata import WATER_DENSITY_KG_M3
from recon.se3 import transform_from


def _down_run(z0=-0.5, dz=-2.0):
    T0 = np.eye(4)
    T0[2, 3] = z0
    return StraightTrajectory(T0, [0.0, 0.0, dz], 4.0)


def test_hand_values_fresh_and_sea():
    tr = _down_run()  # from 0.5 m to 2.5 m below a surface at z = 0
    t = np.array([0.0, 4.0])
    p = synthesize_pressure(tr, t, np.eye(4), 0.0, WATER_DENSITY_KG_M3["fresh"]).pressure_pa
    np.testing.assert_allclose(p, [101325 + 997 * 9.81 * 0.5, 101325 + 997 * 9.81 * 2.5], rtol=1e-14)
    np.testing.assert_allclose(p, [106215.285, 125776.425], rtol=1e-12)  # 997 * 9.81 = 9780.57 Pa/m
    sea = synthesize_pressure(tr, t, np.eye(4), 0.0, WATER_DENSITY_KG_M3["sea"]).pressure_pa
    np.testing.assert_allclose(sea, [101325 + 1025 * 9.81 * 0.5, 101325 + 1025 * 9.81 * 2.5], rtol=1e-14)
    # the surface height and the air pressure shift it
    p2 = synthesize_pressure(tr, t, np.eye(4), 1.0, 1000.0, surface_pa=100000.0).pressure_pa
    np.testing.assert_allclose(p2, [100000 + 1000 * 9.81 * 1.5, 100000 + 1000 * 9.81 * 3.5], rtol=1e-14)


def test_lever_arm_of_the_sensor():
    # rolling 180 deg about W x puts a sensor 0.3 m above the origin of L 0.3 m below it
    T0 = np.eye(4)
    T0[2, 3] = -1.0
    tr = RotationInPlaceTrajectory(T0, [1.0, 0.0, 0.0], math.pi, 2.0)
    T_L_P = transform_from(np.eye(3), [0.2, 0.0, 0.3])
    np.testing.assert_allclose(sensor_depth(tr, [0.0, 2.0], T_L_P, 0.0), [0.7, 1.3], atol=1e-12)


def test_above_the_surface_reads_air_pressure():
    tr = _down_run(z0=1.0, dz=-2.0)  # from 1 m above to 1 m below
    t = np.linspace(0, 4, 9)
    p = synthesize_pressure(tr, t, np.eye(4), 0.0, 997.0, surface_pa=101000.0).pressure_pa
    above = tr.pose(t)[:, 2, 3] >= 0
    assert above.any() and (~above).any()
    np.testing.assert_array_equal(p[above], 101000.0)
    assert np.all(p[~above] > 101000.0)


def test_resolution_and_noise_statistics():
    tr = _down_run(z0=-1.0, dz=-0.3)
    t = np.linspace(0, 4, 20001)
    exact = synthesize_pressure(tr, t, np.eye(4), 0.0, 997.0).pressure_pa
    q = synthesize_pressure(tr, t, np.eye(4), 0.0, 997.0, PressureNoise(sigma_pa=0.0, resolution_pa=20.0), 0)
    np.testing.assert_allclose(q.pressure_pa / 20.0, np.round(q.pressure_pa / 20.0), atol=1e-9)  # 0.2 mbar steps
    err = q.pressure_pa - exact
    assert np.abs(err).max() <= 10.0 + 1e-9  # round to nearest
    np.testing.assert_allclose(err.std(), 20.0 / math.sqrt(12), rtol=0.05)  # uniform quantisation error
    n = synthesize_pressure(tr, t, np.eye(4), 0.0, 997.0, PressureNoise(sigma_pa=15.0, resolution_pa=0.0), 1)
    r = n.pressure_pa - exact
    np.testing.assert_allclose(r.std(), 15.0, rtol=0.03)
    assert abs(r.mean()) < 4 * 15.0 / math.sqrt(t.size)
    # default: 20 Pa white noise and 20 Pa resolution; same seed, same bytes
    a = synthesize_pressure(tr, t, np.eye(4), 0.0, 997.0, PressureNoise(), 7).pressure_pa
    b = synthesize_pressure(tr, t, np.eye(4), 0.0, 997.0, PressureNoise(), 7).pressure_pa
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose((a - exact).std(), math.sqrt(20.0**2 + 20.0**2 / 12), rtol=0.05)


def test_bad_arguments():
    tr = _down_run()
    with pytest.raises(ValueError, match="rng"):
        synthesize_pressure(tr, [0.0], np.eye(4), 0.0, 997.0, PressureNoise())
    with pytest.raises(ValueError, match="density"):
        synthesize_pressure(tr, [0.0], np.eye(4), 0.0, -1.0)
    with pytest.raises(ValueError, match="sigma_pa"):
        PressureNoise(sigma_pa=float("nan"))
    with pytest.raises(ValueError, match="strictly"):
        synthesize_pressure(tr, [1.0, 0.5], np.eye(4), 0.0, 997.0)
