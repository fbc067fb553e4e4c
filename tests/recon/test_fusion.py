"""Multi-rate fusion (recon.fusion) against analytic trajectories and synthesised sensors.

Ground truth: the trajectory's exact state (recon.trajectory); sensors from the
simulator (bsl_sensors.imu / dvl / pressure), which model the lever arms
independently of the estimator.
"""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bsl_sensors.dvl import DvlNoise, synthesize_dvl
from bsl_sensors.imu import ImuNoise, imu_timestamps, synthesize_imu
from bsl_sensors.pressure import PressureNoise, synthesize_pressure
from recon.fusion import MODES, FusionConfig, FusionError, InitialState, NavExtrinsics, fuse
from recon.navdata import DvlStream, ImuStream, NavStreams, PressureStream
from recon.se3 import exp_so3
from recon.strapdown import interval_weights, strapdown
from tests.recon.fusion_cases import EXT, T_L_D, T_L_I, nav_streams, rov_trajectory, true_initial


def _errors(T_est, T_true):
    dp = np.linalg.norm(T_est[:, :3, 3] - T_true[:, :3, 3], axis=1)
    dR = np.swapaxes(T_est[:, :3, :3], 1, 2) @ T_true[:, :3, :3]
    ang = np.degrees(np.arccos(np.clip((np.trace(dR, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)))
    return dp, ang


# ----------------------------------------------------------------------------- kernels


def test_exp_so3_matches_scipy_including_tiny_angles():
    rng = np.random.default_rng(0)
    v = np.vstack([rng.normal(size=(20, 3)), 1e-9 * rng.normal(size=(5, 3)), np.zeros((1, 3))])
    np.testing.assert_allclose(exp_so3(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-14)


def test_interval_weights_are_adams_moulton_and_exact_for_cubics():
    t = np.array([[0.0, 1.0, 2.0, 3.0]])
    np.testing.assert_allclose(interval_weights(t, [2.0], [3.0]), [[1 / 24, -5 / 24, 19 / 24, 9 / 24]], atol=1e-14)
    rng = np.random.default_rng(1)
    nodes = np.sort(rng.uniform(0, 1, (6, 4)), axis=1)
    a, b = nodes[:, 2], nodes[:, 3]
    c = rng.normal(size=4)
    y = np.polyval(c, nodes)
    exact = np.polyval(np.polyint(c), b) - np.polyval(np.polyint(c), a)
    np.testing.assert_allclose((interval_weights(nodes, a, b) * y).sum(1), exact, rtol=1e-10)


def test_strapdown_constant_rate_and_force_against_closed_form():
    # body turning at a constant rate w with a constant specific force f in the body frame:
    # R(t) = R0 Exp(w t); v(t) = v0 + g t + R0 int_0^t Exp(w s) ds f (closed form below)
    w = np.array([0.3, -0.2, 0.5])
    f = np.array([0.4, 0.1, 9.81])
    g = np.array([0.0, 0.0, -9.81])
    t = np.linspace(0.0, 4.0, 1601)
    R, p, v, _ = strapdown(t, np.tile(w, (t.size, 1)), np.tile(f, (t.size, 1)), np.eye(3), np.zeros(3), np.zeros(3), g)
    np.testing.assert_allclose(R[-1], Rotation.from_rotvec(w * 4.0).as_matrix(), atol=1e-12)
    th = np.linalg.norm(w)
    K = np.cross(np.eye(3), w / th)  # [axis]x: row i is e_i x axis
    T = 4.0
    int_R = T * np.eye(3) + (1 - math.cos(th * T)) / th * K + (T - math.sin(th * T) / th) * K @ K
    int2_R = T ** 2 / 2 * np.eye(3) + (T / th - math.sin(th * T) / th ** 2) * K + \
        (T ** 2 / 2 - (1 - math.cos(th * T)) / th ** 2) * K @ K
    err = [np.abs(v[-1] - g * T - int_R @ f).max(), np.abs(p[-1] - g * T ** 2 / 2 - int2_R @ f).max()]
    assert max(err) < 1e-5
    # second order in the step: half the step, a quarter of the error
    t2 = np.linspace(0.0, 4.0, 3201)
    _, p2, v2, _ = strapdown(t2, np.tile(w, (t2.size, 1)), np.tile(f, (t2.size, 1)), np.eye(3), np.zeros(3),
                             np.zeros(3), g)
    err2 = [np.abs(v2[-1] - g * T - int_R @ f).max(), np.abs(p2[-1] - g * T ** 2 / 2 - int2_R @ f).max()]
    np.testing.assert_allclose(np.array(err) / np.array(err2), 4.0, rtol=0.05)


def test_strapdown_rotation_is_fourth_order_with_the_coning_term():
    # a rate linear in time with a turning direction (coning): the sampled rate is exactly linear
    # between samples, so the only error is the integrator's; fourth order: half the step, 1/16 the error
    w0, w1 = np.array([0.8, -0.3, 0.2]), np.array([-0.5, 0.9, 0.4])

    def R_end(n):
        t = np.linspace(0.0, 2.0, n + 1)
        w = w0 + np.outer(t, w1)
        return strapdown(t, w, np.zeros_like(w), np.eye(3), np.zeros(3), np.zeros(3))[0][-1]

    ref = R_end(4096)
    err = [np.linalg.norm(Rotation.from_matrix(R_end(n) @ ref.T).as_rotvec()) for n in (64, 128)]
    assert err[0] / err[1] > 12.0, err
    assert err[0] < 1e-7


def test_mf_mapping_takes_position_from_the_dvl_velocity():
    """Within the first EKF epoch (no update yet) an unknown accelerometer bias drives the HF
    mapping off; once DVL reports arrive the MF position follows the DVL velocity instead."""
    traj = rov_trajectory(4, 2.0)
    streams = nav_streams(traj, 2.0, bias_accel=(0.4, -0.3, 0.2))
    q = np.arange(0.0, 0.25, 1.0 / 40.0)
    late = q > 2.0 / 12.0  # after the second DVL report
    err = {}
    for mode in ("imu_only", "fusion"):
        res = fuse(streams, EXT, true_initial(traj), q, FusionConfig(mode=mode))
        err[mode] = _errors(res.T_W_L, traj.pose(q))[0]
    np.testing.assert_allclose(err["fusion"][q < 1.0 / 12.0], err["imu_only"][q < 1.0 / 12.0], atol=1e-9)
    assert err["imu_only"][late].min() > 5e-3
    assert np.all(err["fusion"][late] < 0.2 * err["imu_only"][late]), err


def test_error_state_transition_matches_finite_differences():
    from recon.fusion import _cumulative_jacobians, _phi
    traj = rov_trajectory(3, 1.0)
    t = imu_timestamps(0.0, 0.25, 400.0)
    d = synthesize_imu(traj, T_L_I, t)
    y = np.hstack([d.gyro_rad_s, d.accel_m_s2])
    g = np.array([0.0, 0.0, -9.81])
    R0 = traj.pose(0.0)[:3, :3] @ T_L_I[:3, :3]
    p0, v0 = np.array([0.1, 0.2, -1.0]), np.array([0.05, -0.02, 0.01])

    def run(dx):
        R, p, v, _ = strapdown(t, y[:, :3] - dx[9:12], y[:, 3:] - dx[12:15], exp_so3(dx[6:9]) @ R0,
                               p0 + dx[:3], v0 + dx[3:6], g)
        return R, p, v

    R, p, v = run(np.zeros(15))
    _, _, _, a_sf = strapdown(t, y[:, :3], y[:, 3:], R0, p0, v0, g)
    ix = np.array([t.size // 3, t.size - 1])
    dt = t[ix]
    Phi = _phi(dt, v[ix] - v0 - np.outer(dt, g), p[ix] - p0 - np.outer(dt, v0) - np.outer(dt ** 2 / 2, g),
               *_cumulative_jacobians(t, R, a_sf, ix))
    eps = np.r_[np.full(3, 1e-4), np.full(3, 1e-4), np.full(3, 1e-5), np.full(3, 1e-5), np.full(3, 1e-4)]
    for j in range(15):
        dx = np.zeros(15)
        dx[j] = eps[j]
        Rp, pp, vp = run(dx)
        Rm, pm, vm = run(-dx)
        for n, k in enumerate(ix):
            col = np.r_[(pp[k] - pm[k]), (vp[k] - vm[k]),
                        Rotation.from_matrix(Rp[k] @ Rm[k].T).as_rotvec(), 2 * dx[9:]] / (2 * eps[j])
            np.testing.assert_allclose(Phi[n, :, j], col, atol=2e-4 * max(1.0, np.abs(col).max()), err_msg=f"col {j}")


# ----------------------------------------------------------------------------- acceptance: noise-free


@pytest.fixture(scope="module")
def noise_free():
    traj = rov_trajectory(1, 10.0)
    # nothing aligned: IMU, DVL and query clocks are offset from each other
    streams = nav_streams(traj, 10.0, imu_t0=-0.0407, dvl_t0=0.0031)
    q = 0.0113 + np.arange(0.0, 9.98, 1.0 / 40.0)
    return traj, streams, q


@pytest.mark.parametrize("mode", MODES)
def test_noise_free_every_mode_reproduces_the_truth(noise_free, mode):
    traj, streams, q = noise_free
    res = fuse(streams, EXT, true_initial(traj), q, FusionConfig(mode=mode))
    dp, ang = _errors(res.state_T_W_L, traj.pose(res.state_t_s))
    assert dp.max() < 1e-3 and ang.max() < 0.01, (dp.max(), ang.max())
    assert np.abs(res.state_velocity_W_m_s - traj.velocity_world(res.state_t_s)).max() < 1e-3
    if mode == "dead_reckoning":
        # a pose only at each DVL report; queries take the last one
        assert np.array_equal(res.state_t_s[1:], streams.dvl.t_s[streams.dvl.t_s <= streams.imu.t_s[-1]])
        last = np.searchsorted(res.state_t_s, q, side="right") - 1
        np.testing.assert_array_equal(res.T_W_L, res.state_T_W_L[last])
        # which leaves the queries up to one DVL period behind: cm-class errors while moving
        assert _errors(res.T_W_L, traj.pose(q))[0].max() > 5e-3
    else:
        dq, aq = _errors(res.T_W_L, traj.pose(q))
        assert dq.max() < 1e-3 and aq.max() < 0.01, (dq.max(), aq.max())
        assert res.state_t_s.size == np.count_nonzero(streams.imu.t_s >= 0.0)


def test_dead_reckoning_bridges_dvl_dropouts(noise_free):
    traj, _, q = noise_free
    streams = nav_streams(traj, 10.0, dvl_valid=lambda t: (t < 3.0) | (t > 3.4))
    res = fuse(streams, EXT, true_initial(traj), q, FusionConfig(mode="dead_reckoning"))
    assert not np.any((res.state_t_s > 3.0) & (res.state_t_s < 3.4))
    dp, ang = _errors(res.state_T_W_L, traj.pose(res.state_t_s))
    assert dp.max() < 1e-3 and ang.max() < 0.01
    fus = fuse(streams, EXT, true_initial(traj), q, FusionConfig(mode="fusion"))
    assert _errors(fus.T_W_L, traj.pose(q))[0].max() < 1e-3


def test_estimates_are_causal(noise_free):
    """A query's pose does not change when every sample after it is removed."""
    traj, _, q = noise_free
    rng = np.random.default_rng(5)
    full = nav_streams(traj, 10.0, rng=rng, imu_noise=ImuNoise(), dvl_noise=DvlNoise(), pressure_noise=PressureNoise())
    t_cut = 6.1
    imu, dvl, pr = full.imu, full.dvl, full.pressure
    k = np.searchsorted(imu.t_s, t_cut) + 1  # up to the first IMU sample at or after t_cut
    cut = NavStreams(imu=ImuStream(imu.t_s[:k], imu.gyro_rad_s[:k], imu.accel_m_s2[:k]),
                     dvl=DvlStream(dvl.t_s[dvl.t_s <= t_cut], dvl.velocity_D_m_s[dvl.t_s <= t_cut],
                                   dvl.valid[dvl.t_s <= t_cut]),
                     pressure=PressureStream(pr.t_s[pr.t_s <= t_cut], pr.pressure_pa[pr.t_s <= t_cut]))
    qc = q[q <= t_cut]
    for mode in MODES:
        a = fuse(full, EXT, true_initial(traj), q, FusionConfig(mode=mode)).T_W_L[:qc.size]
        b = fuse(cut, EXT, true_initial(traj), qc, FusionConfig(mode=mode)).T_W_L
        np.testing.assert_allclose(a, b, atol=1e-9, err_msg=mode)


# ----------------------------------------------------------------------------- acceptance: realistic noise


@pytest.fixture(scope="module")
def noisy_runs():
    """Per seed and mode: per-axis RMSE (m) at the 40 Hz queries over 12 s."""
    out = []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        traj = rov_trajectory(100 + seed, 12.0)
        streams = nav_streams(traj, 12.0, rng=rng, imu_noise=ImuNoise(), dvl_noise=DvlNoise(velocity_sigma_m_s=0.01),
                           pressure_noise=PressureNoise(), bias_gyro=rng.normal(0, 2e-3, 3),
                           bias_accel=rng.normal(0, 0.03, 3))
        q = np.arange(0.0, 12.0, 1.0 / 40.0)
        truth = traj.pose(q)[:, :3, 3]
        rmse = {}
        for mode in MODES:
            res = fuse(streams, EXT, true_initial(traj), q, FusionConfig(mode=mode, dvl_sigma_m_s=0.01))
            rmse[mode] = np.sqrt(np.mean((res.T_W_L[:, :3, 3] - truth) ** 2, axis=0))
        out.append(rmse)
    return out


def test_imu_only_is_far_worse_than_fusion(noisy_runs):
    for rmse in noisy_runs:
        assert np.linalg.norm(rmse["imu_only"]) > 20 * np.linalg.norm(rmse["fusion"]), rmse
        assert np.linalg.norm(rmse["fusion"]) < 0.02


def test_pressure_removes_most_of_the_z_drift(noisy_runs):
    for rmse in noisy_runs:
        assert rmse["fusion"][2] <= 0.5 * rmse["dead_reckoning"][2], rmse
        assert rmse["fusion_no_pressure"][2] > 1.5 * rmse["fusion"][2], rmse
        assert rmse["fusion"][2] < 3e-3


# ----------------------------------------------------------------------------- EKF consistency


def test_ekf_is_consistent_and_finds_constant_biases():
    """Constant turn-on biases, white IMU noise: NEES of the 15-d error near 15, biases found within 3 sigma."""
    nees = []
    for seed in range(2):
        rng = np.random.default_rng(seed)
        traj = rov_trajectory(200 + seed, 20.0)
        bg, ba = rng.normal(0, 2e-3, 3), rng.normal(0, 0.05, 3)
        streams = nav_streams(traj, 20.0, rng=rng, imu_noise=ImuNoise(gyro_random_walk=0.0, accel_random_walk=0.0),
                           dvl_noise=DvlNoise(velocity_sigma_m_s=0.01, scale_factor_sigma=0.0),
                           pressure_noise=PressureNoise(), bias_gyro=bg, bias_accel=ba)
        cfg = FusionConfig(dvl_sigma_m_s=0.01, gyro_random_walk=1e-7, accel_random_walk=1e-5,
                           sigma_bias_gyro_rad_s=2e-3, sigma_bias_accel_m_s2=0.05)
        res = fuse(streams, EXT, true_initial(traj), np.array([0.0]), cfg)
        st = traj.state(res.epoch_t_s)
        T_W_I = st.T_W_L @ T_L_I
        v_I = st.v_W + np.einsum("nij,nj->ni", st.T_W_L[:, :3, :3],
                                            np.cross(st.omega_L, T_L_I[:3, 3]))
        R_err = T_W_I[:, :3, :3] @ np.swapaxes(res.epoch_T_W_I[:, :3, :3], 1, 2)  # R = Exp(dtheta) R^
        e = np.hstack([T_W_I[:, :3, 3] - res.epoch_T_W_I[:, :3, 3], v_I - res.epoch_velocity_W_I_m_s,
                       Rotation.from_matrix(R_err).as_rotvec(),
                       bg - res.epoch_bias_gyro_rad_s, ba - res.epoch_bias_accel_m_s2])
        nees.append(np.einsum("ni,ni->n", e, np.linalg.solve(res.epoch_covariance, e[..., None])[..., 0]))
        sig = np.sqrt(np.diag(res.epoch_covariance[-1]))
        assert np.all(np.abs(e[-1][12:15]) < 3 * sig[12:15]) and np.all(np.abs(e[-1][9:12]) < 3 * sig[9:12])
        # the biases are learnt: errors well below the prior sigmas (0.05 m/s^2, 2e-3 rad/s per axis)
        assert np.linalg.norm(e[-1][12:15]) < 0.01 and np.all(sig[12:15] < 0.2 * 0.05)
        # gyro: I's x and z axes lie near W's horizontal (tilt, seen through gravity in the DVL
        # velocity); I's y axis is near W's vertical: a yaw rate bias, seen only as the +-15 deg
        # motion tilts it, and the filter knows it is the least certain
        assert np.all(np.abs(e[-1][[9, 11]]) < 3e-4) and np.all(sig[[9, 11]] < 0.25 * 2e-3)
        assert sig[10] > 3 * sig[[9, 11]].max()
    mean_nees = np.concatenate(nees).mean()
    assert 0.5 * 15 < mean_nees < 2 * 15, mean_nees


# ----------------------------------------------------------------------------- bad input


def test_bad_input_is_a_clear_error(noise_free):
    traj, streams, q = noise_free
    init = true_initial(traj)
    empty = NavStreams(imu=ImuStream(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))), dvl=streams.dvl,
                       pressure=streams.pressure)
    with pytest.raises(FusionError, match="IMU stream with >= 2 samples, got 0"):
        fuse(empty, EXT, init, q)
    with pytest.raises(FusionError, match="IMU stream"):
        fuse(NavStreams(dvl=streams.dvl), EXT, init, q)
    with pytest.raises(FusionError, match="outside the data"):
        fuse(streams, EXT, init, np.r_[q, 20.0])
    with pytest.raises(FusionError, match="outside the data"):
        fuse(streams, EXT, init, np.r_[-0.01, q])
    with pytest.raises(FusionError, match="increase strictly"):
        fuse(streams, EXT, init, np.r_[q[:3], q[2:]])
    with pytest.raises(FusionError, match="non-finite"):
        fuse(streams, EXT, init, np.r_[q, np.nan])
    with pytest.raises(FusionError, match="initial.t_s=30"):
        fuse(streams, EXT, InitialState(30.0, init.T_W_L), q)
    with pytest.raises(FusionError, match="needs a pressure stream"):
        fuse(NavStreams(imu=streams.imu, dvl=streams.dvl), EXT, init, q)
    with pytest.raises(FusionError, match="needs a DVL stream"):
        fuse(NavStreams(imu=streams.imu), EXT, init, q, FusionConfig(mode="dead_reckoning"))
    with pytest.raises(FusionError, match="T_L_D"):
        fuse(streams, NavExtrinsics(T_L_I), init, q, FusionConfig(mode="fusion_no_pressure"))
    with pytest.raises(FusionError, match="mode='kalman'"):
        FusionConfig(mode="kalman")
    with pytest.raises(FusionError, match="ekf_rate_hz"):
        FusionConfig(ekf_rate_hz=0.0)
    with pytest.raises(FusionError, match="T_L_I"):
        NavExtrinsics(np.diag([1.0, 1.0, -1.0, 1.0]))
    # imu_only needs neither DVL nor pressure
    res = fuse(NavStreams(imu=streams.imu), NavExtrinsics(T_L_I), init, q, FusionConfig(mode="imu_only"))
    assert res.T_W_L.shape == (q.size, 4, 4)
