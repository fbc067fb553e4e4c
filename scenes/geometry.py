"""Triangle meshes of scene targets, in the world frame W.

The renderer draws exactly these meshes and the ground truth ray-casts
against them, so rendered images and ground truth share one geometry.
"""
from __future__ import annotations

import numpy as np
import trimesh

from bsl.errors import BslError
from scenes.schema import (BoxTarget, CylinderTarget, MeshTarget, PlaneTarget, SceneSpec,
                           SphereTarget, TankTarget)


class MeshError(BslError):
    """A mesh file cannot be read or holds no triangles."""


def _plane(sx: float, sy: float) -> trimesh.Trimesh:
    hx, hy = sx / 2, sy / 2
    v = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return trimesh.Trimesh(v, f, process=False)


def _tank(size, open_top: bool) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=size)
    # reversed winding: normals point inward. (Not box.invert(): trimesh 5.2 keeps the
    # outward face_normals cached after it, so selecting walls by normal picks the wrong one.)
    faces = box.faces[:, ::-1]
    if open_top:
        # the open side is local -y ("up", camera-style y down): drop the wall at y = -size_y / 2
        top = np.isclose(box.triangles_center[:, 1], -size[1] / 2)
        faces = faces[~top]
    return trimesh.Trimesh(box.vertices.copy(), faces, process=False)


def target_mesh_local(target) -> trimesh.Trimesh:
    """The target's mesh in its own frame (metres)."""
    if isinstance(target, PlaneTarget):
        return _plane(*target.size_m)
    if isinstance(target, BoxTarget):
        return trimesh.creation.box(extents=target.size_m)
    if isinstance(target, SphereTarget):
        return trimesh.creation.icosphere(subdivisions=target.subdivisions, radius=target.radius_m)
    if isinstance(target, CylinderTarget):
        return trimesh.creation.cylinder(radius=target.radius_m, height=target.length_m, sections=target.sections)
    if isinstance(target, TankTarget):
        return _tank(target.size_m, target.open_top)
    if isinstance(target, MeshTarget):
        try:
            m = trimesh.load(target.file, force="mesh")
        except Exception as e:  # trimesh raises many types
            raise MeshError(f"{target.file}: cannot read mesh ({type(e).__name__}: {e})".splitlines()[0]) from None
        if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
            raise MeshError(f"{target.file}: mesh has no triangles")
        m.apply_scale(target.scale)
        return m
    raise TypeError(f"unknown target type {type(target).__name__}")


def target_mesh_world(target) -> trimesh.Trimesh:
    """The target's mesh in W: its local mesh moved by ``pose`` (T_W_target)."""
    m = target_mesh_local(target).copy()
    m.apply_transform(target.pose.as_matrix())
    return m


def scene_meshes(scene: SceneSpec) -> list[trimesh.Trimesh]:
    """One world-frame mesh per target, in scene order."""
    return [target_mesh_world(t) for t in scene.targets]
