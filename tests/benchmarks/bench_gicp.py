"""GICP per pair (our wrapper vs small_gicp's own call) and camera-DVL calibration time and accuracy.

Run: ``python -m tests.benchmarks.bench_gicp``. Prints figures; asserts nothing.

1. GICP on exact laser sweeps of the tank-with-boxes scene of
   tests/recon/test_registration.py (two rig poses, 8 deg / 7 cm apart):
   ``recon.registration.register`` against ``small_gicp.align`` on the same
   clouds with the same parameters (5 mm voxels, 20 neighbours, 3 cm
   correspondences, 30 iterations, one thread), whole call (preprocessing
   included) and align-only on clouds prepared once; plus our default
   coarse-to-fine call. Pose errors against the true relative pose.
2. Calibration (calib.dvl.calibrate_camera_dvl) on 40 matched synthetic pairs
   with GICP-like and DR-like noise: wall time and error over seeds, with and
   without the time offset / scale unknowns; Fig. 8 (calibrated vs a physical
   measurement 1 cm / 2 deg off, on a held-out run).
3. The end-to-end chain of tests/calib/test_dvl.py (fast scans -> local maps ->
   GICP pairs -> calibration with the renderer's DVL dead reckoning): time of
   each stage and the final error.
"""
from __future__ import annotations

import os
import sys

if "numpy" not in sys.modules:
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402
import small_gicp  # noqa: E402

from calib.dvl import calibrate_camera_dvl, evaluate_extrinsic, perturbed_extrinsic  # noqa: E402
from calib.dvl_motions import RelativeMotions, bsl_motions_from_maps, dvl_relative_motions  # noqa: E402
from recon.registration import GicpParams, prepare_cloud, register, register_prepared  # noqa: E402
from recon.se3 import invert_transform, rotation_about_axis, transform_from  # noqa: E402
from scenes.loader import PACKAGE_DIR, scene_from_dict  # noqa: E402
from tests.benchmarks.timing import best_time  # noqa: E402
from tests.calib.test_dvl import (T_L_D_TRUE, add_noise, bsl_pairs,  # noqa: E402
                                  dead_reckoning, motion, pose_error)
from tests.recon.test_registration import T_W_BASE, TANK_WITH_BOXES, Sweeper  # noqa: E402


def _gicp() -> None:
    sw = Sweeper(scene_from_dict(TANK_WITH_BOXES, "tank_with_boxes", base_dir=PACKAGE_DIR))
    T12 = transform_from(rotation_about_axis((1.0, -0.2, 0.5), np.deg2rad(8.0)), (-0.05, 0.03, 0.04))
    P1, P2 = sw.local_map(T_W_BASE), sw.local_map(T_W_BASE @ T12)
    p = GicpParams(coarse_resolution_m=None)
    kw = dict(registration_type="GICP", max_correspondence_distance=p.max_correspondence_distance_m,
              num_threads=1, max_iterations=p.max_iterations)
    print(f"clouds: {len(P1)} and {len(P2)} points; true motion 8.0 deg, {np.linalg.norm(T12[:3, 3]) * 100:.1f} cm")
    print(f"{'call (best of 9, each pair of rows interleaved)':58s} {'time ms':>8s} {'err mm':>8s} {'err deg':>8s}")

    def pair(label_a, fa, label_b, fb, repeats=9):
        best = [np.inf, np.inf]
        out = [None, None]
        for _ in range(repeats):
            for i, f in enumerate((fa, fb)):
                t0 = time.perf_counter()
                out[i] = f()
                best[i] = min(best[i], time.perf_counter() - t0)
        for label, t, r in zip((label_a, label_b), best, out):
            dt, dr = pose_error(np.asarray(r.T_target_source), T12)
            print(f"{label:58s} {t * 1e3:8.1f} {dt * 1e3:8.4f} {dr:8.5f}")

    # whole calls: small_gicp's numpy call preprocesses with its own neighbour count (the
    # prepared rows below compare like with like)
    pair("register (fine stage only), preprocessing included", lambda: register(P1, P2, params=p),
         "small_gicp.align(numpy), preprocessing included",
         lambda: small_gicp.align(P1, P2, downsampling_resolution=p.downsampling_resolution_m, **kw))
    tgt, src = prepare_cloud(P1, 0.005, 20), prepare_cloud(P2, 0.005, 20)
    pair("register_prepared (align + checks), prepared clouds", lambda: register_prepared(tgt, src, params=p),
         "small_gicp.align(PointCloud, KdTree), same prepared clouds",
         lambda: small_gicp.align(tgt.cloud, src.cloud, tgt.tree, **kw))
    t_def = best_time(lambda: register(P1, P2), 5)
    default = register(P1, P2)
    dt, dr = pose_error(default.T_target_source, T12)
    print(f"{'register (default: 2 cm coarse stage, then 5 mm)':58s} {t_def * 1e3:8.1f} {dt * 1e3:8.4f} {dr:8.5f}")
    t_prep = best_time(lambda: (prepare_cloud(P1, 0.005, 20), prepare_cloud(P2, 0.005, 20)), 5)
    print(f"preparing both clouds (5 mm voxels, covariances, KD-tree): {t_prep * 1e3:.1f} ms; "
          f"{tgt.n_points} / {src.n_points} points; fitness {default.fitness:.2f}, "
          f"observability {default.observability:.3f}")


def _calibration() -> None:
    print(f"\n{'case':44s} {'time ms':>8s} {'max err mm':>10s} {'max err deg':>11s}  (8 seeds, 40 pairs)")
    t_maps = np.arange(0.5, 40.6, 1.0)
    cases = [("matched pairs, huber", {}), ("matched pairs, + DVL scale", {"estimate_scale": True})]
    for label, kw in cases:
        times, errs = [], []
        for seed in range(8):
            rng = np.random.default_rng(100 + seed)
            bsl = bsl_pairs(motion(seed=seed), t_maps)
            B = np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl.T_L0_L1])
            A_n = RelativeMotions(bsl.t0_s, bsl.t1_s, add_noise(bsl.T_L0_L1, rng, np.deg2rad(0.01), 2e-4))
            B_n = add_noise(B, rng, 1.5e-3, 2e-3)
            t0 = time.perf_counter()
            res = calibrate_camera_dvl(A_n, B_n, **kw)
            times.append(time.perf_counter() - t0)
            errs.append(pose_error(res.T_L_D, T_L_D_TRUE))
        e = np.array(errs)
        print(f"{label:44s} {np.median(times) * 1e3:8.1f} {e[:, 0].max() * 1e3:10.2f} {e[:, 1].max():11.3f}")
    times, errs, tds = [], [], []
    for seed in range(4):
        traj = motion(seed=seed)
        bsl = bsl_pairs(traj, t_maps)
        dr = dead_reckoning(traj, rate_hz=12.0, t_end=41.0, time_offset_s=0.025)
        t0 = time.perf_counter()
        res = calibrate_camera_dvl(bsl, dr, estimate_time_offset=True, max_time_offset_s=0.1)
        times.append(time.perf_counter() - t0)
        errs.append(pose_error(res.T_L_D, T_L_D_TRUE))
        tds.append(abs(res.time_offset_s - 0.025))
    e = np.array(errs)
    print(f"{'exact 12 Hz DR, 25 ms offset (4 seeds)':44s} {np.median(times) * 1e3:8.1f} {e[:, 0].max() * 1e3:10.3f} "
          f"{e[:, 1].max():11.4f}  time offset error max {max(tds) * 1e3:.3f} ms")
    # Fig. 8 on a held-out run
    rng = np.random.default_rng(11)
    bsl_t = bsl_pairs(motion(seed=6), t_maps)
    B_t = add_noise(np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl_t.T_L0_L1]), rng, 1.5e-3,
                    2e-3)
    cal = calibrate_camera_dvl(bsl_t, B_t).T_L_D
    bsl_h = bsl_pairs(motion(seed=7), t_maps)
    B_h = add_noise(np.array([invert_transform(T_L_D_TRUE) @ A @ T_L_D_TRUE for A in bsl_h.T_L0_L1]), rng, 1.5e-3,
                    2e-3)
    print("Fig. 8 (held-out run, per-pair position error, mean +- std):")
    for label, X in (("calibrated", cal), ("physical (1 cm, 2 deg off)", perturbed_extrinsic(T_L_D_TRUE, 0.01, 2.0, 3)),
                     ("truth", T_L_D_TRUE)):
        ev = evaluate_extrinsic(X, bsl_h, B_h)
        print(f"  {label:28s} {ev.mean_position_error_m * 1e3:6.2f} +- {ev.std_position_error_m * 1e3:5.2f} mm; "
              f"chained trajectory mean {ev.mean_trajectory_error_m * 1e3:6.2f} mm")


def _end_to_end() -> None:
    from tests.calib.test_dvl import end_to_end_inputs

    t0 = time.perf_counter()
    e = end_to_end_inputs()
    t1 = time.perf_counter()
    X, traj, scans, maps, dr, n_maps = e["X"], e["traj"], e["scans"], e["maps"], e["dr"], e["n_maps"]
    physical = perturbed_extrinsic(X, 0.01, 2.0, seed=0)
    pairs = np.array([(i, i + d) for d in (1, 2) for i in range(n_maps - d)])
    t_maps = np.array([mp.t_s for mp in maps])
    B = dvl_relative_motions(dr, t_maps[pairs[:, 0]], t_maps[pairs[:, 1]])
    t2 = time.perf_counter()
    bsl, skipped = bsl_motions_from_maps(maps, pairs=pairs, init_T_L0_L1=physical[None] @ B @ invert_transform(
        physical)[None], on_failure="skip")
    t3 = time.perf_counter()
    res = {kw: calibrate_camera_dvl(bsl, dr, estimate_scale=kw) for kw in (False, True)}
    t4 = time.perf_counter()
    A_true = np.array([invert_transform(traj.pose(a)) @ traj.pose(b) for a, b in zip(bsl.t0_s, bsl.t1_s)])
    g = np.array([pose_error(a, t) for a, t in zip(bsl.T_L0_L1, A_true)])
    print(f"\nend to end: {len(scans)} fast scans + local maps + DR {t1 - t0:.1f} s, "
          f"GICP {len(pairs)} pairs {t3 - t2:.2f} s ({len(skipped)} refused), calibration x2 {t4 - t3:.2f} s")
    print(f"  GICP error per pair: median {np.median(g[:, 0]) * 1e3:.2f} mm / {np.median(g[:, 1]):.3f} deg, "
          f"max {g[:, 0].max() * 1e3:.2f} mm / {g[:, 1].max():.3f} deg")
    for kw, r in res.items():
        dt, dr_deg = pose_error(r.T_L_D, X)
        print(f"  T_L_D error {'with' if kw else 'without'} the DVL scale unknown: {dt * 1e3:.2f} mm, {dr_deg:.3f} deg"
              + (f" (scale {r.scale_error * 100:+.2f} %)" if kw else ""))
    print("  physical measurement: 10.00 mm, 2.000 deg")


def run() -> None:
    _gicp()
    _calibration()
    _end_to_end()


if __name__ == "__main__":
    run()
