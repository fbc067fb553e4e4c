"""Map metrics (Tables V / VI) on clouds with known answers: offset and tilted planes, shapes of known
area, a surface moved by a known transform."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml
from scipy.spatial.transform import Rotation

from eval.map_metrics import (MapEvalError, evaluate_map, fitted_plane_angle_deg, icp_errors, projected_area_m2,
                              read_map_points, surface_distances, true_plane_of_mesh)
from recon.scan import write_ply
from scenes.geometry import scene_meshes
from scenes.loader import load_scene

ROOT = Path(__file__).resolve().parents[2]
PLANE_SCENE = ROOT / "scenes" / "plane_1m.yaml"  # 2 x 2 m plane centred at (0.07, 0, 1.0), normal +z in W
TANK_SCENE = ROOT / "scenes" / "tank_planes.yaml"
CENTRE = np.array([0.07, 0.0, 1.0])


def patch(n=2000, half=0.3, seed=0):
    """Random points on the plane z = 1 around its centre, in a square of +-half (m)."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-half, half, (n, 2))
    return CENTRE + np.column_stack([uv, np.zeros(n)])


def surf(x, y):
    return 0.01 * np.sin(40 * x) * np.cos(30 * y) + 0.3 * x * x + 0.1 * y


def wavy_reference(h=0.0005, size=0.1):
    g = np.arange(0.0, size + 1e-12, h)
    X, Y = np.meshgrid(g, g)
    return np.column_stack([X.ravel(), Y.ravel(), surf(X, Y).ravel()])


def rigid(rotvec_deg, t):
    G = np.eye(4)
    G[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    G[:3, 3] = t
    return G


# --------------------------------------------------------------------------- Table V


def test_offset_plane_distances_are_the_offset():
    scene = load_scene(PLANE_SCENE)
    p = patch() + [0.0, 0.0, 0.012]
    d, nearest = surface_distances(p, scene_meshes(scene))
    np.testing.assert_allclose(d, 0.012, atol=1e-12)
    assert np.all(nearest == 0)
    ev = evaluate_map(p, scene)
    assert ev.distances.max_m == pytest.approx(0.012, abs=1e-12)
    assert ev.distances.mae_m == pytest.approx(0.012, abs=1e-12)
    assert ev.plane_angle_deg == pytest.approx(0.0, abs=1e-6)


def test_tilted_plane_gives_its_angle_and_distances():
    """A patch turned by 3 deg about the y axis through the centre: angle 3 deg, distance |u| sin 3 deg."""
    scene = load_scene(PLANE_SCENE)
    theta = np.radians(3.0)
    p0 = patch(n=3000, half=0.3, seed=1)
    u = p0[:, 0] - CENTRE[0]
    p = CENTRE + np.column_stack([u * np.cos(theta), p0[:, 1] - CENTRE[1], u * np.sin(theta)])
    ev = evaluate_map(p, scene)
    assert ev.plane_angle_deg == pytest.approx(3.0, abs=1e-9)
    assert ev.distances.max_m == pytest.approx(np.abs(u).max() * np.sin(theta), rel=1e-9)
    assert ev.distances.mae_m == pytest.approx(np.abs(u).mean() * np.sin(theta), rel=1e-9)
    true_plane = true_plane_of_mesh(scene_meshes(scene)[0])
    angle, fitted = fitted_plane_angle_deg(p, true_plane)
    assert angle == pytest.approx(3.0, abs=1e-9) and fitted.n_points == 3000


def test_named_target_in_a_tank_takes_the_points_nearest_to_it():
    scene = load_scene(TANK_SCENE)
    meshes = scene_meshes(scene)  # alpha, beta, gamma, left_wall
    on_alpha = trimesh.sample.sample_surface(meshes[0], 12000, seed=2)[0]
    on_alpha = on_alpha[np.all(np.abs(on_alpha[:, :2]) < 0.15, axis=1)][:1500]  # inside the tank's walls
    on_gamma = trimesh.sample.sample_surface(meshes[2], 700, seed=3)[0]
    normal_alpha = true_plane_of_mesh(meshes[0]).normal
    p = np.concatenate([on_alpha + 0.004 * normal_alpha, on_gamma])
    ev = evaluate_map(p, scene, target="alpha")
    assert ev.targets == ("alpha",) and ev.n_points == 1500 and ev.n_total == 2200
    assert ev.distances.mae_m == pytest.approx(0.004, abs=1e-9)
    assert ev.plane_angle_deg == pytest.approx(0.0, abs=1e-6)
    everything = evaluate_map(p, scene)
    assert everything.n_points == 2200 and everything.plane_angle_deg is None and "--target" in everything.note


def test_sphere_target_has_no_plane_angle(tmp_path):
    raw = yaml.safe_load(PLANE_SCENE.read_text())
    raw["targets"] = [{"type": "sphere", "name": "ball", "radius_m": 0.2, "subdivisions": 3,
                       "pose": {"position_m": [0.0, 0.0, 1.0]}}]
    path = tmp_path / "ball.yaml"
    path.write_text(yaml.safe_dump(raw))
    scene = load_scene(path)
    mesh = scene_meshes(scene)[0]
    with pytest.raises(MapEvalError, match="not a planar target"):
        true_plane_of_mesh(mesh, "ball")
    ev = evaluate_map(np.asarray(mesh.vertices), scene, target="ball")
    assert ev.plane_angle_deg is None and "not a planar target" in ev.note
    assert ev.distances.max_m < 1e-12


# --------------------------------------------------------------------------- Table VI: area


def test_area_of_a_regular_grid_square_with_a_slope_is_its_footprint():
    x = np.arange(0.0, 0.2 + 1e-12, 0.005)  # scan lines 5 mm apart, 0.5 mm along each
    y = np.arange(0.0, 0.1 + 1e-12, 0.0005)
    X, Y = np.meshgrid(x, y)
    p = np.column_stack([X.ravel(), Y.ravel(), 0.3 * X.ravel() + 0.1 * np.sin(20 * Y.ravel())])
    assert projected_area_m2(p).area_m2 == pytest.approx(0.02, rel=1e-9)


def test_area_follows_a_concave_outline():
    """An L shape (0.2 x 0.2 m minus a 0.1 x 0.1 m corner) sampled on a 2 mm grid: 0.03 m^2."""
    g = np.arange(0.0, 0.2 + 1e-12, 0.002)
    X, Y = np.meshgrid(g, g)
    keep = (X <= 0.1 + 1e-12) | (Y <= 0.1 + 1e-12)
    p = np.column_stack([X[keep], Y[keep], np.zeros(keep.sum())])
    a = projected_area_m2(p)
    assert a.max_edge_m == pytest.approx(0.006)  # 3 x the grid spacing
    assert 0.0 <= a.area_m2 - 0.03 <= 0.5 * a.max_edge_m ** 2  # bridged at most across the inner corner
    assert projected_area_m2(p, max_edge_m=1.0).area_m2 == pytest.approx(0.035)  # no limit: the convex hull


@pytest.mark.parametrize("r_in", [0.0, 0.04])
def test_area_of_a_random_disc_and_annulus(r_in):
    """Uniform random points: short of the true area by less than perimeter x mean spacing."""
    rng = np.random.default_rng(4)
    r_out, n = 0.1, 20000
    r = np.sqrt(rng.uniform(r_in ** 2, r_out ** 2, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    p = np.column_stack([r * np.cos(phi), r * np.sin(phi), rng.normal(0, 0.01, n)])
    true = np.pi * (r_out ** 2 - r_in ** 2)
    spacing = np.sqrt(true / n)
    perimeter = 2 * np.pi * (r_out + r_in)
    got = projected_area_m2(p).area_m2
    assert 0.0 < true - got < perimeter * spacing


def test_area_bad_input():
    with pytest.raises(MapEvalError, match="collinear"):
        projected_area_m2(np.column_stack([np.linspace(0, 1, 10), np.zeros(10), np.linspace(0, 1, 10)]))
    with pytest.raises(MapEvalError, match="at least 3"):
        projected_area_m2(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))


# --------------------------------------------------------------------------- Table VI: ICP


def test_gicp_undoes_a_known_offset():
    ref = wavy_reference()
    rng = np.random.default_rng(0)
    sub = ref[rng.choice(len(ref), 5000, replace=False)]
    G = rigid([1.0, -0.5, 2.0], [0.004, -0.003, 0.005])
    mapped = sub @ G[:3, :3].T + G[:3, 3]
    r = icp_errors(mapped, ref, method="GICP")
    E = r.T_ref_map @ G  # identity when the offset is undone
    assert np.linalg.norm(E[:3, 3]) < 2e-5
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec())) < 0.01
    assert r.converged and r.rmse_m < 2e-5 and r.inlier_fraction == 1.0
    assert r.rotation_deg == pytest.approx(np.linalg.norm([1.0, -0.5, 2.0]), abs=0.01)


def test_rmse_after_gicp_is_the_noise():
    """Isotropic noise sigma on a map of the reference's points: the nearest-point distance is the normal
    component (RMS sigma) plus the grid's lateral offset (h^2 / 6), so RMSE = sqrt(sigma^2 + h^2 / 6)."""
    h, sigma = 0.0005, 0.001
    ref = wavy_reference(h)
    rng = np.random.default_rng(1)
    mapped = ref[rng.choice(len(ref), 5000, replace=False)] + rng.normal(0, sigma, (5000, 3))
    r = icp_errors(mapped, ref, method="GICP")
    assert r.rmse_m == pytest.approx(np.sqrt(sigma ** 2 + h ** 2 / 6), rel=0.05)
    assert r.mean_m == pytest.approx(sigma * np.sqrt(2 / np.pi), rel=0.1)


def test_icp_bad_input():
    ref = wavy_reference(0.005)
    with pytest.raises(MapEvalError, match="method"):
        icp_errors(ref, ref, method="NDT")
    with pytest.raises(MapEvalError, match="at least 10"):
        icp_errors(ref[:5], ref)


# --------------------------------------------------------------------------- the whole evaluation and files


def test_evaluate_map_with_reference(tmp_path):
    scene = load_scene(PLANE_SCENE)
    ref = patch(4000, 0.1, seed=5)
    mapped = patch(3000, 0.1, seed=6) + [0.0, 0.0, 0.002]
    write_ply(tmp_path / "map.ply", mapped)
    points = read_map_points(tmp_path / "map.ply")
    np.testing.assert_allclose(points, mapped, atol=1e-6)  # PLY stores float32
    ev = evaluate_map(points, scene, reference_points=ref)
    assert ev.icp is not None and ev.reference_area is not None
    assert ev.area.area_m2 == pytest.approx(0.04, rel=0.05)
    assert ev.reference_area.area_m2 == pytest.approx(0.04, rel=0.05)
    assert ev.icp.T_ref_map[2, 3] == pytest.approx(-0.002, abs=2e-4)  # GICP removes the 2 mm lift
    d = ev.as_dict()
    assert d["max_distance_m"] == pytest.approx(0.002, abs=1e-6) and "Table VI" in ev.table()


def test_read_map_points_errors(tmp_path):
    with pytest.raises(MapEvalError, match="no such file"):
        read_map_points(tmp_path / "missing.ply")
    bad = tmp_path / "bad.ply"
    bad.write_text("not a ply\n")
    with pytest.raises(MapEvalError, match="not a PLY"):
        read_map_points(bad)
    with pytest.raises(MapEvalError, match="not in the scene"):
        evaluate_map(patch(), load_scene(PLANE_SCENE), target="floor")
