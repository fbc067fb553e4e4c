"""Pool scenes, seeded obstacle layouts and hull clearance against analytic geometry."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from scenes.loader import load_mission
from nav.layout import (LayoutError, hull_clearance, mission_scene, pool_geometry, random_box_layout,
                        scene_with_boxes)
from nav.vehicle import DEFAULT_T_V_L, VehicleParams, pose_from_state
from scenes.geometry import scene_meshes
from scenes.loader import load_scene

ROOT = Path(__file__).resolve().parents[2]
from tests.reference import load_reference  # noqa: E402

REF = load_reference()
HULL = VehicleParams().hull_size_m


@pytest.fixture(scope="module")
def obstacles():
    m, path = load_mission(ROOT / "scenes" / "pool_obstacles.mission.yaml")
    return m, load_scene(path)


@pytest.mark.parametrize("name", ["pool_cruise", "pool_obstacles"])
def test_pool_scenes_load_with_the_papers_pool(name):
    m, path = load_mission(ROOT / "scenes" / f"{name}.mission.yaml")
    scene = load_scene(path)
    g = pool_geometry(scene)
    size = [g.x_range[1] - g.x_range[0], g.y_range[1] - g.y_range[0], g.z_range[1] - g.z_range[0]]
    np.testing.assert_allclose(size, REF["experiments"]["pool_size_m"], atol=1e-12)
    # the rig starts where the mission's vehicle starts: rig_pose = T_W_V0 T_V_L
    T = pose_from_state(m.start.position_m, m.start_yaw_rad()) @ DEFAULT_T_V_L
    np.testing.assert_allclose(scene.rig_pose.as_matrix(), T, atol=1e-9)
    # the start is inside the pool, below the surface, with the hull clear of everything
    c = hull_clearance([m.start.position_m], [m.start_yaw_rad()], HULL, g)
    assert not c["collision"][0] and c["min"][0] > 0.2
    assert m.start.position_m[2] < scene.navigation.surface_z_m


def test_obstacle_scene_boxes_stand_on_the_floor_on_the_way(obstacles):
    m, scene = obstacles
    g = pool_geometry(scene)
    assert len(g.obstacles) == 3
    for f in g.obstacles:
        assert f.z_min == pytest.approx(0.0, abs=1e-12)
        assert f.z_max > m.start.position_m[2] + HULL[2] / 2  # taller than the hull's top at cruise depth
    # the straight line from the start to the target passes through every box
    a = np.array(m.start.position_m[:2])
    b = np.array(m.targets.centres_m[0])
    s = np.linspace(0, 1, 2001)[:, None]
    line = a + s * (b - a)
    z = np.full(len(line), m.start.position_m[2])
    c = hull_clearance(np.c_[line, z], np.zeros(len(line)), (1e-6, 1e-6, 0.2), g)
    assert np.all(np.isfinite(c["obstacles"]).all(axis=0))
    assert np.all((c["obstacles"] == 0).any(axis=0))


def test_footprint_corners_of_a_turned_box(obstacles):
    _, scene = obstacles
    f = pool_geometry(scene).obstacles[0]  # 0.4 x 0.4 at (-1, -0.25), turned 10 deg
    a = math.radians(10.0)
    expect = [(-1.0 + 0.2 * (sx * math.cos(a) - sy * math.sin(a)), -0.25 + 0.2 * (sx * math.sin(a) + sy * math.cos(a)))
              for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    np.testing.assert_allclose(f.corners_xy, expect, atol=1e-12)


def test_hull_clearance_analytic():
    from nav.layout import Footprint, PoolGeometry
    box = Footprint("b", np.array([[1.0, -0.2], [1.4, -0.2], [1.4, 0.2], [1.0, 0.2]]), 0.0, 0.8)
    diamond_c = np.array([0.0, 1.5])
    r = 0.2 * math.sqrt(2)
    diamond = Footprint("d", diamond_c + np.array([[0, -r], [r, 0], [0, r], [-r, 0]]), 0.0, 0.8)
    pool = PoolGeometry((-2.5, 2.5), (-2.0, 2.0), (0.0, 1.5), (box, diamond))
    L, W, H = 0.4, 0.6, 0.2
    P = np.array([[0.5, 0.0, 0.4],   # front face at x = 0.7: 0.3 from the box
                  [0.9, 0.0, 0.4],   # overlapping the box
                  [0.5, 0.0, 1.0],   # above the box's top (0.8): hull 0.9-1.1
                  [0.0, 0.8, 0.4],   # the diamond's lowest vertex (y = 1.5 - r) above the hull's left side y = 1.1
                  [2.1, 1.5, 0.4]])  # near the +x wall: hull reaches x = 2.3
    c = hull_clearance(P, np.zeros(5), (L, W, H), pool)
    assert c["obstacles"][0, 0] == pytest.approx(0.3)
    assert c["obstacles"][1, 0] == 0.0 and c["collision"][1]
    assert np.isinf(c["obstacles"][2, :]).all()
    assert c["obstacles"][3, 1] == pytest.approx(1.5 - r - 1.1)
    assert c["walls"][4] == pytest.approx(0.2)
    assert c["walls"][0] == pytest.approx(0.4 - 0.1)  # the floor: hull bottom at z = 0.3
    # turned 90 deg, the hull is 0.6 long in x: front face at 0.8, 0.2 from the box
    assert hull_clearance(P[:1], [math.pi / 2], (L, W, H), pool)["obstacles"][0, 0] == pytest.approx(0.2)


def test_random_layout_is_seeded_and_keeps_its_distances(obstacles):
    m, scene = obstacles
    lay = m.random_layout
    a = mission_scene(m, scene, seed=4)
    b = mission_scene(m, scene, seed=4)
    c = mission_scene(m, scene, seed=5)
    boxes = lambda s: [t.pose.position_m for t in s.targets if t.type == "box"]  # noqa: E731
    assert boxes(a) == boxes(b) and boxes(a) != boxes(c)
    for seed in range(10):
        g = pool_geometry(mission_scene(m, scene, seed=seed))
        assert len(g.obstacles) == lay.count
        centres = [f.corners_xy.mean(axis=0) for f in g.obstacles]
        radii = [np.linalg.norm(f.corners_xy[0] - f.corners_xy[2]) / 2 for f in g.obstacles]
        for p in [m.start.position_m[:2], *m.targets.centres_m]:
            for ce, r in zip(centres, radii):
                assert np.hypot(*(ce - p)) >= lay.keep_clear_m + r - 1e-9
        for i in range(len(centres)):
            for j in range(i):
                assert np.hypot(*(centres[i] - centres[j])) >= lay.gap_m + radii[i] + radii[j] - 1e-9
        for f in g.obstacles:
            assert f.z_min == pytest.approx(0.0, abs=1e-12) and f.z_max == pytest.approx(lay.height_m)
    meshes = scene_meshes(a)  # the layout is real geometry the ray caster and renderer see
    assert len(meshes) == 1 + lay.count


def test_impossible_layout_raises(obstacles):
    _, scene = obstacles
    with pytest.raises(LayoutError, match="placed only"):
        random_box_layout(pool_geometry(scene), (-2, -0.5), [(2, 0.5)], count=40, seed=0, max_tries=3000)


def test_scene_with_boxes_replaces_only_boxes(obstacles):
    _, scene = obstacles
    s = scene_with_boxes(scene, [])
    assert [t.type for t in s.targets] == ["tank"]
