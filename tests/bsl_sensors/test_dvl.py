"""DVL synthesis (bsl_sensors.dvl) against analytic cases: constant body velocity,
rotation with a lever arm (v = omega x r), slant-range drop-outs over a floor,
noise statistics, and dead reckoning equal to the true relative pose."""

import math

import numpy as np
import pytest
import trimesh

from bsl_sensors.dvl import (DvlBeams, DvlNoise, dvl_beam_ranges, dvl_true_velocity, synthesize_dvl,
                             synthesize_dvl_dead_reckoning)
from recon.motion import ExactTrajectory, RotationInPlaceTrajectory, StraightTrajectory
from recon.se3 import invert_transform, rotation_about_axis, transform_from
from renderer.groundtruth import SceneRaycaster

# a DVL 30 cm behind and 5 cm below a forward-looking camera, head looking down (Table II-like)
T_L_D = transform_from(rotation_about_axis([1.0, 0.3, -0.2], 1.3), [0.15, 0.05, -0.30])


def _level_rig(z=1.0):
    """Camera level, looking along W +x (L: x = -W y, y = -W z, z = W x)."""
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    T[:3, 3] = [0.0, 0.0, z]
    return T


class ConstantVelocity(ExactTrajectory):
    """p(t) = p0 + v t, fixed rotation (an independent, trivially exact motion)."""

    def __init__(self, T0, v_W, t_end):
        super().__init__(T0, 0.0, t_end)
        self.v = np.asarray(v_W, float)

    def _full(self, t):
        n = t.size
        zero = np.zeros((n, 3))
        return (np.broadcast_to(self.T_W_L0[:3, :3], (n, 3, 3)).copy(), self.T_W_L0[:3, 3] + t[:, None] * self.v,
                np.tile(self.v, (n, 1)), zero, zero.copy(), zero.copy())


def _floor(size=20.0):
    """The plane z = 0 of W, facing up."""
    h = size / 2
    return SceneRaycaster([trimesh.Trimesh([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], [[0, 1, 2], [0, 2, 3]],
                                           process=False)])


def test_constant_velocity_is_constant_in_D():
    T0 = _level_rig() @ transform_from(rotation_about_axis([0, 1, 0], 0.4), [0, 0, 0])
    v_W = np.array([0.3, -0.1, 0.05])
    tr = ConstantVelocity(T0, v_W, 5.0)
    t = np.linspace(0, 5, 61)
    dvl = synthesize_dvl(tr, T_L_D, t)
    expect = (T0[:3, :3] @ T_L_D[:3, :3]).T @ v_W  # R_D_W v_W, no rotation so no lever-arm term
    np.testing.assert_allclose(dvl.velocity_D_m_s, np.tile(expect, (t.size, 1)), atol=1e-15)
    assert dvl.valid.all()


def test_straight_run_velocity_follows_the_profile():
    d = np.array([0.6, 0.0, -0.1])
    tr = StraightTrajectory(_level_rig(), d, 4.0)
    t = np.array([1.0, 2.0, 3.0])
    v = dvl_true_velocity(tr, T_L_D, t)
    R_D_W = (_level_rig()[:3, :3] @ T_L_D[:3, :3]).T
    speed = 30 * (t / 4) ** 2 * (1 - t / 4) ** 2 / 4  # smootherstep s'(tau) / duration
    np.testing.assert_allclose(v, speed[:, None] * (R_D_W @ d)[None], atol=1e-15)


def test_rotation_with_lever_arm():
    # yaw in place about the camera's vertical axis: the DVL swings on its lever arm
    T0 = _level_rig()
    tr = RotationInPlaceTrajectory(T0, [0, 0, 1], math.radians(270), 6.0)
    t = np.linspace(0.1, 5.9, 30)
    v = synthesize_dvl(tr, T_L_D, t).velocity_D_m_s
    st = tr.state(t)
    r = T_L_D[:3, 3]
    expect = np.cross(st.omega_L, r) @ T_L_D[:3, :3]  # R_D_L (omega_L x r)
    np.testing.assert_allclose(v, expect, atol=1e-14)
    # independent: finite differences of the DVL origin's world position, rotated into D
    h = 1e-5
    p = lambda tt: (tr.pose(tt) @ T_L_D)[:, :3, 3]  # noqa: E731
    v_W_fd = (p(t + h) - p(t - h)) / (2 * h)
    R_W_D = (tr.pose(t) @ T_L_D)[:, :3, :3]
    np.testing.assert_allclose(v, np.einsum("nji,nj->ni", R_W_D, v_W_fd), atol=1e-8)
    assert np.abs(v).max() > 0.1


def test_dropouts_on_the_slant_range():
    # DVL level and looking straight down; descend from 1.3 m to 0.9 m altitude
    T_L_Dd = np.eye(4)  # D = L here; point L's z down: camera looking down
    T0 = np.eye(4)
    T0[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T0[2, 3] = 1.3
    tr = StraightTrajectory(T0, [0, 0, -0.4], 4.0)
    t = np.linspace(0, 4, 401)
    beams = DvlBeams(beam_angle_deg=22.5, max_range_m=1.2)
    caster = _floor()
    ranges = dvl_beam_ranges(tr, T_L_Dd, t, caster, beams)
    alt = tr.pose(t)[:, 2, 3]
    np.testing.assert_allclose(ranges, np.tile((alt / math.cos(math.radians(22.5)))[:, None], 4), atol=1e-12)
    dvl = synthesize_dvl(tr, T_L_Dd, t, caster, beams=beams)
    # valid iff the slant range alt / cos(22.5 deg) <= 1.2 m, i.e. alt <= 1.1087 m (not alt <= 1.2)
    np.testing.assert_array_equal(dvl.valid, alt <= 1.2 * math.cos(math.radians(22.5)))
    assert 0 < dvl.valid.sum() < t.size
    assert np.all(np.isnan(dvl.velocity_D_m_s[~dvl.valid]))
    # too close: below min range
    close = synthesize_dvl(tr, T_L_Dd, t, caster, beams=DvlBeams(min_range_m=1.05))
    np.testing.assert_array_equal(close.valid, alt / math.cos(math.radians(22.5)) >= 1.05)
    # a floor too small for the outer beams: they miss, every report drops out
    assert not synthesize_dvl(tr, T_L_Dd, t, _floor(0.2), beams=beams).valid.any()
    # beams point 22.5 deg off +z in an X layout
    dirs = DvlBeams().directions_D()
    np.testing.assert_allclose(dirs[:, 2], math.cos(math.radians(22.5)))
    np.testing.assert_allclose(np.abs(dirs[:, 0]), np.abs(dirs[:, 1]))


def test_noise_statistics():
    tr = ConstantVelocity(_level_rig(), [0.2, 0.1, 0.0], 2000.0)
    t = np.arange(0, 2000.0, 0.1)
    truth = dvl_true_velocity(tr, T_L_D, t)
    white = synthesize_dvl(tr, T_L_D, t, noise=DvlNoise(velocity_sigma_m_s=0.004, scale_factor_sigma=0.0), rng=1)
    res = white.velocity_D_m_s - truth
    np.testing.assert_allclose(res.std(axis=0), 0.004, rtol=0.03)
    np.testing.assert_allclose(res.mean(axis=0), 0.0, atol=4 * 0.004 / math.sqrt(t.size))
    # the scale error is one factor per run: its spread over runs is the configured sigma
    short = t[:5]
    s = []
    for seed in range(400):
        d = synthesize_dvl(tr, T_L_D, short, noise=DvlNoise(velocity_sigma_m_s=0.0, scale_factor_sigma=0.01), rng=seed)
        ratio = d.velocity_D_m_s / truth[:5]
        assert np.ptp(ratio) < 1e-12
        s.append(ratio[0, 0] - 1.0)
    assert abs(np.std(s) - 0.01) < 0.0012 and abs(np.mean(s)) < 0.0015
    # determinism
    a = synthesize_dvl(tr, T_L_D, short, noise=DvlNoise(), rng=5).velocity_D_m_s
    np.testing.assert_array_equal(a, synthesize_dvl(tr, T_L_D, short, noise=DvlNoise(), rng=5).velocity_D_m_s)
    with pytest.raises(ValueError, match="rng"):
        synthesize_dvl(tr, T_L_D, short, noise=DvlNoise())


def _true_relative(tr, t):
    T_W_D = tr.pose(t) @ T_L_D
    return invert_transform(T_W_D[0]) @ T_W_D


def test_dead_reckoning_noise_free_is_the_true_relative_pose():
    tr = RotationInPlaceTrajectory(_level_rig(), [0.1, 0.2, 1.0], math.radians(200), 5.0, hold_s=0.5)
    t = np.arange(0, 6.0, 1 / 12)
    dr = synthesize_dvl_dead_reckoning(tr, T_L_D, t)
    np.testing.assert_allclose(dr.T_D0_D, _true_relative(tr, t), atol=1e-12)
    np.testing.assert_array_equal(dr.T_D0_D[0], np.eye(4))


def test_dead_reckoning_integrates_the_scale_error_and_holds_over_dropouts():
    d = np.array([1.0, 0.5, 0.0])
    tr = StraightTrajectory(_level_rig(), d, 6.0, hold_s=0.5)
    t = np.arange(0, 7.0 + 1e-9, 1 / 200)  # fine reports: the rectangle rule is near exact
    noise = DvlNoise(velocity_sigma_m_s=0.0, scale_factor_sigma=0.01, heading_random_walk_rad_per_sqrt_s=0.0)
    dvl = synthesize_dvl(tr, T_L_D, t, noise=noise, rng=3)
    s = dvl.velocity_D_m_s[700, 0] / dvl_true_velocity(tr, T_L_D, t[700:701])[0, 0] - 1.0
    dr = synthesize_dvl_dead_reckoning(tr, T_L_D, noise=noise, rng=4, dvl=dvl)
    true = _true_relative(tr, t)
    err = dr.T_D0_D[-1, :3, 3] - true[-1, :3, 3]
    np.testing.assert_allclose(err, s * true[-1, :3, 3], atol=1e-4 * np.linalg.norm(d))
    np.testing.assert_allclose(dr.T_D0_D[:, :3, :3], true[:, :3, :3], atol=1e-12)  # no heading drift configured
    # a drop-out mid-run: the DR holds the last velocity, so it overshoots where the truth slows down
    valid = np.ones(t.size, bool)
    valid[(t > 3.5) & (t < 6.5)] = False
    held = synthesize_dvl_dead_reckoning(tr, T_L_D, dvl=type(dvl)(t, dvl_true_velocity(tr, T_L_D, t), valid))
    i0, i1 = np.flatnonzero(~valid)[[0, -1]] + [0, 1]  # first report lost, first one back
    v_hold = dvl_true_velocity(tr, T_L_D, t[i0 - 1:i0])[0]
    expect_extra = v_hold * (t[i1] - t[i0]) - (true[i1, :3, 3] - true[i0, :3, 3])  # held minus true motion
    assert np.linalg.norm(expect_extra) > 0.1
    # (rectangle rule over the gap: error ~ dt / 2 |v(i1) - v(i0)| < 1 mm)
    np.testing.assert_allclose(held.T_D0_D[-1, :3, 3] - true[-1, :3, 3], expect_extra, atol=1e-3)


def test_dead_reckoning_heading_walk_statistics():
    tr = ConstantVelocity(_level_rig(), [0.0, 0.0, 0.0], 100.0)
    t = np.linspace(0, 100.0, 11)
    sigma = 2e-3
    noise = DvlNoise(velocity_sigma_m_s=0.0, scale_factor_sigma=0.0, heading_random_walk_rad_per_sqrt_s=sigma)
    T_W_D0 = _level_rig() @ T_L_D
    psi = []
    for seed in range(300):
        dr = synthesize_dvl_dead_reckoning(tr, T_L_D, t, noise=noise, rng=seed)
        R_err_W = T_W_D0[:3, :3] @ dr.T_D0_D[-1, :3, :3] @ T_W_D0[:3, :3].T  # drift seen in W
        np.testing.assert_allclose(R_err_W[2], [0, 0, 1], atol=1e-12)  # about W's vertical only
        psi.append(math.atan2(R_err_W[1, 0], R_err_W[0, 0]))
    np.testing.assert_allclose(np.std(psi), sigma * math.sqrt(100.0), rtol=0.12)


def test_bad_arguments():
    tr = ConstantVelocity(_level_rig(), [0.1, 0, 0], 1.0)
    with pytest.raises(ValueError, match="strictly increasing"):
        synthesize_dvl(tr, T_L_D, [0.0, 0.0])
    with pytest.raises(ValueError, match="min_range_m"):
        DvlBeams(min_range_m=2.0, max_range_m=1.0)
    with pytest.raises(ValueError, match="velocity_sigma_m_s"):
        DvlNoise(velocity_sigma_m_s=-1.0)
    with pytest.raises(ValueError, match="t_s"):
        synthesize_dvl_dead_reckoning(tr, T_L_D)
