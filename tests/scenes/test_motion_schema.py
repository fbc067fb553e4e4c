"""Scene sections for motion and navigation sensors: defaults (paper, ImuNoise),
strict one-line errors naming the key, poses-file paths, the bundled pool scene."""

import dataclasses

import numpy as np
import pytest
import yaml

from bsl_sensors.imu import ImuNoise
from recon.motion import trajectory_from_spec
from recon.navdata import WATER_DENSITY_KG_M3
from recon.tum import write_tum
from scenes.loader import PACKAGE_DIR, SceneError, dump_scene, load_scene, scene_from_dict
from scenes.schema import NavigationSpec, RigSpec

BASE = {"rig": "rov_scanner", "sequence": {"galvo_angles_deg": [0.0]}}


def _scene(**extra):
    return scene_from_dict({**BASE, **extra}, "s.yaml")


def test_navigation_defaults_are_the_papers_and_imu_noise():
    nav = _scene().navigation
    r = nav.rates_hz
    assert (r.camera, r.scan, r.imu, r.dvl, r.pressure) == (100.0, 40.0, 400.0, 12.0, 60.0)
    assert nav.pressure.resolution_mbar == 0.2
    assert nav.noise is True and nav.water in WATER_DENSITY_KG_M3
    for f in dataclasses.fields(ImuNoise):
        assert getattr(nav.imu, f.name) == f.default
    assert set(type(nav.imu).model_fields) == {f.name for f in dataclasses.fields(ImuNoise)}
    assert _scene().motion is None


def test_scene_without_new_sections_is_unchanged():
    a = load_scene(PACKAGE_DIR / "tank_planes.yaml")
    assert a.motion is None and a.navigation == NavigationSpec()


@pytest.mark.parametrize("motion, where, what", [
    ({}, "motion", "exactly one of"),
    ({"straight": {"displacement_m": [1, 0, 0], "duration_s": 1}, "rotation": {"angle_deg": 90, "duration_s": 1}},
     "motion", "got straight, rotation"),
    ({"straight": {"displacement_m": [1, 0, 0]}}, "motion.straight.duration_s", "Field required"),
    ({"straight": {"displacement_m": [1, 0, 0], "duration_s": -1}}, "motion.straight.duration_s", "greater than 0"),
    ({"straight": {"displacement_m": [1, 0, 0], "duration_s": 1, "speed": 2}}, "motion.straight.speed", "unknown key"),
    ({"straight": {"displacement_m": [1, 0, 0], "duration_s": 1, "frame": "W"}}, "motion.straight.frame", "'body'"),
    ({"rotation": {"angle_deg": 90, "duration_s": 1, "axis": [0, 0, 0]}}, "motion.rotation.axis", "non-zero"),
    ({"random": {"duration_s": 2, "ramp_s": 1.5}}, "motion.random", "at most half"),
    ({"random": {"duration_s": 2, "rotation_amplitude_deg": [1, 2]}}, "motion.random.rotation_amplitude_deg.2",
     "Field required"),
    ({"random": {"duration_s": 2, "rotation_amplitude_deg": [1, 2, 100]}},
     "motion.random.rotation_amplitude_deg.2", "less than or equal to 90"),
    ({"random": {"duration_s": 2, "frequency_hz": [0.5, 0.1]}}, "motion.random.frequency_hz", "low <= high"),
    ({"poses_file": {"file": "x.tum", "degree": 4}}, "motion.poses_file.degree", "3 or 5"),
])
def test_motion_errors_name_the_key(motion, where, what):
    with pytest.raises(SceneError) as e:
        _scene(motion=motion)
    msg = str(e.value)
    assert msg.startswith(f"s.yaml: {where}: ") and what in msg and "\n" not in msg


@pytest.mark.parametrize("nav, where, what", [
    ({"rates_hz": {"dvl": 0}}, "navigation.rates_hz.dvl", "greater than 0"),
    ({"rates_hz": {"sonar": 5}}, "navigation.rates_hz.sonar", "unknown key"),
    ({"dvl": {"min_range_m": 3.0, "max_range_m": 1.0}}, "navigation.dvl", "below max_range_m"),
    ({"dvl": {"beam_angle_deg": 75}}, "navigation.dvl.beam_angle_deg", "less than 60"),
    ({"pressure": {"sigma_mbar": -1}}, "navigation.pressure.sigma_mbar", "greater than or equal to 0"),
    ({"water": "salty"}, "navigation.water", "'fresh' or 'sea'"),
    ({"imu": {"gyro_noise_density": float("nan")}}, "navigation.imu.gyro_noise_density", "finite"),
])
def test_navigation_errors_name_the_key(nav, where, what):
    with pytest.raises(SceneError) as e:
        _scene(navigation=nav)
    assert str(e.value).startswith(f"s.yaml: {where}: ") and what in str(e.value)


def test_frames_must_fit_in_the_motion():
    seq = {"sine": {"amplitude_deg": 5.0, "frequency_hz": 10.0, "frame_rate_hz": 100.0}, "frames": 301}
    straight = {"straight": {"displacement_m": [0, 0, 1], "duration_s": 2.0, "hold_s": 0.5}}
    msg = r"s.yaml: motion: the motion lasts 2.98 s but the sequence's 301 frames run to 3 s"
    with pytest.raises(SceneError, match=msg):
        scene_from_dict({**BASE, "sequence": seq, "motion": {"straight": {**straight["straight"], "hold_s": 0.49}}},
                        "s.yaml")
    ok = scene_from_dict({**BASE, "sequence": seq, "motion": straight}, "s.yaml")  # last frame at 3.00 s
    assert ok.motion.duration_s() == 3.0
    assert scene_from_dict({**BASE, "motion": {"random": {"duration_s": 4.0}}}).motion.duration_s() == 4.0
    assert scene_from_dict({**BASE, "motion": {"poses_file": {"file": "x.tum"}}}).motion.duration_s() is None


def test_pressure_sensor_pose_defaults_to_the_dvl():
    rig = load_scene(PACKAGE_DIR / "tank_planes.yaml").rig
    np.testing.assert_array_equal(rig.pressure_sensor_pose(), rig.T_L_D.as_matrix())
    assert np.array_equal(RigSpec().pressure_sensor_pose(), np.eye(4))
    own = RigSpec(T_L_P={"position_m": [0.1, 0.2, 0.3]}, T_L_D={"position_m": [1.0, 0.0, 0.0]})
    np.testing.assert_array_equal(own.pressure_sensor_pose()[:3, 3], [0.1, 0.2, 0.3])


def test_poses_file_resolved_relative_to_the_scene(tmp_path):
    (tmp_path / "sub").mkdir()
    write_tum(tmp_path / "sub" / "run.tum", np.arange(5.0), np.tile(np.eye(4), (5, 1, 1)))
    data = {**BASE, "motion": {"poses_file": {"file": "sub/run.tum"}}}
    (tmp_path / "scene.yaml").write_text(yaml.safe_dump(data))
    scene = load_scene(tmp_path / "scene.yaml")
    assert scene.motion.kind == "poses_file"
    assert scene.motion.poses_file.file == str((tmp_path / "sub" / "run.tum").resolve())
    tr = trajectory_from_spec(scene.motion, scene.rig_pose.as_matrix(), base_dir="/nonexistent")
    assert tr.t_end_s == 4.0


def test_motion_pool_scene_loads_moves_and_round_trips():
    scene = load_scene(PACKAGE_DIR / "motion_pool.yaml")
    assert scene.motion.kind == "straight"
    T0 = scene.rig_pose.as_matrix()
    tr = trajectory_from_spec(scene.motion, T0, PACKAGE_DIR)
    end = tr.pose(tr.t_end_s)
    # 0.6 m forward (W +x) and 0.1 m down (W -z), cameras level (L's y is W's down)
    np.testing.assert_allclose(end[:3, 3] - T0[:3, 3], [0.6, 0.0, -0.1], atol=1e-12)
    np.testing.assert_allclose(T0[:3, 1], [0, 0, -1], atol=1e-12)
    assert scene.navigation.surface_z_m > T0[2, 3]  # the rig is under water
    again = scene_from_dict(yaml.safe_load(dump_scene(scene)), PACKAGE_DIR / "x.yaml")
    assert again == scene
