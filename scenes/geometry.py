"""Triangle meshes of scene targets, in the world frame W.

The renderer draws exactly these meshes and the ground truth ray-casts
against them, so rendered images and ground truth share one geometry.
"""
from __future__ import annotations

import numpy as np
import trimesh

from bsl_base.errors import BslError
from scenes.schema import (BoardTarget, BoxTarget, CylinderTarget, MeshTarget, PlaneTarget, SceneSpec,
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
    if isinstance(target, BoardTarget):
        v, f, _ = target.board().mesh_B()  # frame B; face normals -z, towards the printed face's viewer
        return trimesh.Trimesh(v, f, process=False)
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


def target_mesh_world(target, T_W_target: np.ndarray | None = None) -> trimesh.Trimesh:
    """The target's mesh in W: its local mesh moved by ``T_W_target``
    (default: its ``pose``). Vertex order is that of the local mesh."""
    m = target_mesh_local(target).copy()
    m.apply_transform(target.pose.as_matrix() if T_W_target is None else T_W_target)
    return m


def moving_board_T_W_B(scene: SceneSpec, board_poses_L: np.ndarray | None = None) -> np.ndarray | None:
    """(F, 4, 4) ``T_W_B = T_W_L T_L_B`` of the board moved by
    ``sequence.board_poses`` (None without one). ``board_poses_L`` may be
    passed to avoid regenerating random poses."""
    T_L_B = scene.board_poses_L() if board_poses_L is None else board_poses_L
    return None if T_L_B is None else scene.rig_pose.as_matrix() @ T_L_B


def scene_meshes(scene: SceneSpec, frame: int = 0, T_W_B: np.ndarray | None = None) -> list[trimesh.Trimesh]:
    """One world-frame mesh per target, in scene order, at ``frame``: a board
    moved by ``sequence.board_poses`` sits at its pose of that frame
    (``T_W_B`` (F, 4, 4), from :func:`moving_board_T_W_B`, may be passed)."""
    moving = scene.moving_board()
    if moving is not None and T_W_B is None:
        T_W_B = moving_board_T_W_B(scene)
    return [target_mesh_world(t, T_W_B[frame] if i == moving else None) for i, t in enumerate(scene.targets)]
