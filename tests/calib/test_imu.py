"""Camera-IMU calibration on synthetic data with exact ground truth (Table II T_L_I, known offset and biases)."""
import math
from functools import lru_cache

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bsl_sensors.imu import GRAVITY_W, ImuNoise, imu_timestamps, simulate_camera_poses, synthesize_imu
from calib.errors import CalibrationError
from calib.imu import _camera_model, _imu_model, calibrate_camera_imu
from recon.se3 import orthonormalize_rotation, transform_from
from recon.trajectory import SinusoidTrajectory, exciting_trajectory

# Paper Table II, T_L_I (IMU -> left camera) as printed; re-orthonormalised.
TABLE_II_T_L_I = np.array([
    [0.9959, -0.0885, 0.0195, 0.0312],
    [0.0163, -0.0364, -0.9992, 0.0530],
    [0.0891, 0.9954, -0.0348, -0.0479],
    [0.0, 0.0, 0.0, 1.0],
])
T_L_I = transform_from(orthonormalize_rotation(TABLE_II_T_L_I[:3, :3]), TABLE_II_T_L_I[:3, 3])
TD = 0.0123  # t_imu = t_cam + TD
BG = np.array([0.002, -0.001, 0.003])
BA = np.array([0.05, -0.03, 0.02])
NOISE = ImuNoise()
DURATION = 15.0
CAM_RATE = 20.0


@lru_cache(maxsize=None)
def dataset(noisy: bool, seed: int = 0):
    traj = exciting_trajectory(DURATION + 1.0, seed=seed)
    t_cam = np.arange(0.5, DURATION + 0.5, 1.0 / CAM_RATE)
    t_imu = imu_timestamps(0.3, DURATION + 0.7)
    kw = dict(time_offset_s=TD, initial_bias_gyro=BG, initial_bias_accel=BA)
    if noisy:
        imu = synthesize_imu(traj, T_L_I, t_imu, noise=NOISE, seed=seed + 100, **kw)
        T_W_L = simulate_camera_poses(traj, t_cam, seed=seed + 200)
    else:
        imu = synthesize_imu(traj, T_L_I, t_imu, **kw)
        T_W_L = traj.pose(t_cam)
    return traj, t_cam, T_W_L, imu


def calibrate(t_cam, T_W_L, imu, **kw):
    return calibrate_camera_imu(t_cam, T_W_L, imu.t_s, imu.gyro_rad_s, imu.accel_m_s2,
                                gyro_noise_density=NOISE.gyro_noise_density,
                                accel_noise_density=NOISE.accel_noise_density, **kw)


def errors(res):
    rot_deg = math.degrees(Rotation.from_matrix(res.T_L_I[:3, :3].T @ T_L_I[:3, :3]).magnitude())
    trans_mm = 1e3 * np.linalg.norm(res.T_L_I[:3, 3] - T_L_I[:3, 3])
    td_ms = 1e3 * abs(res.time_offset_s - TD)
    return rot_deg, trans_mm, td_ms


@lru_cache(maxsize=None)
def result(noisy: bool):
    _, t_cam, T_W_L, imu = dataset(noisy)
    return calibrate(t_cam, T_W_L, imu)


def test_measurement_models_match_the_simulator():
    """The CasADi IMU/camera models, fed the true state and parameters, reproduce bsl_sensors.imu exactly."""
    traj, t_cam, T_W_L, imu = dataset(False)
    idx = np.arange(0, imu.t_s.size, 97)
    t = imu.t_s[idx] - TD
    g, gd, gdd, _, _, a = traj._evaluate(t)
    R_L_I0 = T_L_I[:3, :3] @ Rotation.from_rotvec([0.01, -0.02, 0.015]).as_matrix()  # dR corrects it back
    dR = -np.array([0.01, -0.02, 0.015])
    dR_cay = np.tan(np.linalg.norm(dR) / 2) * dR / np.linalg.norm(dR)
    d0 = np.array([0.1, 0.0, -1.0]) / np.linalg.norm([0.1, 0.0, -1.0])
    E = np.linalg.svd(d0[None])[2][1:].T
    u = E.T @ np.array([0.0, 0.0, -1.0]) / (d0 @ [0, 0, -1.0])  # d0 + E u is parallel to -z
    imu_res, _ = _imu_model(R_L_I0, traj.R_W_ref, d0, E, 9.81, 1.0, 1.0)
    theta = np.r_[dR_cay, T_L_I[:3, 3], BG, BA, u]
    for j, i in enumerate(idx):
        meas = np.r_[imu.gyro_rad_s[i], imu.accel_m_s2[i]]
        r = np.array(imu_res(np.r_[g[j], gd[j], gdd[j], a[j]], theta, meas)).ravel()
        np.testing.assert_allclose(r, 0.0, atol=1e-12)
    cam_res, _ = _camera_model(1.0, 1.0)
    gc, _, _, p, _, _ = traj._evaluate(t_cam[:5])
    for j in range(5):
        A = T_W_L[j, :3, :3].T @ traj.R_W_ref
        r = np.array(cam_res(np.r_[p[j], gc[j]], A, T_W_L[j, :3, 3])).ravel()
        np.testing.assert_allclose(r, 0.0, atol=1e-13)
    assert np.allclose(imu.gravity_W, GRAVITY_W)


def test_noise_free_recovers_truth():
    res = result(False)
    rot_deg, trans_mm, td_ms = errors(res)
    assert res.converged, res.solver_status
    assert rot_deg < 1e-3 and trans_mm < 0.1 and td_ms < 0.05, (rot_deg, trans_mm, td_ms)
    np.testing.assert_allclose(res.gyro_bias, BG, atol=1e-6)
    np.testing.assert_allclose(res.accel_bias, BA, atol=1e-4)
    np.testing.assert_allclose(res.gravity_W, GRAVITY_W, atol=1e-5)
    assert res.rms_position_m < 1e-6 and res.rms_rotation_rad < 1e-5
    # the closed-form initialisation alone is already close
    init_rot = math.degrees(Rotation.from_matrix(res.initial_T_L_I[:3, :3].T @ T_L_I[:3, :3]).magnitude())
    assert init_rot < 0.5 and abs(res.initial_time_offset_s - TD) < 2e-3
    assert res.n_imu > 0.9 * DURATION * 400 and res.n_camera > 0.9 * DURATION * CAM_RATE
    assert res.excitation_rad_s.shape == (3,) and res.excitation_rad_s[2] > 0.2


def test_default_noise_within_bounds():
    res = result(True)
    rot_deg, trans_mm, td_ms = errors(res)
    assert res.converged, res.solver_status
    assert rot_deg <= 0.1 and trans_mm <= 2.0 and td_ms <= 0.5, (rot_deg, trans_mm, td_ms)
    # residuals at the noise level: sigma_c sqrt(rate) for the IMU, the simulated PnP noise for the poses
    assert res.rms_gyro_rad_s == pytest.approx(NOISE.gyro_noise_density * 20.0, rel=0.1)
    assert res.rms_accel_m_s2 == pytest.approx(NOISE.accel_noise_density * 20.0, rel=0.1)
    assert res.rms_position_m < 1.5e-4 and res.rms_rotation_rad < math.radians(0.03)
    np.testing.assert_allclose(res.gyro_bias, BG, atol=2e-4)
    np.testing.assert_allclose(res.gravity_W, GRAVITY_W, atol=0.02)


def _still_rotation(A):
    F, P = np.full((3, 1), 0.5), np.zeros((3, 1))
    return SinusoidTrajectory(np.eye(4), A, F, P, np.full((3, 1), 0.1), F, P, 0.0, 12.0)


@pytest.mark.parametrize("A, match", [
    (np.zeros((3, 1)), "no motion excitation: camera rotation rate RMS"),
    (np.array([[0.2], [0.0], [0.0]]), "no motion excitation: rotation about fewer than 2 axes"),
])
def test_no_excitation(A, match):
    traj = _still_rotation(A)
    t_cam = np.arange(0.5, 10.5, 0.05)
    imu = synthesize_imu(traj, T_L_I, imu_timestamps(0.3, 10.7), noise=NOISE, seed=1)
    with pytest.raises(CalibrationError, match=match) as e:
        calibrate(t_cam, traj.pose(t_cam), imu)
    assert "\n" not in str(e.value)


def test_bad_input():
    _, t_cam, T_W_L, imu = dataset(False)
    with pytest.raises(CalibrationError, match=r"sequence too short: 1\.95 s of overlapping"):
        sel = t_cam < 2.5
        calibrate(t_cam[sel], T_W_L[sel], imu)
    with pytest.raises(CalibrationError, match="sequence too short: 10 camera poses"):
        calibrate(t_cam[:10], T_W_L[:10], imu)
    with pytest.raises(CalibrationError, match="not g"):
        calibrate_camera_imu(t_cam, T_W_L, imu.t_s, imu.gyro_rad_s, imu.accel_m_s2 / 9.81,
                             gyro_noise_density=1e-4, accel_noise_density=1e-3)
    with pytest.raises(CalibrationError, match=r"gyro_rad_s: expected shape"):
        calibrate_camera_imu(t_cam, T_W_L, imu.t_s, imu.gyro_rad_s[:-1], imu.accel_m_s2,
                             gyro_noise_density=1e-4, accel_noise_density=1e-3)
    with pytest.raises(CalibrationError, match="strictly increasing"):
        calibrate(t_cam[::-1], T_W_L, imu)
    with pytest.raises(CalibrationError, match="gyro_noise_density"):
        calibrate_camera_imu(t_cam, T_W_L, imu.t_s, imu.gyro_rad_s, imu.accel_m_s2,
                             gyro_noise_density=0.0, accel_noise_density=1e-3)
    T_bad = T_W_L.copy()
    T_bad[5, :3, :3] *= 1.1
    with pytest.raises(CalibrationError, match=r"T_W_L\[5\]"):
        calibrate(t_cam, T_bad, imu)
