"""The moving-rig folder layout (bsl_dataset.moving_rig): where each file goes, where a reader finds
the streams, scans written in order and read back with their times."""
from types import SimpleNamespace

import numpy as np

from bsl_dataset.moving_rig import (DVL_DR_FILE, NAV_DIR, find_stream, map_path, scan_path, trajectory_path,
                                    write_scans)
from recon.scan import read_ply


def test_paths_follow_the_documented_layout(tmp_path):
    assert scan_path(tmp_path, 7) == tmp_path / "scans" / "000007.ply"
    assert map_path(tmp_path, "fusion") == tmp_path / "maps" / "fusion.ply"
    assert trajectory_path(tmp_path, "fusion") == tmp_path / "trajectories" / "fusion.tum"


def test_a_stream_is_found_at_the_top_level_first_then_in_nav(tmp_path):
    assert find_stream(tmp_path, DVL_DR_FILE) is None
    (tmp_path / NAV_DIR).mkdir()
    (tmp_path / NAV_DIR / DVL_DR_FILE).write_text("# nav\n")
    assert find_stream(tmp_path, DVL_DR_FILE) == tmp_path / "nav" / "dvl_dr.tum"
    (tmp_path / DVL_DR_FILE).write_text("# top\n")
    assert find_stream(tmp_path, DVL_DR_FILE) == tmp_path / "dvl_dr.tum"


def test_scans_are_numbered_in_order_with_their_times(tmp_path):
    scans = [SimpleNamespace(points_L=np.full((3, 3), float(k)), timestamp_s=0.25 * k) for k in range(3)]
    write_scans(tmp_path, scans)
    assert sorted(p.name for p in (tmp_path / "scans").iterdir()) == ["000000.ply", "000001.ply", "000002.ply"]
    for k in range(3):
        d = read_ply(scan_path(tmp_path, k))
        assert d.frame == "L" and d.time_s == 0.25 * k
        np.testing.assert_array_equal(d.points, np.full((3, 3), float(k)))
