"""Fusion test cases shared by tests/recon/test_fusion.py, tests/recon/test_streaming_fusion.py and
tests/benchmarks/bench_fusion.py: the paper's Table II extrinsics, an ROV-like trajectory, its
synthesised IMU (400 Hz) / DVL (12 Hz) / pressure (60 Hz) streams and the true initial state."""
import numpy as np

from bsl_sensors.dvl import synthesize_dvl
from bsl_sensors.imu import imu_timestamps, synthesize_imu
from bsl_sensors.pressure import synthesize_pressure
from recon.fusion import InitialState, NavExtrinsics
from recon.navdata import DvlStream, NavStreams
from recon.se3 import orthonormalize_rotation
from recon.trajectory import exciting_trajectory


def table_ii(M):
    T = np.array(M, dtype=float)
    T[:3, :3] = orthonormalize_rotation(T[:3, :3])
    return T


T_L_I = table_ii([[0.9959, -0.0885, 0.0195, 0.0312], [0.0163, -0.0364, -0.9992, 0.0530],
                   [0.0891, 0.9954, -0.0348, -0.0479], [0, 0, 0, 1]])
T_L_D = table_ii([[-0.2092, 0.9687, -0.1338, 0.1582], [-0.0672, 0.1222, 0.9902, 0.0222],
                   [0.9756, 0.2161, -0.0396, -0.3546], [0, 0, 0, 1]])
T_L_P = np.eye(4)
T_L_P[:3, 3] = [0.05, -0.10, -0.20]
EXT = NavExtrinsics(T_L_I, T_L_D, T_L_P)
DENSITY = 997.0


def rov_trajectory(seed, duration_s):
    """ROV-like smooth motion: +-15 deg, +-0.3 m, 0.05-0.4 Hz, camera looking down 1 m below the surface."""
    base = np.diag([1.0, -1.0, -1.0, 1.0])
    base[2, 3] = -1.0
    return exciting_trajectory(duration_s, seed, rotation_amplitude_deg=15.0, rotation_freq_hz=(0.1, 0.4),
                               translation_amplitude_m=0.3, translation_freq_hz=(0.05, 0.3), T_W_base=base)


def nav_streams(traj, duration_s, *, imu_t0=0.0, dvl_t0=0.0, rng=None, imu_noise=None, dvl_noise=None,
             pressure_noise=None, bias_gyro=(0, 0, 0), bias_accel=(0, 0, 0), dvl_valid=None):
    imu = synthesize_imu(traj, T_L_I, imu_timestamps(imu_t0, duration_s + 0.01, 400.0), noise=imu_noise,
                         seed=rng, initial_bias_gyro=bias_gyro, initial_bias_accel=bias_accel).as_stream()
    td = dvl_t0 + np.arange(0.0, duration_s - dvl_t0 + 1e-9, 1.0 / 12.0)
    dvl = synthesize_dvl(traj, T_L_D, td, noise=dvl_noise, rng=rng)
    if dvl_valid is not None:
        dvl = DvlStream(dvl.t_s, dvl.velocity_D_m_s, dvl_valid(dvl.t_s))
    tp = np.arange(0.0, duration_s + 1e-9, 1.0 / 60.0)
    pressure = synthesize_pressure(traj, tp, T_L_P, 0.0, DENSITY, noise=pressure_noise, rng=rng)
    return NavStreams(imu=imu, dvl=dvl, pressure=pressure)


def true_initial(traj, t=0.0):
    return InitialState(t, traj.pose(t), traj.velocity_world(t))
