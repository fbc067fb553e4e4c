"""EuRoC layout export, read back the way the layout's readers read it: evo's
``read_euroc_csv_trajectory`` for the ground truth, and the camera / IMU CSVs and
sensor.yaml as Basalt's and OpenVINS' EuRoC loaders parse them (``#`` header,
``timestamp [ns],filename``, integer ns stamps)."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from bsl_export.common import ExportError
from bsl_export.euroc import export_euroc
from recon.navdata import read_imu_csv
from recon.tum import read_tum

pytestmark = pytest.mark.render

EPOCH = 1_403_636_579_000_000_000
RIG = yaml.safe_load((Path(__file__).parents[2] / "scenes" / "rigs" / "rov_scanner.yaml").read_text())
T_L_I_FILE = np.array(RIG["T_L_I"]["matrix"], float)


def _csv(path: Path) -> list[list[str]]:
    """Rows of an EuRoC CSV as the VIO loaders read them: skip '#' lines, split on commas."""
    return [[c.strip() for c in line.split(",")] for line in path.read_text().splitlines()
            if line and not line.startswith("#")]


@pytest.fixture(scope="module")
def euroc(moving_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("euroc")
    summary = export_euroc(moving_dataset, out, epoch_ns=EPOCH, progress=False)
    return out / "mav0", summary


def test_cameras(euroc, moving_dataset):
    mav, summary = euroc
    t_cam, _ = read_tum(moving_dataset / "poses_gt.tum")
    cams = json.loads((moving_dataset / "cameras.json").read_text())
    for k, name in enumerate(("left", "right")):
        rows = _csv(mav / f"cam{k}" / "data.csv")
        assert (mav / f"cam{k}" / "data.csv").read_text().startswith("#timestamp [ns],filename\n")
        stamps = [int(r[0]) for r in rows]
        assert stamps == list(EPOCH + np.round(t_cam * 1e9).astype(np.int64))
        for i, (s, fname) in enumerate(rows):
            assert fname == f"{s}.png"
            img = cv2.imread(str(mav / f"cam{k}" / "data" / fname), cv2.IMREAD_GRAYSCALE)
            raw = cv2.imread(str(moving_dataset / name / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
            np.testing.assert_array_equal(img, (raw >> 8).astype(np.uint8))  # PNG: DN << 4 -> top 8 bits
        sensor = yaml.safe_load((mav / f"cam{k}" / "sensor.yaml").read_text())
        K = np.array(cams[name]["K"])
        np.testing.assert_allclose(sensor["intrinsics"], [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], rtol=1e-15)
        assert sensor["resolution"] == [cams[name]["width"], cams[name]["height"]]
        assert sensor["rate_hz"] == pytest.approx(100.0)
        T_BS = np.array(sensor["T_BS"]["data"]).reshape(sensor["T_BS"]["rows"], sensor["T_BS"]["cols"])
        T_L_C = np.eye(4) if name == "left" else np.array(cams["T_L_R"])
        # body = the IMU: T_BS = T_I_C = inv(T_L_I) T_L_C
        np.testing.assert_allclose(T_L_I_FILE[:3, 3], (T_L_C @ np.linalg.inv(T_BS))[:3, 3], atol=1e-9)
        np.testing.assert_allclose(T_L_I_FILE[:3, :3], (T_L_C @ np.linalg.inv(T_BS))[:3, :3], atol=2e-3)
    assert summary["cam0"] == summary["cam1"] == 3


def test_imu(euroc, moving_dataset):
    mav, _ = euroc
    imu = read_imu_csv(moving_dataset / "imu.csv")
    rows = _csv(mav / "imu0" / "data.csv")
    assert len(rows) == len(imu) and all(len(r) == 7 for r in rows)
    assert [int(r[0]) for r in rows] == list(EPOCH + np.round(imu.t_s * 1e9).astype(np.int64))
    vals = np.array([[float(x) for x in r[1:]] for r in rows])
    np.testing.assert_allclose(vals[:, :3], imu.gyro_rad_s, rtol=1e-15)
    np.testing.assert_allclose(vals[:, 3:], imu.accel_m_s2, rtol=1e-15)
    sensor = yaml.safe_load((mav / "imu0" / "sensor.yaml").read_text())
    assert sensor["rate_hz"] == 400.0 and sensor["gyroscope_noise_density"] == pytest.approx(1.6968e-4)


def test_ground_truth_read_by_evo(euroc, moving_dataset):
    """evo's EuRoC reader: the ground truth is the left camera L (the body of our TUM files; its
    sensor.yaml states T_BS = inv(T_L_I), L in the IMU body of the sensors): at the camera times it equals
    poses_gt.tum; the velocity is the analytic one of the straight motion."""
    from evo.tools import file_interface

    mav, _ = euroc
    traj = file_interface.read_euroc_csv_trajectory(str(mav / "state_groundtruth_estimate0" / "data.csv"))
    imu = read_imu_csv(moving_dataset / "imu.csv")
    assert traj.num_poses == len(imu)  # at the IMU times
    np.testing.assert_allclose(traj.timestamps, (EPOCH + np.round(imu.t_s * 1e9)) / 1e9, atol=1e-6)
    t_cam, T_W_L = read_tum(moving_dataset / "poses_gt.tum")
    rel = np.round(imu.t_s * 1e9).astype(np.int64)
    for t, T in zip(t_cam, T_W_L):
        k = int(np.flatnonzero(rel == round(t * 1e9))[0])
        np.testing.assert_allclose(traj.positions_xyz[k], T[:3, 3], atol=1e-9)
        q = traj.orientations_quat_wxyz[k]
        R = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
        np.testing.assert_allclose(R, T[:3, :3], atol=1e-9)
    sensor = yaml.safe_load((mav / "state_groundtruth_estimate0" / "sensor.yaml").read_text())
    T_BS = np.array(sensor["T_BS"]["data"]).reshape(4, 4)
    np.testing.assert_allclose(T_L_I_FILE[:3, 3], np.linalg.inv(T_BS)[:3, 3], atol=1e-9)
    rows = np.array([[float(x) for x in r[1:]] for r in _csv(mav / "state_groundtruth_estimate0" / "data.csv")])
    d, dur = np.array([0.02, 0.0, -0.1]), 0.04
    tau = imu.t_s / dur
    v = d[None] * ((30 * tau ** 4 - 60 * tau ** 3 + 30 * tau ** 2) / dur)[:, None]  # no rotation: v_I = v_L
    np.testing.assert_allclose(rows[:, 7:10], v, atol=1e-9)
    assert np.isnan(rows[:, 10:]).all()  # the true biases are not in a dataset


def test_replaces_whole_and_bad_epoch(moving_dataset, tmp_path):
    export_euroc(moving_dataset, tmp_path, progress=False)
    (tmp_path / "mav0" / "stale.txt").write_text("old")
    with pytest.raises(ExportError, match="epoch"):
        export_euroc(moving_dataset, tmp_path, epoch_ns=-5, progress=False)
    assert (tmp_path / "mav0" / "stale.txt").exists()  # a failed export leaves the earlier one
    export_euroc(moving_dataset, tmp_path, progress=False)
    assert not (tmp_path / "mav0" / "stale.txt").exists()  # a new one replaces it whole
    assert int(_csv(tmp_path / "mav0" / "cam0" / "data.csv")[0][0]) == 1_700_000_000 * 10 ** 9


def test_rig_without_imu(tmp_path):
    """No imu.csv: the body frame is the left camera, no imu0 folder, ground truth at the camera times."""
    from tests.bsl_dataset.fake_dataset import write_fake_dataset

    truth = write_fake_dataset(tmp_path / "ds", exr=False, imu=False)
    summary = export_euroc(tmp_path / "ds", tmp_path / "out", epoch_ns=EPOCH, progress=False)
    mav = tmp_path / "out" / "mav0"
    assert not (mav / "imu0").exists() and "imu0" not in summary
    sensor = yaml.safe_load((mav / "cam0" / "sensor.yaml").read_text())
    np.testing.assert_array_equal(np.array(sensor["T_BS"]["data"]).reshape(4, 4), np.eye(4))
    from evo.tools import file_interface

    traj = file_interface.read_euroc_csv_trajectory(str(mav / "state_groundtruth_estimate0" / "data.csv"))
    np.testing.assert_allclose(traj.positions_xyz, truth["T"][:, :3, 3], atol=1e-12)
    np.testing.assert_allclose(traj.timestamps, (EPOCH + np.round(truth["t"] * 1e9)) / 1e9, atol=1e-6)
