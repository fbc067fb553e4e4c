"""Target meshes in the world frame W, checked against their analytic shapes."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from scenes.geometry import MeshError, scene_meshes, target_mesh_local, target_mesh_world
from scenes.loader import load_scene
from scenes.schema import (BoxTarget, CylinderTarget, MeshTarget, PlaneTarget, Pose, SphereTarget,
                           TankTarget)

PLANE = Path(__file__).resolve().parents[2] / "scenes" / "plane_1m.yaml"
POSITION = np.array([0.3, -0.2, 1.5])
EULER_DEG = (20.0, -35.0, 50.0)
POSE = Pose(position_m=tuple(POSITION), rotation_deg=EULER_DEG)
R_W_T = Rotation.from_euler("xyz", EULER_DEG, degrees=True).as_matrix()  # independent of Pose.as_matrix


def to_local(P_W):
    """World points into the target frame (with the independent rotation)."""
    return (np.asarray(P_W) - POSITION) @ R_W_T


def same_point_sets(A, B, atol):
    A, B = np.asarray(A), np.asarray(B)
    d = np.linalg.norm(A[:, None] - B[None], axis=2)
    assert d.min(axis=1).max() < atol and d.min(axis=0).max() < atol


class TestPlane:
    def test_smoke(self):
        m = target_mesh_world(PlaneTarget(type="plane", size_m=(2.0, 1.0)))
        assert isinstance(m, trimesh.Trimesh) and m.faces.shape == (2, 3) and m.vertices.dtype == np.float64

    def test_corners_at_pose(self):
        sx, sy = 0.8, 0.5
        m = target_mesh_world(PlaneTarget(type="plane", size_m=(sx, sy), pose=POSE))
        corners_local = np.array([[sx / 2, sy / 2, 0], [-sx / 2, sy / 2, 0], [-sx / 2, -sy / 2, 0], [sx / 2, -sy / 2, 0]])
        same_point_sets(m.vertices, corners_local @ R_W_T.T + POSITION, atol=1e-12)
        assert m.area == pytest.approx(sx * sy, rel=1e-12)

    def test_normal_along_local_z(self):
        m = target_mesh_world(PlaneTarget(type="plane", size_m=(1.0, 1.0), pose=POSE))
        np.testing.assert_allclose(m.face_normals, np.tile(R_W_T[:, 2], (2, 1)), atol=1e-12)

    def test_bundled_wall(self):
        (m,) = scene_meshes(load_scene(PLANE))  # 2 m x 2 m at (0.07, 0, 1)
        same_point_sets(m.vertices, [[1.07, 1, 1], [-0.93, 1, 1], [-0.93, -1, 1], [1.07, -1, 1]], atol=1e-12)


class TestBox:
    def test_extents_at_pose(self):
        size = np.array([0.1, 0.25, 0.4])
        m = target_mesh_world(BoxTarget(type="box", size_m=tuple(size), pose=POSE))
        local = to_local(m.vertices)
        np.testing.assert_allclose(local.max(axis=0), size / 2, atol=1e-12)
        np.testing.assert_allclose(local.min(axis=0), -size / 2, atol=1e-12)
        assert m.is_watertight
        assert m.volume == pytest.approx(np.prod(size), rel=1e-12)
        # outward normals
        assert np.all(np.einsum("ij,ij->i", m.face_normals, m.triangles_center - POSITION) > 0)


class TestSphere:
    @pytest.mark.parametrize("subdivisions", [1, 3])
    def test_vertices_at_radius(self, subdivisions):
        r = 0.15
        m = target_mesh_world(SphereTarget(type="sphere", radius_m=r, subdivisions=subdivisions, pose=POSE))
        np.testing.assert_allclose(np.linalg.norm(m.vertices - POSITION, axis=1), r, rtol=0, atol=1e-12)
        assert m.is_watertight
        assert m.volume < 4 / 3 * np.pi * r**3  # inscribed polyhedron
        assert len(m.vertices) == 10 * 4**subdivisions + 2


class TestCylinder:
    def test_radius_and_length(self):
        r, L, n = 0.05, 0.3, 64
        m = target_mesh_world(CylinderTarget(type="cylinder", radius_m=r, length_m=L, sections=n, pose=POSE))
        local = to_local(m.vertices)
        z = local[:, 2]
        np.testing.assert_allclose(np.abs(z), L / 2, atol=1e-12)  # every vertex on a cap plane
        rho = np.hypot(local[:, 0], local[:, 1])
        rim = rho > 1e-9
        np.testing.assert_allclose(rho[rim], r, atol=1e-12)
        assert rim.sum() == 2 * n
        assert m.is_watertight
        # regular n-gon prism: area (n/2) r^2 sin(2 pi / n)
        assert m.volume == pytest.approx(n / 2 * r**2 * np.sin(2 * np.pi / n) * L, rel=1e-9)


class TestTank:
    SIZE = np.array([1.5, 0.4, 0.4])  # the paper's tank (Section VI-C)

    def walls(self, m):
        """Per face: (axis, side) of the wall it lies on, in the tank frame."""
        c = to_local(m.triangles_center)
        on = np.isclose(np.abs(c), self.SIZE / 2, atol=1e-12)
        assert np.all(on.sum(axis=1) == 1)
        axis = on.argmax(axis=1)
        return axis, np.sign(c[np.arange(len(c)), axis])

    def test_inward_open_top(self):
        m = target_mesh_world(TankTarget(type="tank", size_m=tuple(self.SIZE), pose=POSE))
        assert len(m.faces) == 10
        axis, side = self.walls(m)
        assert not np.any((axis == 1) & (side < 0)), "the -y (top) wall is present"
        assert np.sum((axis == 1) & (side > 0)) == 2  # the floor is there
        for a in (0, 2):
            assert np.sum((axis == a) & (side > 0)) == 2 and np.sum((axis == a) & (side < 0)) == 2
        # inward: each normal points from its wall towards the centre, along the wall's axis
        n_local = m.face_normals @ R_W_T
        expected = np.zeros_like(n_local)
        expected[np.arange(len(axis)), axis] = -side
        np.testing.assert_allclose(n_local, expected, atol=1e-12)

    def test_closed(self):
        m = target_mesh_world(TankTarget(type="tank", size_m=tuple(self.SIZE), open_top=False, pose=POSE))
        assert len(m.faces) == 12
        axis, side = self.walls(m)
        assert np.sum((axis == 1) & (side < 0)) == 2
        assert np.all(np.einsum("ij,ij->i", m.face_normals, m.triangles_center - POSITION) < 0)
        assert m.volume == pytest.approx(-np.prod(self.SIZE), rel=1e-12)  # inverted: negative volume

    @pytest.mark.parametrize("open_top", [True, False])
    def test_local_normals_inward(self, open_top):
        m = target_mesh_local(TankTarget(type="tank", size_m=tuple(self.SIZE), open_top=open_top))
        assert np.all(np.einsum("ij,ij->i", m.face_normals, m.triangles_center) < 0)
        top = np.isclose(m.triangles_center[:, 1], -self.SIZE[1] / 2)
        floor = np.isclose(m.triangles_center[:, 1], self.SIZE[1] / 2)
        assert top.sum() == (0 if open_top else 2) and floor.sum() == 2


class TestMeshFile:
    @pytest.mark.parametrize("ext", ["obj", "ply", "stl"])
    def test_loaded_and_scaled(self, tmp_path, ext):
        src = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
        src.apply_translation([0.5, 0.0, -1.0])
        path = tmp_path / f"part.{ext}"
        src.export(path)
        scale = 0.01
        m = target_mesh_world(MeshTarget(type="mesh", file=str(path), scale=scale, pose=POSE))
        assert len(m.faces) == 12
        expected = (src.vertices * scale) @ R_W_T.T + POSITION  # scaled in its own frame, then posed
        same_point_sets(m.vertices, expected, atol=1e-7)
        assert abs(m.volume) == pytest.approx(6.0 * scale**3, rel=1e-6)

    def test_through_scene_file(self, tmp_path):
        trimesh.creation.icosphere(subdivisions=2, radius=2.0).export(tmp_path / "ball.ply")
        (tmp_path / "scene.yaml").write_text(
            "rig: rov_scanner\nsequence: {galvo_angles_deg: [0]}\n"
            "targets:\n  - {type: mesh, file: ball.ply, scale: 0.05, pose: {position_m: [0.0, 0.1, 0.8]}}\n")
        (m,) = scene_meshes(load_scene(tmp_path / "scene.yaml"))
        np.testing.assert_allclose(np.linalg.norm(m.vertices - [0.0, 0.1, 0.8], axis=1), 0.1, atol=1e-7)

    def test_local_mesh_is_a_copy(self, tmp_path):
        path = tmp_path / "part.obj"
        trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(path)
        t = MeshTarget(type="mesh", file=str(path), scale=2.0, pose=POSE)
        target_mesh_world(t)
        np.testing.assert_allclose(np.abs(target_mesh_local(t).vertices), 1.0, atol=1e-9)

    @pytest.mark.parametrize("name, content, match", [
        ("garbage.ply", b"\x00\x01garbage\xff\xfe", "cannot read mesh"),
        ("garbage.obj", b"\x00\x01garbage\xff\xfe", "mesh has no triangles"),
        ("garbage.stl", b"\x00\x01garbage\xff\xfe", ""),
        ("points.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "mesh has no triangles"),
        ("missing.obj", None, "cannot read mesh"),
    ])
    def test_unreadable(self, tmp_path, name, content, match):
        path = tmp_path / name
        if content is not None:
            path.write_bytes(content)
        with pytest.raises(MeshError, match=rf"^{re.escape(str(path))}: {match}") as e:
            target_mesh_world(MeshTarget(type="mesh", file=str(path)))
        assert "\n" not in str(e.value)
