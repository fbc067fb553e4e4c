"""A written rig loads back onto the images it came from, at any resolution scale (issue 10, point 5),
and ``bsl calibrate imu`` writes its calibration files."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from bsl.cli import main
from calib.rig_files import rig_yaml_text
from recon.rig import RigGeometryError, rig_for_images, rig_from_spec, scale_for_images, scale_intrinsic_matrix
from scenes.loader import RIGS_DIR, load_rig
from scenes.schema import RigSpec
from tests.renderer.scenes_for_tests import plane_scene

FULL = load_rig(RIGS_DIR / "rov_scanner.yaml")


def _rig_at(spec: RigSpec, scale: float) -> RigSpec:
    """``spec`` as a calibration on ``scale`` x images writes it: sizes and K of those images."""
    d = spec.model_dump(mode="json")
    for n in ("left", "right"):
        cam = getattr(spec, n)
        K = scale_intrinsic_matrix(cam.K(), scale)
        d[n].update(width=round(cam.width * scale), height=round(cam.height * scale), fx_px=K[0, 0], fy_px=K[1, 1],
                    cx_px=K[0, 2], cy_px=K[1, 2])
    return RigSpec.model_validate(d)


@pytest.mark.parametrize("rig_scale,image_scale", [(1.0, 0.5), (0.5, 0.5), (0.5, 0.25), (0.5, 1.0)])
def test_rig_maps_onto_images_of_any_scale(rig_scale, image_scale):
    """Same camera whatever size its K refers to: K equals the full rig's binned to the image scale."""
    spec = _rig_at(FULL, rig_scale)
    sizes = {n: (round(1280 * image_scale), round(1024 * image_scale)) for n in ("left", "right")}
    assert scale_for_images(spec, sizes) == pytest.approx(image_scale / rig_scale, rel=1e-12)
    rig = rig_for_images(spec, sizes)
    truth = rig_from_spec(FULL, image_scale)  # independent: the full-resolution rig binned directly
    for n in ("left", "right"):
        np.testing.assert_allclose(rig.camera(n).K, truth.camera(n).K, rtol=1e-12, atol=1e-9)
        assert (rig.camera(n).width, rig.camera(n).height) == sizes[n]


def test_images_of_another_aspect_are_refused():
    with pytest.raises(RigGeometryError, match=r"left camera is 1280x1024 but the images are 640x480"):
        scale_for_images(FULL, {"left": (640, 480), "right": (640, 480)})


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    from renderer.render_dataset import render_dataset

    root = tmp_path_factory.mktemp("roundtrip") / "ds"
    render_dataset(plane_scene(1.0, water=None, scale=0.25, spp=4, angles=(0.0,), noise=False), root, progress=False)
    return root


@pytest.mark.render
def test_reconstruct_takes_a_rig_calibrated_on_the_same_images(small_dataset, tmp_path, capsys):
    """A rig written at the dataset's 320x256 (as a calibration on it writes it) and the full-resolution
    rig both reconstruct the dataset like its own cameras do."""
    from bsl_dataset.reader import open_dataset

    ds = open_dataset(small_dataset)
    counts = {}
    for name, spec in (("own", None), ("at 0.25", _rig_at(ds.scene.rig, 0.25)), ("full", ds.scene.rig)):
        argv = ["reconstruct", str(small_dataset), "--out", str(tmp_path / name.replace(" ", "")), "-q"]
        if spec is not None:
            path = tmp_path / f"rig_{name.replace(' ', '')}.yaml"
            path.write_text(rig_yaml_text(spec))
            argv += ["--rig", str(path)]
            K = open_dataset(small_dataset, rig=load_rig(path)).rig.left.K
            np.testing.assert_allclose(K, ds.rig.left.K, rtol=1e-12, atol=1e-9)
        assert main(argv) == 0, capsys.readouterr().err
        counts[name] = int(capsys.readouterr().out.split(":")[1].split()[0])
    assert counts["own"] > 20 and counts["at 0.25"] == counts["own"] == counts["full"]


@pytest.mark.render
def test_a_rig_that_does_not_fit_the_images_is_one_line(small_dataset, tmp_path, capsys):
    d = FULL.model_dump(mode="json")
    for n in ("left", "right"):
        d[n]["height"] = 960  # 1280x960: another aspect than the 320x256 images
    path = tmp_path / "other.yaml"
    path.write_text(yaml.safe_dump(d))
    out = tmp_path / "recon"
    assert main(["reconstruct", str(small_dataset), "--rig", str(path), "--out", str(out), "-q"]) == 1
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith(f"bsl: error: {path}: rig: the left camera is 1280x960")
    assert "320x256" in err and not out.exists()


def test_imu_outputs_are_written(tmp_path):
    """rig YAML with T_L_I, Kalibr camchain with T_cam_imu and timeshift_cam_imu, Kalibr IMU YAML."""
    from calib.imu_dataset import ImuStudyResult, write_imu_outputs

    T_L_I = np.eye(4)
    T_L_I[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    T_L_I[:3, 3] = [0.031, -0.012, 0.045]
    r = ImuStudyResult([], {}, 0, {}, 0.0, T_L_I, 0.0041)
    files = write_imu_outputs(tmp_path / "calibration", r, FULL)
    rig = load_rig(files["rig"])
    np.testing.assert_allclose(rig.T_L_I.as_matrix(), T_L_I, atol=1e-12)
    assert rig.left == FULL.left and rig.T_L_R == FULL.T_L_R
    cc = yaml.safe_load(files["camchain"].read_text())
    np.testing.assert_allclose(np.array(cc["cam0"]["T_cam_imu"]), T_L_I, atol=1e-12)
    assert cc["cam0"]["timeshift_cam_imu"] == pytest.approx(0.0041, abs=1e-15)
    imu = yaml.safe_load(files["imu"].read_text())
    assert imu["update_rate"] == 400.0 and imu["gyroscope_noise_density"] > 0


def test_air_intrinsics_of_a_half_scale_rig_map_onto_full_resolution():
    """``bsl calibrate imu --air`` / ``calibrate port --air`` with a rig calibrated on 640x512 images: the
    intrinsics the stage gets are those of the images it runs on (imu_study: full resolution)."""
    from calib.board_dataset import air_intrinsics_from_rig

    half = _rig_at(FULL, 0.5)
    full_sizes = {n: (1280, 1024) for n in ("left", "right")}
    air = air_intrinsics_from_rig(half, image_sizes=full_sizes)
    np.testing.assert_allclose(air.K_L, FULL.left.K(), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(air.K_R, FULL.right.K(), rtol=1e-12, atol=1e-9)
    same = air_intrinsics_from_rig(half, image_sizes={n: (640, 512) for n in ("left", "right")})
    np.testing.assert_allclose(same.K_L, half.left.K(), rtol=1e-12, atol=1e-9)
