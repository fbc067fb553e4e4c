"""Speed and accuracy of the multi-rate fusion (recon.fusion) on the full sensor set.

Run: ``python -m tests.benchmarks.bench_fusion``. Prints figures; asserts nothing.

60 s of ROV-like motion (+-15 deg, +-0.3 m, 0.05-0.4 Hz), paper rates (IMU
400 Hz, DVL 12 Hz, pressure 60 Hz, scans 40 Hz), Table II extrinsics, default
simulator noise (IMU ADIS16448 / EuRoC with random walks and turn-on biases,
DVL 2 mm/s + 0.5 % scale, pressure 20 Pa + 0.2 mbar resolution). Speed is
the best of 3 wall times on one core (BLAS threads pinned to 1) as a multiple
of real time; accuracy is the per-axis RMSE of the 40 Hz scan poses.
"""

from __future__ import annotations

import os
import sys

if "numpy" not in sys.modules:
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from bsl_sensors.dvl import DvlNoise, synthesize_dvl  # noqa: E402
from bsl_sensors.imu import ImuNoise, imu_timestamps, synthesize_imu  # noqa: E402
from bsl_sensors.pressure import PressureNoise, synthesize_pressure  # noqa: E402
from recon.fusion import MODES, FusionConfig, InitialState, NavExtrinsics, fuse  # noqa: E402
from recon.navdata import NavStreams  # noqa: E402
from recon.trajectory import exciting_trajectory  # noqa: E402
from tests.benchmarks.timing import best_time  # noqa: E402
from tests.recon.fusion_cases import T_L_D, T_L_I, T_L_P  # noqa: E402  (Table II, as the tests use them)

DURATION_S = 60.0


def _setup(seed: int = 0):
    base = np.diag([1.0, -1.0, -1.0, 1.0])
    base[2, 3] = -1.0
    traj = exciting_trajectory(DURATION_S, seed, rotation_amplitude_deg=15.0, rotation_freq_hz=(0.1, 0.4),
                               translation_amplitude_m=0.3, translation_freq_hz=(0.05, 0.3), T_W_base=base)
    rng = np.random.default_rng(seed)
    imu = synthesize_imu(traj, T_L_I, imu_timestamps(0.0, DURATION_S, 400.0), noise=ImuNoise(), seed=rng,
                         initial_bias_gyro=rng.normal(0, 2e-3, 3), initial_bias_accel=rng.normal(0, 0.03, 3))
    dvl = synthesize_dvl(traj, T_L_D, np.arange(0.0, DURATION_S + 1e-9, 1 / 12), noise=DvlNoise(), rng=rng)
    pr = synthesize_pressure(traj, np.arange(0.0, DURATION_S + 1e-9, 1 / 60), T_L_P, 0.0, 997.0,
                             noise=PressureNoise(), rng=rng)
    streams = NavStreams(imu=imu.as_stream(), dvl=dvl, pressure=pr)
    q = np.arange(0.0, DURATION_S, 1 / 40)
    return traj, streams, NavExtrinsics(T_L_I, T_L_D, T_L_P), InitialState(0.0, traj.pose(0.0),
                                                                            traj.velocity_world(0.0)), q


def run() -> None:
    traj, streams, ext, init, q = _setup()
    truth = traj.pose(q)[:, :3, 3]
    print(f"fusion on {DURATION_S:.0f} s of data (IMU {len(streams.imu)}, DVL {len(streams.dvl)}, "
          f"pressure {len(streams.pressure)} samples, {q.size} scan queries), one core:")
    print(f"{'mode':<20} {'wall s':>8} {'x real time':>12} {'RMSE x / y / z, mm':>30}")
    for mode in MODES:
        cfg = FusionConfig(mode=mode)
        res = fuse(streams, ext, init, q, cfg)
        wall = best_time(lambda: fuse(streams, ext, init, q, cfg), 3)
        rmse = np.sqrt(np.mean((res.T_W_L[:, :3, 3] - truth) ** 2, axis=0)) * 1e3
        print(f"{mode:<20} {wall:8.3f} {DURATION_S / wall:12.0f} {rmse[0]:10.1f}{rmse[1]:10.1f}{rmse[2]:10.1f}")
    print("target: fusion >= 100x real time")


if __name__ == "__main__":
    run()
