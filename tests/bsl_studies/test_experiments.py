"""The experiment commands (Tables V-VIII, Fig. 8) on their bundled scenes: they run, write their
files, and show the paper's qualitative results against the simulator's truth."""
import json

import pytest

from bsl_studies import experiments as E


@pytest.mark.slow
def test_dvl_calibration_one_seed(tmp_path):
    """Camera-DVL calibration on the hover-and-scan motion: within the issue's 5 mm / 0.2 deg of
    the true T_L_D, and better than the physical measurement on a held-out motion (Fig. 8)."""
    r = E.dvl_calibration(tmp_path, seeds=1, progress=False)
    s = r.figures["seeds"][0]
    assert s["error_translation_mm"] < 5.0 and s["error_rotation_deg"] < 0.2
    held = s["heldout_mean_position_error_m"]
    assert held["calibrated"] < held["physical_measurement"]
    assert (tmp_path / "T_L_D_calibrated.json").is_file() and (tmp_path / "table.md").is_file()


@pytest.mark.slow
def test_plane_linear_table_v(tmp_path):
    """Only-IMU maps are far worse than fusion; the calibrated (here: true) extrinsic beats the
    physical measurement; the fitted plane of the fused map is within a degree of the truth."""
    scene = E._scene("plane_linear")
    r = E.plane_linear(tmp_path, T_L_D_calibrated=scene.rig.T_L_D.as_matrix(), progress=False)
    f = r.figures
    imu, phys, cal = f["only_imu"], f["fusion_physical_extrinsics"], f["fusion_calibrated_extrinsics"]
    assert imu["mean_distance_m"] > 5 * cal["mean_distance_m"]
    assert phys["mean_distance_m"] > cal["mean_distance_m"]
    assert cal["plane_angle_deg"] < 1.0
    assert f["truth"]["mean_distance_m"] < 2e-3
    assert "Table V" in r.table and json.loads((tmp_path / "results.json").read_text())
    assert (tmp_path / "maps" / "only_imu.ply").is_file()


@pytest.mark.slow
def test_curved_rotary_table_vi(tmp_path):
    """Low-rate dead reckoning distorts the bottle (larger area error and ICP RMSE than fusion)."""
    r = E.curved_rotary(tmp_path, progress=False)
    f = r.figures
    gt = f["ground_truth"]["surface_m2"]
    dr, fu = f["palomer_low_rate_dead_reckoning"], f["multi_rate_fusion"]
    assert abs(fu["surface_m2"] - gt) < abs(dr["surface_m2"] - gt)
    assert fu["rmse_cm"] < dr["rmse_cm"]


@pytest.mark.slow
def test_free_motion_tables_vii_viii(tmp_path):
    """Over 30 s of free motion: pressure keeps Z (fusion Z RMSE <= half of DR's), IMU only drifts
    far, DR keeps one scan per report."""
    r = E.free_motion(tmp_path, duration_s=30.0, progress=False)
    f = r.figures
    assert f["fusion"]["rmse_xyz_m"][2] <= 0.5 * f["dead_reckoning_sparse"]["rmse_xyz_m"][2]
    assert f["imu_only"]["rmse_m"] > 10 * f["fusion"]["rmse_m"]
    assert f["dead_reckoning_sparse"]["n_scans"] < 0.4 * f["fusion"]["n_scans"]
    assert (tmp_path / "free_motion_xy.png").is_file()


def test_unknown_experiment(tmp_path):
    with pytest.raises(E.ExperimentError, match="expected one of"):
        E.run_experiment("table-ix", tmp_path)
    with pytest.raises(E.ExperimentError, match="seeds"):
        E.dvl_calibration(tmp_path, seeds=0)
