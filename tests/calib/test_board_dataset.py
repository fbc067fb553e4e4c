"""Port calibration of board datasets: outlier corners (a sub-pixel refinement that slid to the next
edge) are dropped before the final port fit; the port table shows every fit."""
from __future__ import annotations

import numpy as np
import pytest

from calib.port import reject_outlier_corners
from calib.detect import Detection
from calib.port import calibrate_port, port_errors
from recon.rig import rig_from_spec
from scenes.boards import Board, random_board_poses
from scenes.loader import RIGS_DIR, load_rig
from tests.textnum import cells, line_with, no_negative_zero, numbers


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


@pytest.mark.slow  # ~28 s on 2 busy cores (joint port fit)
def test_port_table_shows_the_fixed_and_the_joint_fit():
    from calib.board_dataset import PortResult, _intrinsic_errors, port_table
    from calib.port import calibrate_port
    from calib.port_bundles import calibrate_port_joint
    from tests.calib.port_cases import AIR_BOARD, DENSE, INIT, K, TILTED, joint_data

    air, water = joint_data(0.0, 0)
    fixed = calibrate_port(K, None, water, DENSE, 0.01, 1.52, init=INIT)
    joint = calibrate_port_joint(K, None, air, AIR_BOARD, water, DENSE, 0.01, 1.52, init=INIT)

    class Cam:  # the true camera: K, no distortion
        pass

    cam = Cam()
    cam.K, cam.dist = K, None
    e = {**port_errors(fixed, TILTED), "std_distance_mm": 0.1}
    je = {**port_errors(joint.port, TILTED), "std_distance_mm": 0.2,
          "intrinsics": _intrinsic_errors(joint.K, joint.dist, cam), "air_intrinsics": _intrinsic_errors(K, None, cam)}
    text = port_table(PortResult({"left": fixed}, {"left": e}, {}, 0.0, {"left": joint}, {"left": je}))
    assert "| left | air intrinsics fixed |" in text and "| left | joint with intrinsics |" in text
    assert "(1-sigma 0.200)" in text and "12 + 12 air" in text and "| left joint |" in text
    air = cells(line_with(text, "| left air stage |"))  # the rig's own K: no error
    assert np.allclose(numbers(" ".join(air[1:3])), 0.0, atol=1e-3) and no_negative_zero(text)
    assert port_table(PortResult({"left": fixed}, {"left": e}, {}, 0.0)).count("\n") == 2


def test_port_table_shows_the_stereo_bundle():
    from calib.board_dataset import PortResult, _intrinsic_errors, port_table
    from calib.port import calibrate_port
    from calib.port_bundles import calibrate_port_stereo
    from tests.calib.port_cases import AIR_BOARD, DENSE, DIST, INIT, K, RIG, STEREO_START, TILTED, stereo_data

    aL, aR, wL, wR = stereo_data(0.0, 0)
    fixed = calibrate_port(K, DIST, wL, DENSE, 0.01, 1.52, init=INIT)
    st = calibrate_port_stereo(aL, aR, AIR_BOARD, wL, wR, DENSE, K, DIST, K, DIST, RIG.T_L_R, STEREO_START)
    e = {**port_errors(fixed, TILTED), "std_distance_mm": 0.1}
    se = {**port_errors(st.ports[0], TILTED), "std_distance_mm": st.std["left"]["distance_mm"],
          "intrinsics": _intrinsic_errors(st.K_L, st.dist_L, RIG.left)}
    text = port_table(PortResult({"left": fixed}, {"left": e}, {}, 0.0, None, None, st, {"left": se}))
    row = cells(line_with(text, "| left | stereo bundle with intrinsics |"))
    assert row[2].endswith(")") and " mm (1-sigma " in row[2] and "12 + 10 air" in text
    assert abs(numbers(row[2])[0] - se["distance_mm"]) <= 5e-4  # the distance error, printed to 0.001 mm
    assert abs(se["distance_mm"]) < 0.05 and no_negative_zero(text)
