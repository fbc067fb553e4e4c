"""Board targets and board-pose sequences in scenes: validation, poses, meshes."""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from scenes.geometry import scene_meshes
from scenes.loader import RIGS_DIR, SceneError, dump_scene, load_scene, scene_from_dict
from recon.camera import PinholeCamera
from recon.refraction import RefractiveCamera
from recon.rig import rig_from_spec
from scenes.loader import load_rig
from scenes.schema import BoardTarget

ROOT = Path(__file__).resolve().parents[2]
CALIB_AIR = ROOT / "scenes" / "calib_air.yaml"
CALIB_WATER = ROOT / "scenes" / "calib_water.yaml"


RANDOM = {CALIB_AIR: {"count": 20, "seed": 0, "distance_range_m": [0.5, 1.1], "max_tilt_deg": 40},
          CALIB_WATER: {"count": 30, "seed": 0, "distance_range_m": [0.35, 0.7], "max_tilt_deg": 40}}


def raw_calib(name: Path = CALIB_AIR) -> dict:
    """A bundled calibration scene as a dict, with seeded random board poses
    (``RANDOM``) in place of its listed ones, and a rig whose right camera is
    the left one's twin."""
    raw = yaml.safe_load(name.read_text())
    rig = yaml.safe_load((RIGS_DIR / "rov_scanner.yaml").read_text())
    rig["right"] = copy.deepcopy(rig["left"])
    raw["rig"] = rig
    bp = raw["sequence"]["board_poses"]
    bp.pop("poses", None)
    bp["random"] = dict(RANDOM[name])
    return raw


def load_error(tmp_path: Path, raw: dict) -> str:
    p = tmp_path / "scene.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    with pytest.raises(SceneError) as e:
        load_scene(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{p}: "), msg
    return msg.removeprefix(f"{p}: ")


def _board(**change) -> dict:
    b = {"type": "board", "name": "charuco", "pattern": "charuco", "squares": [8, 6], "square_m": 0.04,
         "marker_m": 0.03}
    b.update(change)
    return {k: v for k, v in b.items() if v is not None}


# ------------------------------------------------------------------ bundled scenes
def test_bundled_calibration_scenes_load():
    """Both bundled scenes list close, partly visible poses of the 12x9 board,
    planned alternately for the left and the right camera (their centres at
    0.25-0.6 m in air and 0.2-0.6 m in water along the planning camera's axis)."""
    air, water = load_scene(CALIB_AIR), load_scene(CALIB_WATER)
    rig = rig_from_spec(load_rig(RIGS_DIR / "rov_scanner.yaml"))
    expect = {id(air): (40, (0.25, 0.6), None), id(water): (40, (0.2, 0.6), rig.left.port)}
    for s in (air, water):
        n, (z0, z1), port = expect[id(s)]
        b = s.targets[0]
        assert isinstance(b, BoardTarget) and b.pattern == "charuco" and b.squares == (12, 9)
        assert (b.square_m, b.marker_m, b.dictionary) == (0.025, 0.019, "DICT_5X5_100")
        assert s.sequence.n_frames() == n and s.moving_board() == 0
        assert s.sequence.board_poses.poses is not None and s.sequence.board_poses.random is None
        assert not s.render.laser and s.render.spp == 16 and s.render.resolution_scale == 1.0
        T = s.board_poses_L()
        assert T.shape == (n, 4, 4)
        centre = np.array([b.squares[0] * b.square_m / 2, b.squares[1] * b.square_m / 2, 0.0])
        for k, T_L_C in ((0, np.eye(4)), (1, rig.T_L_R)):  # even poses planned for the left camera, odd the right
            T_C_B = np.linalg.inv(T_L_C) @ T[k::2]
            z = (T_C_B[:, :3, :3] @ centre + T_C_B[:, :3, 3])[:, 2]
            assert z.min() >= z0 - 1e-3 and z.max() <= z1 + 1e-3, (z.min(), z.max())
            # >= 40 % of the corners inside the planning camera's image (pinhole in air; refraction in water)
            cam = rig.left if k == 0 else rig.right
            for P in (T_C_B[:, :3, :3] @ b.board().corners_B().T).transpose(0, 2, 1) + T_C_B[:, None, :3, 3]:
                uv = (RefractiveCamera(cam.K, cam.port, cam.width, cam.height).project(P) if port is not None
                      else PinholeCamera(cam.K, cam.width, cam.height).project(P))
                inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= cam.width - 1)
                inside &= (uv[:, 1] >= 0) & (uv[:, 1] <= cam.height - 1)
                assert inside.mean() >= 0.4
        np.testing.assert_allclose(s.sequence.times_s()[:3], [0.0, 0.1, 0.2])
        np.testing.assert_array_equal(s.sequence.mirror_angles_rad(), np.zeros(n))
    assert air.water is None and not air.render.port and air.render.ambient_radiance > 0
    assert water.water is not None and water.render.port and len(water.lights) == 2


def test_dump_round_trip_keeps_board_and_poses():
    s = load_scene(CALIB_WATER)
    again = scene_from_dict(yaml.safe_load(dump_scene(s)))
    assert again == s
    np.testing.assert_array_equal(again.board_poses_L(), s.board_poses_L())


# ------------------------------------------------------------------ validation errors
ERROR_CASES = {
    "charuco without marker": (_board(marker_m=None), "targets.0.marker_m: a charuco board needs 'marker_m'"),
    "marker as large as square": (_board(marker_m=0.04), "targets.0.marker_m: marker_m (0.04) must be smaller than square_m (0.04)"),
    "marker larger than square": (_board(marker_m=0.05), "targets.0.marker_m: marker_m (0.05) must be smaller"),
    "unknown dictionary": (_board(dictionary="DICT_9X9_7"), "targets.0.dictionary: unknown aruco dictionary 'DICT_9X9_7'"),
    "dictionary too small": (_board(squares=[20, 20], dictionary="DICT_4X4_50"),
                             "targets.0.dictionary: DICT_4X4_50 has 50 markers but a 20x20 charuco board needs 200"),
    "too few squares": (_board(squares=[2, 6]), "targets.0.squares.0: Input should be greater than or equal to 3"),
    "too many squares": (_board(squares=[8, 65]), "targets.0.squares.1: Input should be less than or equal to 64"),
    "checkerboard with marker": (_board(pattern="checkerboard"), "targets.0.marker_m: 'marker_m' is for charuco boards"),
    "unknown pattern": (_board(pattern="circles"), "targets.0.pattern: Input should be 'charuco' or 'checkerboard'"),
    "texture too large": (_board(squares=[9, 6], px_per_square=1024), "targets.0.px_per_square: texture would be 9216x6144 px"),
}


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_board_target_errors_name_the_key(tmp_path, case):
    board, expected = ERROR_CASES[case]
    raw = raw_calib()
    raw["targets"] = [board]
    msg = load_error(tmp_path, raw)
    assert msg.startswith(expected), msg
    assert "[and" not in msg


def _seq(raw, **bp):
    raw["sequence"] = {"board_poses": bp}
    return raw


SEQUENCE_CASES = {
    "board poses and galvo angles": (
        lambda r: r["sequence"].update(galvo_angles_deg=[0.0]),
        "sequence: give exactly one of 'galvo_angles_deg' or 'sine' or 'board_poses'"),
    "board poses and sine": (
        lambda r: r["sequence"].update(sine={}, frames=20),
        "sequence: give exactly one of 'galvo_angles_deg' or 'sine' or 'board_poses'"),
    "poses and random": (
        lambda r: r["sequence"]["board_poses"].update(poses=[{"position_m": [0, 0, 1]}]),
        "sequence.board_poses: give exactly one of 'poses' or 'random'"),
    "empty poses": (
        lambda r: _seq(r, board="charuco", poses=[]), "sequence.board_poses: 'poses' is empty"),
    "frames disagree": (
        lambda r: r["sequence"].update(frames=3), "sequence: 'frames' disagrees with the number of board poses"),
    "unknown board": (
        lambda r: r["sequence"]["board_poses"].update(board="wall"),
        "sequence: board_poses.board 'wall' names no board target (board targets: 'charuco')"),
    "moving board with a pose": (
        lambda r: r["targets"][0].update(pose={"position_m": [0, 0, 1]}),
        "sequence: board_poses moves targets.0; remove its 'pose'"),
    "reversed distance range": (
        lambda r: r["sequence"]["board_poses"]["random"].update(distance_range_m=[1.1, 0.5]),
        "sequence.board_poses.random.distance_range_m: expected [min, max] with min < max"),
    "board cannot fit": (
        lambda r: r["sequence"]["board_poses"]["random"].update(distance_range_m=[0.05, 0.1], count=1),
        "sequence: cannot place the board inside the view"),
    "no port in water": (
        lambda r: r.update(water="clear"), "render: 'port: false' (cameras in air without ports) needs 'water: null'"),
    "sampler needs power of 4 spp": (
        lambda r: r["render"].update(spp=10), "render: sampler 'multijitter' needs spp = a x b with b = floor(sqrt(spp))"),
    "light intensity": (
        lambda r: r.update(lights=[{"position_m": [0, 0, 0.1], "intensity_w_per_sr": -1}]),
        "lights.0.intensity_w_per_sr: Input should be greater than 0"),
    "laser not a bool": (lambda r: r["render"].update(laser="sometimes"), "render.laser: Input should be a valid boolean"),
}


@pytest.mark.parametrize("case", list(SEQUENCE_CASES))
def test_sequence_and_render_errors_name_the_key(tmp_path, case):
    mutate, expected = SEQUENCE_CASES[case]
    raw = raw_calib()
    mutate(raw)
    msg = load_error(tmp_path, raw)
    assert msg.startswith(expected), msg


def test_board_name_may_be_left_out_with_one_board_but_not_with_two(tmp_path):
    raw = raw_calib()
    del raw["sequence"]["board_poses"]["board"]
    assert scene_from_dict(raw).moving_board() == 0
    raw["targets"].append(_board(name="other", pose={"position_m": [0, 0, 2]}))
    msg = load_error(tmp_path, raw)
    assert msg.startswith("sequence: board_poses needs 'board'"), msg
    raw["sequence"]["board_poses"]["board"] = "other"
    del raw["targets"][1]["pose"]
    raw["targets"][0]["pose"] = {"position_m": [0, 0, 2]}
    assert scene_from_dict(raw).moving_board() == 1


# ------------------------------------------------------------------ poses
def test_random_poses_reproducible_for_a_seed():
    a = scene_from_dict(raw_calib()).board_poses_L()
    b = scene_from_dict(raw_calib()).board_poses_L()
    np.testing.assert_array_equal(a, b)
    raw = raw_calib()
    raw["sequence"]["board_poses"]["random"]["seed"] = 1
    c = scene_from_dict(raw).board_poses_L()
    assert np.abs(a - c).max() > 0.01
    for T in a:  # rigid
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)


def test_random_poses_do_not_depend_on_resolution_scale():
    raw = raw_calib()
    raw["render"]["resolution_scale"] = 0.25
    np.testing.assert_array_equal(scene_from_dict(raw).board_poses_L(), scene_from_dict(raw_calib()).board_poses_L())


def test_random_poses_keep_the_board_in_the_left_view_with_the_water_margin():
    s = scene_from_dict(raw_calib(CALIB_WATER))
    K, cam = s.rig.left.K(), s.rig.left
    W, H = s.targets[0].board().size_m
    corners = np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0]], float)
    for T in s.board_poses_L():
        P = corners @ T[:3, :3].T + T[:3, 3]
        f = K[0, 0] * cam.port.n_water  # the margin the generator keeps
        u = f * P[:, 0] / P[:, 2] + K[0, 2]
        v = f * P[:, 1] / P[:, 2] + K[1, 2]
        assert u.min() > 0 and u.max() < cam.width and v.min() > 0 and v.max() < cam.height
        assert T[2, 2] > 0  # printed face (-z of B) looks back towards the camera
    raw = raw_calib(CALIB_WATER)
    raw["water"] = None  # no water: no margin, other poses
    assert np.abs(scene_from_dict(raw).board_poses_L() - s.board_poses_L()).max() > 1e-3


def test_explicit_poses_are_T_L_B_and_move_the_mesh():
    raw = raw_calib()
    raw["rig_pose"] = {"position_m": [1.0, 2.0, 3.0], "rotation_deg": [0.0, 30.0, 0.0]}
    poses = [{"position_m": [-0.16, -0.12, 0.6]}, {"position_m": [-0.1, -0.1, 0.8], "rotation_deg": [20.0, 0.0, 5.0]}]
    raw["sequence"] = {"board_poses": {"board": "charuco", "poses": poses, "frame_rate_hz": 4.0}}
    s = scene_from_dict(raw)
    assert s.sequence.n_frames() == 2
    np.testing.assert_allclose(s.sequence.times_s(), [0.0, 0.25])
    T_L_B = s.board_poses_L()
    T_W_L = s.rig_pose.as_matrix()
    for i in range(2):
        np.testing.assert_allclose(T_L_B[i], s.sequence.board_poses.poses[i].as_matrix())
        m = scene_meshes(s, i)[0]
        np.testing.assert_allclose(m.vertices[0], (T_W_L @ T_L_B[i])[:3, 3], atol=1e-12)  # B origin: vertex 0
        n_W = m.face_normals[0]
        np.testing.assert_allclose(n_W, -(T_W_L @ T_L_B[i])[:3, 2], atol=1e-12)  # normals: -z of B


def test_static_board_uses_its_pose():
    raw = raw_calib()
    raw["targets"][0]["pose"] = {"position_m": [0.0, 0.0, 0.7]}
    raw["sequence"] = {"galvo_angles_deg": [0.0]}
    s = scene_from_dict(raw)
    assert s.moving_board() is None and s.board_poses_L() is None
    m = scene_meshes(s)[0]
    W, H = s.targets[0].board().size_m
    np.testing.assert_allclose(m.bounds, [[0, 0, 0.7], [W, H, 0.7]], atol=1e-12)
