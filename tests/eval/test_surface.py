import numpy as np
import pytest
import trimesh

from eval.planes import Plane
from eval.surface import ErrorStats, distance_to_mesh, signed_distance_to_planes


def _random_directions(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


class TestDistanceToMesh:
    def test_smoke(self):
        box = trimesh.creation.box(extents=(1, 1, 1))
        assert distance_to_mesh([[0, 0, 2]], box)[0] == pytest.approx(1.5)

    def test_shapes(self):
        box = trimesh.creation.box(extents=(1, 1, 1))
        d = distance_to_mesh(np.zeros((7, 3)), box)
        assert d.shape == (7,) and d.dtype == np.float64
        assert distance_to_mesh(np.zeros((0, 3)), box).shape == (0,)

    def test_exceptions(self):
        box = trimesh.creation.box(extents=(1, 1, 1))
        with pytest.raises(ValueError, match="not finite"):
            distance_to_mesh([[0, np.nan, 0]], box)
        with pytest.raises(ValueError, match=r"\(N, 3\)"):
            distance_to_mesh(np.zeros(3), box)
        with pytest.raises(ValueError, match="no triangles"):
            distance_to_mesh(np.zeros((1, 3)), trimesh.Trimesh())
        with pytest.raises(ValueError, match="trimesh.Trimesh"):
            distance_to_mesh(np.zeros((1, 3)), "box.ply")

    def test_sphere_against_analytic(self):
        r = 0.1
        sphere = trimesh.creation.icosphere(subdivisions=5, radius=r)
        # Vertices lie on the sphere, flat faces inside it: the mesh lies in the shell
        # [r - s, r] with s the largest sagitta (r minus the nearest face-plane distance),
        # so |distance to mesh - distance to sphere| <= s for every point.
        plane_dist = np.abs(np.einsum("ij,ij->i", sphere.face_normals, sphere.triangles[:, 0]))
        sagitta = r - plane_dist.min()
        assert 0 < sagitta < 4e-5  # 2.85e-5 m for 20480 faces at r = 0.1 m
        rng = np.random.default_rng(0)
        # mostly near the surface (as reconstructed points are), a few far inside/outside
        # (those are slow: every face is a candidate)
        radii = np.concatenate([rng.uniform(0.07, 0.13, 2000), rng.uniform(0.02, 0.3, 20)])
        pts = _random_directions(rng, len(radii)) * radii[:, None]
        want = np.abs(radii - r)
        got = distance_to_mesh(pts, sphere)
        err = got - want
        assert np.max(np.abs(err)) <= sagitta + 1e-12
        # outside the mesh is further than the sphere, inside (below the shell) nearer
        assert np.all(err[radii > r] >= -1e-12) and np.all(err[radii < r - sagitta] <= 1e-12)
        # at the vertices the distance is exact
        dirs = sphere.vertices[:50] / r
        np.testing.assert_allclose(distance_to_mesh(dirs * 0.2, sphere), 0.1, atol=1e-12)

    def test_box_against_analytic(self):
        h = np.array([0.1, 0.15, 0.2])  # half extents
        box = trimesh.creation.box(extents=2 * h)
        rng = np.random.default_rng(1)
        pts = rng.uniform(-0.5, 0.5, (3000, 3))
        q = np.abs(pts) - h
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        inside = -np.max(q, axis=1)  # distance to the nearest face from inside
        want = np.where(np.any(q > 0, axis=1), outside, inside)
        np.testing.assert_allclose(distance_to_mesh(pts, box), want, rtol=0, atol=1e-12)
        assert np.any(want == inside) and np.any(want == outside)


class TestSignedDistanceToPlanes:
    def test_values(self):
        planes = [Plane.from_normal_offset([0, 0, -1], -1.0), Plane.from_normal_offset([-1, 0, 0], -0.5)]
        pts = np.array([[0, 0, 0.99], [0.0, 0, 1.02], [0.51, 0, 0.0], [0.45, 0, 0.5]])
        np.testing.assert_allclose(signed_distance_to_planes(pts, planes), [0.01, -0.02, -0.01, 0.05],
                                   atol=1e-15)
        got = signed_distance_to_planes(pts, planes, labels=np.array([1, 0, -1, 0]))
        np.testing.assert_allclose(got, [0.5, -0.02, np.nan, 0.5], atol=1e-15)
        assert signed_distance_to_planes(np.zeros((0, 3)), planes).shape == (0,)

    def test_exceptions(self):
        pl = [Plane.from_normal_offset([0, 0, 1], 1.0)]
        with pytest.raises(ValueError, match="at least one plane"):
            signed_distance_to_planes(np.zeros((2, 3)), [])
        with pytest.raises(ValueError, match="labels"):
            signed_distance_to_planes(np.zeros((2, 3)), pl, labels=np.array([0, 1]))
        with pytest.raises(ValueError, match="labels"):
            signed_distance_to_planes(np.zeros((2, 3)), pl, labels=np.array([0.0, 0.0]))
        with pytest.raises(ValueError, match="not finite"):
            signed_distance_to_planes([[np.inf, 0, 0]], pl)


class TestErrorStats:
    def test_values(self):
        e = np.array([1.0, -1.0, 2.0, -2.0, 5.0])
        s = ErrorStats.from_errors(e)
        assert s.n == 5
        assert s.bias_m == pytest.approx(1.0)
        assert s.rms_m == pytest.approx(np.sqrt((1 + 1 + 4 + 4 + 25) / 5))
        assert s.mae_m == pytest.approx(11 / 5)
        assert s.max_m == 5.0
        # |e| sorted = 1 1 2 2 5; 95th percentile (linear) = 2 + 0.8 * 3
        assert s.p95_m == pytest.approx(4.4)
        assert "5 points" in s.summary()

    def test_gaussian(self):
        e = np.random.default_rng(0).normal(0.0, 1e-3, 200_000)
        s = ErrorStats.from_errors(e)
        assert s.rms_m == pytest.approx(1e-3, rel=0.01)
        assert s.mae_m == pytest.approx(1e-3 * np.sqrt(2 / np.pi), rel=0.01)
        assert s.p95_m == pytest.approx(1.96e-3, rel=0.02)

    @pytest.mark.parametrize("bad, match", [([], "empty"), ([0.0, np.nan], "not finite"),
                                            (np.zeros((2, 2)), "1-D")])
    def test_exceptions(self, bad, match):
        with pytest.raises(ValueError, match=match):
            ErrorStats.from_errors(bad)


def test_distance_to_mesh_sub_mm_matches_brute_force():
    """Near the surface (distances ~0.1 mm in metres) the result is the minimum over all
    faces; trimesh.proximity.closest_point's squared-distance tie-break misses it here."""
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.1)
    rng = np.random.default_rng(0)
    radii = 0.1 + rng.uniform(-3e-4, 3e-4, 60)
    pts = _random_directions(rng, 60) * radii[:, None]
    got = distance_to_mesh(pts, sphere)
    tri = sphere.triangles
    want = np.empty(len(pts))
    for i, q in enumerate(pts):
        cp = trimesh.triangles.closest_point(tri, np.repeat(q[None], len(tri), axis=0))
        want[i] = np.sqrt(np.min(np.einsum("ij,ij->i", cp - q, cp - q)))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
