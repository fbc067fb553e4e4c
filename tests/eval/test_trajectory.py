"""Trajectory errors against hand-computed cases and against evo 1.38.1 (APE / RPE on the same data)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eval.trajectory import (TrajectoryEvalError, evaluate_tum_files, interpolate_poses, match_trajectories,
                             relative_pose_error, trajectory_errors, umeyama_alignment)
from recon.tum import write_tum

evo_metrics = pytest.importorskip("evo.core.metrics")
from evo.core import sync  # noqa: E402
from evo.core.trajectory import PoseTrajectory3D  # noqa: E402


def poses(p, rotvec) -> np.ndarray:
    T = np.tile(np.eye(4), (len(p), 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:, :3, 3] = p
    return T


def wavy(t) -> np.ndarray:
    """A smooth 3-D motion (m, rad) with yaw, roll and pitch."""
    p = np.column_stack([0.5 * np.sin(0.3 * t) + 0.1 * t, 0.4 * np.cos(0.25 * t), 0.05 * np.sin(0.7 * t) - 0.02 * t])
    r = np.column_stack([0.1 * np.sin(0.5 * t), 0.08 * np.cos(0.4 * t), 0.6 * np.sin(0.2 * t)])
    return poses(p, r)


def noisy_estimate(t, seed=1):
    """The wavy truth at times ``t`` with a drift and noise in position and rotation."""
    rng = np.random.default_rng(seed)
    T = wavy(t)
    T[:, :3, 3] += np.column_stack([0.01 * t, -0.004 * t, 0.002 * t ** 1.2]) + rng.normal(0, 0.003, (len(t), 3))
    dR = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.002, (len(t), 3)), axis=0))
    T[:, :3, :3] = (Rotation.from_matrix(T[:, :3, :3]) * dR).as_matrix()
    return T


def evo_traj(t, T) -> PoseTrajectory3D:
    return PoseTrajectory3D(poses_se3=list(T), timestamps=np.asarray(t, float))


# --------------------------------------------------------------------------- hand-computed


def test_constant_offset_gives_its_components():
    t = np.linspace(0, 5, 51)
    T_true = wavy(t)
    T_est = T_true.copy()
    T_est[:, :3, 3] += [0.01, -0.02, 0.03]
    e = trajectory_errors(t, T_est, t, T_true)
    np.testing.assert_allclose(e.rmse_xyz_m, [0.01, 0.02, 0.03], atol=1e-12)
    np.testing.assert_allclose(e.mae_xyz_m, [0.01, 0.02, 0.03], atol=1e-12)
    assert e.rmse_m == pytest.approx(np.sqrt(0.01 ** 2 + 0.02 ** 2 + 0.03 ** 2), abs=1e-12)
    assert e.rotation_rmse_deg < 1e-6
    assert e.n == 51 and e.n_dropped == 0


def test_rmse_and_mae_differ_as_computed_by_hand():
    t = np.arange(4.0)
    T_true = poses(np.zeros((4, 3)), np.zeros((4, 3)))
    T_est = T_true.copy()
    T_est[:, 0, 3] = [0.0, 3.0, -4.0, 0.0]  # X: RMSE sqrt(25/4) = 2.5, MAE 7/4
    T_est[:, 2, 3] = [1.0, 1.0, 1.0, -1.0]
    e = trajectory_errors(t, T_est, t, T_true)
    np.testing.assert_allclose(e.rmse_xyz_m, [2.5, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(e.mae_xyz_m, [1.75, 0.0, 1.0], atol=1e-12)
    assert e.max_m == pytest.approx(np.hypot(4.0, 1.0))


def test_constant_rotation_error_in_degrees():
    t = np.linspace(0, 3, 31)
    T_true = wavy(t)
    T_est = T_true.copy()
    T_est[:, :3, :3] = T_true[:, :3, :3] @ Rotation.from_euler("z", 2.0, degrees=True).as_matrix()
    e = trajectory_errors(t, T_est, t, T_true)
    assert e.rotation_rmse_deg == pytest.approx(2.0, abs=1e-9)
    assert e.rmse_m < 1e-12


def test_interpolation_is_exact_for_constant_velocity_screw_motion():
    """Constant linear and angular velocity: linear position + slerp reproduce the motion between knots."""
    def motion(t):
        return poses(np.outer(t, [0.3, -0.1, 0.05]), np.outer(t, [0.0, 0.2, 0.5]))
    knots = np.linspace(0, 2, 5)
    q = np.array([0.0, 0.13, 0.5, 1.77, 2.0])
    got = interpolate_poses(knots, motion(knots), q)
    np.testing.assert_allclose(got, motion(q), atol=1e-12)
    assert np.array_equal(interpolate_poses(knots, motion(knots), knots), motion(knots))  # knots: bit for bit


def test_interpolation_matches_evo():
    tg = np.linspace(0, 10, 201)
    te = np.sort(np.random.default_rng(3).uniform(0.0, 10.0, 50))
    ours = interpolate_poses(tg, wavy(tg), te)
    theirs = np.array(evo_traj(tg, wavy(tg)).interpolate(te).poses_se3)
    np.testing.assert_allclose(ours, theirs, atol=1e-10)


def test_umeyama_recovers_a_known_similarity():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 3))
    R = Rotation.from_rotvec([0.3, -0.2, 1.1]).as_matrix()
    y = 1.7 * x @ R.T + [1.0, -2.0, 0.5]
    R_hat, t_hat, s_hat = umeyama_alignment(x, y, with_scale=True)
    np.testing.assert_allclose(R_hat, R, atol=1e-12)
    np.testing.assert_allclose(t_hat, [1.0, -2.0, 0.5], atol=1e-12)
    assert s_hat == pytest.approx(1.7, abs=1e-12)


def test_se3_and_sim3_alignment_remove_a_known_transform():
    t = np.linspace(0, 20, 101)
    T_true = wavy(t)
    G = np.eye(4)
    G[:3, :3] = Rotation.from_rotvec([0.05, 0.02, 0.4]).as_matrix()
    G[:3, 3] = [0.3, -0.2, 0.1]
    T_est = G @ T_true
    assert trajectory_errors(t, T_est, t, T_true).rmse_m > 0.1
    e = trajectory_errors(t, T_est, t, T_true, align="se3")
    assert e.rmse_m < 1e-10 and e.rotation_rmse_deg < 1e-6
    np.testing.assert_allclose(e.alignment.R_W_est, G[:3, :3].T, atol=1e-10)
    T_scaled = T_est.copy()
    T_scaled[:, :3, 3] *= 0.8
    e3 = trajectory_errors(t, T_scaled, t, T_true, align="sim3")
    assert e3.alignment.scale == pytest.approx(1.25, abs=1e-10)
    assert e3.rmse_m < 1e-10


# --------------------------------------------------------------------------- against evo


@pytest.mark.parametrize("align", ["none", "se3", "sim3"])
def test_ape_matches_evo_with_interpolated_truth(align):
    tg = np.arange(0, 30, 0.01)  # truth at 100 Hz
    te = np.arange(0.0037, 30, 0.25)  # estimate at 4 Hz, off the truth's grid
    T_est = noisy_estimate(te)
    e = trajectory_errors(te, T_est, tg, wavy(tg), align=align)

    ref, est = sync.associate_trajectories(evo_traj(tg, wavy(tg)), evo_traj(te, T_est),
                                           sync_method=sync.SyncMethod.interpolation, max_diff=0.01)
    if align != "none":
        est.align(ref, correct_scale=align == "sim3")
    ape_t = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape_t.process_data((ref, est))
    ape_r = evo_metrics.APE(evo_metrics.PoseRelation.rotation_angle_deg)
    ape_r.process_data((ref, est))
    assert e.n == est.num_poses
    assert e.rmse_m == pytest.approx(ape_t.get_statistic(evo_metrics.StatisticsType.rmse), rel=1e-9)
    assert e.mean_m == pytest.approx(ape_t.get_statistic(evo_metrics.StatisticsType.mean), rel=1e-9)
    assert e.max_m == pytest.approx(ape_t.get_statistic(evo_metrics.StatisticsType.max), rel=1e-9)
    assert e.rotation_rmse_deg == pytest.approx(ape_r.get_statistic(evo_metrics.StatisticsType.rmse), rel=1e-7)
    d = est.positions_xyz - ref.positions_xyz
    np.testing.assert_allclose(e.rmse_xyz_m, np.sqrt(np.mean(d ** 2, axis=0)), rtol=1e-9)
    np.testing.assert_allclose(e.mae_xyz_m, np.mean(np.abs(d), axis=0), rtol=1e-9)


def test_nearest_matching_matches_evo_association():
    tg = np.arange(0, 10, 0.01)
    te = np.arange(0.002, 10, 0.1) + np.random.default_rng(5).uniform(-0.004, 0.004, 100)
    T_est = noisy_estimate(te)
    e = trajectory_errors(te, T_est, tg, wavy(tg), match="nearest", max_dt_s=0.01)
    ref, est = sync.associate_trajectories(evo_traj(tg, wavy(tg)), evo_traj(te, T_est), max_diff=0.01)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    assert e.rmse_m == pytest.approx(ape.get_statistic(evo_metrics.StatisticsType.rmse), rel=1e-12)
    np.testing.assert_allclose(e.T_W_true, np.array(ref.poses_se3), atol=1e-12)


@pytest.mark.parametrize("delta, unit, all_pairs", [(0.2, "m", False), (0.2, "m", True), (10, "frames", False),
                                                      (10, "frames", True)])
def test_rpe_matches_evo(delta, unit, all_pairs):
    t = np.arange(0, 20, 0.05)
    T_true, T_est = wavy(t), noisy_estimate(t)
    rpe = relative_pose_error(trajectory_errors(t, T_est, t, T_true), delta, unit, all_pairs=all_pairs)
    evo_unit = evo_metrics.Unit.meters if unit == "m" else evo_metrics.Unit.frames
    ref, est = evo_traj(t, T_true), evo_traj(t, T_est)
    for rel, ours in ((evo_metrics.PoseRelation.translation_part, rpe.translation_m),
                      (evo_metrics.PoseRelation.rotation_angle_deg, rpe.rotation_deg)):
        m = evo_metrics.RPE(rel, delta=delta, delta_unit=evo_unit, all_pairs=all_pairs, pairs_from_reference=True)
        m.process_data((ref, est))
        assert len(m.error) == rpe.n > 5
        np.testing.assert_allclose(ours, m.error, rtol=1e-7, atol=1e-12)
    assert rpe.pairs[:, 1].tolist() == m.delta_ids


def test_rpe_over_time_by_hand():
    """A scale error of 1 % on a straight 0.2 m/s run: each 2 s pair is 0.4 m long, 4 mm wrong."""
    t = np.arange(0, 10.001, 0.1)
    T_true = poses(np.outer(t, [0.2, 0.0, 0.0]), np.zeros((len(t), 3)))
    T_est = T_true.copy()
    T_est[:, :3, 3] *= 1.01
    rpe = relative_pose_error(trajectory_errors(t, T_est, t, T_true), 2.0, "s")
    assert rpe.n == 5
    assert rpe.pairs.tolist() == [[0, 20], [20, 40], [40, 60], [60, 80], [80, 100]]
    np.testing.assert_allclose(rpe.translation_m, 0.004, atol=1e-12)
    assert rpe.rotation_rmse_deg == 0.0


# --------------------------------------------------------------------------- files and bad input


def test_tum_files_round_trip(tmp_path):
    t = np.arange(0, 5, 0.1)
    T_est = noisy_estimate(t)
    est = write_tum(tmp_path / "est.tum", t, T_est)
    gt = write_tum(tmp_path / "gt.tum", t, wavy(t))
    e = evaluate_tum_files(est, gt)
    direct = trajectory_errors(t, T_est, t, wavy(t))
    np.testing.assert_allclose(e.rmse_xyz_m, direct.rmse_xyz_m, atol=1e-8)  # TUM stores 9 decimals


def test_estimate_outside_the_truth_is_dropped():
    tg = np.linspace(0, 5, 51)
    te = np.linspace(-1, 6, 15)  # 0.5 s steps: -1, -0.5 and 5.5, 6 are outside
    m = match_trajectories(te, wavy(te), tg, wavy(tg))
    assert m.n_dropped == 4 and m.t_s[0] == 0.0 and m.t_s[-1] == 5.0


def test_no_time_overlap_is_an_error():
    with pytest.raises(TrajectoryEvalError, match="no time overlap"):
        trajectory_errors(np.arange(10, 12.0), wavy(np.arange(10, 12.0)), np.arange(3.0), wavy(np.arange(3.0)))
    with pytest.raises(TrajectoryEvalError, match="no time overlap"):
        trajectory_errors([0.5], wavy(np.array([0.5])), [0.0, 1.0], wavy(np.array([0.0, 1.0])), match="nearest")


def test_bad_input_errors():
    t = np.arange(5.0)
    with pytest.raises(TrajectoryEvalError, match="increase strictly"):
        trajectory_errors(t[::-1], wavy(t), t, wavy(t))
    with pytest.raises(TrajectoryEvalError, match="shape"):
        trajectory_errors(t, wavy(t)[:3], t, wavy(t))
    bad = wavy(t)
    bad[2, :3, :3] *= 2.0
    with pytest.raises(TrajectoryEvalError, match="not rotations"):
        trajectory_errors(t, bad, t, wavy(t))
    with pytest.raises(TrajectoryEvalError, match="alignment"):
        trajectory_errors(t, wavy(t), t, wavy(t), align="umeyama")
    line = poses(np.outer(t, [1.0, 0.0, 0.0]), np.zeros((5, 3)))
    with pytest.raises(TrajectoryEvalError, match="collinear"):
        trajectory_errors(t, line, t, line, align="se3")
    with pytest.raises(TrajectoryEvalError, match="no pose pair"):
        relative_pose_error(trajectory_errors(t, wavy(t), t, wavy(t)), 100.0, "m")


# --------------------------------------------------------------------------- plots


def test_plots_show_the_data_and_are_png(tmp_path):
    import matplotlib.image

    from eval.plotting import save_figure
    from eval.trajectory_plots import figure_axis_errors, figure_paths_xy, write_trajectory_plots

    t = np.arange(0, 10, 0.1)
    errs = {"a": trajectory_errors(t, noisy_estimate(t, 1), t, wavy(t)),
            "b": trajectory_errors(t, noisy_estimate(t, 2), t, wavy(t))}
    fig = figure_axis_errors(errs)
    for i, ax in enumerate(fig.axes[:3]):  # X, Y, Z panels: one line per estimate (after the zero line)
        lines = ax.get_lines()[1:]
        assert [ln.get_label().split()[0] for ln in lines] == ["a", "b"]
        np.testing.assert_allclose(lines[1].get_ydata(), errs["b"].error_W_m[:, i])
    fig_xy = figure_paths_xy(wavy(t)[:, :3, 3], {"a": errs["a"].T_W_est[:, :3, 3]})
    np.testing.assert_allclose(fig_xy.axes[0].get_lines()[1].get_xydata(), errs["a"].T_W_est[:, :2, 3])
    path = save_figure(fig_xy, tmp_path / "xy.png")
    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and img.shape[0] > 300 and img[..., :3].std() > 0.01  # drawn, not blank
    written = write_trajectory_plots(tmp_path / "plots", errs)
    assert sorted(p.name for p in written.values()) == ["trajectory_errors.png", "trajectory_xy.png"]
    assert not list((tmp_path / "plots").glob(".*.tmp"))  # atomic writes leave no temporary files
    with pytest.raises(ValueError, match="N, 3"):
        figure_paths_xy(np.zeros((0, 3)), {})
