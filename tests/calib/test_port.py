"""Underwater stage: flat-port calibration on synthetic corners with exact truth.

Corners are projected with the true ``recon.refraction.RefractiveCamera``
(exact), board poses from ``scenes.boards.random_board_poses``, seeded
Gaussian pixel noise. The optimisation starts from a wrong port (normal on
the axis, d = 35 mm, n_water = 1.33).
"""
import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.detect import Detection
from calib.errors import CalibrationError
from calib.port import PortCalibration, board_pose_errors, calibrate_port, port_errors
from recon.refraction import FlatPort, RefractiveCamera
from recon.rig import rig_from_spec
from recon.se3 import transform_points
from scenes.boards import Board, random_board_poses
from scenes.loader import RIGS_DIR, load_rig

RIG = rig_from_spec(load_rig(RIGS_DIR / "rov_scanner.yaml"))
K = RIG.left.K
W, H = RIG.left.width, RIG.left.height
BOARD = Board("charuco", (8, 6), 0.04, 0.03)  # 35 corners
BUNDLED = RIG.left.port
TILTED = FlatPort(Rotation.from_rotvec(np.radians(3.0) * np.array([0.6, 0.8, 0.0])).apply([0.0, 0.0, 1.0]),
                  distance_m=0.02, thickness_m=0.01, n_glass=1.52, n_water=1.337)
INIT = FlatPort((0.0, 0.0, 1.0), 0.035, 0.01, n_water=1.33)
NOISE_PX = 0.05


def observe(port, poses, board=BOARD, noise=NOISE_PX, seed=0, dist=None):
    """(N_board, 2) pixels per pose, NaN outside the image; optionally through a distorting lens."""
    cam = RefractiveCamera(K, port, W, H)
    rng = np.random.default_rng(seed)
    views = []
    for T in poses:
        uv = cam.project(transform_points(T, board.corners_B()))
        if dist is not None:  # the ideal pixel's air ray, through the lens
            x = np.c_[(uv[:, 0] - K[0, 2]) / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(uv))]
            uv = cv2.projectPoints(x, np.zeros(3), np.zeros(3), K, dist)[0].reshape(-1, 2)
        uv = uv + rng.normal(0.0, noise, uv.shape)
        uv[~cam.in_image(uv)] = np.nan
        views.append(uv)
    return views


def poses_for(port, count=20, seed=1, board=BOARD, distance_range_m=(0.3, 0.7)):
    return random_board_poses(board, K, W, H, count, seed=seed, distance_range_m=distance_range_m,
                              max_tilt_deg=45.0, n_water=port.n_water)


@pytest.fixture(scope="module", params=["bundled", "tilted"])
def case(request):
    port = {"bundled": BUNDLED, "tilted": TILTED}[request.param]
    poses = poses_for(port)
    est = calibrate_port(K, None, observe(port, poses, seed=2), BOARD, port.thickness_m, port.n_glass, init=INIT)
    return port, poses, est


@pytest.mark.parametrize("port", [BUNDLED, TILTED], ids=["bundled", "tilted"])
def test_exact_corners_recover_the_port(port):
    poses = poses_for(port, count=10)
    est = calibrate_port(K, None, observe(port, poses, noise=0.0), BOARD, port.thickness_m, port.n_glass, init=INIT)
    e = port_errors(est, port)
    assert abs(e["distance_mm"]) < 1e-3 and e["normal_deg"] < 1e-4 and abs(e["n_water"]) < 1e-6
    assert est.rms_px < 1e-5
    pe = board_pose_errors(est, poses)
    assert pe["rotation_deg"] < 1e-4 and pe["translation_mm"] < 1e-3
    assert est.port.thickness_m == port.thickness_m and est.port.n_glass == port.n_glass


def test_noisy_corners(case):
    port, poses, est = case
    e = port_errors(est, port)
    std = est.diagnostics.std
    assert 0.06 <= est.rms_px <= 0.075
    assert e["normal_deg"] <= 0.1
    assert abs(e["n_water"]) <= 1e-3
    # d is weakly observable (paraxially it only shifts the virtual viewpoint, which the board
    # poses absorb): its 1-sigma here is ~0.5 mm, so 0.2 mm cannot be promised at 0.05 px
    assert 0.2 <= std["distance_mm"] <= 1.0
    assert abs(e["distance_mm"]) <= 2.0
    assert abs(e["distance_mm"]) <= 4 * std["distance_mm"]
    assert e["normal_deg"] <= 4 * std["normal_deg"] and abs(e["n_water"]) <= 4 * std["n_water"]
    assert est.n_views == 20 and est.board_poses.shape == (20, 4, 4)
    pe = board_pose_errors(est, poses)
    assert pe["rotation_deg"] < 0.2 and pe["translation_mm"] < 3.0


def test_dense_close_board_pins_the_distance():
    board = Board("charuco", (14, 10), 0.025, 0.019)  # 117 corners
    poses = poses_for(TILTED, board=board, distance_range_m=(0.25, 0.6))
    est = calibrate_port(K, None, observe(TILTED, poses, board=board, seed=4), board, 0.01, 1.52, init=INIT)
    e = port_errors(est, TILTED)
    assert est.diagnostics.std["distance_mm"] < 0.2
    assert abs(e["distance_mm"]) <= 0.5 and e["normal_deg"] <= 0.05 and abs(e["n_water"]) <= 5e-4


def test_known_water_index_is_kept():
    poses = poses_for(TILTED)
    est = calibrate_port(K, None, observe(TILTED, poses, seed=5), BOARD, 0.01, 1.52,
                         init=INIT.with_indices(n_water=1.337), fit_n_water=False)
    assert est.port.n_water == 1.337
    assert "n_water" not in est.diagnostics.fitted and "n_water" not in est.diagnostics.std
    e = port_errors(est, TILTED)
    assert e["normal_deg"] <= 0.1 and abs(e["distance_mm"]) <= 2.0


def test_lens_distortion_is_undone_first():
    dist = np.array([-0.12, 0.08, 2e-4, -1e-4, 0.0])
    poses = poses_for(TILTED, count=10)
    est = calibrate_port(K, dist, observe(TILTED, poses, noise=0.0, dist=dist), BOARD, 0.01, 1.52, init=INIT)
    e = port_errors(est, TILTED)
    assert abs(e["distance_mm"]) < 1e-2 and e["normal_deg"] < 1e-3 and abs(e["n_water"]) < 1e-5


def test_detections_as_input():
    poses = poses_for(BUNDLED, count=10)
    views = observe(BUNDLED, poses, noise=0.0)
    dets = []
    for uv in views:
        ids = np.flatnonzero(np.isfinite(uv[:, 0]))
        dets.append(Detection(ids, uv[ids], True))
    dets.insert(3, Detection.failed("board not found"))
    est = calibrate_port(K, None, dets, BOARD, 0.01, 1.52, init=INIT)
    assert est.n_views == 10 and 3 not in est.diagnostics.views
    assert abs(port_errors(est, BUNDLED)["distance_mm"]) < 1e-3


def test_single_fronto_parallel_board_is_not_observable():
    T = np.eye(4)
    T[:3, 3] = [-BOARD.size_m[0] / 2, -BOARD.size_m[1] / 2, 0.6]
    views = observe(BUNDLED, [T], seed=6)
    with pytest.raises(CalibrationError, match="not observable") as info:
        calibrate_port(K, None, views, BOARD, 0.01, 1.52, init=INIT)
    assert "distance_mm" in str(info.value) and "\n" not in str(info.value)


def test_bad_input():
    with pytest.raises(CalibrationError, match="no view has >= 6 board corners"):
        calibrate_port(K, None, [np.full((35, 2), np.nan)], BOARD, 0.01, 1.52)
    with pytest.raises(CalibrationError, match=r"expected a Detection or a \(35, 2\) array"):
        calibrate_port(K, None, [np.zeros((10, 2))], BOARD, 0.01, 1.52)
    with pytest.raises(ValueError, match="thickness_m"):
        calibrate_port(K, None, [np.zeros((35, 2))], BOARD, -0.01, 1.52)


def test_port_errors_known_offsets():
    tilt = FlatPort(Rotation.from_rotvec([0.0, np.radians(0.5), 0.0]).apply([0, 0, 1.0]), 0.0213, 0.01,
                    n_water=1.338)
    e = port_errors(tilt, BUNDLED)
    assert e["distance_mm"] == pytest.approx(1.3)
    assert e["normal_deg"] == pytest.approx(0.5)
    assert e["n_water"] == pytest.approx(0.001)


def test_result_is_frozen(case):
    _, _, est = case
    assert isinstance(est, PortCalibration)
    with pytest.raises(ValueError):
        est.board_poses[0, 0, 0] = 2.0
    assert "port: d" in est.summary()
