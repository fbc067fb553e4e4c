"""Point-to-surface distances against ground-truth geometry, and their summary.

* :func:`distance_to_mesh`: exact unsigned distance from each point to a
  triangle mesh (closest point on the triangles, ``trimesh.proximity``).
* :func:`signed_distance_to_planes`: signed distance to infinite planes (for
  plane targets; beyond a rectangle's edge this differs from the mesh
  distance, use :func:`distance_to_mesh` there).
* :class:`ErrorStats`: bias / RMS / MAE / max / p95 of an error vector (m).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import trimesh

from bsl_base.fmt import fmt_num
from eval.planes import Plane, check_points

__all__ = ["distance_to_mesh", "signed_distance_to_planes", "ErrorStats"]

_CHUNK = 20_000


def distance_to_mesh(points, mesh: trimesh.Trimesh) -> np.ndarray:
    """(N,) unsigned distance (m) from each point to the nearest point of the mesh's triangles.

    Exact for the triangles (not the surface they approximate: for a
    tessellated sphere the difference is up to the tessellation's sagitta).
    Candidate faces come from ``trimesh.proximity.nearby_faces`` (guaranteed to
    hold the closest face), the point-triangle distances from
    ``trimesh.triangles.closest_point``, and the minimum is taken here, in
    chunks of 20 000 points. Not ``trimesh.proximity.closest_point`` itself:
    its tie-break between the two nearest candidate faces compares *squared*
    distances against ``tol.merge`` (1e-8), so below ~0.1 mm (in metres) it can
    return the farther face (seen: 3.9 um too far at 0.18 mm on an icosphere).
    Cost grows with the number of candidate faces, all faces within the
    distance to the nearest vertex: fast near the surface (100 000 points
    within ~1 mm of a 20 480-face icosphere: ~2 s), slow for points far from a
    fine mesh. An empty (0, 3) array gives an empty result. Raises ValueError for a
    non-(N, 3) or non-finite array or a mesh without triangles.
    """
    p = check_points(points, allow_empty=True)
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"mesh: expected a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0:
        raise ValueError("mesh: has no triangles")
    out = np.empty(len(p))
    triangles = np.asarray(mesh.triangles, dtype=np.float64)
    for s in range(0, len(p), _CHUNK):
        q = p[s:s + _CHUNK]
        candidates = trimesh.proximity.nearby_faces(mesh, q)
        counts = np.fromiter((len(c) for c in candidates), dtype=np.int64, count=len(q))
        if np.any(counts == 0):  # cannot happen for a mesh whose faces reference its vertices
            raise ValueError("mesh: no candidate face found for some points (unreferenced vertices?)")
        faces = np.concatenate([np.asarray(c, dtype=np.int64) for c in candidates])
        owner = np.repeat(np.arange(len(q)), counts)
        closest = trimesh.triangles.closest_point(triangles[faces], q[owner])
        d2 = np.einsum("ij,ij->i", closest - q[owner], closest - q[owner])
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        out[s:s + _CHUNK] = np.sqrt(np.minimum.reduceat(d2, starts))
    return out


def signed_distance_to_planes(points, planes: Sequence[Plane], labels=None) -> np.ndarray:
    """(N,) signed distance (m) to infinite planes: ``n . p - offset_m`` (positive on the normal's side).

    labels=None: each point against the plane nearest to it (smallest
    ``|distance|``). labels (N,) int: each point against plane ``labels[i]``;
    points labelled -1 get NaN (filter them before :meth:`ErrorStats.from_errors`).
    """
    p = check_points(points, allow_empty=True)
    planes = tuple(planes)
    if not planes:
        raise ValueError("planes: need at least one plane")
    for x in planes:
        if not isinstance(x, Plane):
            raise ValueError(f"planes: expected Plane objects, got {type(x).__name__}")
    normals = np.stack([pl.normal for pl in planes])
    offsets = np.array([pl.offset_m for pl in planes])
    d = p @ normals.T - offsets  # (N, K)
    if labels is None:
        if len(p) == 0:
            return np.zeros(0)
        k = np.argmin(np.abs(d), axis=1)
        return d[np.arange(len(p)), k]
    lab = np.asarray(labels)
    if lab.shape != (len(p),) or not np.issubdtype(lab.dtype, np.integer):
        raise ValueError(f"labels: expected ({len(p)},) integers, got shape {lab.shape} dtype {lab.dtype}")
    if np.any(lab >= len(planes)) or np.any(lab < -1):
        raise ValueError(f"labels: must be -1 or in [0, {len(planes) - 1}]")
    out = np.full(len(p), np.nan)
    ok = lab >= 0
    out[ok] = d[np.flatnonzero(ok), lab[ok]]
    return out


@dataclass(frozen=True)
class ErrorStats:
    """Summary of signed errors ``e`` (m): bias = mean(e), rms = sqrt(mean(e**2)),
    mae = mean(|e|), max = max(|e|), p95 = 95th percentile of |e| (linear interpolation), n."""

    bias_m: float
    rms_m: float
    mae_m: float
    max_m: float
    p95_m: float
    n: int

    @classmethod
    def from_errors(cls, e) -> "ErrorStats":
        """Stats of a 1-D error array (m). ValueError for an empty or non-finite array."""
        a = np.asarray(e, dtype=np.float64)
        if a.ndim != 1:
            raise ValueError(f"errors: expected a 1-D array, got shape {a.shape}")
        if a.size == 0:
            raise ValueError("errors: empty (0 values); nothing to summarise")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"errors: {int(np.sum(~np.isfinite(a)))} of {a.size} values are not finite; "
                             f"filter them first, e.g. e[np.isfinite(e)]")
        ab = np.abs(a)
        return cls(bias_m=float(a.mean()), rms_m=float(np.sqrt(np.mean(a * a))), mae_m=float(ab.mean()),
                   max_m=float(ab.max()), p95_m=float(np.percentile(ab, 95)), n=int(a.size))

    def summary(self) -> str:
        return (f"{self.n} points: bias {fmt_num(self.bias_m * 1e3, '+.3f')}, RMS {fmt_num(self.rms_m * 1e3, '.3f')}, "
                f"MAE {fmt_num(self.mae_m * 1e3, '.3f')}, p95 {fmt_num(self.p95_m * 1e3, '.3f')}, "
                f"max {fmt_num(self.max_m * 1e3, '.3f')} mm")
