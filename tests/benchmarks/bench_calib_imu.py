"""Accuracy and speed of the camera-IMU calibration (calib.imu) over seeds.

Run: ``python -m tests.benchmarks.bench_calib_imu``. Prints figures; asserts nothing.

Each seed draws an exciting trajectory (recon.trajectory.exciting_trajectory),
a time offset in +-20 ms and turn-on biases; the IMU is the paper's Table II
T_L_I at 400 Hz with the default (ADIS16448 / EuRoC) noise, random walks
included, and camera poses at 20 Hz carry PnP-like noise (0.1 mm, 0.01 deg per
axis). The noise-free rows use exact poses and a noise-free IMU (biases kept).
"""

from __future__ import annotations

import os
import sys

if "numpy" not in sys.modules:
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from bsl_sensors.imu import ImuNoise, imu_timestamps, simulate_camera_poses, synthesize_imu  # noqa: E402
from calib.imu import calibrate_camera_imu  # noqa: E402
from recon.se3 import orthonormalize_rotation, transform_from  # noqa: E402
from recon.trajectory import exciting_trajectory  # noqa: E402

TABLE_II_T_L_I = np.array([  # paper Table II as printed (IMU -> left camera)
    [0.9959, -0.0885, 0.0195, 0.0312],
    [0.0163, -0.0364, -0.9992, 0.0530],
    [0.0891, 0.9954, -0.0348, -0.0479],
    [0.0, 0.0, 0.0, 1.0],
])


def _one(seed: int, noisy: bool, duration_s: float, camera_rate_hz: float, knot_spacing_s: float) -> dict:
    T_L_I = transform_from(orthonormalize_rotation(TABLE_II_T_L_I[:3, :3]), TABLE_II_T_L_I[:3, 3])
    rng = np.random.default_rng(seed)
    td = rng.uniform(-0.02, 0.02)
    bg, ba = rng.normal(0, 0.005, 3), rng.normal(0, 0.05, 3)
    traj = exciting_trajectory(duration_s + 1.0, seed=rng)
    t_cam = np.arange(0.5, duration_s + 0.5, 1.0 / camera_rate_hz)
    t_imu = imu_timestamps(0.3, duration_s + 0.7)
    noise = ImuNoise()
    if noisy:
        imu = synthesize_imu(traj, T_L_I, t_imu, noise=noise, seed=rng, time_offset_s=td,
                             initial_bias_gyro=bg, initial_bias_accel=ba)
        T_W_L = simulate_camera_poses(traj, t_cam, seed=rng)
    else:
        imu = synthesize_imu(traj, T_L_I, t_imu, time_offset_s=td, initial_bias_gyro=bg, initial_bias_accel=ba)
        T_W_L = traj.pose(t_cam)
    t0 = time.perf_counter()
    res = calibrate_camera_imu(t_cam, T_W_L, imu.t_s, imu.gyro_rad_s, imu.accel_m_s2,
                               gyro_noise_density=noise.gyro_noise_density,
                               accel_noise_density=noise.accel_noise_density, knot_spacing_s=knot_spacing_s)
    wall = time.perf_counter() - t0
    return {
        "rot_deg": math.degrees(Rotation.from_matrix(res.T_L_I[:3, :3].T @ T_L_I[:3, :3]).magnitude()),
        "trans_mm": 1e3 * float(np.linalg.norm(res.T_L_I[:3, 3] - T_L_I[:3, 3])),
        "td_ms": 1e3 * abs(res.time_offset_s - td),
        "wall_s": wall,
        "iterations": res.iterations,
        "converged": res.converged,
    }


def run(seeds=range(5), duration_s: float = 30.0, camera_rate_hz: float = 20.0, knot_spacing_s: float = 0.1) -> dict:
    """Calibrate noise-free and noisy data for each seed; print per-seed rows and mean / std / max.

    Returns
    -------
    dict
        ``{"noise_free": [...], "noisy": [...]}``, one dict per seed with ``rot_deg``,
        ``trans_mm``, ``td_ms`` (absolute errors), ``wall_s``, ``iterations``, ``converged``.
    """
    out = {}
    print(f"camera-IMU calibration: {duration_s:g} s, camera {camera_rate_hz:g} Hz, IMU 400 Hz, "
          f"knots {knot_spacing_s:g} s (degree 5)")
    for label, noisy in (("noise_free", False), ("noisy", True)):
        rows = [_one(int(s), noisy, duration_s, camera_rate_hz, knot_spacing_s) for s in seeds]
        out[label] = rows
        print(f"\n{label}:")
        print(f"  {'seed':>4} {'rot [deg]':>11} {'trans [mm]':>11} {'t_d [ms]':>11} {'wall [s]':>9} {'iters':>6} conv")
        for s, r in zip(seeds, rows):
            print(f"  {s:>4} {r['rot_deg']:11.2e} {r['trans_mm']:11.2e} {r['td_ms']:11.2e} {r['wall_s']:9.2f} "
                  f"{r['iterations']:>6} {r['converged']}")
        for stat, fn in (("mean", np.mean), ("std", np.std), ("max", np.max)):
            v = {k: fn([r[k] for r in rows]) for k in ("rot_deg", "trans_mm", "td_ms", "wall_s")}
            print(f"  {stat:>4} {v['rot_deg']:11.2e} {v['trans_mm']:11.2e} {v['td_ms']:11.2e} {v['wall_s']:9.2f}")
    return out


if __name__ == "__main__":
    run()
