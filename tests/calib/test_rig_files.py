"""Calibration exports: rig YAML round trip, OpenCV FileStorage, Kalibr camchain / IMU."""
import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from calib.errors import CalibrationError
from calib.rig_files import (export_kalibr_camchain, export_kalibr_imu, export_opencv_stereo, export_rig_yaml,
                             read_opencv_stereo)
from calib.stereo import StereoCalibration
from recon.refraction import FlatPort
from recon.rig import rig_from_spec
from recon.se3 import invert_transform, transform_points
from scenes.loader import RIGS_DIR, load_rig

TEMPLATE = load_rig(RIGS_DIR / "rov_scanner.yaml")


def make_calibration(dist_L=(-0.11, 0.07, 1.5e-4, -2e-4, 0.0), dist_R=(-0.09, 0.05, -1e-4, 1e-4, 0.0)):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.001, -0.015, 0.0014]).as_matrix()
    T[:3, 3] = [0.13731234567, 0.0058765, 0.00241]
    K_L = np.array([[1251.123456789, 0, 640.987654321], [0, 1249.87654321, 512.3456789], [0, 0, 1]])
    K_R = np.array([[1248.5, 0, 638.25], [0, 1248.75, 510.125], [0, 0, 1]])
    return StereoCalibration(K_L, dist_L, K_R, dist_R, T, 0.07, np.full(3, 0.07), 3, (1280, 1024), None)


PORT_L = FlatPort((0.01, -0.02, 1.0), 0.0201234, 0.01, 1.0, 1.52, 1.33712345)
PORT_R = FlatPort((-0.005, 0.01, 1.0), 0.0198765, 0.01, 1.0, 1.52, 1.33698765)


class TestRigYaml:
    def test_round_trip(self, tmp_path):
        c = make_calibration()
        path = tmp_path / "rig.yaml"
        written = export_rig_yaml(path, c, TEMPLATE, ports=(PORT_L, PORT_R))
        spec = load_rig(path)
        assert spec == written
        for cam, K, D, port in ((spec.left, c.K_L, c.dist_L, PORT_L), (spec.right, c.K_R, c.dist_R, PORT_R)):
            np.testing.assert_array_equal(cam.K(), K)
            np.testing.assert_array_equal(cam.distortion, D)
            assert (cam.width, cam.height) == c.image_size
            assert cam.port.distance_m == port.distance_m and cam.port.n_water == port.n_water
            np.testing.assert_allclose(cam.port.normal, port.normal, atol=1e-15)
            assert cam.sensor == TEMPLATE.left.sensor
        np.testing.assert_allclose(spec.T_L_R.as_matrix(), c.T_L_R, atol=1e-15)
        assert spec.laser == TEMPLATE.laser
        rig = rig_from_spec(spec)  # the measurement model accepts it (geometry checks pass)
        assert rig.left.port.distance_m == PORT_L.distance_m
        text = path.read_text()
        assert text.startswith("# Rig written by calib.export") and "matrix:" in text

    def test_imu_pose_written_and_template_sensors_kept(self, tmp_path):
        T_L_I = np.eye(4)
        T_L_I[:3, 3] = [0.01, 0.02, -0.03]
        spec = export_rig_yaml(tmp_path / "rig.yaml", make_calibration(), TEMPLATE, T_L_I=T_L_I)
        back = load_rig(tmp_path / "rig.yaml")
        np.testing.assert_allclose(back.T_L_I.as_matrix(), T_L_I, atol=1e-15)
        assert back == spec and back.T_L_D == TEMPLATE.T_L_D and back.T_L_P == TEMPLATE.T_L_P

    def test_template_ports_kept(self, tmp_path):
        spec = export_rig_yaml(tmp_path / "rig.yaml", make_calibration(), TEMPLATE)
        assert spec.left.port == TEMPLATE.left.port and spec.right.port == TEMPLATE.right.port
        assert spec.name == "ROV-Scanner (calibrated)"

    def test_bad_values_write_nothing(self, tmp_path):
        path = tmp_path / "rig.yaml"
        with pytest.raises(CalibrationError, match="distortion"):
            export_rig_yaml(path, make_calibration(dist_L=np.zeros(14)), TEMPLATE)
        assert not path.exists()
        path.write_text("old")
        with pytest.raises(CalibrationError, match="ports must be"):
            export_rig_yaml(path, make_calibration(), TEMPLATE, ports=(PORT_L,))
        assert path.read_text() == "old"
        with pytest.raises(CalibrationError, match="does not exist"):
            export_rig_yaml(tmp_path / "missing" / "rig.yaml", make_calibration(), TEMPLATE)
        with pytest.raises(CalibrationError, match="template must be a RigSpec"):
            export_rig_yaml(path, make_calibration(), "rov_scanner.yaml")


class TestOpenCV:
    def test_filestorage_read_back(self, tmp_path):
        c = make_calibration()
        path = tmp_path / "stereo.yaml"
        export_opencv_stereo(path, c)
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        K1, D1, K2, D2 = (fs.getNode(k).mat() for k in ("K1", "D1", "K2", "D2"))
        R, T = fs.getNode("R").mat(), fs.getNode("T").mat()
        size = fs.getNode("image_size")
        assert (int(size.at(0).real()), int(size.at(1).real())) == (1280, 1024)
        fs.release()
        np.testing.assert_array_equal(K1, c.K_L)
        np.testing.assert_array_equal(K2, c.K_R)
        np.testing.assert_array_equal(D1.ravel(), c.dist_L)
        np.testing.assert_array_equal(D2.ravel(), c.dist_R)
        assert R.shape == (3, 3) and T.shape == (3, 1)
        # OpenCV's meaning: X_R = R X_L + T. The left optical centre seen from the right camera:
        np.testing.assert_allclose((R @ np.zeros(3) + T.ravel()), transform_points(c.T_R_L, np.zeros(3)), atol=1e-15)
        # and the right optical centre (T_L_R's translation, in L) maps to the right origin
        np.testing.assert_allclose(R @ c.T_L_R[:3, 3] + T.ravel(), np.zeros(3), atol=1e-15)
        back = read_opencv_stereo(path)
        np.testing.assert_allclose(back["T_L_R"], c.T_L_R, atol=1e-15)
        assert back["image_size"] == (1280, 1024)

    def test_read_missing(self, tmp_path):
        with pytest.raises(CalibrationError, match="file not found"):
            read_opencv_stereo(tmp_path / "nope.yaml")


class TestKalibr:
    def test_camchain(self, tmp_path):
        c = make_calibration(dist_L=(-0.11, 0.07, 1.5e-4, -2e-4))  # 4 coefficients, as Kalibr's radtan
        T_L_I = np.eye(4)
        T_L_I[:3, :3] = Rotation.from_rotvec([0.0, 0.0, np.pi / 2]).as_matrix()
        T_L_I[:3, 3] = [0.02, -0.01, 0.03]
        path = tmp_path / "camchain.yaml"
        export_kalibr_camchain(path, c, T_L_I=T_L_I)
        d = yaml.safe_load(path.read_text())
        cam0, cam1 = d["cam0"], d["cam1"]
        assert cam0["camera_model"] == "pinhole" and cam0["distortion_model"] == "radtan"
        assert cam0["intrinsics"] == [c.K_L[0, 0], c.K_L[1, 1], c.K_L[0, 2], c.K_L[1, 2]]
        assert cam0["distortion_coeffs"] == list(c.dist_L[:4])
        assert cam1["distortion_coeffs"] == list(c.dist_R[:4])  # k3 = 0 dropped
        assert cam0["resolution"] == [1280, 1024]
        assert "T_cn_cnm1" not in cam0
        T_cn_cnm1 = np.array(cam1["T_cn_cnm1"])
        # Kalibr: T_cn_cnm1 takes cam0 (left) coordinates to cam1 (right) coordinates;
        # the right optical centre, in left coordinates, lands on the right origin
        np.testing.assert_allclose(transform_points(T_cn_cnm1, c.T_L_R[:3, 3]), np.zeros(3), atol=1e-15)
        np.testing.assert_allclose(T_cn_cnm1, invert_transform(c.T_L_R), atol=1e-15)
        # T_cam_imu takes IMU coordinates to camera coordinates
        np.testing.assert_allclose(np.array(cam0["T_cam_imu"]), T_L_I, atol=1e-15)
        np.testing.assert_allclose(np.array(cam1["T_cam_imu"]), invert_transform(c.T_L_R) @ T_L_I, atol=1e-15)

    def test_camchain_timeshift(self, tmp_path):
        """timeshift_cam_imu (t_imu = t_cam + shift, Kalibr's and calib.imu's time_offset_s) with T_cam_imu."""
        T_L_I = np.eye(4)
        T_L_I[:3, 3] = [0.02, -0.01, 0.03]
        path = tmp_path / "camchain.yaml"
        export_kalibr_camchain(path, make_calibration(dist_L=(-0.11, 0.07, 1.5e-4, -2e-4)), T_L_I=T_L_I,
                               timeshift_cam_imu_s=0.0041)
        d = yaml.safe_load(path.read_text())
        assert d["cam0"]["timeshift_cam_imu"] == 0.0041 and d["cam1"]["timeshift_cam_imu"] == 0.0041
        with pytest.raises(CalibrationError, match="needs T_L_I"):
            export_kalibr_camchain(tmp_path / "x.yaml", make_calibration(dist_L=(-0.11, 0.07, 1.5e-4, -2e-4)),
                                   timeshift_cam_imu_s=0.004)
        assert not (tmp_path / "x.yaml").exists()

    def test_camchain_from_a_rig(self, tmp_path):
        """A rig YAML's cameras (the camera-IMU stage's output has no StereoCalibration)."""
        T_L_I = np.eye(4)
        T_L_I[:3, 3] = [0.05, 0.0, -0.02]
        path = tmp_path / "camchain.yaml"
        export_kalibr_camchain(path, TEMPLATE, T_L_I=T_L_I, timeshift_cam_imu_s=-0.002)
        d = yaml.safe_load(path.read_text())
        K = TEMPLATE.left.K()
        assert d["cam0"]["intrinsics"] == [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
        assert d["cam0"]["resolution"] == [TEMPLATE.left.width, TEMPLATE.left.height]
        np.testing.assert_allclose(np.array(d["cam1"]["T_cn_cnm1"]), invert_transform(TEMPLATE.T_L_R.as_matrix()),
                                   atol=1e-15)
        np.testing.assert_allclose(np.array(d["cam0"]["T_cam_imu"]), T_L_I, atol=1e-15)
        assert d["cam1"]["timeshift_cam_imu"] == -0.002

    def test_camchain_without_imu(self, tmp_path):
        path = tmp_path / "camchain.yaml"
        export_kalibr_camchain(path, make_calibration())
        assert "T_cam_imu" not in yaml.safe_load(path.read_text())["cam0"]

    def test_k3_cannot_be_exported(self, tmp_path):
        path = tmp_path / "camchain.yaml"
        with pytest.raises(CalibrationError, match="radtan model has no k3"):
            export_kalibr_camchain(path, make_calibration(dist_R=(-0.09, 0.05, 0, 0, 0.01)))
        assert not path.exists()

    def test_imu(self, tmp_path):
        values = dict(accelerometer_noise_density=2.0e-3, accelerometer_random_walk=3.0e-4,
                      gyroscope_noise_density=1.7e-4, gyroscope_random_walk=2.0e-5, update_rate_hz=400.0)
        path = tmp_path / "imu.yaml"
        export_kalibr_imu(path, **values)
        d = yaml.safe_load(path.read_text())
        assert d == {"rostopic": "/imu0", "update_rate": 400.0, "accelerometer_noise_density": 2.0e-3,
                     "accelerometer_random_walk": 3.0e-4, "gyroscope_noise_density": 1.7e-4,
                     "gyroscope_random_walk": 2.0e-5}
        with pytest.raises(CalibrationError, match="gyroscope_random_walk: expected a finite number > 0"):
            export_kalibr_imu(path, **{**values, "gyroscope_random_walk": -1.0})
        assert yaml.safe_load(path.read_text()) == d
