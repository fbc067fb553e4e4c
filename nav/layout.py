"""Obstacle layouts in a pool scene and the vehicle's clearance to them.

- :func:`random_box_layout` draws seeded box obstacles (standing on the pool
  floor, turned about z) along the way from the start to the targets, clear
  of the start, the targets and each other; :func:`scene_with_boxes` puts
  them into a scene in place of its own boxes. (The scene schema has no
  random-layout option; the mission file's ``random_layout`` holds it.)
- :func:`pool_geometry` reads the pool (the ``tank`` target) and the boxes of a
  scene as footprints in W's xy-plane with their height ranges.
- :func:`hull_clearance` gives, for vehicle poses, the smallest distance
  between the hull (a box centred on V's origin, :attr:`nav.vehicle.VehicleParams.hull_size_m`)
  and any obstacle or pool wall; 0 means contact or overlap: a collision.

W is z-up; the pool's floor and walls are those of its tank target.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bsl_base.errors import BslError
from bsl_base.rng import as_generator
from scenes.schema import BoxTarget, SceneSpec, TankTarget

__all__ = [
    "Footprint",
    "LayoutError",
    "PoolGeometry",
    "hull_clearance",
    "pool_geometry",
    "mission_scene",
    "random_box_layout",
    "scene_with_boxes",
]


class LayoutError(BslError):
    """A layout cannot be drawn, or a scene has no pool for one."""


@dataclass(frozen=True)
class Footprint:
    """An obstacle as a rectangle in W's xy-plane (corners (4, 2), counter-clockwise) over z in [z_min, z_max]."""

    name: str
    corners_xy: np.ndarray
    z_min: float
    z_max: float


@dataclass(frozen=True)
class PoolGeometry:
    """The pool's inner walls (x_min, x_max, y_min, y_max), floor and rim z, and the box obstacles."""

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    z_range: tuple[float, float]
    obstacles: tuple[Footprint, ...]


def _yaw_only(T: np.ndarray, what: str) -> float:
    R = T[:3, :3]
    if abs(R[2, 2]) < 1 - 1e-9:
        raise LayoutError(f"{what}: only turns about W's z are supported for obstacles and pools")
    return math.atan2(R[1, 0], R[0, 0])


def _rect(centre_xy, size_xy, yaw: float) -> np.ndarray:
    hx, hy = size_xy[0] / 2, size_xy[1] / 2
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(centre_xy, dtype=np.float64)


def pool_geometry(scene: SceneSpec) -> PoolGeometry:
    """The pool (the scene's one tank target, open top up in W) and its box obstacles."""
    tanks = [t for t in scene.targets if isinstance(t, TankTarget)]
    if len(tanks) != 1:
        raise LayoutError(f"expected exactly one tank target (the pool), found {len(tanks)}")
    tank = tanks[0]
    T = tank.pose.as_matrix()
    # the tank's local axes in W: its local -y must be W's +z (open top up)
    up = -T[:3, 1]
    if not np.allclose(up, [0, 0, 1], atol=1e-9):
        raise LayoutError("the pool tank must have its open side (local -y) facing W's +z")
    ext = np.abs(T[:3, :3]) @ np.asarray(tank.size_m, dtype=np.float64)
    c = T[:3, 3]
    if not (np.allclose(np.abs(T[:3, 0]), [1, 0, 0], atol=1e-9) or np.allclose(np.abs(T[:3, 0]), [0, 1, 0], atol=1e-9)):
        raise LayoutError("the pool tank must be aligned with W's axes")
    obstacles = []
    for i, t in enumerate(scene.targets):
        if not isinstance(t, BoxTarget):
            continue
        Tb = t.pose.as_matrix()
        yaw = _yaw_only(Tb, f"targets.{i}")
        sx, sy, sz = t.size_m
        obstacles.append(Footprint(t.name or f"box{i}", _rect(Tb[:2, 3], (sx, sy), yaw),
                                   float(Tb[2, 3] - sz / 2), float(Tb[2, 3] + sz / 2)))
    return PoolGeometry((c[0] - ext[0] / 2, c[0] + ext[0] / 2), (c[1] - ext[1] / 2, c[1] + ext[1] / 2),
                        (c[2] - ext[2] / 2, c[2] + ext[2] / 2), tuple(obstacles))


def random_box_layout(pool: PoolGeometry, start_xy, targets_xy, *, count: int = 3, seed=0,
                      size_range_m=(0.3, 0.5), height_m: float = 0.8, keep_clear_m: float = 0.8,
                      gap_m: float = 0.8, wall_margin_m: float = 0.6, corridor_m: float = 0.5,
                      max_tries: int = 20000) -> list[BoxTarget]:
    """Seeded box obstacles standing on the pool floor along the route.

    Each box centre is drawn at a uniform position along the polyline
    start -> targets (in order), offset sideways by up to ``corridor_m``;
    side lengths uniform in ``size_range_m``, turned by a uniform angle about z.
    A box is kept when its footprint's circumscribed circle stays
    ``keep_clear_m`` from the start and every target centre, ``gap_m`` from
    every other box's and ``wall_margin_m`` inside the walls; after 500
    rejected draws in a row the layout starts over.

    Returns
    -------
    list of scenes.schema.BoxTarget named ``obstacle_0``, ... (poses T_W_box).

    Raises
    ------
    LayoutError
        If ``count`` boxes cannot be placed in ``max_tries`` draws.
    """
    rng = as_generator(seed)
    pts = np.array([np.asarray(start_xy, float)[:2]] + [np.asarray(t, float)[:2] for t in targets_xy])
    seg = np.diff(pts, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    if lengths.sum() <= 0:
        raise LayoutError("the route from the start through the targets has zero length")
    cum = np.r_[0.0, np.cumsum(lengths)]
    floor_z = pool.z_range[0]
    boxes: list[tuple[np.ndarray, float]] = []
    out: list[BoxTarget] = []
    per_box = 500  # draws for one box before the layout starts over
    misses = 0
    for _ in range(max_tries):
        if len(out) == count:
            break
        if misses >= per_box:  # stuck behind the boxes placed so far: start the layout over
            boxes, out, misses = [], [], 0
        misses += 1
        s = rng.uniform(0, cum[-1])
        k = min(int(np.searchsorted(cum, s, side="right") - 1), len(seg) - 1)
        along = seg[k] / lengths[k] if lengths[k] > 0 else np.array([1.0, 0.0])
        normal = np.array([-along[1], along[0]])
        centre = pts[k] + along * (s - cum[k]) + normal * rng.uniform(-corridor_m, corridor_m)
        size = rng.uniform(size_range_m[0], size_range_m[1], 2)
        yaw = rng.uniform(0.0, math.pi / 2)
        rad = 0.5 * float(np.hypot(*size))
        if np.min(np.hypot(*(pts - centre).T)) < keep_clear_m + rad:
            continue
        if any(np.hypot(*(c - centre)) < gap_m + rad + r for c, r in boxes):
            continue
        x0, x1 = pool.x_range
        y0, y1 = pool.y_range
        if not (x0 + wall_margin_m + rad <= centre[0] <= x1 - wall_margin_m - rad
                and y0 + wall_margin_m + rad <= centre[1] <= y1 - wall_margin_m - rad):
            continue
        boxes.append((centre, rad))
        misses = 0
        pose = {"position_m": (float(centre[0]), float(centre[1]), floor_z + height_m / 2),
                "rotation_deg": (0.0, 0.0, math.degrees(yaw))}
        out.append(BoxTarget(type="box", name=f"obstacle_{len(out)}",
                             size_m=(float(size[0]), float(size[1]), height_m), albedo=0.6, pose=pose))
    if len(out) < count:
        raise LayoutError(f"placed only {len(out)} of {count} boxes in {max_tries} draws; "
                          "lower count, keep_clear_m or gap_m, or widen corridor_m")
    return out


def scene_with_boxes(scene: SceneSpec, boxes) -> SceneSpec:
    """The scene with its box targets replaced by ``boxes`` (validated again)."""
    data = scene.model_dump(mode="python")
    data["targets"] = [t for t in data["targets"] if t.get("type") != "box"] + \
        [b.model_dump(mode="python") for b in boxes]
    return SceneSpec.model_validate(data)


# ----------------------------------------------------------------------------- clearance


def _seg_point_dist(P, A, B):
    """Distances (..., ) from points P (..., 2) to segments A-B (..., 2)."""
    AB = B - A
    t = np.clip(np.einsum("...i,...i->...", P - A, AB) / np.maximum(np.einsum("...i,...i->...", AB, AB), 1e-300), 0, 1)
    return np.linalg.norm(A + t[..., None] * AB - P, axis=-1)


def _rect_distance(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Distance between convex quadrilaterals Ra (N, 4, 2) and Rb (4, 2); 0 where they overlap."""
    def edges(R):
        return R, np.roll(R, -1, axis=-2)

    def separated(R1, R2):  # SAT on R1's edge normals: True where some axis separates
        A, B = edges(R1)
        n = np.stack([-(B - A)[..., 1], (B - A)[..., 0]], axis=-1)  # (..., 4, 2)
        p1 = np.einsum("...ki,...ji->...kj", n, R1)
        p2 = np.einsum("...ki,...ji->...kj", n, np.broadcast_to(R2, R1.shape))
        return np.any((p1.max(-1) < p2.min(-1)) | (p2.max(-1) < p1.min(-1)), axis=-1)

    Rb_n = np.broadcast_to(Rb, Ra.shape)
    overlap = ~(separated(Ra, Rb_n) | separated(Rb_n, Ra))
    A, B = edges(Rb_n)
    d1 = _seg_point_dist(Ra[:, :, None, :], A[:, None, :, :], B[:, None, :, :]).min(axis=(1, 2))
    A, B = edges(Ra)
    d2 = _seg_point_dist(Rb_n[:, :, None, :], A[:, None, :, :], B[:, None, :, :]).min(axis=(1, 2))
    return np.where(overlap, 0.0, np.minimum(d1, d2))


def hull_clearance(position_W, yaw_rad, hull_size_m, pool: PoolGeometry) -> dict:
    """Clearance of the hull box to every obstacle and to the pool walls and floor.

    Parameters
    ----------
    position_W : (N, 3) V's origin in W, m; yaw_rad : (N,) headings.
    hull_size_m : (3,) length, width, height of the hull (centred on V).
    pool : PoolGeometry

    Returns
    -------
    dict with ``obstacles`` (N, M) horizontal distances (0: overlap) to each
    obstacle that overlaps the hull's height range (inf where the hull passes
    above or below it), ``walls`` (N,) smallest distance to a wall or the
    floor (negative: outside the pool), ``min`` (N,) the smaller of the two,
    and ``collision`` (N,) bool (``min <= 0``).
    """
    P = np.asarray(position_W, dtype=np.float64).reshape(-1, 3)
    y = np.asarray(yaw_rad, dtype=np.float64).reshape(-1)
    if y.shape[0] != P.shape[0]:
        raise LayoutError(f"yaw_rad: expected {P.shape[0]} headings, got {y.shape[0]}")
    L, W, H = (float(v) for v in hull_size_m)
    local = np.array([[-L / 2, -W / 2], [L / 2, -W / 2], [L / 2, W / 2], [-L / 2, W / 2]])
    c, s = np.cos(y), np.sin(y)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (N, 2, 2)
    hull = np.einsum("nij,kj->nki", R, local) + P[:, None, :2]  # (N, 4, 2)
    zlo, zhi = P[:, 2] - H / 2, P[:, 2] + H / 2
    obs = np.full((P.shape[0], len(pool.obstacles)), np.inf)
    for j, f in enumerate(pool.obstacles):
        d = _rect_distance(hull, f.corners_xy)
        vertical = (zhi > f.z_min) & (zlo < f.z_max)
        obs[:, j] = np.where(vertical, d, np.inf)
    walls = np.minimum.reduce([hull[:, :, 0].min(1) - pool.x_range[0], pool.x_range[1] - hull[:, :, 0].max(1),
                               hull[:, :, 1].min(1) - pool.y_range[0], pool.y_range[1] - hull[:, :, 1].max(1),
                               zlo - pool.z_range[0]])
    m = np.minimum(walls, obs.min(axis=1) if obs.shape[1] else np.inf)
    return {"obstacles": obs, "walls": walls, "min": m, "collision": m <= 0}


def mission_scene(mission, scene: SceneSpec, seed: int | None = None) -> SceneSpec:
    """The scene a mission runs in: with ``mission.random_layout``, its boxes
    replaced by a seeded random layout (``seed`` overrides the layout's seed;
    the scene's own boxes otherwise)."""
    lay = mission.random_layout
    if lay is None:
        return scene
    boxes = random_box_layout(pool_geometry(scene), mission.start.position_m[:2], mission.targets.centres_m,
                              count=lay.count, seed=lay.seed if seed is None else seed, size_range_m=lay.size_range_m,
                              height_m=lay.height_m, keep_clear_m=lay.keep_clear_m, gap_m=lay.gap_m,
                              wall_margin_m=lay.wall_margin_m, corridor_m=lay.corridor_m)
    return scene_with_boxes(scene, boxes)
