import dataclasses

import numpy as np
import pytest
from scipy.optimize import minimize, root

from recon.camera import PinholeCamera, intrinsic_matrix
from recon.refraction import FlatPort, RefractiveCamera, refract

W, H = 1280, 1024


def random_rig(rng, max_tilt_deg=10.0):
    """Random camera + port in the ranges of real underwater housings."""
    fx = rng.uniform(800, 1600)
    K = intrinsic_matrix(fx, fx * rng.uniform(0.98, 1.02), W / 2 + rng.uniform(-60, 60), H / 2 + rng.uniform(-60, 60))
    tilt, azimuth = np.radians(rng.uniform(0, max_tilt_deg)), rng.uniform(0, 2 * np.pi)
    normal = (np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt))
    port = FlatPort(
        normal=normal,
        distance_m=rng.uniform(0.005, 0.05),
        thickness_m=rng.uniform(0.003, 0.02),
        n_air=1.0,
        n_glass=rng.uniform(1.47, 1.6),
        n_water=rng.uniform(1.33, 1.345),
    )
    return RefractiveCamera(K=K, port=port, width=W, height=H)


def random_pixels(rng, n):
    return rng.uniform([-0.5, -0.5], [W - 0.5, H - 0.5], size=(n, 2))


def point_line_distance(P, origins, dirs):
    return np.linalg.norm(np.cross(P - origins, dirs), axis=1) / np.linalg.norm(dirs, axis=1)


def sin_angle(r, n):
    return np.linalg.norm(np.cross(r, n), axis=-1) / np.linalg.norm(r, axis=-1)


@pytest.fixture
def cam():
    K = intrinsic_matrix(1200.0, 1190.0, 650.3, 500.7)
    return RefractiveCamera(K=K, port=FlatPort((0.0, 0.0, 1.0), 0.02, 0.01), width=W, height=H)


class TestFlatPort:
    def test_smoke(self):
        port = FlatPort(normal=(0, 0, 2), distance_m=0.02, thickness_m=0.01)
        assert port.normal == (0.0, 0.0, 1.0)
        assert port.indices == (1.0, 1.52, 1.337)
        assert port.outer_distance_m == pytest.approx(0.03)
        np.testing.assert_array_equal(port.normal_vector, [0, 0, 1])

    def test_value_semantics(self):
        port = FlatPort(np.array([0.1, 0.0, 1.0]), 0.02, 0.01)
        assert np.linalg.norm(port.normal) == pytest.approx(1.0, abs=1e-15)
        assert port.with_indices(n_water=1.34) == dataclasses.replace(port, n_water=1.34)
        assert port.with_indices(n_water=1.34).n_glass == port.n_glass
        assert hash(port) == hash(FlatPort(np.array([0.1, 0.0, 1.0]), 0.02, 0.01))
        with pytest.raises(dataclasses.FrozenInstanceError):
            port.distance_m = 0.1

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            ({"normal": (0, 0, 0)}, "FlatPort.normal: expected a finite, non-zero 3-vector"),
            ({"normal": (0, np.nan, 1)}, "FlatPort.normal"),
            ({"normal": (0, 1)}, "FlatPort.normal"),
            ({"distance_m": 0.0}, r"FlatPort.distance_m: expected a finite number > 0 \(optical centre"),
            ({"distance_m": np.inf}, "FlatPort.distance_m"),
            ({"thickness_m": -0.01}, r"FlatPort.thickness_m: expected a finite number > 0 \(glass thickness"),
            ({"n_water": 0.0}, r"FlatPort.n_water: .*refractive index of water"),
            ({"n_glass": "glass"}, "FlatPort.n_glass"),
            ({"n_air": np.nan}, "FlatPort.n_air"),
        ],
    )
    def test_exceptions(self, kwargs, match):
        args = {"normal": (0, 0, 1), "distance_m": 0.02, "thickness_m": 0.01, **kwargs}
        with pytest.raises(ValueError, match=match):
            FlatPort(**args)


class TestRefract:
    def test_smoke(self):
        np.testing.assert_allclose(refract([[0.0, 0.0, 1.0]], [0, 0, 1], 1.0, 1.5), [[0, 0, 1]])

    def test_shapes(self):
        assert refract(np.zeros((0, 3)), [0, 0, 1], 1.0, 1.5).shape == (0, 3)
        assert refract([0.0, 0.0, 1.0], [0, 0, 1], 1.0, 1.5).shape == (3,)
        with pytest.raises(ValueError, match="last axis of 3"):
            refract(np.zeros((4, 2)), [0, 0, 1], 1.0, 1.5)

    def test_snell(self):
        rng = np.random.default_rng(10)
        n = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
        d = rng.normal(size=(500, 3)) + 3 * n
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        d = d[d @ n > 0]
        r = refract(d, n, 1.0, 1.52)
        np.testing.assert_allclose(np.linalg.norm(r, axis=1), 1.0, atol=1e-15)
        np.testing.assert_allclose(1.0 * sin_angle(d, n), 1.52 * sin_angle(r, n), atol=1e-15)
        np.testing.assert_allclose(np.einsum("ij,ij->i", np.cross(d, n), r), 0, atol=1e-15)  # coplanar with d and n
        assert np.all(r @ n > 0)

    def test_total_internal_reflection_is_nan(self):
        theta = np.radians([30.0, 60.0])  # critical angle glass -> air: 41.8 deg
        d = np.stack([np.sin(theta), 0 * theta, np.cos(theta)], axis=1)
        r = refract(d, [0, 0, 1], 1.5, 1.0)
        assert np.isfinite(r[0]).all() and np.isnan(r[1]).all()
        assert np.isnan(refract([[0.0, 0.0, -1.0]], [0, 0, 1], 1.0, 1.5)).all()  # normal against propagation


class TestRefractiveCamera:
    def test_smoke(self, cam):
        origins, dirs = cam.backproject([[650.3, 500.7]])
        np.testing.assert_allclose(origins, [[0, 0, 0.03]], atol=1e-17)
        np.testing.assert_allclose(dirs, [[0, 0, 1]], atol=1e-17)
        np.testing.assert_allclose(cam.project([[0.0, 0.0, 1.0]]), [[650.3, 500.7]], atol=1e-12)

    def test_shapes(self, cam):
        assert cam.project(np.zeros((0, 3))).shape == (0, 2)
        origins, dirs = cam.backproject(np.zeros((0, 2)))
        assert origins.shape == dirs.shape == (0, 3)
        P = np.random.default_rng(0).uniform(-0.1, 0.1, (4, 5, 3)) + [0, 0, 1]
        assert cam.project(P).shape == (4, 5, 2)
        assert cam.backproject(np.zeros((4, 5, 2)))[1].shape == (4, 5, 3)

    def test_exceptions(self, cam):
        with pytest.raises(ValueError, match=r"P_C: expected shape \(N, 3\)"):
            cam.project(np.zeros((3, 2)))
        with pytest.raises(ValueError, match=r"P_C: expected shape \(N, 3\)"):
            cam.project(np.zeros(3))
        with pytest.raises(ValueError, match=r"uv: expected shape \(N, 2\)"):
            cam.backproject(np.zeros((3, 3)))
        with pytest.raises(ValueError, match="port: expected a FlatPort"):
            RefractiveCamera(cam.K, port=None, width=W, height=H)
        with pytest.raises(ValueError, match="K: "):
            RefractiveCamera(np.eye(4), cam.port, W, H)

    def test_round_trip_pixels(self):
        """pixel -> water ray -> point 0.2-3 m along it -> pixel, on random rigs."""
        rng = np.random.default_rng(20)
        worst = 0.0
        for _ in range(25):
            cam = random_rig(rng)
            uv = random_pixels(rng, 2000)
            origins, dirs = cam.backproject(uv)
            np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-15)
            np.testing.assert_allclose(origins @ cam.port.normal_vector, cam.port.outer_distance_m, atol=1e-15)
            P = origins + rng.uniform(0.2, 3.0, (len(uv), 1)) * dirs
            worst = max(worst, np.abs(cam.project(P) - uv).max())
        assert worst < 1e-9

    def test_round_trip_points(self):
        """point in water -> pixel -> water ray through the point, on random rigs."""
        rng = np.random.default_rng(21)
        for _ in range(25):
            cam = random_rig(rng)
            z = rng.uniform(0.2, 3.0, 2000)
            P = np.c_[rng.uniform(-0.6, 0.6, (2000, 2)) * z[:, None], z]
            origins, dirs = cam.backproject(cam.project(P))
            assert point_line_distance(P, origins, dirs).max() < 1e-12
            assert np.all(np.einsum("ij,ij->i", P - origins, dirs) > 0)  # the point is ahead on the ray

    def test_analytic_untilted(self, cam):
        """Forward from chosen air angles (closed form), then project back."""
        p = cam.port
        theta0 = np.radians(np.linspace(0.0, 60.0, 13))
        phi = np.linspace(0.0, 2 * np.pi, 13)
        theta1 = np.arcsin(np.sin(theta0) * p.n_air / p.n_glass)
        theta2 = np.arcsin(np.sin(theta0) * p.n_air / p.n_water)
        z = 1.5
        rho = p.distance_m * np.tan(theta0) + p.thickness_m * np.tan(theta1) + (z - 0.03) * np.tan(theta2)
        P = np.c_[rho * np.cos(phi), rho * np.sin(phi), np.full_like(rho, z)]
        expected = np.c_[1200.0 * np.tan(theta0) * np.cos(phi) + 650.3, 1190.0 * np.tan(theta0) * np.sin(phi) + 500.7]
        np.testing.assert_allclose(cam.project(P), expected, rtol=0, atol=1e-9)

    def test_on_axis(self):
        cam = random_rig(np.random.default_rng(22))
        n = cam.port.normal_vector
        P = np.outer([0.1, 0.5, 2.0], n)
        expected = cam.K @ n / n[2]
        np.testing.assert_allclose(cam.project(P), np.tile(expected[:2], (3, 1)), atol=1e-10)

    def test_fermat(self):
        """project() agrees with a direct minimisation of the optical path length."""
        rng = np.random.default_rng(23)
        errors = []
        for _ in range(6):
            cam = random_rig(rng)
            z = rng.uniform(0.2, 3.0)
            P = np.array([*rng.uniform(-0.5, 0.5, 2) * z, z])
            uv_fermat = fermat_pixel(cam, P)
            errors.append(np.abs(cam.project(P[None])[0] - uv_fermat).max())
        assert max(errors) < 1e-9

    def test_snell_at_both_faces(self):
        rng = np.random.default_rng(24)
        cam = random_rig(rng)
        p, n = cam.port, cam.port.normal_vector
        uv = random_pixels(rng, 500)
        I2, r2 = cam.backproject(uv)
        # Independent reconstruction of the air and glass segments from the pixels and I2.
        r0 = (np.linalg.inv(cam.K) @ np.c_[uv, np.ones(len(uv))].T).T
        r0 /= np.linalg.norm(r0, axis=1, keepdims=True)
        I1 = r0 * (p.distance_m / (r0 @ n))[:, None]
        r1 = (I2 - I1) / np.linalg.norm(I2 - I1, axis=1, keepdims=True)
        s0, s1, s2 = sin_angle(r0, n), sin_angle(r1, n), sin_angle(r2, n)
        np.testing.assert_allclose(p.n_air * s0, p.n_glass * s1, atol=1e-12)
        np.testing.assert_allclose(p.n_glass * s1, p.n_water * s2, atol=1e-12)
        for r in (r1, r2):  # all segments in the plane spanned by r0 and n
            np.testing.assert_allclose(np.einsum("ij,ij->i", np.cross(r0, np.broadcast_to(n, r0.shape)), r), 0, atol=1e-12)
        assert np.all(r1 @ n > 0) and np.all(r2 @ n > 0)

    @pytest.mark.parametrize("index", [1.0, 1.337])
    def test_equal_indices_is_pinhole(self, index):
        rng = np.random.default_rng(25)
        cam = random_rig(rng)
        cam = dataclasses.replace(cam, port=cam.port.with_indices(index, index, index))
        pinhole = PinholeCamera(cam.K, W, H)
        uv = random_pixels(rng, 1000)
        origins, dirs = cam.backproject(uv)
        np.testing.assert_allclose(dirs, pinhole.backproject(uv)[1], atol=1e-15)
        assert point_line_distance(origins, np.zeros(3), dirs).max() < 1e-15
        P = origins + rng.uniform(0.2, 3.0, (1000, 1)) * dirs
        np.testing.assert_allclose(cam.project(P), pinhole.project(P), atol=1e-9)

    def test_points_not_beyond_port_are_nan(self, cam):
        P = [[0.0, 0.0, 0.025], [0.01, 0.0, 0.03], [0.0, 0.0, -1.0], [np.nan, 0, 1], [0, np.inf, 1], [0.0, 0.0, 0.0301]]
        uv = cam.project(P)
        assert np.isnan(uv[:5]).all() and np.isfinite(uv[5]).all()
        assert np.isnan(np.concatenate(cam.backproject([[np.inf, 0.0], [np.nan, 1.0]]))).all()

    def test_grazing_path_is_nan_when_air_ray_behind_camera(self):
        """A point just beyond the port and far to the side needs water at the critical angle and an
        air ray grazing the glass; with a 10 deg tilt that air ray points behind the camera."""
        tilt = np.radians(10.0)
        n = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
        e = np.array([np.cos(tilt), 0.0, -np.sin(tilt)])  # in-plane direction that tips r0 backwards
        cam = RefractiveCamera(intrinsic_matrix(1000, 1000, 640, 512), FlatPort(n, 0.02, 0.01), W, H)
        P = np.array([0.04 * n + 1.0 * e, 0.04 * n - 1.0 * e, 0.04 * n + 0.02 * e])
        uv = cam.project(P)
        assert np.isnan(uv[0]).all() and np.isfinite(uv[1:]).all()
        # The path that exists still obeys the critical angle in water.
        _, dirs = cam.backproject(uv[1:])
        assert np.all(sin_angle(dirs, n) < cam.port.n_air / cam.port.n_water)

    def test_out_of_image_not_masked(self, cam):
        uv = cam.project([[2.0, 0.0, 1.0]])
        assert np.isfinite(uv).all() and not cam.in_image(uv)[0]
        assert cam.in_image([[-0.5, -0.5]])[0] and not cam.in_image([[W - 0.5, 0.0]])[0]

    def test_air_ray_missing_port_is_nan(self):
        n = np.array([np.sin(np.radians(10)), 0.0, np.cos(np.radians(10))])
        cam = RefractiveCamera(intrinsic_matrix(1000, 1000, 640, 512), FlatPort(n, 0.02, 0.01), W, H)
        origins, dirs = cam.backproject([[640 - 6000.0, 512.0], [640.0, 512.0]])  # x/z = -6 < -cot(10 deg)
        assert np.isnan(origins[0]).all() and np.isnan(dirs[0]).all()
        assert np.isfinite(origins[1]).all() and np.isfinite(dirs[1]).all()


def fermat_pixel(cam, P):
    """Pixel of the stationary optical path O -> I1 (inner face) -> I2 (outer face) -> P.

    Minimises mu_a |I1| + mu_g |I2 - I1| + mu_w |P - I2| over the in-plane coordinates of I1, I2
    with an exact-Hessian trust region, then solves grad = 0 with scipy's hybrid root finder;
    independent of recon.refraction's 1-D solver.
    """
    p = cam.port
    n = p.normal_vector
    e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    J = np.stack([e1, e2], axis=1)  # (3, 2)
    mu_a, mu_g, mu_w = p.indices

    def points(x):
        return p.distance_m * n + J @ x[:2], p.outer_distance_m * n + J @ x[2:]

    def segments(x):
        I1, I2 = points(x)
        return I1, I2 - I1, P - I2

    def unit_and_hess(v):
        length = np.linalg.norm(v)
        u = v / length
        return length, u, (np.eye(3) - np.outer(u, u)) / length

    def opl(x):
        (la, _, _), (lg, _, _), (lw, _, _) = (unit_and_hess(s) for s in segments(x))
        return mu_a * la + mu_g * lg + mu_w * lw

    def grad(x):
        (_, ua, _), (_, ug, _), (_, uw, _) = (unit_and_hess(s) for s in segments(x))
        return np.r_[J.T @ (mu_a * ua - mu_g * ug), J.T @ (mu_g * ug - mu_w * uw)]

    def hess(x):
        (_, _, Ha), (_, _, Hg), (_, _, Hw) = (unit_and_hess(s) for s in segments(x))
        H11, H12, H22 = mu_a * Ha + mu_g * Hg, -mu_g * Hg, mu_g * Hg + mu_w * Hw
        return np.block([[J.T @ H11 @ J, J.T @ H12 @ J], [J.T @ H12.T @ J, J.T @ H22 @ J]])

    # start from the straight line O -> P
    x0 = np.r_[J.T @ (P * p.distance_m / (P @ n)), J.T @ (P * p.outer_distance_m / (P @ n))]
    res = minimize(opl, x0, jac=grad, hess=hess, method="trust-exact", options={"gtol": 1e-14, "maxiter": 200})
    # The minimiser stops once OPL changes drop below rounding (~1e-5 px); polish the stationarity
    # condition grad(OPL) = 0 itself, which is what Fermat's principle states.
    sol = root(grad, res.x, jac=hess, method="hybr", options={"xtol": 1e-15})
    assert sol.success or np.abs(grad(sol.x)).max() < 1e-13, sol.message
    assert opl(sol.x) <= res.fun + 1e-12  # still the minimum
    I1, _ = points(sol.x)
    q = cam.K @ I1
    return q[:2] / q[2]
