"""Kalibr export: the ROS 1 bag read back with rosbags' rosbag1 reader; target.yaml checked
against Kalibr's documented checkerboard keys and against the rendered board itself
(OpenCV's chessboard detector, which Kalibr's checkerboard extractor wraps, finds exactly
targetCols x targetRows corners, and PnP with rowSpacingMeters puts the board where it is)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from bsl_export.common import ExportError
from bsl_export.kalibr import export_kalibr, kalibr_target_dict
from recon.navdata import read_imu_csv
from recon.tum import read_tum
from scenes.loader import load_scene, scene_from_dict

pytestmark = pytest.mark.render

ROOT = Path(__file__).parents[2]
EPOCH = 1_600_000_000_000_000_000
KALIBR_CHECKERBOARD_KEYS = {"target_type", "targetCols", "targetRows", "rowSpacingMeters", "colSpacingMeters"}


def small_checkerboard_scene():
    """scenes/calib_imu_checkerboard.yaml shortened: 4 frames (0.15 s) of a 2 s motion, 320x256, 4 spp."""
    raw = load_scene(ROOT / "scenes" / "calib_imu_checkerboard.yaml").model_dump(mode="json")
    raw["sequence"]["frames"] = 4
    raw["motion"]["random"].update(duration_s=2.0, ramp_s=0.2)
    raw["render"].update(resolution_scale=0.25, spp=4)
    return scene_from_dict(raw, base_dir=ROOT / "scenes")


@pytest.fixture(scope="module")
def kalibr(tmp_path_factory):
    from renderer.render_dataset import render_dataset

    ds = tmp_path_factory.mktemp("kalibr") / "ds"
    render_dataset(small_checkerboard_scene(), ds, progress=False)
    out = ds.parent / "kalibr"
    counts = export_kalibr(ds, out, epoch_ns=EPOCH, progress=False)
    return ds, out, counts


def _bag(path: Path) -> dict:
    from rosbags.rosbag1 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    out = {}
    with Reader(path) as r:
        for con, t, raw in r.messages():
            out.setdefault(con.topic, []).append((t, con.msgtype, ts.deserialize_ros1(raw, con.msgtype)))
    return out


def test_ros1_bag(kalibr):
    ds, out, counts = kalibr
    msgs = _bag(out / "kalibr.bag")
    imu = read_imu_csv(ds / "imu.csv")
    t_cam, _ = read_tum(ds / "poses_gt.tum")
    assert {k: len(v) for k, v in msgs.items()} == {"/cam0/image_raw": 4, "/cam1/image_raw": 4, "/imu0": len(imu)}
    assert {k: v for k, v in counts.items() if k != "files"} == {k: len(v) for k, v in msgs.items()}
    cam_ns = list(EPOCH + np.round(t_cam * 1e9).astype(np.int64))
    for k, name in enumerate(("left", "right")):
        rows = msgs[f"/cam{k}/image_raw"]
        assert [t for t, _, _ in rows] == cam_ns
        for i, (t, msgtype, m) in enumerate(rows):
            assert msgtype == "sensor_msgs/msg/Image" and m.encoding == "mono8"
            assert m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec == t
            raw = cv2.imread(str(ds / name / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
            # the PNG holds DN << 4 (12 bit, MSB-aligned): its top 8 bits
            np.testing.assert_array_equal(m.data.reshape(m.height, m.width), (raw >> 8).astype(np.uint8))
    t_imu = [t for t, _, _ in msgs["/imu0"]]
    assert t_imu == list(EPOCH + np.round(imu.t_s * 1e9).astype(np.int64))
    g = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for _, _, m in msgs["/imu0"]])
    a = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                  for _, _, m in msgs["/imu0"]])
    np.testing.assert_array_equal(g, imu.gyro_rad_s)
    np.testing.assert_array_equal(a, imu.accel_m_s2)


def test_target_describes_the_rendered_board(kalibr):
    ds, out, _ = kalibr
    target = yaml.safe_load((out / "target.yaml").read_text())
    assert set(target) == KALIBR_CHECKERBOARD_KEYS and target["target_type"] == "checkerboard"
    cols, rows, sq = target["targetCols"], target["targetRows"], target["rowSpacingMeters"]
    assert target["colSpacingMeters"] == sq
    cam = yaml.safe_load((out / "camchain_truth.yaml").read_text())["cam0"]
    fu, fv, pu, pv = cam["intrinsics"]
    K = np.array([[fu, 0, pu], [0, fv, pv], [0, 0, 1.0]])
    msgs = _bag(out / "kalibr.bag")["/cam0/image_raw"]
    _, T_W_L = read_tum(ds / "poses_gt.tum")
    scene = yaml.safe_load((ROOT / "scenes" / "calib_imu_checkerboard.yaml").read_text())
    board = scene["targets"][0]
    centre_W = np.array(board["pose"]["position_m"]) + np.array([board["squares"][0], board["squares"][1], 0]) \
        * board["square_m"] / 2  # the board is not rotated in W
    obj = np.array([[i * sq, j * sq, 0.0] for j in range(rows) for i in range(cols)])
    found = 0
    for k, (_, _, m) in enumerate(msgs):
        img = m.data.reshape(m.height, m.width)
        ok, corners = cv2.findChessboardCorners(img, (cols, rows))
        if not ok:
            continue
        found += 1
        assert not cv2.findChessboardCorners(img, (cols + 1, rows))[0]  # inner corners, not squares
        ok, rvec, tvec = cv2.solvePnP(obj, corners.reshape(-1, 2), K, None)
        centre_L = cv2.Rodrigues(rvec)[0] @ obj.mean(axis=0) + tvec.ravel()
        true_L = np.linalg.inv(T_W_L[k]) @ np.append(centre_W, 1.0)
        np.testing.assert_allclose(centre_L, true_L[:3], atol=0.01)  # a wrong square size moves it by ~0.1 m
    assert found >= 3


def test_camchain_truth_conventions(kalibr):
    _, out, _ = kalibr
    cc = yaml.safe_load((out / "camchain_truth.yaml").read_text())
    rig = yaml.safe_load((ROOT / "scenes" / "rigs" / "rov_scanner.yaml").read_text())
    T_L_I = np.array(rig["T_L_I"]["matrix"], float)
    T0, T1 = np.array(cc["cam0"]["T_cam_imu"]), np.array(cc["cam1"]["T_cam_imu"])
    np.testing.assert_allclose(T0[:3, 3], T_L_I[:3, 3], atol=1e-12)
    np.testing.assert_allclose(T0[:3, :3], T_L_I[:3, :3], atol=2e-3)
    np.testing.assert_allclose(T1, np.array(cc["cam1"]["T_cn_cnm1"]) @ T0, atol=1e-12)
    imu = yaml.safe_load((out / "imu_truth.yaml").read_text())
    assert imu["rostopic"] == "/imu0" and imu["update_rate"] == 200.0


def test_charuco_and_boardless_datasets_refused(moving_dataset, tmp_path):
    charuco = next(t for t in load_scene(ROOT / "scenes" / "calib_air.yaml").targets if t.type == "board")
    with pytest.raises(ExportError, match="not ChArUco.*calib_imu_checkerboard"):
        kalibr_target_dict(charuco)
    with pytest.raises(ExportError, match="exactly one board"):
        export_kalibr(moving_dataset, tmp_path / "k", progress=False)
    assert not (tmp_path / "k" / "kalibr.bag").exists()
