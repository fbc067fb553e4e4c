"""The calibration study's pieces that run without rendering."""
from __future__ import annotations

import numpy as np


def test_study_view_count_takes_the_first_listed_poses():
    """calib_water.yaml and calib_air.yaml list their poses: ``--views-water N`` keeps the first N of them."""
    from bsl_studies.calibration_study import _scene_with
    from scenes.loader import PACKAGE_DIR, load_scene

    full = load_scene(PACKAGE_DIR / "calib_water.yaml")
    assert full.sequence.board_poses.poses is not None and full.sequence.n_frames() >= 30
    few = _scene_with(PACKAGE_DIR / "calib_water.yaml", views=5)
    assert few.sequence.n_frames() == 5
    np.testing.assert_array_equal(few.board_poses_L(), full.board_poses_L()[:5])
    air = _scene_with(PACKAGE_DIR / "calib_air.yaml", views=3)  # listed too: its first 3
    assert air.sequence.n_frames() == 3
