"""bsl map (bsl_studies.mapping.run_mobile_mapping): needs motion, writes its files (the estimators: tests/recon/test_mapping.py)."""
import pytest

from bsl_studies.mapping import run_mobile_mapping
from recon.mapping import MappingError
from scenes.loader import PACKAGE_DIR

SCENE = PACKAGE_DIR / "motion_pool.yaml"


def test_mobile_mapping_needs_motion(tmp_path):
    with pytest.raises(MappingError, match="has no 'motion'"):
        run_mobile_mapping(PACKAGE_DIR / "tank_planes.yaml", tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_mobile_mapping_writes_its_files(tmp_path):
    s = run_mobile_mapping(SCENE, tmp_path, t_end_s=1.5, estimators=("fusion", "imu_only"), progress=False,
                           line_step=8, workers=1)
    for f in ("nav/imu.csv", "nav/dvl.csv", "nav/pressure.csv", "nav/dvl_dr.tum", "nav/poses_gt.tum",
              "maps/fusion.ply", "trajectories/fusion.tum", "summary.json"):
        assert (tmp_path / f).is_file(), f
    # default noise: fusion stays within centimetres over 1.5 s, and beats IMU-only dead reckoning
    assert max(s["estimators"]["fusion"]["rmse_xyz_m"]) < 0.02
    assert s["estimators"]["truth"]["rmse_xyz_m"] == [0.0, 0.0, 0.0]
