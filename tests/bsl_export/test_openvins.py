"""bsl export openvins: OpenVINS' three config files for our ROS 2 bag, read back the way OpenVINS
reads them (OpenCV FileStorage, ``%YAML:1.0``) and as plain YAML, checked against the dataset's
true extrinsics, its IMU's noise model and the bag that ``bsl export rosbag`` writes of it; and
``bsl calibrate imu``'s Kalibr camchain at the size of the images it was calibrated on."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import yaml

from bsl.cli import main
from bsl_dataset.reader import open_dataset
from bsl_export.common import ExportError
from bsl_export.openvins import OPENVINS_OUTPUTS, export_openvins


def _yaml(path) -> dict:
    """An OpenVINS YAML as plain YAML: its first line is OpenCV's ``%YAML:1.0`` directive (a YAML 1.1
    parser rejects it), the rest is ordinary YAML."""
    text = path.read_text()
    first, _, rest = text.partition("\n")
    assert first == "%YAML:1.0"
    return yaml.safe_load(rest)


def _cv_matrix(node) -> np.ndarray:
    return np.array([[node.at(i).at(j).real() for j in range(node.at(i).size())] for i in range(node.size())])


@pytest.fixture(scope="module")
def ov(moving_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("openvins")
    return out, export_openvins(moving_dataset, out)


@pytest.mark.render
def test_imucam_chain_inverts_the_true_extrinsics(ov, moving_dataset):
    """T_imu_cam @ T_cam_imu = I (1e-12) for cam0 and cam1 against the dataset's T_L_I and T_L_R, in
    both readers; intrinsics are the rendered K."""
    out, _ = ov
    ds = open_dataset(moving_dataset)
    T_cam_imu = {"cam0": ds.T_L_I, "cam1": np.linalg.inv(ds.rig.T_L_R) @ ds.T_L_I}
    doc = _yaml(out / "kalibr_imucam_chain.yaml")
    fs = cv2.FileStorage(str(out / "kalibr_imucam_chain.yaml"), cv2.FILE_STORAGE_READ)
    try:
        for k, name in (("cam0", "left"), ("cam1", "right")):
            for T_imu_cam in (np.array(doc[k]["T_imu_cam"]), _cv_matrix(fs.getNode(k).getNode("T_imu_cam"))):
                np.testing.assert_allclose(T_imu_cam @ T_cam_imu[k], np.eye(4), atol=1e-12)
            K = ds.rig.camera(name).K
            np.testing.assert_allclose(doc[k]["intrinsics"], [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], rtol=1e-15)
            assert doc[k]["camera_model"] == "pinhole" and doc[k]["distortion_model"] == "radtan"
            assert fs.getNode(k).getNode("distortion_model").string() == "radtan"
    finally:
        fs.release()
    evo_T = json.loads((out / "T_imu_cam0_evo.json").read_text())
    from evo.tools.file_interface import load_transform_json

    np.testing.assert_allclose(load_transform_json(str(out / "T_imu_cam0_evo.json")) @ ds.T_L_I, np.eye(4),
                               atol=1e-12)
    assert set(evo_T) == {"x", "y", "z", "qx", "qy", "qz", "qw"}


@pytest.mark.render
def test_topics_and_resolution_match_our_bag(ov, moving_dataset, tmp_path):
    """The rostopics are topics of `bsl export rosbag`'s bag of the same dataset (Image, Image, Imu), and
    each camera's resolution is the width x height of that topic's messages (= the PNGs)."""
    from bsl_export.rosbag import export_rosbag
    from tests.bsl_export.bag_reading import read_rosbags

    out, summary = ov
    export_rosbag(moving_dataset, tmp_path / "bag", storage="sqlite3", progress=False)
    bag = read_rosbags(tmp_path / "bag")
    cams = _yaml(out / "kalibr_imucam_chain.yaml")
    ds = open_dataset(moving_dataset)
    for k, name in (("cam0", "left"), ("cam1", "right")):
        msgs = bag[cams[k]["rostopic"]]
        assert msgs and {(m.width, m.height) for _, m in msgs} == {tuple(cams[k]["resolution"])}
        assert msgs[0][1].__msgtype__ == "sensor_msgs/msg/Image"
        h, w = ds.image(name, 0).shape
        assert cams[k]["resolution"] == [w, h]
    imu = _yaml(out / "kalibr_imu_chain.yaml")["imu0"]
    assert bag[imu["rostopic"]][0][1].__msgtype__ == "sensor_msgs/msg/Imu"
    assert len(bag[imu["rostopic"]]) == len(ds.imu())
    assert summary["resolution"] == tuple(cams["cam0"]["resolution"])


@pytest.mark.render
def test_imu_chain_and_estimator_config(ov, moving_dataset):
    """kalibr_imu_chain.yaml: the scene's noise densities and random walks unchanged (ours are in the
    continuous-time units OpenVINS uses), its rate; estimator_config.yaml: stereo, 2 cameras, names
    the two files beside it, read the same by OpenCV."""
    out, _ = ov
    nav = open_dataset(moving_dataset).scene.navigation
    imu = _yaml(out / "kalibr_imu_chain.yaml")["imu0"]
    assert imu["accelerometer_noise_density"] == nav.imu.accel_noise_density
    assert imu["accelerometer_random_walk"] == nav.imu.accel_random_walk
    assert imu["gyroscope_noise_density"] == nav.imu.gyro_noise_density
    assert imu["gyroscope_random_walk"] == nav.imu.gyro_random_walk
    assert imu["update_rate"] == nav.rates_hz.imu == 400.0
    fs = cv2.FileStorage(str(out / "kalibr_imu_chain.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.getNode("imu0").getNode("gyroscope_noise_density").real() == nav.imu.gyro_noise_density
    fs.release()
    est = _yaml(out / "estimator_config.yaml")
    assert est["use_stereo"] is True and est["max_cameras"] == 2
    assert est["track_frequency"] == pytest.approx(100.0)
    for key in ("relative_config_imu", "relative_config_imucam"):
        assert (out / est[key]).is_file()
    fs = cv2.FileStorage(str(out / "estimator_config.yaml"), cv2.FILE_STORAGE_READ)
    try:  # OpenCV keeps a comment after a plain scalar as part of it: none there
        assert fs.getNode("use_stereo").string() == "true"
        assert fs.getNode("relative_config_imucam").string() == "kalibr_imucam_chain.yaml"
        assert fs.getNode("max_cameras").real() == 2
    finally:
        fs.release()


@pytest.mark.render
def test_cli_and_foreign_files(moving_dataset, tmp_path, capsys):
    """`bsl export openvins` writes the four files; run again it replaces its own; a file of the same
    name it did not write is refused (one line, exit 1, nothing written) unless --force."""
    out = tmp_path / "ov"
    assert main(["export", "openvins", str(moving_dataset), "--out", str(out), "-q"]) == 0
    printed = capsys.readouterr().out
    assert "/left/image_raw" in printed and "160x128" in printed
    assert sorted(p.name for p in out.iterdir()) == sorted(OPENVINS_OUTPUTS)
    assert main(["export", "openvins", str(moving_dataset), "--out", str(out), "-q"]) == 0
    (out / "kalibr_imu_chain.yaml").write_text("%YAML:1.0\nimu0: {}\n")
    capsys.readouterr()
    assert main(["export", "openvins", str(moving_dataset), "--out", str(out), "-q"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bsl: error:") and "--force" in err[0]
    assert (out / "kalibr_imu_chain.yaml").read_text() == "%YAML:1.0\nimu0: {}\n"
    assert main(["export", "openvins", str(moving_dataset), "--out", str(out), "--force", "-q"]) == 0
    assert _yaml(out / "kalibr_imu_chain.yaml")["imu0"]["rostopic"] == "/imu/data"


def test_no_imu_is_one_line(tmp_path):
    from tests.bsl_dataset.fake_dataset import write_fake_dataset

    write_fake_dataset(tmp_path / "ds", exr=False, imu=False)
    with pytest.raises(ExportError, match="no imu.csv"):
        export_openvins(tmp_path / "ds", tmp_path / "ov")
    assert not (tmp_path / "ov").exists()


def test_calibrate_imu_camchain_at_the_rendered_images(tmp_path):
    """`bsl calibrate imu` renders calib_air.yaml's 1280x1024 rig at scale 0.5: its camchain_kalibr.yaml
    says 640x512 and K of those images (fx/2, (cx + 0.5)/2 - 0.5), not the rig's 1280x1024."""
    from calib.imu_dataset import ImuStudyResult, write_imu_outputs
    from recon.rig import rig_from_spec
    from scenes.loader import PACKAGE_DIR, load_scene

    spec = load_scene(PACKAGE_DIR / "calib_air.yaml").rig
    rendered = rig_from_spec(spec, 0.5)  # what imu_study renders (scale=0.5)
    size = (rendered.left.width, rendered.left.height)
    assert size == (640, 512) and (spec.left.width, spec.left.height) == (1280, 1024)
    T_L_I = np.eye(4)
    T_L_I[:3, 3] = [0.03, -0.01, 0.04]
    r = ImuStudyResult([], {}, 0, {}, 0.0, T_L_I, 0.004, image_size=size)
    cc = yaml.safe_load(write_imu_outputs(tmp_path, r, spec)["camchain"].read_text())
    for k, name in (("cam0", "left"), ("cam1", "right")):
        K = rendered.camera(name).K
        assert cc[k]["resolution"] == [640, 512]
        np.testing.assert_allclose(cc[k]["intrinsics"], [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], rtol=1e-15)
    np.testing.assert_allclose(cc["cam0"]["T_cam_imu"], T_L_I, atol=1e-15)
    from calib.errors import CalibrationError
    from calib.rig_files import kalibr_camchain_from_rig
    from recon.rig import RigGeometryError

    with pytest.raises((CalibrationError, RigGeometryError), match="aspect"):
        kalibr_camchain_from_rig(spec, T_L_I, image_size=(640, 500))
