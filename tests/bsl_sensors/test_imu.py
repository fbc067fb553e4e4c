"""IMU synthesis against analytic cases (static, constant rate, lever arm), noise statistics, seeds."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bsl_sensors.imu import GRAVITY_W, ImuNoise, imu_timestamps, simulate_camera_poses, synthesize_imu
from recon.se3 import orthonormalize_rotation, transform_from
from recon.trajectory import SinusoidTrajectory, Trajectory, exciting_trajectory

# Paper Table II, T_L_I (IMU -> left camera) as printed (shared/reference/rov_scanner_parameters.yaml);
# the rotation is rounded to 4 digits, so re-orthonormalise it.
TABLE_II_T_L_I = np.array([
    [0.9959, -0.0885, 0.0195, 0.0312],
    [0.0163, -0.0364, -0.9992, 0.0530],
    [0.0891, 0.9954, -0.0348, -0.0479],
    [0.0, 0.0, 0.0, 1.0],
])


def table_ii_T_L_I():
    return transform_from(orthonormalize_rotation(TABLE_II_T_L_I[:3, :3]), TABLE_II_T_L_I[:3, 3])


T_L_I = table_ii_T_L_I()


def still(T_W_base):
    z = np.zeros((3, 1))
    return SinusoidTrajectory(T_W_base, z, z, z, z, z, z)


class SingleAxis(Trajectory):
    """Rotation theta(t) about a fixed axis of L (Cayley g = tan(theta / 2) axis), origin at rest."""

    def __init__(self, axis, theta, theta_d, theta_dd, R_W_ref=np.eye(3)):
        super().__init__(R_W_ref, -np.inf, np.inf)
        self.axis = np.asarray(axis, float) / np.linalg.norm(axis)
        self.th, self.thd, self.thdd = theta, theta_d, theta_dd

    def _evaluate(self, t):
        th, thd, thdd = self.th(t), self.thd(t), self.thdd(t)
        c2 = 1.0 / np.cos(th / 2) ** 2
        g = np.tan(th / 2)
        gd = 0.5 * c2 * thd
        gdd = 0.5 * c2 * thdd + 0.5 * c2 * g * thd**2
        z = np.zeros((t.size, 3))
        return g[:, None] * self.axis, gd[:, None] * self.axis, gdd[:, None] * self.axis, z, z, z


def test_static_gravity_only():
    R_W_L = Rotation.from_euler("xyz", [20, -35, 110], degrees=True).as_matrix()
    traj = still(transform_from(R_W_L, [0.3, -0.2, 1.0]))
    imu = synthesize_imu(traj, T_L_I, imu_timestamps(0.0, 1.0))
    R_W_I = R_W_L @ T_L_I[:3, :3]
    assert imu.t_s.size == 401 and imu.rate_hz == pytest.approx(400.0)
    np.testing.assert_allclose(imu.gyro_rad_s, 0.0, atol=1e-15)
    np.testing.assert_allclose(imu.accel_m_s2, np.broadcast_to(R_W_I.T @ [0, 0, 9.81], (401, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(imu.accel_m_s2, axis=1), 9.81, atol=1e-12)
    # a level IMU (I = W) reads +g up, whatever the lever arm
    traj_level = still(np.eye(4))
    imu_level = synthesize_imu(traj_level, transform_from(np.eye(3), [0.1, 0.2, 0.3]), np.array([0.0, 0.1]))
    np.testing.assert_allclose(imu_level.accel_m_s2, [[0, 0, 9.81]] * 2, atol=1e-15)


def test_constant_rotation_centripetal():
    w = 2.0  # rad/s about L z = W z (up); L's origin at rest
    traj = SingleAxis([0, 0, 1], lambda t: w * t, lambda t: w + 0 * t, lambda t: 0 * t)
    t = np.linspace(0.0, 1.4, 50)  # below a half-turn
    imu = synthesize_imu(traj, T_L_I, t)
    r = T_L_I[:3, 3]
    R_I_L = T_L_I[:3, :3].T
    np.testing.assert_allclose(imu.gyro_rad_s, np.broadcast_to(R_I_L @ [0, 0, w], (50, 3)), atol=1e-12)
    f_L = np.array([-w**2 * r[0], -w**2 * r[1], 9.81])  # centripetal towards the axis + gravity reaction
    np.testing.assert_allclose(imu.accel_m_s2, np.broadcast_to(R_I_L @ f_L, (50, 3)), atol=1e-12)


def test_lever_arm_with_angular_acceleration():
    A, f = 0.6, 0.8
    om = 2 * np.pi * f
    traj = SingleAxis([1, 0, 0], lambda t: A * np.sin(om * t), lambda t: A * om * np.cos(om * t),
                      lambda t: -A * om**2 * np.sin(om * t))
    t = np.linspace(0.0, 2.0, 81)
    imu = synthesize_imu(traj, T_L_I, t)
    r = T_L_I[:3, 3]
    th, thd, thdd = A * np.sin(om * t), A * om * np.cos(om * t), -A * om**2 * np.sin(om * t)
    ex = np.array([1.0, 0, 0])
    tangential = thdd[:, None] * np.cross(ex, r)
    centripetal = -thd[:, None] ** 2 * np.array([0.0, r[1], r[2]])
    grav_L = np.stack([np.zeros_like(th), 9.81 * np.sin(th), 9.81 * np.cos(th)], axis=1)  # Rx(th)^T (0, 0, g)
    np.testing.assert_allclose(imu.accel_m_s2, (tangential + centripetal + grav_L) @ T_L_I[:3, :3], atol=1e-12)
    np.testing.assert_allclose(imu.gyro_rad_s, (thd[:, None] * ex) @ T_L_I[:3, :3], atol=1e-12)


def test_specific_force_against_twice_differentiated_imu_position():
    traj = exciting_trajectory(5.0, seed=11)
    t = np.linspace(0.5, 4.5, 23)
    imu = synthesize_imu(traj, T_L_I, t)
    h = 1e-4

    def p_I(tt):
        T = traj.pose(tt)
        return T[:, :3, 3] + T[:, :3, :3] @ T_L_I[:3, 3]

    a_I = (p_I(t + h) - 2 * p_I(t) + p_I(t - h)) / h**2
    R_W_I = traj.pose(t)[:, :3, :3] @ T_L_I[:3, :3]
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R_W_I, imu.accel_m_s2) + GRAVITY_W, a_I, atol=1e-5)


def test_time_offset_shifts_the_motion():
    traj = exciting_trajectory(5.0, seed=12)
    t = imu_timestamps(1.0, 3.0)
    td = 0.0123
    shifted = synthesize_imu(traj, T_L_I, t, time_offset_s=td)
    ref = synthesize_imu(traj, T_L_I, t - td)
    np.testing.assert_array_equal(shifted.gyro_rad_s, ref.gyro_rad_s)
    np.testing.assert_array_equal(shifted.accel_m_s2, ref.accel_m_s2)
    assert shifted.time_offset_s == td


def allan_deviation(x, m):
    """Non-overlapping Allan deviation of a rate signal for clusters of m samples (per column)."""
    n = (len(x) // m) * m
    means = x[:n].reshape(-1, m, x.shape[1]).mean(axis=1)
    return np.sqrt(0.5 * np.mean(np.diff(means, axis=0) ** 2, axis=0))


def test_white_noise_statistics():
    noise = ImuNoise(gyro_random_walk=0.0, accel_random_walk=0.0)
    t = imu_timestamps(0.0, 100.0)  # 40001 samples
    imu = synthesize_imu(still(np.eye(4)), np.eye(4), t, noise=noise, seed=1,
                         initial_bias_gyro=[0.01, -0.02, 0.03])
    eg = imu.gyro_rad_s - imu.gyro_true_rad_s - imu.bias_gyro
    ea = imu.accel_m_s2 - imu.accel_true_m_s2 - imu.bias_accel
    np.testing.assert_allclose(eg.std(axis=0), noise.gyro_noise_density * math.sqrt(400), rtol=0.03)
    np.testing.assert_allclose(ea.std(axis=0), noise.accel_noise_density * math.sqrt(400), rtol=0.03)
    np.testing.assert_allclose(imu.bias_gyro, np.broadcast_to([0.01, -0.02, 0.03], (t.size, 3)))
    # Allan deviation of the white noise at tau = 0.1 s: sigma_c / sqrt(tau)
    np.testing.assert_allclose(allan_deviation(imu.gyro_rad_s, 40), noise.gyro_noise_density / math.sqrt(0.1),
                               rtol=0.08)


def test_bias_random_walk_statistics():
    noise = ImuNoise(gyro_noise_density=0.0, accel_noise_density=0.0)
    t = imu_timestamps(0.0, 100.0)
    imu = synthesize_imu(still(np.eye(4)), np.eye(4), t, noise=noise, seed=2)
    tau_n = 400  # 1 s
    for meas, true, sig in ((imu.gyro_rad_s, imu.gyro_true_rad_s, noise.gyro_random_walk),
                            (imu.accel_m_s2, imu.accel_true_m_s2, noise.accel_random_walk)):
        d = meas[tau_n::tau_n] - meas[:-tau_n:tau_n] - (true[tau_n::tau_n] - true[:-tau_n:tau_n])
        # increments over 1 s: variance sigma_rw^2 * 1 s (300 samples -> ~8 % std error on the std)
        np.testing.assert_allclose(np.sqrt(np.mean(d**2)), sig, rtol=0.15)
    assert np.all(imu.bias_gyro[0] == 0)


def test_seeds():
    traj = exciting_trajectory(2.0, seed=0)
    t = imu_timestamps(0.0, 2.0)
    a = synthesize_imu(traj, T_L_I, t, noise=ImuNoise(), seed=5)
    b = synthesize_imu(traj, T_L_I, t, noise=ImuNoise(), seed=np.random.default_rng(5))
    c = synthesize_imu(traj, T_L_I, t, noise=ImuNoise(), seed=6)
    assert a.gyro_rad_s.tobytes() == b.gyro_rad_s.tobytes() and a.accel_m_s2.tobytes() == b.accel_m_s2.tobytes()
    assert not np.array_equal(a.gyro_rad_s, c.gyro_rad_s)
    with pytest.raises(TypeError, match="seed"):
        synthesize_imu(traj, T_L_I, t, noise=ImuNoise())
    with pytest.raises(ValueError):
        a.gyro_rad_s[0, 0] = 1.0


def test_bad_input():
    traj = still(np.eye(4))
    with pytest.raises(ValueError, match="strictly increasing"):
        synthesize_imu(traj, T_L_I, [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="T_L_I"):
        synthesize_imu(traj, np.diag([1.0, 1.0, -1.0, 1.0]), [0.0, 1.0])
    with pytest.raises(ValueError, match="ImuNoise.gyro_noise_density"):
        ImuNoise(gyro_noise_density=-1.0)
    with pytest.raises(ValueError, match="gravity_W"):
        synthesize_imu(traj, T_L_I, [0.0, 1.0], gravity_W=[0, 9.81])


def test_simulated_camera_poses():
    traj = exciting_trajectory(10.0, seed=3)
    t = np.arange(0.0, 10.0, 0.005)
    exact = simulate_camera_poses(traj, t, sigma_position_m=0.0, sigma_rotation_rad=0.0)
    np.testing.assert_array_equal(exact, traj.pose(t))
    T = simulate_camera_poses(traj, t, seed=4)
    dp = T[:, :3, 3] - exact[:, :3, 3]
    np.testing.assert_allclose(dp.std(axis=0), 1e-4, rtol=0.1)
    rv = Rotation.from_matrix(np.swapaxes(exact[:, :3, :3], 1, 2) @ T[:, :3, :3]).as_rotvec()
    np.testing.assert_allclose(rv.std(axis=0), math.radians(0.01), rtol=0.1)
    np.testing.assert_array_equal(simulate_camera_poses(traj, t, seed=4), T)
