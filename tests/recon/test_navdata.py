import numpy as np
import pytest

from recon.navdata import (DvlStream, ImuStream, NavDataError, PressureStream, read_dvl_csv, read_imu_csv,
                           read_pressure_csv, write_dvl_csv, write_imu_csv, write_pressure_csv)


def test_csv_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    t = np.arange(40) / 400.0
    imu = ImuStream(t, rng.normal(size=(40, 3)), rng.normal(size=(40, 3)))
    back = read_imu_csv(write_imu_csv(tmp_path / "imu.csv", imu))
    np.testing.assert_array_equal(back.gyro_rad_s, imu.gyro_rad_s)
    np.testing.assert_array_equal(back.accel_m_s2, imu.accel_m_s2)
    np.testing.assert_allclose(back.t_s, t, atol=1e-9)

    valid = np.arange(10) % 3 != 0
    dvl = DvlStream(np.arange(10) / 12.0, rng.normal(size=(10, 3)), valid)
    assert np.all(np.isnan(dvl.velocity_D_m_s[~valid]))
    back = read_dvl_csv(write_dvl_csv(tmp_path / "dvl.csv", dvl))
    np.testing.assert_array_equal(back.valid, valid)
    np.testing.assert_array_equal(back.velocity_D_m_s[valid], dvl.velocity_D_m_s[valid])

    p = PressureStream(np.arange(5) / 60.0, 101325.0 + rng.normal(size=5))
    back = read_pressure_csv(write_pressure_csv(tmp_path / "p.csv", p))
    np.testing.assert_array_equal(back.pressure_pa, p.pressure_pa)


def test_streams_are_read_only_and_checked():
    imu = ImuStream(np.arange(3.0), np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError):
        imu.gyro_rad_s[0, 0] = 1.0
    with pytest.raises(NavDataError, match=r"imu.gyro_rad_s: expected shape \(3, 3\)"):
        ImuStream(np.arange(3.0), np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(NavDataError, match="increase strictly"):
        PressureStream([0.0, 0.0], [1.0, 2.0])
    with pytest.raises(NavDataError, match="non-finite value in a valid report"):
        DvlStream([0.0], [[np.nan, 0, 0]], [True])


def test_bad_csv(tmp_path):
    p = tmp_path / "imu.csv"
    p.write_text("t,a\n1,2\n")
    with pytest.raises(NavDataError, match="expected columns"):
        read_imu_csv(p)
    p.write_text("t_s,pressure_pa\n0,1\n1,x\n")
    with pytest.raises(NavDataError, match=r"imu.csv:3: not a number"):
        read_pressure_csv(p)


def test_pascal_law_against_hand_values():
    from recon.navdata import depth_from_pressure, pressure_from_depth
    # 10 m of sea water: 1025 * 9.81 * 10 = 100552.5 Pa above the surface pressure
    assert pressure_from_depth(10.0, 1025.0) == pytest.approx(101325.0 + 100552.5)
    assert depth_from_pressure(101325.0 + 100552.5, 1025.0) == pytest.approx(10.0)
