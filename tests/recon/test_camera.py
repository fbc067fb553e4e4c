import numpy as np
import pytest

from recon.camera import PinholeCamera, in_image, intrinsic_matrix


@pytest.fixture
def cam():
    return PinholeCamera(intrinsic_matrix(1200.0, 1180.0, 655.2, 498.7), 1280, 1024)


class TestIntrinsicMatrix:
    def test_smoke(self):
        K = intrinsic_matrix(1000, 1100, 640, 512)
        np.testing.assert_array_equal(K, [[1000, 0, 640], [0, 1100, 512], [0, 0, 1]])
        assert K.dtype == np.float64

    def test_exceptions(self):
        with pytest.raises(ValueError, match="focal lengths"):
            intrinsic_matrix(-1000, 1000, 640, 512)
        with pytest.raises(ValueError, match="non-finite"):
            intrinsic_matrix(np.nan, 1000, 640, 512)


class TestPinholeCamera:
    def test_smoke(self, cam):
        uv = cam.project([[0.0, 0.0, 1.0]])
        np.testing.assert_allclose(uv, [[655.2, 498.7]])

    def test_shapes(self, cam):
        assert cam.project(np.zeros((5, 3)) + [0, 0, 1]).shape == (5, 2)
        assert cam.project(np.zeros((0, 3))).shape == (0, 2)
        origins, dirs = cam.backproject(np.zeros((4, 2)))
        assert origins.shape == dirs.shape == (4, 3)
        o0, d0 = cam.backproject(np.zeros((0, 2)))
        assert o0.shape == d0.shape == (0, 3)

    def test_exceptions(self, cam):
        with pytest.raises(ValueError, match=r"P_C: expected shape \(N, 3\)"):
            cam.project(np.zeros((5, 2)))
        with pytest.raises(ValueError, match=r"uv: expected shape \(N, 2\)"):
            cam.backproject(np.zeros(2))
        with pytest.raises(ValueError, match=r"K: expected a \(3, 3\)"):
            PinholeCamera(np.eye(2), 10, 10)
        with pytest.raises(ValueError, match=r"K: expected \[\[fx, s, cx\]"):
            PinholeCamera(np.ones((3, 3)), 10, 10)
        with pytest.raises(ValueError, match="width: expected a positive integer"):
            PinholeCamera(np.eye(3), 0, 10)
        with pytest.raises(ValueError, match="height: expected a positive integer"):
            PinholeCamera(np.eye(3), 10, 2.5)

    def test_known_pixel(self, cam):
        # (0.1, -0.05, 2) m: u = 1200 * 0.05 + 655.2, v = 1180 * -0.025 + 498.7
        np.testing.assert_allclose(cam.project([[0.1, -0.05, 2.0]]), [[715.2, 469.2]], atol=1e-12)

    def test_known_ray(self, cam):
        origins, dirs = cam.backproject([[655.2 + 1200.0, 498.7]])  # one focal length right: 45 deg
        np.testing.assert_array_equal(origins, 0.0)
        np.testing.assert_allclose(dirs, [[np.sqrt(0.5), 0.0, np.sqrt(0.5)]], atol=1e-15)

    def test_round_trip(self, cam):
        rng = np.random.default_rng(0)
        uv = rng.uniform(-0.5, [1279.5, 1023.5], size=(1000, 2))
        origins, dirs = cam.backproject(uv)
        np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-15)
        P = origins + rng.uniform(0.1, 10.0, size=(1000, 1)) * dirs
        np.testing.assert_allclose(cam.project(P), uv, atol=1e-10)

    def test_skew(self):
        K = np.array([[1000.0, 3.0, 600.0], [0.0, 1000.0, 500.0], [0.0, 0.0, 1.0]])
        cam = PinholeCamera(K, 1200, 1000)
        uv = np.array([[10.0, 20.0], [1100.0, 900.0]])
        np.testing.assert_allclose(cam.project(cam.backproject(uv)[1]), uv, atol=1e-10)

    def test_behind_camera_is_nan(self, cam):
        uv = cam.project([[0.0, 0.0, -1.0], [0.1, 0.0, 0.0], [0.0, 0.0, 1.0]])
        assert np.isnan(uv[:2]).all() and np.isfinite(uv[2]).all()

    def test_K_read_only(self, cam):
        with pytest.raises(ValueError):
            cam.K[0, 0] = 1.0


class TestInImage:
    def test_pixel_convention(self):
        uv = np.array([[-0.5, -0.5], [-0.51, 0.0], [9.49, 4.49], [9.5, 0.0], [0.0, 4.5], [np.nan, 0.0]])
        np.testing.assert_array_equal(in_image(uv, 10, 5), [True, False, True, False, False, False])
