"""Refractive stereo triangulation (paper Eq. 9), its pinhole baselines, and the Scan/PLY helpers.

Ground truth: points placed in water, imaged with the exact flat-port
projection (``RefractiveCamera.project``, itself tested against Snell's law in
test_refraction.py); triangulation must return them.
"""
from __future__ import annotations

import numpy as np
import pytest

from recon.camera import PinholeCamera, intrinsic_matrix
from recon.refraction import FlatPort, RefractiveCamera
from recon.rig import rig_from_spec
from recon.scan import PlyData, Scan, merge_scans, read_ply, write_ply
from recon.se3 import invert_transform, rotation_about_axis, transform_from, transform_points
from recon.triangulate import camera_model, pinhole_in_air, pinhole_water_scaled, triangulate, triangulate_rays
from scenes.loader import RIGS_DIR, load_rig

W, H = 1280, 1024


def random_camera(rng, max_tilt_deg=10.0, indices=None):
    fx = rng.uniform(900, 1600)
    K = intrinsic_matrix(fx, fx * rng.uniform(0.98, 1.02), W / 2 + rng.uniform(-50, 50), H / 2 + rng.uniform(-50, 50))
    tilt, azimuth = np.radians(rng.uniform(0, max_tilt_deg)), rng.uniform(0, 2 * np.pi)
    normal = (np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt))
    n_air, n_glass, n_water = indices or (1.0, rng.uniform(1.47, 1.6), rng.uniform(1.33, 1.345))
    port = FlatPort(normal, rng.uniform(0.005, 0.04), rng.uniform(0.003, 0.02), n_air, n_glass, n_water)
    return RefractiveCamera(K=K, port=port, width=W, height=H)


def random_rig(rng, indices=None):
    """Two random port cameras, baseline 0.05-0.3 m roughly along x, relative rotation up to 3 deg."""
    baseline = rng.uniform(0.05, 0.3)
    t = np.array([baseline, rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01)])
    R = rotation_about_axis(rng.normal(size=3), np.radians(rng.uniform(0, 3)))
    return random_camera(rng, indices=indices), random_camera(rng, indices=indices), transform_from(R, t)


def points_in_water(rng, cam_L, n, s_range=(0.3, 3.0)):
    """Points along random left water rays, 0.3-3 m from the port."""
    uv = rng.uniform([-0.5, -0.5], [W - 0.5, H - 0.5], size=(n, 2))
    o, d = cam_L.backproject(uv)
    return o + rng.uniform(*s_range, size=(n, 1)) * d


def image_pair(cam_L, cam_R, T_L_R, P_L):
    return cam_L.project(P_L), cam_R.project(transform_points(invert_transform(T_L_R), P_L))


@pytest.fixture(scope="module")
def rig():
    return rig_from_spec(load_rig(RIGS_DIR / "rov_scanner.yaml"))


# ------------------------------------------------------------------ triangulate
class TestTriangulate:
    def test_smoke(self, rig):
        P = np.array([[0.07, 0.02, 1.0]])
        uv_L, uv_R = image_pair(rig.left, rig.right, rig.T_L_R, P)
        P_L, gap = triangulate(rig.left, rig.right, rig.T_L_R, uv_L, uv_R)
        np.testing.assert_allclose(P_L, P, atol=1e-12)
        assert gap[0] < 1e-12

    def test_shapes(self, rig):
        for n in (0, 1, 7):
            P_L, gap = triangulate(rig.left, rig.right, rig.T_L_R, np.full((n, 2), 600.0), np.full((n, 2), 500.0))
            assert P_L.shape == (n, 3) and gap.shape == (n,)
            assert P_L.dtype == np.float64
        P, g = triangulate_rays(np.zeros((3, 3)), np.tile([0, 0, 1.0], (3, 1)), np.tile([1.0, 0, 0], (3, 1)),
                                np.tile([-1, 0, 1.0], (3, 1)))
        np.testing.assert_allclose(P, np.tile([0, 0, 1.0], (3, 1)))
        np.testing.assert_allclose(g, 0, atol=1e-15)

    def test_exceptions(self, rig):
        with pytest.raises(ValueError, match="same shape"):
            triangulate(rig.left, rig.right, rig.T_L_R, np.zeros((3, 2)), np.zeros((4, 2)))
        with pytest.raises(ValueError, match=r"uv_L: expected shape \(N, 2\)"):
            triangulate(rig.left, rig.right, rig.T_L_R, np.zeros((3, 3)), np.zeros((3, 3)))
        with pytest.raises(ValueError, match="T_L_R"):
            triangulate(rig.left, rig.right, np.eye(3), np.zeros((3, 2)), np.zeros((3, 2)))
        with pytest.raises(ValueError, match="differ in number"):
            triangulate_rays(np.zeros((2, 3)), np.ones((2, 3)), np.zeros((3, 3)), np.ones((3, 3)))

    def test_nan_rows(self, rig):
        P = np.array([[0.07, 0.02, 1.0], [0.0, 0.1, 2.0], [0.1, -0.1, 0.6]])
        uv_L, uv_R = image_pair(rig.left, rig.right, rig.T_L_R, P)
        uv_L[1, 0] = np.nan
        P_L, gap = triangulate(rig.left, rig.right, rig.T_L_R, uv_L, uv_R)
        assert np.isnan(P_L[1]).all() and np.isnan(gap[1])
        np.testing.assert_allclose(P_L[[0, 2]], P[[0, 2]], atol=1e-12)

    def test_parallel_and_behind(self):
        cam = PinholeCamera(intrinsic_matrix(1000.0, 1000.0, 640.0, 512.0), W, H)
        T_L_R = transform_from(np.eye(3), [0.1, 0.0, 0.0])  # right camera 0.1 m to the right
        uv_L = np.array([[700.0, 500.0], [700.0, 500.0], [700.0, 500.0]])
        # same pixel: parallel rays; negative disparity: they meet behind the cameras; positive: 1 m ahead.
        uv_R = np.array([[700.0, 500.0], [750.0, 500.0], [600.0, 500.0]])
        P_L, gap = triangulate(cam, cam, T_L_R, uv_L, uv_R)
        assert np.isnan(P_L[:2]).all() and np.isnan(gap[:2]).all()
        np.testing.assert_allclose(P_L[2], [0.06, -0.012, 1.0], atol=1e-12)

    def test_exact_on_random_rigs(self):
        """Exact pixels in both cameras -> the points themselves, with zero gap."""
        worst_err = worst_gap = 0.0
        for seed in range(20):
            rng = np.random.default_rng(seed)
            cam_L, cam_R, T_L_R = random_rig(rng)
            P = points_in_water(rng, cam_L, 2000)
            uv_L, uv_R = image_pair(cam_L, cam_R, T_L_R, P)
            ok = np.isfinite(uv_R).all(axis=1)
            assert ok.mean() > 0.99
            P_L, gap = triangulate(cam_L, cam_R, T_L_R, uv_L[ok], uv_R[ok])
            worst_err = max(worst_err, np.linalg.norm(P_L - P[ok], axis=1).max())
            worst_gap = max(worst_gap, gap.max())
        assert worst_err < 1e-9
        assert worst_gap < 1e-9

    def test_gap_grows_with_pixel_error(self, rig):
        rng = np.random.default_rng(3)
        P = points_in_water(rng, rig.left, 200, (0.8, 1.2))
        uv_L, uv_R = image_pair(rig.left, rig.right, rig.T_L_R, P)
        ok = np.isfinite(uv_R).all(axis=1)
        _, gap0 = triangulate(rig.left, rig.right, rig.T_L_R, uv_L[ok], uv_R[ok])
        _, gap1 = triangulate(rig.left, rig.right, rig.T_L_R, uv_L[ok], uv_R[ok] + [0.0, 1.0])
        assert gap0.max() < 1e-10
        # 1 px across the (horizontal) epipolar direction at ~1 m: ~ 1 m / (n_w f) ~ 0.6 mm
        assert gap1.min() > 2e-4 and gap1.max() < 1.5e-3
        _, gap2 = triangulate(rig.left, rig.right, rig.T_L_R, uv_L[ok], uv_R[ok] + [0.0, 2.0])
        np.testing.assert_allclose(gap2 / gap1, 2.0, rtol=0.05)


# ------------------------------------------------------------------ pinhole baselines
class TestCameraModels:
    def test_smoke(self, rig):
        assert camera_model(rig.left, "refractive") is rig.left
        air, water = camera_model(rig.left, "pinhole_air"), camera_model(rig.left, "pinhole_water")
        assert isinstance(air, PinholeCamera) and isinstance(water, PinholeCamera)
        np.testing.assert_array_equal(air.K, rig.left.K)
        n = rig.left.port.n_water
        np.testing.assert_allclose(water.K, [[1250 * n, 0, 639.5], [0, 1250 * n, 511.5], [0, 0, 1]])
        assert (water.width, water.height) == (rig.left.width, rig.left.height)

    def test_exceptions(self, rig):
        with pytest.raises(ValueError, match="expected one of refractive, pinhole_air, pinhole_water"):
            camera_model(rig.left, "pinhole")
        with pytest.raises(ValueError, match="flat port"):
            pinhole_water_scaled(rig.left.pinhole)

    def test_index_one_ports_agree_with_pinhole(self):
        """With all indices 1 the port is optically absent: the refractive rays are the pinhole rays."""
        for seed in range(5):
            rng = np.random.default_rng(100 + seed)
            cam_L, cam_R, T_L_R = random_rig(rng, indices=(1.0, 1.0, 1.0))
            P = points_in_water(rng, cam_L, 500)
            uv_L, uv_R = image_pair(cam_L, cam_R, T_L_R, P)
            ok = np.isfinite(uv_R).all(axis=1)
            P_ref, _ = triangulate(cam_L, cam_R, T_L_R, uv_L[ok], uv_R[ok])
            P_pin, gap = triangulate(pinhole_in_air(cam_L), pinhole_in_air(cam_R), T_L_R, uv_L[ok], uv_R[ok])
            np.testing.assert_allclose(P_pin, P[ok], atol=1e-9)
            np.testing.assert_allclose(P_pin, P_ref, atol=1e-9)
            assert gap.max() < 1e-9
            # and with n_water = 1, the water-scaled pinhole is the same pinhole
            np.testing.assert_allclose(pinhole_water_scaled(cam_L).K, cam_L.K)

    def test_pinhole_models_with_real_indices(self, rig):
        """Points at 1 m depth over the whole image, including its corners."""
        u, v = np.meshgrid(np.linspace(0, W - 1, 9), np.linspace(0, H - 1, 7))
        uv = np.stack([u.ravel(), v.ravel()], axis=1)
        o, d = rig.left.backproject(uv)
        P = o + ((1.0 - o[:, 2]) / d[:, 2])[:, None] * d  # z = 1 m
        uv_L, uv_R = image_pair(rig.left, rig.right, rig.T_L_R, P)
        assert np.isfinite(uv_R).all()
        err = {}
        for model in ("refractive", "pinhole_air", "pinhole_water"):
            P_m, _ = triangulate(camera_model(rig.left, model), camera_model(rig.right, model), rig.T_L_R, uv_L, uv_R)
            err[model] = np.linalg.norm(P_m - P, axis=1)
        assert err["refractive"].max() < 1e-9
        assert err["pinhole_air"].min() > 5e-3  # ignoring the water: centimetres (in fact ~25 cm) at 1 m
        assert np.all(err["pinhole_water"] < err["pinhole_air"])
        corners = [0, 8, 54, 62]
        assert err["pinhole_water"][corners].min() > 1e-5  # the approximation is not exact off-axis
        # paraxially (image centre) it is good, far off-axis it is off by decimetres (0.21 m in the corner at 1 m)
        assert err["pinhole_water"][31] < 1e-3
        assert err["pinhole_water"][corners].max() > 0.05


# ------------------------------------------------------------------ Scan and PLY (recon/scan.py)
class TestScan:
    def test_smoke(self):
        s = Scan(np.zeros((4, 3)), 0.025, np.zeros((4, 2)), np.zeros((4, 2)), np.zeros(4), 1)
        assert len(s) == 4 and s.frame == 1 and s.timestamp_s == 0.025
        assert not s.points_L.flags.writeable

    def test_exceptions(self):
        with pytest.raises(ValueError, match=r"Scan.uv_R: expected 4 rows"):
            Scan(np.zeros((4, 3)), 0.0, np.zeros((4, 2)), np.zeros((3, 2)), np.zeros(4), 0)
        with pytest.raises(ValueError, match=r"Scan.points_L: expected shape \(N, 3\)"):
            Scan(np.zeros((4, 2)), 0.0, np.zeros((4, 2)), np.zeros((4, 2)), np.zeros(4), 0)
        with pytest.raises(ValueError, match="timestamp_s"):
            Scan(np.zeros((1, 3)), np.nan, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1), 0)
        with pytest.raises(ValueError, match="frame"):
            Scan(np.zeros((1, 3)), 0.0, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1), 1.5)

    def test_merge(self):
        a = Scan(np.ones((2, 3)), 0.0, np.zeros((2, 2)), np.zeros((2, 2)), np.zeros(2), 0)
        P = np.array([[1.0, 2.0, 3.0], [np.nan, 0, 0], [4.0, 5.0, 6.0]])
        b = Scan(P, 0.025, np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(3), 1)
        np.testing.assert_array_equal(merge_scans([a, b]), np.vstack([np.ones((2, 3)), P[[0, 2]]]))
        assert merge_scans([]).shape == (0, 3)


class TestPly:
    def test_round_trip(self, tmp_path):
        rng = np.random.default_rng(0)
        P = rng.normal(size=(100, 3))
        colors = rng.integers(0, 256, size=(100, 3), dtype=np.uint8)
        scalars = {"gap_m": rng.uniform(0, 1e-3, 100), "frame": np.arange(100, dtype=np.int64),
                   "intensity": rng.uniform(0, 1, 100).astype(np.float32), "valid": rng.uniform(size=100) > 0.5}
        path = write_ply(tmp_path / "cloud.ply", P, colors, scalars)
        data = read_ply(path)
        assert isinstance(data, PlyData)
        np.testing.assert_array_equal(data.points, P)  # doubles: bit-exact
        np.testing.assert_array_equal(data.colors, colors)
        np.testing.assert_array_equal(data.scalars["gap_m"], scalars["gap_m"])
        np.testing.assert_array_equal(data.scalars["frame"], np.arange(100))
        assert data.scalars["frame"].dtype == np.int32 and data.scalars["intensity"].dtype == np.float32
        np.testing.assert_array_equal(data.scalars["valid"], scalars["valid"].astype(np.uint8))
        head = path.read_bytes()[:400]
        assert b"format binary_little_endian 1.0" in head and b"property double x" in head
        assert [p.name for p in tmp_path.iterdir()] == ["cloud.ply"]  # no temporary file left

    def test_points_only_and_empty(self, tmp_path):
        data = read_ply(write_ply(tmp_path / "a.ply", [[1.0, 2.0, 3.0]]))
        np.testing.assert_array_equal(data.points, [[1.0, 2.0, 3.0]])
        assert data.colors is None and data.scalars == {}
        assert read_ply(write_ply(tmp_path / "e.ply", np.zeros((0, 3)))).points.shape == (0, 3)
        # float colours in [0, 1]
        data = read_ply(write_ply(tmp_path / "c.ply", np.zeros((2, 3)), colors=[[0.0, 0.5, 1.0], [1.0, 1.0, 1.0]]))
        np.testing.assert_array_equal(data.colors, [[0, 128, 255], [255, 255, 255]])

    def test_reads_ascii(self, tmp_path):
        p = tmp_path / "ascii.ply"
        p.write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
                     "property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 0\n"
                     "property list uchar int vertex_indices\nend_header\n1 2 3 10 20 30\n4 5 6 40 50 60\n")
        data = read_ply(p)
        np.testing.assert_array_equal(data.points, [[1, 2, 3], [4, 5, 6]])
        np.testing.assert_array_equal(data.colors, [[10, 20, 30], [40, 50, 60]])

    def test_exceptions(self, tmp_path):
        with pytest.raises(ValueError, match="colors"):
            write_ply(tmp_path / "x.ply", np.zeros((2, 3)), colors=np.zeros((3, 3)))
        with pytest.raises(ValueError, match="scalar name 'x'"):
            write_ply(tmp_path / "x.ply", np.zeros((2, 3)), scalars={"x": np.zeros(2)})
        with pytest.raises(ValueError, match="does not exist"):
            write_ply(tmp_path / "missing" / "x.ply", np.zeros((2, 3)))
        assert list(tmp_path.iterdir()) == []  # nothing half-written
        (tmp_path / "bad.ply").write_bytes(b"not a ply")
        with pytest.raises(ValueError, match="not a PLY file"):
            read_ply(tmp_path / "bad.ply")

    def test_overwrite_is_atomic(self, tmp_path, monkeypatch):
        path = write_ply(tmp_path / "c.ply", np.ones((3, 3)))
        import bsl_base.atomic as scan_module

        def fail(*args, **kwargs):
            raise OSError("disk full")

        monkeypatch.setattr(scan_module.os, "replace", fail)
        with pytest.raises(OSError, match="disk full"):
            write_ply(path, np.zeros((5, 3)))
        monkeypatch.undo()
        np.testing.assert_array_equal(read_ply(path).points, np.ones((3, 3)))  # the old file, intact
        assert [p.name for p in tmp_path.iterdir()] == ["c.ply"]
