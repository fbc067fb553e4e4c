"""Camera-DVL calibration (calib.dvl) against a known trajectory and the true T_L_D.

Ground truth: an analytic trajectory ``T_W_L(t)`` (recon.trajectory) and the
rig's ``T_L_D`` (scenes/rigs/rov_scanner.yaml); the DVL pose is
``T_W_D = T_W_L T_L_D`` and the DR poses ``T_D0_D`` follow from it, so the
matched motions are exact before any noise is added.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.dvl import (MIN_PAIRS, DvlCalibration, calibrate_camera_dvl, evaluate_extrinsic, hand_eye,
                       perturbed_extrinsic)
from calib.dvl_motions import RelativeMotions, dvl_relative_motions, local_maps
from calib.errors import CalibrationError
from recon.navdata import DvlDeadReckoning
from recon.scan import Scan
from recon.se3 import invert_transform, rotation_about_axis, transform_from, transform_points
from recon.trajectory import exciting_trajectory
from scenes.loader import RIGS_DIR, load_rig

T_L_D_TRUE = load_rig(RIGS_DIR / "rov_scanner.yaml").T_L_D.as_matrix()


def pose_error(T_est, T_true):
    E = invert_transform(T_true) @ T_est
    return float(np.linalg.norm(E[:3, 3])), float(np.rad2deg(Rotation.from_matrix(E[:3, :3]).magnitude()))


def motion(duration_s=41.0, seed=0, rotation_deg=25.0):
    """A calibration run: rotations of up to 25 deg at 0.1-0.3 Hz about all axes (~17 deg per 1 s pair)."""
    return exciting_trajectory(duration_s, seed, rotation_amplitude_deg=rotation_deg, rotation_freq_hz=(0.1, 0.3),
                               translation_amplitude_m=0.2, translation_freq_hz=(0.03, 0.1))


def bsl_pairs(traj, t_maps):
    T = traj.pose(t_maps)
    A = invert_transform_batch(T[:-1]) @ T[1:]
    return RelativeMotions(t_maps[:-1], t_maps[1:], A)


def invert_transform_batch(T):
    return np.array([invert_transform(x) for x in T])


def dead_reckoning(traj, rate_hz=100.0, t_end=None, time_offset_s=0.0, X=T_L_D_TRUE):
    """Exact DR on the DVL clock: report at DVL time s is the pose at camera time s - t_d."""
    t_end = traj.t_end_s if t_end is None else t_end
    s = np.arange(0.0, t_end + 1e-9, 1.0 / rate_hz)
    T_W_D = traj.pose(s - time_offset_s) @ X
    return DvlDeadReckoning(s, invert_transform(T_W_D[0])[None] @ T_W_D)


def so3_noise(rng, sigma, m):
    return Rotation.from_rotvec(rng.normal(0, sigma, (m, 3))).as_matrix()


def add_noise(T, rng, sigma_rot, sigma_t):
    T = T.copy()
    T[:, :3, :3] = so3_noise(rng, sigma_rot, len(T)) @ T[:, :3, :3]
    T[:, :3, 3] += rng.normal(0, sigma_t, (len(T), 3))
    return T


T_MAPS = np.arange(0.5, 40.6, 1.0)  # 41 local maps 1 s apart: 40 pairs


def test_exact_motions_return_truth():
    traj = motion()
    bsl = bsl_pairs(traj, T_MAPS)
    B = np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl.T_L0_L1])  # Eq. 1 with the truth
    X, _ = hand_eye(bsl.T_L0_L1, B)
    dt, dr = pose_error(X, T_L_D_TRUE)
    assert dt < 1e-9 and dr < 1e-7
    res = calibrate_camera_dvl(bsl, B, loss="linear")
    dt, dr = pose_error(res.T_L_D, T_L_D_TRUE)
    assert dt < 1e-6 and np.deg2rad(dr) < 1e-6
    assert np.abs(res.residuals).max() < 1e-9
    assert isinstance(res, DvlCalibration) and res.n_pairs == len(bsl)


def test_exact_dead_reckoning_and_start_far_from_truth():
    """Through the DR interpolation (100 Hz) and from a 5 cm / 10 deg wrong initial guess."""
    traj = motion(seed=3)
    bsl = bsl_pairs(traj, T_MAPS)
    dr = dead_reckoning(traj)
    guess = perturbed_extrinsic(T_L_D_TRUE, 0.05, 10.0, seed=1)
    res = calibrate_camera_dvl(bsl, dr, T_L_D_init=guess, loss="linear")
    dt, dr_deg = pose_error(res.T_L_D, T_L_D_TRUE)
    assert dt < 1e-6 and np.deg2rad(dr_deg) < 1e-6


def test_dvl_relative_motions_match_truth():
    traj = motion(seed=2)
    dr = dead_reckoning(traj, rate_hz=12.0)
    t0, t1 = np.array([1.03, 7.77]), np.array([2.0, 9.1])  # between DR reports
    B = dvl_relative_motions(dr, t0, t1)
    B_true = invert_transform(T_L_D_TRUE) @ invert_transform_batch(traj.pose(t0)) @ traj.pose(t1) @ T_L_D_TRUE
    for b, bt in zip(B, B_true):
        dt, drot = pose_error(b, bt)
        assert dt < 1e-4 and drot < 0.01  # cubic interpolation of a 12 Hz DR of slow motion
    with pytest.raises(CalibrationError, match="does not cover"):
        dvl_relative_motions(dr, np.array([40.0]), np.array([42.0]))


@pytest.mark.parametrize("seed", range(6))
def test_noisy_motions_meet_acceptance(seed):
    """GICP-like (0.2 mm, 0.01 deg) and DR-like (2 mm, 0.09 deg) noise on the relative
    motions: <= 5 mm and <= 0.2 deg (issue acceptance)."""
    rng = np.random.default_rng(100 + seed)
    traj = motion(seed=seed)
    bsl = bsl_pairs(traj, T_MAPS)
    B = np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl.T_L0_L1])
    A_noisy = add_noise(bsl.T_L0_L1, rng, np.deg2rad(0.01), 2e-4)
    B_noisy = add_noise(B, rng, 1.5e-3, 2e-3)
    res = calibrate_camera_dvl(RelativeMotions(bsl.t0_s, bsl.t1_s, A_noisy), B_noisy)
    dt, dr = pose_error(res.T_L_D, T_L_D_TRUE)
    assert dt <= 5e-3 and dr <= 0.2, (dt, dr)
    # the reported 1-sigma is consistent with the error (within 4 sigma per axis)
    E = invert_transform(res.T_L_D) @ T_L_D_TRUE
    assert np.all(np.abs(T_L_D_TRUE[:3, 3] - res.T_L_D[:3, 3]) < 4 * res.std_translation_mm * 1e-3 + 1e-4)
    assert np.all(np.abs(np.rad2deg(Rotation.from_matrix(E[:3, :3]).as_rotvec())) < 4 * res.std_rotation_deg + 1e-3)
    stats = res.residual_stats()
    assert 0.7 < stats["rms_whitened_per_dof"] < 1.4  # the default sigmas describe this noise
    assert "T_L_D from 40 motion pairs" in res.summary()


def test_robust_loss_rejects_outlier_pairs():
    rng = np.random.default_rng(7)
    traj = motion(seed=1)
    bsl = bsl_pairs(traj, T_MAPS)
    B = add_noise(np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl.T_L0_L1]), rng, 1.5e-3, 2e-3)
    bad = [3, 11, 20]
    B[bad, :3, 3] += [0.05, -0.04, 0.06]  # three DR glitches of ~8 cm
    plain = calibrate_camera_dvl(bsl, B, loss="linear")
    robust = calibrate_camera_dvl(bsl, B, loss="cauchy")
    dt_plain, _ = pose_error(plain.T_L_D, T_L_D_TRUE)
    dt_rob, dr_rob = pose_error(robust.T_L_D, T_L_D_TRUE)
    assert dt_rob <= 5e-3 and dr_rob <= 0.2 and dt_plain > 2 * dt_rob
    assert set(np.flatnonzero(robust.weights < 0.1)) == set(bad)


def test_time_offset_is_recovered():
    traj = motion(seed=4)
    t_d = 0.037  # DVL clock ahead of the camera clock
    bsl = bsl_pairs(traj, T_MAPS)
    dr = dead_reckoning(traj, rate_hz=50.0, t_end=41.0, time_offset_s=t_d)
    res = calibrate_camera_dvl(bsl, dr, estimate_time_offset=True, max_time_offset_s=0.1, loss="linear")
    assert abs(res.time_offset_s - t_d) < 1e-5
    dt, dr_deg = pose_error(res.T_L_D, T_L_D_TRUE)
    assert dt < 1e-4 and dr_deg < 1e-3
    # ignoring the offset costs accuracy
    res0 = calibrate_camera_dvl(bsl, dr, loss="linear")
    assert pose_error(res0.T_L_D, T_L_D_TRUE)[0] > 10 * dt


def test_scale_error_is_recovered():
    traj = motion(seed=5)
    bsl = bsl_pairs(traj, T_MAPS)
    B = np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl.T_L0_L1])
    B[:, :3, 3] *= 1.02
    res = calibrate_camera_dvl(bsl, B, estimate_scale=True, loss="linear")
    assert abs(res.scale_error - 0.02) < 1e-8
    assert pose_error(res.T_L_D, T_L_D_TRUE)[0] < 1e-6


def test_evaluation_prefers_truth_over_physical_measurement():
    """Fig. 8 set-up: calibrate on one run, evaluate on a held-out one."""
    rng = np.random.default_rng(11)
    train, held = motion(seed=6), motion(seed=7)
    bsl_t = bsl_pairs(train, T_MAPS)
    B_t = add_noise(np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl_t.T_L0_L1]), rng, 1.5e-3, 2e-3)
    calib = calibrate_camera_dvl(bsl_t, B_t).T_L_D
    physical = perturbed_extrinsic(T_L_D_TRUE, 0.01, 2.0, seed=3)
    dt, dr = pose_error(physical, T_L_D_TRUE)
    assert abs(dt - 0.01) < 1e-12 and abs(dr - 2.0) < 1e-9
    bsl_h = bsl_pairs(held, T_MAPS)
    B_h = add_noise(np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl_h.T_L0_L1]), rng, 1.5e-3, 2e-3)
    ev_cal = evaluate_extrinsic(calib, bsl_h, B_h)
    ev_phys = evaluate_extrinsic(physical, bsl_h, B_h)
    assert ev_cal.mean_position_error_m < ev_phys.mean_position_error_m
    assert ev_cal.std_position_error_m < ev_phys.std_position_error_m
    assert ev_cal.trajectory_position_error_m.shape == (len(bsl_h) + 1,)
    # with exact motions the true extrinsic has zero error (an independent check of the mapping X B X^-1)
    B_exact = np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl_h.T_L0_L1])
    ev = evaluate_extrinsic(T_L_D_TRUE, bsl_h, B_exact)
    assert ev.pair_position_error_m.max() < 1e-12 and ev.mean_trajectory_error_m < 1e-12


def test_local_maps_accumulate_into_reference_frame():
    """Points fixed in W, seen from a moving rig: each map in L(t_ref) equals the W points
    mapped by the true T_L(t_ref)_W."""
    traj = motion(seed=8)
    rng = np.random.default_rng(0)
    P_W = rng.uniform(-0.5, 0.5, (40, 3))
    times = np.arange(0.0, 2.0, 0.025)  # 40 Hz scans
    scans = []
    for k, t in enumerate(times):
        pick = P_W[k % 40:k % 40 + 1]
        P_L = transform_points(invert_transform(traj.pose(t)), pick)
        scans.append(Scan(P_L, t, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1), k))
    maps = local_maps(scans, traj, [(0.0, 1.0)]) + local_maps(scans, traj, [(1.0, 2.0, 1.2)])
    assert [mp.n_scans for mp in maps] == [40, 40]
    assert maps[0].t_s == 0.5 and maps[1].t_s == 1.2
    for mp, sel in zip(maps, (np.arange(40), np.arange(40))):
        expect = transform_points(invert_transform(traj.pose(mp.t_s)), P_W[sel])
        np.testing.assert_allclose(mp.points_L, expect, atol=1e-12)
    with pytest.raises(CalibrationError, match="holds no scans"):
        local_maps(scans, traj, [(5.0, 6.0)])
    with pytest.raises(CalibrationError, match="windows"):
        local_maps(scans, traj, [(1.0, 0.5)])


def _plane_grid(normal, offset, rng, size=0.4, spacing=0.005):
    """Points on the plane n . p = offset (a jittered grid around the foot point), (N, 3)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    g = np.arange(-size / 2, size / 2, spacing)
    a, b = (x.ravel() + rng.uniform(-1e-3, 1e-3, x.size) for x in np.meshgrid(g, g))
    return offset * n + a[:, None] * u + b[:, None] * v


def test_gicp_motions_between_maps_and_failures():
    """Three maps of a three-plane corner seen from known poses (GICP recovers the motions);
    a fourth map of one plane only fails GICP: raised with the pair named, or skipped."""
    from calib.dvl_motions import LocalMap, bsl_motions_from_maps

    rng = np.random.default_rng(0)
    corner_W = np.concatenate([_plane_grid(n, 0.3, rng) for n in ((0, 0, 1), (1, 0, 0), (0, 1, 0))])
    T_W_L = [np.eye(4), transform_from(rotation_about_axis([0.2, 1, 0.3], 0.05), [0.02, 0.01, -0.01]),
             transform_from(rotation_about_axis([1, 0.1, 0.3], 0.08), [-0.01, 0.03, 0.02])]
    maps = [LocalMap(float(k), transform_points(invert_transform(T), corner_W), k - 0.5, k + 0.5, 1, np.eye(4))
            for k, T in enumerate(T_W_L)]
    bsl, skipped = bsl_motions_from_maps(maps, pairs=[(0, 1), (1, 2), (0, 2)])
    assert skipped == [] and len(bsl) == 3 and bsl.covariance.shape == (3, 6, 6)
    for A, (i, j) in zip(bsl.T_L0_L1, [(0, 1), (1, 2), (0, 2)]):
        dt, dr = pose_error(A, invert_transform(T_W_L[i]) @ T_W_L[j])
        assert dt < 1e-4 and dr < 0.01
    np.testing.assert_array_equal(bsl.t0_s, [0.0, 1.0, 0.0])
    floor_only = transform_points(invert_transform(T_W_L[2]), _plane_grid((0, 0, 1), 0.3, rng))
    flat = LocalMap(3.0, floor_only, 2.5, 3.5, 1, np.eye(4))  # one plane: GICP slides
    with pytest.raises(CalibrationError, match=r"GICP failed on pair 2 \(maps at 2.000 s and 3.000 s\).*degenerate"):
        bsl_motions_from_maps(maps + [flat])
    bsl, skipped = bsl_motions_from_maps(maps + [flat], on_failure="skip")
    assert len(bsl) == 2 and [k for k, _ in skipped] == [2]
    with pytest.raises(CalibrationError, match="every pair"):
        bsl_motions_from_maps([maps[0], flat], on_failure="skip")
    with pytest.raises(CalibrationError, match="pairs"):
        bsl_motions_from_maps(maps, pairs=[(1, 0)])


# ------------------------------------------------------------------ degeneracies


def test_too_few_pairs():
    traj = motion()
    bsl = bsl_pairs(traj, T_MAPS[:MIN_PAIRS])
    B = np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl.T_L0_L1])
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate_camera_dvl(bsl, B)


def test_rotation_about_one_axis_is_degenerate():
    """Yaw-only motion (rotation about W z) with translation: t_L_D along the axis is unobservable."""
    t = np.arange(10.0)
    T_W_L = np.array([transform_from(rotation_about_axis([0, 0, 1], 0.3 * np.sin(0.7 * s)),
                                     [0.1 * s, 0.05 * np.cos(s), 0.0]) for s in t])
    bsl = RelativeMotions(t[:-1], t[1:], invert_transform_batch(T_W_L[:-1]) @ T_W_L[1:])
    B = np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl.T_L0_L1])
    with pytest.raises(CalibrationError, match="one axis only"):
        calibrate_camera_dvl(bsl, B)
    # pure translation: no rotation at all
    T_W_L[:, :3, :3] = np.eye(3)
    bsl = RelativeMotions(t[:-1], t[1:], invert_transform_batch(T_W_L[:-1]) @ T_W_L[1:])
    with pytest.raises(CalibrationError, match="non-parallel axes"):
        calibrate_camera_dvl(bsl, bsl.T_L0_L1)


def test_mismatched_motions_are_refused():
    """DVL motions that do not match the BSL ones (a DR stuck by drop-outs, a wrong pairing)."""
    traj = motion()
    bsl = bsl_pairs(traj, T_MAPS)
    stuck = np.broadcast_to(np.eye(4), (len(bsl), 4, 4)).copy()
    with pytest.raises(CalibrationError, match="disagree"):
        calibrate_camera_dvl(bsl, stuck)
    B = np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl.T_L0_L1])
    with pytest.raises(CalibrationError, match="disagree"):
        calibrate_camera_dvl(bsl, B[::-1].copy())


def test_input_errors():
    traj = motion()
    bsl = bsl_pairs(traj, T_MAPS)
    with pytest.raises(CalibrationError, match=r"\(40, 4, 4\)"):
        calibrate_camera_dvl(bsl, bsl.T_L0_L1[:5])
    with pytest.raises(CalibrationError, match="DvlDeadReckoning"):
        calibrate_camera_dvl(bsl, bsl.T_L0_L1, estimate_time_offset=True)
    with pytest.raises(CalibrationError, match="loss"):
        calibrate_camera_dvl(bsl, bsl.T_L0_L1, loss="l2")
    with pytest.raises(CalibrationError, match="does not cover"):
        calibrate_camera_dvl(bsl, dead_reckoning(traj, t_end=10.0))
    with pytest.raises(CalibrationError, match="at least 2"):
        hand_eye(bsl.T_L0_L1[:1], bsl.T_L0_L1[:1])
    with pytest.raises(CalibrationError, match="weights"):
        hand_eye(bsl.T_L0_L1, bsl.T_L0_L1, weights=-np.ones(len(bsl)))
    with pytest.raises(CalibrationError, match="later than"):
        RelativeMotions(np.array([1.0]), np.array([1.0]), np.eye(4)[None])


# ------------------------------------------------------------------ end to end: fast scans + DVL dead reckoning


def _calibration_field_scene():
    """A 2.4 x 2.8 x 1.4 m tank (W z-up, floor at z = 0) with nine tilted boxes on the floor:
    structure in every local map (the paper calibrates 'in some structured scenes')."""
    from scenes.loader import PACKAGE_DIR, scene_from_dict

    rng = np.random.default_rng(5)
    targets = [{"type": "tank", "size_m": [2.4, 1.4, 2.8],
                "pose": {"position_m": [0.0, 0.0, 0.7], "rotation_deg": [-90, 0, 0]}}]  # open side up (+z)
    for i in range(3):
        for j in range(3):
            s = rng.uniform(0.06, 0.12, 3)
            targets.append({"type": "box", "size_m": s.tolist(), "pose": {
                "position_m": [-0.17 + 0.17 * i + rng.uniform(-0.03, 0.03), 0.13 + 0.17 * j + rng.uniform(-0.03, 0.03),
                               s[2] / 2],
                "rotation_deg": [rng.uniform(-25, 25), rng.uniform(-25, 25), rng.uniform(0, 90)]}})
    return scene_from_dict({"name": "calibration field", "rig": "rov_scanner", "water": None, "targets": targets,
                            "sequence": {"galvo_angles_deg": [0.0]}}, "calibration_field", base_dir=PACKAGE_DIR)


def _orbit(duration_s, seed):
    """Seeded smooth motion about a pivot on the box field (up to 25 deg about each axis at
    0.1-0.3 Hz, plus +-0.1 m of free translation): the camera keeps looking at the
    structure, so maps seconds apart still overlap. A C2 spline through 20 Hz samples."""
    from recon.motion import poses_trajectory

    z = np.array([0.0, np.cos(np.pi / 4), -np.sin(np.pi / 4)])  # looking along +y, 45 deg down
    x = np.array([1.0, 0.0, 0.0])
    T_W_base = transform_from(np.column_stack([x, np.cross(z, x), z]), [0.0, -0.35, 0.65])
    T_W_P = transform_from(np.eye(3), [0.0, 0.3, 0.05])
    osc = exciting_trajectory(duration_s, seed, rotation_amplitude_deg=25.0, rotation_freq_hz=(0.1, 0.3),
                              translation_amplitude_m=0.1, translation_freq_hz=(0.05, 0.15), T_W_base=np.eye(4))
    ts = np.arange(0.0, duration_s, 0.05)
    return poses_trajectory(ts, T_W_P[None] @ osc.pose(ts) @ (invert_transform(T_W_P) @ T_W_base)[None])


def end_to_end_inputs():
    """Fast scans (160x128 cameras, 0.02 px centreline noise) over 0.6 s galvo sweeps every 1.2 s
    of the orbit about the calibration field, local maps with the true in-window motion, and the
    renderer's DVL dead reckoning (default noise). Shared with bench_gicp. Returns a dict."""
    from bsl_sensors.dvl import DvlNoise, synthesize_dvl_dead_reckoning
    from recon.reconstruct import scan_from_centrelines, stripe_axis
    from recon.rig import rig_from_spec
    from renderer.fast_scan import FastScanner
    from renderer.groundtruth import SceneRaycaster
    from scenes.geometry import scene_meshes

    scene = _calibration_field_scene()
    X = scene.rig.T_L_D.as_matrix()
    rig = rig_from_spec(scene.rig, 0.125)
    caster = SceneRaycaster(scene_meshes(scene))
    n_maps, win, period = 12, 0.6, 1.2
    traj = _orbit(n_maps * period + 1.0, seed=2)
    scanner = FastScanner(rig, caster, stripe_axis(rig), n_rays=160)
    starts = 0.25 + period * np.arange(n_maps)
    n_per = int(round(win * 40.0))  # 40 Hz scans
    times = (starts[:, None] + np.arange(n_per)[None] / 40.0).ravel()
    phase = (times - np.repeat(starts, n_per)) / win
    angles = np.deg2rad(7.0) * -np.cos(np.pi * phase)  # one sweep of the sheet over +-14 deg per window
    scans = []
    for k, (t, a) in enumerate(zip(times, angles)):
        fs = scanner.scan(traj.pose(t), a, 0.02, k)
        scans.append(scan_from_centrelines(rig, fs.left.uv, fs.right.uv, frame=k, timestamp_s=float(t)))
    maps = local_maps(scans, traj, np.c_[starts, starts + win])
    dr = synthesize_dvl_dead_reckoning(traj, X, np.arange(0.0, traj.t_end_s, 1 / 12), caster, DvlNoise(), 3)
    return {"X": X, "traj": traj, "scans": scans, "maps": maps, "dr": dr, "n_maps": n_maps}


@pytest.mark.slow
def test_end_to_end_fast_scans_and_dead_reckoning():
    """End-to-end inputs (:func:`end_to_end_inputs`); GICP between maps 1 and 2 apart, initialised
    from the DR through a 'physical measurement' (this seed draws a DVL scale error of about 1 %).
    T_L_D within <= 5 mm and <= 0.2 deg."""
    from calib.dvl_motions import bsl_motions_from_maps

    e = end_to_end_inputs()
    X, traj, maps, dr, n_maps = e["X"], e["traj"], e["maps"], e["dr"], e["n_maps"]

    physical = perturbed_extrinsic(X, 0.01, 2.0, seed=0)
    pairs = np.array([(i, i + d) for d in (1, 2) for i in range(n_maps - d)])
    t_maps = np.array([mp.t_s for mp in maps])
    B = dvl_relative_motions(dr, t_maps[pairs[:, 0]], t_maps[pairs[:, 1]])
    init = physical[None] @ B @ invert_transform(physical)[None]
    bsl, skipped = bsl_motions_from_maps(maps, pairs=pairs, init_T_L0_L1=init, on_failure="skip")
    assert len(bsl) >= 15, skipped
    A_true = np.array([invert_transform(traj.pose(a)) @ traj.pose(b) for a, b in zip(bsl.t0_s, bsl.t1_s)])
    gicp_err = np.array([pose_error(a, t)[0] for a, t in zip(bsl.T_L0_L1, A_true)])
    assert np.median(gicp_err) < 2e-3

    res = calibrate_camera_dvl(bsl, dr, estimate_scale=True)
    dt, dr_deg = pose_error(res.T_L_D, X)
    assert dt <= 5e-3 and dr_deg <= 0.2, (dt, dr_deg, res.summary())
    # the scale error the renderer drew is found: compare with the DR's own displacement ratio to the truth
    B_dr = dvl_relative_motions(dr, bsl.t0_s, bsl.t1_s)
    B_true = invert_transform(X)[None] @ A_true @ X[None]
    s_emp = np.median(np.linalg.norm(B_dr[:, :3, 3], axis=1) / np.linalg.norm(B_true[:, :3, 3], axis=1)) - 1.0
    assert abs(res.scale_error - s_emp) < 0.5 * abs(s_emp) + 1e-3, (res.scale_error, s_emp)  # 1.27 % vs 0.98 %
    # Fig. 8: the calibrated extrinsic maps the DR motions onto the GICP ones better
    ev_cal = evaluate_extrinsic(res.T_L_D, bsl, dr, scale_error=res.scale_error)
    ev_phys = evaluate_extrinsic(physical, bsl, dr)
    assert ev_cal.mean_position_error_m < 0.5 * ev_phys.mean_position_error_m
