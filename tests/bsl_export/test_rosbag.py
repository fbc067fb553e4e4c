"""ROS 2 bag export, read back with rosbags and with the mcap library's own reader and ROS 2 decoder."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from bsl_export.common import ExportError
from recon.tum import DEFAULT_EPOCH_NS
from bsl_export.rosbag import export_rosbag
from recon.navdata import read_imu_csv, read_pressure_csv, read_dvl_csv
from recon.scan import write_ply
from recon.tum import read_tum
from tests.bsl_export.bag_reading import EPOCH, read_rosbags

pytestmark = pytest.mark.render

# REP-103: base_link x forward (= optical z), y left (= -optical x), z up (= -optical y)
R_BASE_OPT = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)


def _T(tr):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w]).as_matrix()
    T[:3, 3] = [tr.translation.x, tr.translation.y, tr.translation.z]
    return T


def _stamp(h):
    return h.stamp.sec * 10 ** 9 + h.stamp.nanosec


@pytest.fixture(scope="module")
def bag(moving_dataset, tmp_path_factory):
    recon = tmp_path_factory.mktemp("recon")
    (recon / "scans").mkdir()
    pts = np.array([[0.01, -0.02, 0.8], [0.1, 0.05, 0.79], [np.nan, 0.0, 1.0]])
    write_ply(recon / "scans" / "000001.ply", pts)
    out = tmp_path_factory.mktemp("bag") / "run"
    summary = export_rosbag(moving_dataset, out, recon=recon, epoch_ns=EPOCH, progress=False)
    return out, summary, pts


def test_rosbags_reads_counts_stamps_images(bag, moving_dataset):
    out, summary, pts = bag
    ds = moving_dataset
    msgs = read_rosbags(out)
    t_cam, T_W_L = read_tum(ds / "poses_gt.tum")
    imu = read_imu_csv(ds / "imu.csv")
    pr = read_pressure_csv(ds / "pressure.csv")
    dvl = read_dvl_csv(ds / "dvl.csv")
    expect = {"/left/image_raw": 3, "/right/image_raw": 3, "/left/camera_info": 3, "/right/camera_info": 3,
              "/imu/data": len(imu), "/pressure": len(pr), "/tf": 3, "/ground_truth/odom": 3, "/tf_static": 1,
              "/rig": 1, "/scan/points": 1}
    if dvl.valid.any():
        expect["/dvl/twist"] = int(dvl.valid.sum())
    assert {k: len(v) for k, v in msgs.items()} == expect
    assert {k: v for k, v in summary.items() if v} == expect
    cam_ns = EPOCH + np.round(t_cam * 1e9).astype(np.int64)
    for topic in ("/left/image_raw", "/right/image_raw", "/left/camera_info", "/tf", "/ground_truth/odom"):
        for (t, m), s in zip(msgs[topic], cam_ns):
            h = m.header if hasattr(m, "header") else m.transforms[0].header
            assert t == s and _stamp(h) == s, topic
    assert [t for t, _ in msgs["/imu/data"]] == list(EPOCH + np.round(imu.t_s * 1e9).astype(np.int64))
    for cam in ("left", "right"):
        for k, (_, m) in enumerate(msgs[f"/{cam}/image_raw"]):
            png = cv2.imread(str(ds / cam / f"{k:06d}.png"), cv2.IMREAD_UNCHANGED)
            assert m.encoding == "mono16" and m.step == 2 * m.width and not m.is_bigendian
            img = np.frombuffer(m.data.tobytes(), "<u2").reshape(m.height, m.width)
            np.testing.assert_array_equal(img, png)
            assert m.header.frame_id == f"{cam}_camera_optical"
    cams = json.loads((ds / "cameras.json").read_text())
    info = msgs["/left/camera_info"][0][1]
    assert info.distortion_model == "plumb_bob" and (info.width, info.height) == (cams["left"]["width"],
                                                                                   cams["left"]["height"])
    np.testing.assert_allclose(info.k.reshape(3, 3), cams["left"]["K"], rtol=1e-15)
    np.testing.assert_allclose(info.p.reshape(3, 4)[:, :3], cams["left"]["K"], rtol=1e-15)
    # IMU values and covariance from the scene's noise densities (defaults: EuRoC ADIS16448) at 400 Hz
    m = msgs["/imu/data"][3][1]
    np.testing.assert_allclose([m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z], imu.gyro_rad_s[3])
    assert m.angular_velocity_covariance[0] == pytest.approx(1.6968e-4 ** 2 * 400, rel=1e-12)
    assert m.orientation_covariance[0] == -1.0 and m.header.frame_id == "imu"
    assert msgs["/pressure"][1][1].fluid_pressure == pytest.approx(pr.pressure_pa[1], abs=1e-9)
    # the point cloud of the scan (finite points, float32, left optical frame, the frame's time)
    t_pc, pc = msgs["/scan/points"][0]
    assert t_pc == cam_ns[1] and pc.header.frame_id == "left_camera_optical"
    got = np.frombuffer(pc.data.tobytes(), "<f4").reshape(pc.width, 3)
    np.testing.assert_array_equal(got, pts[:2].astype(np.float32))


def test_frames_compose_to_the_true_pose(bag, moving_dataset):
    """tf: odom -> base_link (per frame) times base_link -> left_camera_optical (static) is T_W_L of
    poses_gt.tum; base_link -> imu is T_base_L T_L_I of the rig; the odometry twist is the analytic
    velocity of the straight smootherstep motion (2 cm x, -10 cm z over 0.04 s, no rotation)."""
    out, _, _ = bag
    msgs = read_rosbags(out)
    t_cam, T_W_L = read_tum(moving_dataset / "poses_gt.tum")
    static = {tr.child_frame_id: (tr.header.frame_id, _T(tr.transform)) for tr in msgs["/tf_static"][0][1].transforms}
    parent, T_b_L = static["left_camera_optical"]
    assert parent == "base_link"
    np.testing.assert_allclose(T_b_L[:3, :3], R_BASE_OPT, atol=1e-12)
    assert static["odom"][0] == "map"
    np.testing.assert_allclose(static["odom"][1], np.eye(4), atol=1e-12)
    rig = yaml.safe_load((Path(__file__).parents[2] / "scenes" / "rigs" / "rov_scanner.yaml").read_text())
    T_L_I_file = np.array(rig["T_L_I"]["matrix"], float)
    T_L_I = np.linalg.inv(T_b_L) @ static["imu"][1]
    np.testing.assert_allclose(T_L_I[:3, 3], T_L_I_file[:3, 3], atol=1e-9)
    np.testing.assert_allclose(T_L_I[:3, :3], T_L_I_file[:3, :3], atol=2e-3)  # the file's is re-orthonormalised
    for k, (_, tfm) in enumerate(msgs["/tf"]):
        tr = tfm.transforms[0]
        assert (tr.header.frame_id, tr.child_frame_id) == ("odom", "base_link")
        np.testing.assert_allclose(_T(tr.transform) @ T_b_L, T_W_L[k], atol=1e-9)
    d, T = np.array([0.02, 0.0, -0.1]), 0.04
    for k, (_, od) in enumerate(msgs["/ground_truth/odom"]):
        tau = t_cam[k] / T
        v_W = d * (30 * tau ** 4 - 60 * tau ** 3 + 30 * tau ** 2) / T
        v = od.twist.twist.linear
        np.testing.assert_allclose([v.x, v.y, v.z], R_BASE_OPT @ v_W, atol=1e-9)
        p = od.pose.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], T_W_L[k][:3, 3], atol=1e-9)


def test_rig_yaml_topic_and_metadata(bag, moving_dataset):
    out, _, _ = bag
    text = read_rosbags(out)["/rig"][0][1].data
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["bsl.rig_yaml"] == text
    assert meta["storage_identifier"] == "mcap"
    doc = yaml.safe_load(text)
    cams = json.loads((moving_dataset / "cameras.json").read_text())
    for cam in ("left", "right"):  # the flat ports as rendered: what CameraInfo cannot hold
        port = doc["rendered_cameras"][cam]["port"]
        assert set(port) == set(cams[cam]["port"])
        for key, v in cams[cam]["port"].items():
            np.testing.assert_allclose(port[key], v, rtol=1e-15)
        np.testing.assert_allclose(doc["rendered_cameras"][cam]["K"], cams[cam]["K"], rtol=1e-15)
    assert doc["rig"]["left"]["port"]["distance_m"] == pytest.approx(0.02)


def test_mcap_reader_decodes_the_bag(bag, moving_dataset):
    """The mcap library's own reader with its ROS 2 decoder (no rosbags)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out, _, _ = bag
    (path,) = sorted(out.glob("*.mcap"))
    counts, stamps, images = {}, {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/left/image_raw":
                stamps.setdefault(channel.topic, []).append(message.log_time)
                assert message.log_time == msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
                images[len(images)] = np.frombuffer(bytes(msg.data), "<u2").reshape(msg.height, msg.width)
            assert schema.encoding == "ros2msg"
    imu = read_imu_csv(moving_dataset / "imu.csv")
    assert counts["/left/image_raw"] == 3 and counts["/imu/data"] == len(imu) and counts["/tf_static"] == 1
    t_cam, _ = read_tum(moving_dataset / "poses_gt.tum")
    assert stamps["/left/image_raw"] == list(EPOCH + np.round(t_cam * 1e9).astype(np.int64))
    png = cv2.imread(str(moving_dataset / "left" / "000002.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(images[2], png)


def test_sqlite3_storage_and_bad_input(moving_dataset, tmp_path):
    out = tmp_path / "b"
    s = export_rosbag(moving_dataset, out, storage="sqlite3", progress=False)
    assert list(out.glob("*.db3"))
    msgs = read_rosbags(out)
    assert len(msgs["/left/image_raw"]) == 3 and s["/left/image_raw"] == 3
    assert msgs["/left/image_raw"][0][0] == DEFAULT_EPOCH_NS  # the first frame is at t = 0
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(ExportError, match="storage"):
        export_rosbag(moving_dataset, out, storage="zip", progress=False)
    with pytest.raises(ExportError, match="epoch"):
        export_rosbag(moving_dataset, out, epoch_ns=0, progress=False)
    with pytest.raises(ExportError, match="no scans/ folder"):
        export_rosbag(moving_dataset, out, recon=tmp_path / "nothing", progress=False)
    assert sorted(p.name for p in out.iterdir()) == before  # the earlier bag is untouched
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".staging")]
