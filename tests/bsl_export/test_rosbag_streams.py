"""ROS 2 bag export of the DVL and pressure streams (and a static-rig ground truth) on a
dataset written from known arrays (no rendering; the rendered plane scene's DVL sees no bottom)."""
from __future__ import annotations

import numpy as np
import pytest

from bsl_export.rosbag import export_rosbag
from tests.bsl_dataset.fake_dataset import write_fake_dataset
from tests.bsl_export.bag_reading import EPOCH, read_rosbags


def test_dvl_pressure_messages(tmp_path):
    truth = write_fake_dataset(tmp_path / "ds", exr=False, imu=False, dvl=True)
    export_rosbag(tmp_path / "ds", tmp_path / "bag", epoch_ns=EPOCH, progress=False)
    msgs = read_rosbags(tmp_path / "bag")
    dvl, pr = truth["dvl"], truth["pressure"]
    ok = dvl.valid
    assert len(msgs["/dvl/twist"]) == int(ok.sum()) == len(dvl) - 1  # the drop-out is not published
    assert [t for t, _ in msgs["/dvl/twist"]] == list(EPOCH + np.round(dvl.t_s[ok] * 1e9).astype(np.int64))
    for (_, m), v in zip(msgs["/dvl/twist"], dvl.velocity_D_m_s[ok]):
        lin = m.twist.twist.linear
        np.testing.assert_array_equal([lin.x, lin.y, lin.z], v)
        cov = m.twist.covariance.reshape(6, 6)
        np.testing.assert_allclose(np.diag(cov)[:3], 0.002 ** 2, rtol=1e-12)  # the scene's velocity_sigma_m_s
        assert m.header.frame_id == "dvl"
    assert [m.fluid_pressure for _, m in msgs["/pressure"]] == pytest.approx(list(pr.pressure_pa), abs=1e-9)
    # 0.2 mbar noise and 0.2 mbar resolution: (20 Pa)^2 + (20 Pa)^2 / 12
    assert msgs["/pressure"][0][1].variance == pytest.approx(400.0 + 400.0 / 12, rel=1e-12)
    assert "/imu/data" not in msgs and "/scan/points" not in msgs
    od = msgs["/ground_truth/odom"]
    assert len(od) == 3 and all(m.twist.twist.linear.x == 0.0 for _, m in od)  # poses, no motion section
    np.testing.assert_allclose([m.pose.pose.position.x for _, m in od], truth["T"][:, 0, 3], atol=1e-12)


def test_point_cloud_frames(tmp_path):
    """A scan PLY in L goes to left_camera_optical, a map PLY in W to map, at its frame's time."""
    from recon.scan import write_ply

    truth = write_fake_dataset(tmp_path / "ds", exr=False, imu=False)
    (tmp_path / "rc" / "scans").mkdir(parents=True)
    P = np.array([[0.0, 0.1, 0.9], [0.2, -0.1, 1.1]])
    write_ply(tmp_path / "rc" / "scans" / "000000.ply", P, frame="L")
    write_ply(tmp_path / "rc" / "scans" / "000002.ply", P + 1.0, frame="W")
    export_rosbag(tmp_path / "ds", tmp_path / "bag", recon=tmp_path / "rc", epoch_ns=EPOCH, progress=False)
    clouds = read_rosbags(tmp_path / "bag")["/scan/points"]
    assert [m.header.frame_id for _, m in clouds] == ["left_camera_optical", "map"]
    assert [t for t, _ in clouds] == [EPOCH + round(truth["t"][k] * 1e9) for k in (0, 2)]
    got = np.frombuffer(clouds[1][1].data.tobytes(), "<f4").reshape(-1, 3)
    np.testing.assert_array_equal(got, (P + 1.0).astype(np.float32))
