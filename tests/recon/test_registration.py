"""GICP wrapper (recon.registration) against exact laser sweeps of known scenes.

Ground truth: the local maps are the exact laser-sheet/mesh intersections
(renderer.groundtruth.SceneRaycaster on scenes.geometry meshes) cast from two
known rig poses and expressed in L at each pose, so the true relative pose
``T_L1_L2`` is known independently of the registration.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from recon.registration import (GicpParams, RegistrationError, observability, prepare_cloud, register,
                                register_prepared)
from recon.rig import rig_from_spec
from recon.se3 import invert_transform, rotation_about_axis, transform_directions, transform_from, transform_points
from renderer.groundtruth import SceneRaycaster
from scenes.geometry import scene_meshes
from scenes.loader import PACKAGE_DIR, load_scene, scene_from_dict

TANK_WITH_BOXES = {
    "name": "tank with two boxes", "rig": "rov_scanner", "water": None,
    "targets": [
        {"type": "tank", "size_m": [1.0, 0.8, 1.6], "pose": {"position_m": [0.0, 0.1, 0.5]}},
        {"type": "box", "size_m": [0.2, 0.2, 0.2], "pose": {"position_m": [-0.15, 0.4, 0.75], "rotation_deg": [0, 30, 0]}},
        {"type": "box", "size_m": [0.15, 0.3, 0.15],
         "pose": {"position_m": [0.2, 0.35, 0.6], "rotation_deg": [0, -20, 10]}},
    ],
    "sequence": {"galvo_angles_deg": [0.0]},
}
# the rig 10 cm above the tank's mid-height, pitched 25 deg down so the sheet reaches the floor
T_W_BASE = transform_from(rotation_about_axis([1, 0, 0], np.deg2rad(-25)), [0.0, -0.1, 0.0])
SWEEP_DEG = np.arange(-15.0, 15.01, 0.25)  # mechanical mirror angles: sheet +-30 deg, 0.5 deg apart


class Sweeper:
    """Exact laser sweeps of a scene: the local map in L at a rig pose."""

    def __init__(self, scene):
        self.rig = rig_from_spec(scene.rig)
        self.caster = SceneRaycaster(scene_meshes(scene))

    def local_map(self, T_W_L, angles_deg=SWEEP_DEG, n_rays=600) -> np.ndarray:
        _, d_S = self.rig.laser.fan_directions(n_rays)
        out = []
        for a in np.deg2rad(angles_deg):
            T_W_S = T_W_L @ self.rig.laser.T_L_sheet(a)
            o_W = np.broadcast_to(T_W_S[:3, 3], (n_rays, 3)).copy()
            _, P_W, tgt = self.caster.cast(o_W, transform_directions(T_W_S, d_S))
            out.append(P_W[tgt >= 0])
        return transform_points(invert_transform(T_W_L), np.concatenate(out))


@pytest.fixture(scope="module")
def tank():
    return Sweeper(scene_from_dict(TANK_WITH_BOXES, "tank_with_boxes", base_dir=PACKAGE_DIR))


def pose_error(T_est, T_true):
    """(translation error m, rotation error deg) of ``T_true^-1 T_est``."""
    E = invert_transform(T_true) @ T_est
    return float(np.linalg.norm(E[:3, 3])), float(np.rad2deg(Rotation.from_matrix(E[:3, :3]).magnitude()))


MOTIONS = [  # (axis, angle deg, translation m) of T_L1_L2
    ((0.3, 1.0, 0.2), 3.0, (0.02, -0.01, 0.03)),
    ((1.0, -0.2, 0.5), 8.0, (-0.05, 0.03, 0.04)),
    ((-0.4, 0.6, 1.0), 14.0, (0.03, 0.06, -0.02)),
]


@pytest.mark.parametrize("axis,deg,t", MOTIONS)
def test_exact_scans_give_true_relative_pose(tank, axis, deg, t):
    T_L1_L2 = transform_from(rotation_about_axis(axis, np.deg2rad(deg)), t)
    P1 = tank.local_map(T_W_BASE)
    P2 = tank.local_map(T_W_BASE @ T_L1_L2)
    r = register(P1, P2)
    dt, dr = pose_error(r.T_target_source, T_L1_L2)
    assert dt < 0.5e-3 and dr < 0.05, (dt, dr)  # issue acceptance
    assert r.converged and r.fitness > 0.5 and r.observability > GicpParams().min_observability
    # roles swapped: the inverse
    r21 = register(P2, P1)
    dt, dr = pose_error(r21.T_target_source, invert_transform(T_L1_L2))
    assert dt < 0.5e-3 and dr < 0.05, (dt, dr)


def test_tank_planes_scene():
    """The bundled three-plane tank scene (Table IV angles) with a fine sweep."""
    sw = Sweeper(load_scene(PACKAGE_DIR / "tank_planes.yaml"))
    angles = np.arange(-8.5, 7.01, 0.25)
    T_L1_L2 = transform_from(rotation_about_axis([0.3, 1.0, 0.2], np.deg2rad(3.0)), [0.02, -0.01, 0.03])
    r = register(sw.local_map(np.eye(4), angles), sw.local_map(T_L1_L2, angles))
    dt, dr = pose_error(r.T_target_source, T_L1_L2)
    assert dt < 0.5e-3 and dr < 0.05, (dt, dr)


def _corner_planes(rng, spacing=0.01, size=0.4, sigma=0.0):
    """Three orthogonal 0.4 m planes (normals z, x, y) as jittered grids, noise ``sigma`` along the normals."""
    g = np.arange(0.0, size, spacing)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    planes = [(np.c_[u - 0.2, v - 0.2, np.full_like(u, 0.6)], (0.0, 0.0, 1.0)),
              (np.c_[np.full_like(u, 0.2), u - 0.2, 0.6 - v], (1.0, 0.0, 0.0)),
              (np.c_[u - 0.2, np.full_like(u, 0.2), 0.6 - v], (0.0, 1.0, 0.0))]
    out = []
    for P, n in planes:
        n = np.asarray(n)
        out.append(P + rng.uniform(-0.4, 0.4, P.shape) * spacing * (1 - n) + rng.normal(0, sigma, (len(P), 1)) * n)
    return np.concatenate(out)


def test_covariance_matches_monte_carlo():
    """``covariance(sigma)`` predicts the scatter of the estimate under point noise sigma
    (no voxel averaging: 2 mm voxels on a 1 cm grid keep every point)."""
    rng = np.random.default_rng(1)
    sigma = 1e-3
    T12 = transform_from(rotation_about_axis([0.3, 1, 0.2], np.deg2rad(3)), [0.01, -0.005, 0.02])
    params = GicpParams(downsampling_resolution_m=0.002, coarse_resolution_m=None)
    errs, covs = [], []
    for _ in range(40):
        P1 = _corner_planes(rng, sigma=sigma)
        P2 = transform_points(invert_transform(T12), _corner_planes(rng, sigma=sigma))
        r = register(P1, P2, params=params)
        E = invert_transform(T12) @ r.T_target_source  # exp(delta), delta = (omega, v) in the source frame
        errs.append(np.r_[Rotation.from_matrix(E[:3, :3]).as_rotvec(), E[:3, 3]])
        covs.append(r.covariance(sigma))
    ratio = np.std(errs, axis=0) / np.sqrt(np.diag(np.mean(covs, axis=0)))
    assert np.all((ratio > 0.6) & (ratio < 1.5)), ratio


def test_hessian_ordering_rotation_first_then_translation():
    """One plane z = 1 m seen from the origin: translation along z (index 5) and tilts
    about x, y (0, 1) are constrained, in-plane shifts (3, 4) and the spin about z (2) are not."""
    rng = np.random.default_rng(0)
    g = np.arange(-0.3, 0.3, 0.005)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    P = np.c_[u + rng.uniform(-2e-3, 2e-3, u.size), v + rng.uniform(-2e-3, 2e-3, u.size), np.ones_like(u)]
    r = register(P, P, params=GicpParams(coarse_resolution_m=None, min_observability=0.0))
    d = np.diag(r.hessian)
    assert d[5] > 100 * max(d[3], d[4])
    assert min(d[0], d[1]) > 100 * d[2]
    assert observability(r.hessian, P) < 1.2e-3  # = small_gicp's in-plane/normal covariance ratio


def test_prepared_clouds_match_register(tank):
    T_L1_L2 = transform_from(rotation_about_axis((1.0, -0.2, 0.5), np.deg2rad(8.0)), (-0.05, 0.03, 0.04))
    P1, P2 = tank.local_map(T_W_BASE), tank.local_map(T_W_BASE @ T_L1_L2)
    p = GicpParams()
    fine = [prepare_cloud(P, p.downsampling_resolution_m, p.num_neighbors) for P in (P1, P2)]
    coarse = [prepare_cloud(P, p.coarse_resolution_m, p.num_neighbors) for P in (P1, P2)]
    a = register_prepared(fine[0], fine[1], params=p, coarse=tuple(coarse))
    b = register(P1, P2, params=p)
    np.testing.assert_allclose(a.T_target_source, b.T_target_source, atol=1e-12)
    assert fine[0].n_input == len(P1) and fine[0].points.shape == (fine[0].n_points, 3)


# ------------------------------------------------------------------ errors


def test_single_plane_is_degenerate():
    sw = Sweeper(load_scene(PACKAGE_DIR / "plane_1m.yaml"))
    T12 = transform_from(rotation_about_axis([0.2, 1, 0.1], np.deg2rad(4)), [0.02, 0.01, 0.03])
    with pytest.raises(RegistrationError, match="degenerate"):
        register(sw.local_map(np.eye(4)), sw.local_map(T12))


def test_too_few_points():
    rng = np.random.default_rng(0)
    with pytest.raises(RegistrationError, match="min_points"):
        register(rng.uniform(0, 0.05, (100, 3)), rng.uniform(0, 0.05, (100, 3)))
    with pytest.raises(RegistrationError, match="finite points"):
        register(np.full((10, 3), np.nan), rng.uniform(0, 1, (300, 3)))


def test_no_overlap_is_low_fitness(tank):
    P = tank.local_map(T_W_BASE)
    far = P + np.array([3.0, 0.0, 0.0])
    with pytest.raises(RegistrationError, match="overlap"):
        register(P, far, params=GicpParams(coarse_resolution_m=None))


def test_not_converged(tank):
    T12 = transform_from(rotation_about_axis((-0.4, 0.6, 1.0), np.deg2rad(14.0)), (0.03, 0.06, -0.02))
    with pytest.raises(RegistrationError, match="did not converge"):
        register(tank.local_map(T_W_BASE), tank.local_map(T_W_BASE @ T12), params=GicpParams(max_iterations=1))


@pytest.mark.parametrize("kw", [{"downsampling_resolution_m": 0.0}, {"num_neighbors": 2},
                                {"coarse_resolution_m": -1.0}, {"min_fitness": 1.5}, {"max_iterations": 0}])
def test_bad_params(kw):
    with pytest.raises(RegistrationError, match="GicpParams"):
        GicpParams(**kw)


def test_bad_shapes():
    with pytest.raises(RegistrationError, match=r"\(N, 3\)"):
        register(np.zeros((100, 2)), np.zeros((100, 3)))
    with pytest.raises(RegistrationError, match="init_T_target_source"):
        P = np.random.default_rng(0).uniform(0, 1, (1000, 3))
        register(P, P, init_T_target_source=np.ones((4, 4)))
