"""Brown-Conrady lens distortion (recon.distortion) and the cameras that carry it.

Ground truth that does not come from the code under test: OpenCV's
``projectPoints`` (forward model) and ``undistortPointsIter`` (inverse), the
closed-form fold of a one-coefficient barrel, finite differences.
"""

import dataclasses

import cv2
import numpy as np
import pytest

from recon.camera import PinholeCamera, intrinsic_matrix
from recon.distortion import (
    check_distortion,
    distort,
    distort_components,
    distortion_jacobian,
    in_domain,
    is_identity,
    max_radius_sq,
    undistort,
)
from recon.refraction import FlatPort, RefractiveCamera
from recon.rig import camera_from_spec, scaled_intrinsics
from scenes.schema import CameraSpec

W, H = 1280, 1024

# realistic and strong coefficient sets: 4, 5 and 8 numbers (OpenCV order k1 k2 p1 p2 [k3 [k4 k5 k6]])
DISTS = {
    "k1k2p1p2": (-0.12, 0.05, 4e-4, -3e-4),
    "barrel5": (-0.28, 0.09, 1e-3, -5e-4, -0.01),
    "strong_barrel": (-0.3, 0.0, 0.0, 0.0, 0.0),
    "pincushion": (0.3, 0.05, -1e-3, 8e-4, 0.0),
    "rational8": (0.1, -0.05, 2e-3, 1e-3, 0.01, 0.05, -0.02, 0.01),
    "wide_rational": (-0.35, 0.12, 0.0, 0.0, -0.02, 0.05, 0.01, 0.0),
}


def cv_project(xy, dist):
    P = np.column_stack([xy, np.ones(len(xy))])
    uv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), np.eye(3), np.array(dist, float))
    return uv.reshape(-1, 2)


def distorted_in_image(rng, dist, n):
    """Distorted normalized points of a 1280 x 1024 image at f = 1000 px, within 0.98 x the largest
    distorted radius the model reaches (strong barrel: the corners lie beyond the fold)."""
    xd = rng.uniform([-0.64, -0.512], [0.64, 0.512], size=(n, 2))
    s_max = max_radius_sq(dist)
    if np.isfinite(s_max):
        g_max = np.hypot(*distort([[np.sqrt(s_max), 0.0]], (dist[0], dist[1], 0, 0) + tuple(dist[4:]))[0])
        xd = xd[np.hypot(*xd.T) < 0.98 * g_max]
    return xd


def random_in_domain(rng, dist, n, r_max=1.0):
    """Normalized points with r < min(r_max, 0.97 sqrt(s_max)) (uniform in the disc)."""
    r_lim = min(r_max, 0.97 * np.sqrt(max_radius_sq(dist)))
    r = r_lim * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


# ------------------------------------------------------------------ validation
class TestCheckDistortion:
    def test_smoke(self):
        assert check_distortion(None) is None
        d = check_distortion(np.array([-0.1, 0.01, 0, 0]))
        assert d == (-0.1, 0.01, 0.0, 0.0) and all(type(x) is float for x in d)
        assert len(check_distortion(range(8))) == 8

    @pytest.mark.parametrize("bad", [(0.1, 0.2, 0.3), (0.0,) * 6, (0.0,) * 12, [[0.1, 0, 0, 0]], "abcd", 0.1])
    def test_wrong_length(self, bad):
        with pytest.raises(ValueError, match=r"dist: expected 4, 5 or 8 OpenCV distortion coefficients"):
            check_distortion(bad)

    def test_non_finite(self):
        with pytest.raises(ValueError, match="lens.dist: distortion coefficients must be finite"):
            check_distortion((np.nan, 0, 0, 0), name="lens.dist")

    def test_identity(self):
        assert is_identity(None) and is_identity((0.0,) * 5) and is_identity([0, 0, 0, 0])
        assert not is_identity((0, 0, 0, 1e-9))

    def test_shapes(self):
        d = DISTS["barrel5"]
        assert distort(np.zeros((0, 2)), d).shape == (0, 2)
        assert undistort(np.zeros((0, 2)), d).shape == (0, 2)
        assert undistort(np.zeros((3, 4, 2)), d).shape == (3, 4, 2)
        assert distortion_jacobian(np.zeros((5, 2)), d).shape == (5, 2, 2)
        with pytest.raises(ValueError, match=r"xy: expected shape \(N, 2\)"):
            distort(np.zeros(2), d)
        with pytest.raises(ValueError, match=r"xy_d: expected shape \(N, 2\)"):
            undistort(np.zeros((4, 3)), d)

    def test_inputs_untouched(self):
        xy = np.array([[0.3, -0.2], [np.nan, 0.1]])
        keep = xy.copy()
        distort(xy, DISTS["barrel5"])
        undistort(xy, DISTS["barrel5"])
        np.testing.assert_array_equal(xy, keep)


# ------------------------------------------------------------------ the forward model
class TestDistort:
    @pytest.mark.parametrize("name", list(DISTS))
    def test_matches_opencv(self, name):
        """OpenCV's formula everywhere, beyond the fold too."""
        dist = DISTS[name]
        rng = np.random.default_rng(1)
        xy = rng.uniform(-1.2, 1.2, size=(20000, 2))
        np.testing.assert_allclose(distort(xy, dist), cv_project(xy, dist), rtol=0, atol=1e-13)

    def test_known_values(self):
        # k1 only: x_d = x (1 + k1 r^2); p1 only at (x, 0): x_d = x, y_d = p1 x^2
        np.testing.assert_allclose(distort([[0.5, 0.0]], (-0.2, 0, 0, 0)), [[0.5 * (1 - 0.2 * 0.25), 0.0]], atol=1e-16)
        np.testing.assert_allclose(distort([[0.5, 0.0]], (0, 0, 0.01, 0)), [[0.5, 0.01 * 0.25]], atol=1e-16)
        np.testing.assert_allclose(distort([[0.0, 0.5]], (0, 0, 0, 0.01)), [[0.01 * 0.25, 0.5]], atol=1e-16)

    def test_zeros_are_identity(self):
        xy = np.random.default_rng(2).uniform(-2, 2, (100, 2))
        for d in (None, (0.0,) * 4, (0.0,) * 5, (0.0,) * 8):
            np.testing.assert_array_equal(distort(xy, d), xy)
            np.testing.assert_array_equal(undistort(xy, d), xy)

    @pytest.mark.parametrize("name", list(DISTS))
    def test_jacobian_finite_differences(self, name):
        dist = DISTS[name]
        xy = random_in_domain(np.random.default_rng(3), dist, 200)
        J = distortion_jacobian(xy, dist)
        h = 1e-6
        for k in range(2):
            e = np.zeros(2)
            e[k] = h
            fd = (distort(xy + e, dist) - distort(xy - e, dist)) / (2 * h)
            np.testing.assert_allclose(J[:, :, k], fd, rtol=0, atol=1e-8)

    def test_components_match(self):
        dist = DISTS["rational8"]
        xy = np.random.default_rng(4).uniform(-1, 1, (50, 2))
        xd, yd, inside = distort_components(xy[:, 0], xy[:, 1], dist)
        np.testing.assert_array_equal(np.column_stack([xd, yd]), distort(xy, dist))
        np.testing.assert_array_equal(inside, in_domain(xy, dist))


# ------------------------------------------------------------------ the domain
class TestDomain:
    def test_one_coefficient_barrel(self):
        # x (1 + k1 r^2) stops increasing at 1 + 3 k1 r^2 = 0
        assert max_radius_sq((-0.3, 0, 0, 0)) == pytest.approx(1 / 0.9, rel=1e-12)
        assert max_radius_sq((-0.05, 0, 0, 0, 0)) == pytest.approx(1 / 0.15, rel=1e-12)

    @pytest.mark.parametrize("dist", [(0.3, 0, 0, 0), (0.1, 0.02, 0, 0, 0.001), None, (0, 0, 0.01, 0.01)])
    def test_no_fold(self, dist):
        assert max_radius_sq(dist) == np.inf

    @pytest.mark.parametrize("name", list(DISTS))
    def test_against_dense_scan(self, name):
        """s_max is the first radius where r L(r^2) stops increasing (or L's denominator hits zero)."""
        k1, k2, p1, p2, k3, k4, k5, k6 = (list(DISTS[name]) + [0.0] * 8)[:8]
        r = np.linspace(0, 6, 600001)
        s = r * r
        den = 1 + k4 * s + k5 * s**2 + k6 * s**3
        g = r * (1 + k1 * s + k2 * s**2 + k3 * s**3) / den
        bad = (np.diff(g) <= 0) | (den[1:] <= 0)
        expected = s[np.argmax(bad)] if bad.any() else np.inf
        got = max_radius_sq(DISTS[name])
        if np.isinf(expected):
            assert got > 36.0
        else:
            assert got == pytest.approx(expected, rel=1e-4)

    def test_pole_of_rational_model(self):
        # numerator constant 1 + k1 s with k1 = 0, denominator 1 - 0.5 s: g' = (1 + 0.5 s) / D^2 > 0 until the pole
        assert max_radius_sq((0, 0, 0, 0, 0, -0.5, 0, 0)) == pytest.approx(2.0, rel=1e-12)

    def test_in_domain(self):
        d = (-0.3, 0, 0, 0)
        np.testing.assert_array_equal(in_domain([[1.0, 0.0], [0.0, 1.06], [np.nan, 0]], d), [True, False, False])


# ------------------------------------------------------------------ the inverse
class TestUndistort:
    @pytest.mark.parametrize("name", list(DISTS))
    def test_round_trip(self, name):
        dist = DISTS[name]
        xy = random_in_domain(np.random.default_rng(5), dist, 50000)
        back = undistort(distort(xy, dist), dist)
        assert np.isfinite(back).all()
        np.testing.assert_allclose(back, xy, rtol=0, atol=1e-12)

    @pytest.mark.parametrize("name", list(DISTS))
    def test_residual(self, name):
        """distort(undistort(x_d)) = x_d for distorted points over a wide image (f = 1000 px, 1280 x 1024)."""
        dist = DISTS[name]
        xd = distorted_in_image(np.random.default_rng(6), dist, 50000)
        x = undistort(xd, dist)
        assert np.isfinite(x).all()
        np.testing.assert_allclose(distort(x, dist), xd, rtol=0, atol=2e-15)

    @pytest.mark.parametrize("name", list(DISTS))
    def test_matches_opencv(self, name):
        dist = DISTS[name]
        xd = distorted_in_image(np.random.default_rng(7), dist, 5000)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 1000, 1e-16)
        ref = cv2.undistortPointsIter(xd.reshape(-1, 1, 2), np.eye(3), np.array(dist), None, None, crit).reshape(-1, 2)
        np.testing.assert_allclose(undistort(xd, dist), ref, rtol=0, atol=1e-12)

    def test_beyond_the_fold_is_nan(self):
        d = (-0.3, 0, 0, 0)
        g_max = np.sqrt(1 / 0.9) * (1 - 0.3 / 0.9)  # the largest distorted radius
        xd = np.array([[0.999 * g_max, 0.0], [1.001 * g_max, 0.0], [0.0, 2.0], [np.nan, 0.1], [np.inf, 0.0]])
        x = undistort(xd, d)
        assert np.isfinite(x[0]).all() and np.isnan(x[1:]).all()
        assert x[0, 0] < np.sqrt(1 / 0.9)

    def test_folded_point_gives_the_preimage_inside(self):
        """A point beyond the fold distorts into the image; undistort returns the ray inside the domain."""
        d = (-0.3, 0, 0, 0)
        outside = np.array([[1.3, 0.0]])
        assert not in_domain(outside, d)[0]
        x = undistort(distort(outside, d), d)
        assert in_domain(x, d)[0] and x[0, 0] < 1.0
        np.testing.assert_allclose(distort(x, d), distort(outside, d), atol=1e-15)

    @pytest.mark.parametrize("name", list(DISTS))
    def test_extreme_inputs(self, name):
        """Huge, tiny and non-finite inputs: NaN or a valid answer, never a warning (warnings are errors)."""
        dist = DISTS[name]
        xd = np.array([[1e200, 1e200], [-1e300, 5.0], [np.nan, 0.0], [0.0, -np.inf], [0.0, 0.0], [1e-300, 0.0]])
        x = undistort(xd, dist)
        assert np.isnan(x[:4]).all()
        np.testing.assert_array_equal(x[4], 0.0)
        assert x[5, 0] == pytest.approx(1e-300, rel=1e-12) and x[5, 1] == 0.0
        assert np.isnan(PinholeCamera(intrinsic_matrix(1000, 1000, 640, 512), W, H, dist).project(
            [[1.0, 0.0, 1e-300], [np.inf, 0, 1], [0, 0, -1]])).all()

    def test_origin_and_axes(self):
        d = DISTS["strong_barrel"]
        np.testing.assert_array_equal(undistort([[0.0, 0.0]], d), [[0.0, 0.0]])
        x = undistort([[0.3, 0.0], [0.0, -0.3]], d)
        np.testing.assert_array_equal(x[[0, 1], [1, 0]], 0.0)
        assert x[0, 0] > 0.3 and x[1, 1] < -0.3


# ------------------------------------------------------------------ cameras with distortion
def random_rig(rng, dist=True, max_tilt_deg=10.0):
    fx = rng.uniform(900, 1600)
    K = intrinsic_matrix(fx, fx * rng.uniform(0.98, 1.02), W / 2 + rng.uniform(-60, 60), H / 2 + rng.uniform(-60, 60))
    tilt, azimuth = np.radians(rng.uniform(0, max_tilt_deg)), rng.uniform(0, 2 * np.pi)
    normal = (np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt))
    port = FlatPort(normal, rng.uniform(0.005, 0.05), rng.uniform(0.003, 0.02),
                    n_glass=rng.uniform(1.47, 1.6), n_water=rng.uniform(1.33, 1.345))
    d = None
    if dist:
        d = (rng.uniform(-0.3, 0.2), rng.uniform(-0.05, 0.1), rng.uniform(-2e-3, 2e-3), rng.uniform(-2e-3, 2e-3),
             rng.uniform(-0.02, 0.02))
        if rng.uniform() < 0.3:
            d = d + (rng.uniform(-0.05, 0.05), rng.uniform(-0.02, 0.02), rng.uniform(-0.01, 0.01))
    return RefractiveCamera(K=K, port=port, width=W, height=H, dist=d)


class TestCameras:
    K = intrinsic_matrix(1250.0, 1240.0, 650.2, 505.9)
    DIST = DISTS["barrel5"]

    def test_pinhole_matches_opencv(self):
        rng = np.random.default_rng(10)
        P = np.column_stack([rng.uniform(-0.4, 0.4, 2000), rng.uniform(-0.3, 0.3, 2000), rng.uniform(0.5, 3, 2000)])
        cam = PinholeCamera(self.K, W, H, self.DIST)
        ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), np.array(self.K), np.array(self.DIST))
        np.testing.assert_allclose(cam.project(P), ref.reshape(-1, 2), rtol=0, atol=1e-9)

    def test_pinhole_backproject_matches_opencv(self):
        uv = np.random.default_rng(11).uniform(-0.5, [W - 0.5, H - 0.5], size=(2000, 2))
        _, dirs = PinholeCamera(self.K, W, H, self.DIST).backproject(uv)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 1000, 1e-16)
        xy = cv2.undistortPointsIter(uv.reshape(-1, 1, 2), np.array(self.K), np.array(self.DIST), None, None,
                                     crit).reshape(-1, 2)
        np.testing.assert_allclose(dirs[:, :2] / dirs[:, 2:], xy, rtol=0, atol=1e-12)

    @pytest.mark.parametrize("seed", range(8))
    def test_round_trip_random_rigs(self, seed):
        rng = np.random.default_rng(seed)
        cam = random_rig(rng)
        uv = rng.uniform(-0.5, [W - 0.5, H - 0.5], size=(5000, 2))
        o, d = cam.backproject(uv)
        assert np.isfinite(d).all()
        P = o + rng.uniform(0.05, 10.0, size=(len(uv), 1)) * d
        np.testing.assert_allclose(cam.project(P), uv, rtol=0, atol=1e-9)
        # and through the port-less camera
        o0, d0 = cam.pinhole.backproject(uv)
        np.testing.assert_allclose(cam.pinhole.project(o0 + 2.0 * d0), uv, rtol=0, atol=1e-9)

    def test_zeros_equal_none(self):
        rng = np.random.default_rng(12)
        cam = random_rig(rng, dist=False)
        zero = dataclasses.replace(cam, dist=(0.0,) * 5)
        uv = rng.uniform(-0.5, [W - 0.5, H - 0.5], size=(500, 2))
        for a, b in zip(cam.backproject(uv), zero.backproject(uv)):
            np.testing.assert_array_equal(a, b)
        P = cam.backproject(uv)[0] + cam.backproject(uv)[1]
        np.testing.assert_array_equal(cam.project(P), zero.project(P))
        assert zero.dist == (0.0,) * 5 and cam.dist is None

    def test_refractive_air_rays_are_the_distorted_pinhole_rays(self):
        """With all indices 1 the port is absent: water rays = the distorted pinhole's rays."""
        cam = RefractiveCamera(self.K, FlatPort((0.05, 0.0, 1.0), 0.02, 0.01, 1.0, 1.0, 1.0), W, H, self.DIST)
        uv = np.random.default_rng(13).uniform(-0.5, [W - 0.5, H - 0.5], size=(500, 2))
        np.testing.assert_allclose(cam.backproject(uv)[1], cam.pinhole.backproject(uv)[1], atol=1e-15)
        assert cam.pinhole.dist == cam.dist

    def test_distortion_moves_pixels(self):
        cam = PinholeCamera(self.K, W, H, self.DIST)
        plain = PinholeCamera(self.K, W, H)
        P = np.array([[0.0, 0.0, 1.0], [0.4, 0.3, 1.0]])
        np.testing.assert_allclose(cam.project(P[:1]), plain.project(P[:1]), atol=1e-12)  # principal point stays
        shift = np.linalg.norm(cam.project(P[1:]) - plain.project(P[1:]))
        assert shift > 20.0  # barrel pulls the corner inwards by tens of pixels
        assert np.linalg.norm(cam.project(P[1:]) - self.K[:2, 2]) < np.linalg.norm(plain.project(P[1:]) - self.K[:2, 2])

    def test_outside_domain_projects_to_nan(self):
        """Beyond the fold the polynomial would put far off-axis points back into the image."""
        cam = PinholeCamera(intrinsic_matrix(800, 800, 640, 512), W, H, (-0.3, 0, 0, 0))
        P = np.array([[1.3, 0.0, 1.0], [0.9, 0.0, 1.0]])  # r = 1.3 > 1.054 (fold), r = 0.9 inside
        uv_naive = 800 * distort(P[:, :2], cam.dist) + [640, 512]
        assert cam.in_image(uv_naive).all()  # the folded pixel would be on the image ...
        uv = cam.project(P)
        assert np.isnan(uv[0]).all() and np.isfinite(uv[1]).all()  # ... the model says no
        rcam = RefractiveCamera(cam.K, FlatPort((0, 0, 1), 0.02, 0.01, 1.0, 1.0, 1.0), W, H, cam.dist)
        np.testing.assert_array_equal(np.isnan(rcam.project(P * 1.0 + [0, 0, 0.05])), [[True, True], [False, False]])

    def test_validation(self):
        with pytest.raises(ValueError, match="dist: expected 4, 5 or 8"):
            PinholeCamera(self.K, W, H, (0.1, 0.2))
        with pytest.raises(ValueError, match="dist: distortion coefficients must be finite"):
            RefractiveCamera(self.K, FlatPort((0, 0, 1), 0.02, 0.01), W, H, (np.inf, 0, 0, 0))
        cam = PinholeCamera(self.K, W, H, [np.float32(-0.1), 0, 0, 0])
        assert cam.dist == (pytest.approx(-0.1), 0.0, 0.0, 0.0) and isinstance(cam.dist, tuple)


class TestRigSpec:
    SPEC = CameraSpec(width=1280, height=1024, fx_px=1250.0, fy_px=1250.0, cx_px=600.3, cy_px=530.8,
                      distortion=(-0.2, 0.05, 1e-3, -1e-3, 0.01))

    def test_camera_from_spec_carries_distortion(self):
        cam = camera_from_spec(self.SPEC)
        assert cam.dist == (-0.2, 0.05, 1e-3, -1e-3, 0.01)
        assert camera_from_spec(CameraSpec()).dist == tuple(CameraSpec().distortion)

    @pytest.mark.parametrize("s", [0.5, 0.25])
    def test_scales_consistently(self, s):
        """Distortion acts on normalized coordinates: pixels map as u' = s (u + 0.5) - 0.5 at every scale."""
        rng = np.random.default_rng(14)
        full, small = camera_from_spec(self.SPEC), camera_from_spec(self.SPEC, s)
        np.testing.assert_array_equal(small.K, scaled_intrinsics(self.SPEC, s)[0])
        assert small.dist == full.dist
        uv = rng.uniform(-0.5, [W - 0.5, H - 0.5], size=(1000, 2))
        o, d = full.backproject(uv)
        P = o + rng.uniform(0.1, 3.0, (len(uv), 1)) * d
        np.testing.assert_allclose(small.project(P), s * (uv + 0.5) - 0.5, rtol=0, atol=1e-9)


def test_radtan_coefficients():
    from recon.distortion import radtan_coefficients

    assert radtan_coefficients([0.1, -0.2, 1e-3, -2e-3, 0.0]) == [0.1, -0.2, 1e-3, -2e-3]
    assert radtan_coefficients(np.array([[0.1, 0.2]])) == [0.1, 0.2, 0.0, 0.0]
    assert radtan_coefficients([0.1, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]) == [0.1, 0.2, 0.0, 0.0]
    assert radtan_coefficients([0.1, 0.2, 0.0, 0.0, 1e-6]) is None
    assert all(type(v) is float for v in radtan_coefficients(np.zeros(5, np.float32)))
