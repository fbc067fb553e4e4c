"""Outlier corners (a sub-pixel refinement that slid to the next edge) are
dropped before the final port fit."""
from __future__ import annotations

import numpy as np

from bsl.calibrate import reject_outlier_corners
from calib.detect import Detection
from calib.port import calibrate_port, port_errors
from recon.rig import rig_from_spec
from scenes.boards import Board, random_board_poses
from scenes.loader import RIGS_DIR, load_rig


def test_a_corner_6px_off_is_dropped_and_the_port_recovers():
    rig = rig_from_spec(load_rig(RIGS_DIR / "rov_scanner.yaml"))
    cam = rig.left
    board = Board("charuco", (12, 9), 0.025, 0.019)
    poses = random_board_poses(board, cam.K, cam.width, cam.height, 12, seed=3, distance_range_m=(0.35, 0.7),
                               n_water=1.337)
    rng = np.random.default_rng(0)
    C = board.corners_B()
    dets = []
    for T in poses:
        uv = cam.project(C @ T[:3, :3].T + T[:3, 3]) + rng.normal(0, 0.05, (len(C), 2))
        ids = np.flatnonzero(cam.in_image(uv))
        dets.append(Detection(ids=ids, uv=uv[ids], ok=True, reason="", image_size=(cam.width, cam.height)))
    bad = dets[4].uv.copy()
    bad[10] += (6.0, 0.5)
    dets[4] = Detection(ids=dets[4].ids, uv=bad, ok=True, reason="", image_size=(cam.width, cam.height))
    p = cam.port
    first = calibrate_port(cam.K, None, dets, board, p.thickness_m, p.n_glass, p.n_air)
    kept, n = reject_outlier_corners(first, cam.K, None, dets, board)
    assert n == 1 and np.isnan(kept[4][dets[4].ids[10]]).all()
    second = calibrate_port(cam.K, None, kept, board, p.thickness_m, p.n_glass, p.n_air, init=first.port)
    assert second.rms_px < first.rms_px
    e1, e2 = port_errors(first, p), port_errors(second, p)
    assert abs(e2["n_water"]) <= abs(e1["n_water"]) + 1e-5 and abs(e2["n_water"]) < 1e-3


def test_study_view_count_takes_the_first_listed_poses():
    """calib_water.yaml lists its poses: ``--views-water N`` keeps the first N of them."""
    from bsl.calibrate import _scene_with
    from scenes.loader import PACKAGE_DIR, load_scene

    full = load_scene(PACKAGE_DIR / "calib_water.yaml")
    assert full.sequence.board_poses.poses is not None and full.sequence.n_frames() >= 30
    few = _scene_with(PACKAGE_DIR / "calib_water.yaml", views=5)
    assert few.sequence.n_frames() == 5
    np.testing.assert_array_equal(few.board_poses_L(), full.board_poses_L()[:5])
    air = _scene_with(PACKAGE_DIR / "calib_air.yaml", views=3)  # seeded poses: the count
    assert air.sequence.n_frames() == 3
