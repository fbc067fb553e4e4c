"""recon.streaming_fusion.StreamingFusion (the closed loop's estimator) against the batch recon.fusion.fuse.

Ground truth for the comparison: the batch estimator on the same streams
(itself tested against the exact trajectory in tests/recon/test_fusion.py)
and the trajectory's exact pose."""
from __future__ import annotations

import numpy as np
import pytest

from bsl_sensors.dvl import DvlNoise
from bsl_sensors.imu import ImuNoise
from bsl_sensors.pressure import PressureNoise
from recon.fusion import FusionConfig, FusionError, fuse
from recon.navdata import DvlStream, ImuStream, NavStreams, PressureStream
from recon.streaming_fusion import StreamingFusion
from tests.recon.fusion_cases import EXT, nav_streams, rov_trajectory, true_initial

DURATION = 4.0


@pytest.fixture(scope="module")
def data():
    traj = rov_trajectory(5, DURATION)
    st = nav_streams(traj, DURATION, rng=np.random.default_rng(2), imu_noise=ImuNoise(), dvl_noise=DvlNoise(),
                  pressure_noise=PressureNoise(), bias_gyro=(0.001, -0.002, 0.0005))
    return traj, st


def _chunk(st: NavStreams, t0: float, t1: float) -> NavStreams:
    def sel(t):
        return (t > t0) & (t <= t1) if t0 > 0 else (t <= t1)
    i, d, p = sel(st.imu.t_s), sel(st.dvl.t_s), sel(st.pressure.t_s)
    return NavStreams(imu=ImuStream(st.imu.t_s[i], st.imu.gyro_rad_s[i], st.imu.accel_m_s2[i]),
                      dvl=DvlStream(st.dvl.t_s[d], st.dvl.velocity_D_m_s[d], st.dvl.valid[d]),
                      pressure=PressureStream(st.pressure.t_s[p], st.pressure.pressure_pa[p]))


@pytest.mark.parametrize("mode", ["fusion", "fusion_no_pressure"])
def test_streaming_equals_the_batch_epochs_and_causal_poses(data, mode):
    traj, st = data
    cfg = FusionConfig(mode=mode, surface_z_m=0.0, density_kg_m3=997.0)
    q = np.arange(0.05, DURATION - 0.05, 0.1)
    batch = fuse(st, EXT, true_initial(traj), q, cfg)
    sf = StreamingFusion(EXT, true_initial(traj), cfg)
    edges = np.round(np.arange(0.0, DURATION + 1e-9, 0.05), 10)
    poses = {}
    for t0, t1 in zip(edges[:-1], edges[1:]):
        sf.add(_chunk(st, t0, t1), process=False)
        for tq in q[(q > t0 - 1e-12) & (q <= t1 + 1e-12)]:
            poses[float(tq)] = sf.pose(tq)[0]  # before the epoch ending in this chunk is run: causal
        sf.process()
    ep_t = np.array([e[0] for e in sf.epochs])
    n = len(ep_t)
    assert n >= 14
    np.testing.assert_allclose(ep_t, batch.epoch_t_s[:n], atol=1e-12)
    np.testing.assert_allclose(np.array([e[2] for e in sf.epochs]), batch.epoch_covariance[:n],
                               atol=1e-8, rtol=1e-6)
    T = np.array([poses[float(t)] for t in q])
    # the batch inserts the query times into the integration grid: agreement to that subdivision's error
    np.testing.assert_allclose(T[:, :3, 3], batch.T_W_L[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(T[:, :3, :3], batch.T_W_L[:, :3, :3], atol=1e-7)
    # and both follow the truth (noisy sensors, 4 s)
    assert np.abs(T[:, :3, 3] - traj.pose(q)[:, :3, 3]).max() < 0.02


def test_bounded_memory_and_velocity(data):
    traj, st = data
    sf = StreamingFusion(EXT, true_initial(traj), FusionConfig(surface_z_m=0.0, density_kg_m3=997.0))
    edges = np.round(np.arange(0.0, DURATION + 1e-9, 0.25), 10)
    for t0, t1 in zip(edges[:-1], edges[1:]):
        sf.add(_chunk(st, t0, t1))
        assert sf._imu_t.size <= 0.25 * 400 + 3  # only the samples since the last anchor
    t = sf.last_imu_t_s - 0.01
    if t < sf.anchor_t_s:
        t = sf.last_imu_t_s
    _, v = sf.pose(t)
    np.testing.assert_allclose(v, traj.velocity_world(t), atol=0.02)


def test_bad_use_raises(data):
    traj, st = data
    with pytest.raises(FusionError):
        StreamingFusion(EXT, true_initial(traj), FusionConfig(mode="imu_only"))
    sf = StreamingFusion(EXT, true_initial(traj), FusionConfig())
    with pytest.raises(FusionError):
        sf.pose(0.0)  # no data yet
    sf.add(_chunk(st, 0.0, 0.5))
    with pytest.raises(FusionError):
        sf.add(_chunk(st, 0.0, 0.5))  # the same samples again
    with pytest.raises(FusionError):
        sf.pose(3.0)  # after the last sample
