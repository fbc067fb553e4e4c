"""Calibration of real cameras from plain image folders (calib/folders.py, ``bsl calibrate stereo|port
--left --right --board``): rendered board views copied as bare PNGs (no manifest, other names),
calibrated, and compared with the rig the renderer used and with the dataset path's result."""
from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from bsl.cli import main
from calib.errors import CalibrationError
from calib.folders import list_images, pair_images, read_grey
from scenes.loader import PACKAGE_DIR, SceneError, load_board, load_scene, scene_from_dict

BOARD_YAML = "pattern: charuco\nsquares: [12, 9]\nsquare_m: 0.025\nmarker_m: 0.019\ndictionary: DICT_5X5_100\n"


def _write(path, img):
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), img)
    return path


def test_pairing_listing_and_reading(tmp_path):
    g = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000
    for i in (2, 0, 1):
        _write(tmp_path / "a" / f"{i:03d}.png", g)
        _write(tmp_path / "b" / f"{i:03d}.png", g)
        _write(tmp_path / "c" / f"right_{i}.png", g)
    (tmp_path / "a" / "notes.txt").write_text("not an image")
    assert [p.name for p in list_images(tmp_path / "a")] == ["000.png", "001.png", "002.png"]
    assert [p.name for p in list_images(str(tmp_path / "c" / "*_1.png"))] == ["right_1.png"]
    assert [(a.name, b.name) for a, b in pair_images(tmp_path / "a", tmp_path / "b")][0] == ("000.png", "000.png")
    assert [b.name for _, b in pair_images(tmp_path / "a", tmp_path / "c")] == ["right_0.png", "right_1.png",
                                                                                  "right_2.png"]
    (tmp_path / "c" / "right_3.png").write_bytes((tmp_path / "c" / "right_0.png").read_bytes())
    with pytest.raises(CalibrationError, match="3 left images .* but 4 right images"):
        pair_images(tmp_path / "a", tmp_path / "c")
    with pytest.raises(CalibrationError, match="no images"):
        list_images(tmp_path / "nothing*.png")
    np.testing.assert_array_equal(read_grey(tmp_path / "a" / "000.png"), g)  # 16-bit kept as stored
    bgr = np.zeros((2, 2, 3), np.uint8)
    bgr[..., 0], bgr[..., 1], bgr[..., 2] = 200, 100, 50  # B, G, R
    grey = read_grey(_write(tmp_path / "colour.png", bgr))
    np.testing.assert_allclose(grey.astype(float), 0.114 * 200 + 0.587 * 100 + 0.299 * 50, atol=1.0)  # ITU-R 601
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(CalibrationError, match="bad.png: not a readable image"):
        read_grey(tmp_path / "bad.png")


def test_board_yaml_is_checked(tmp_path):
    p = tmp_path / "board.yaml"
    p.write_text(BOARD_YAML)
    b = load_board(p)
    assert b.pattern == "charuco" and b.squares == (12, 9) and b.marker_m == 0.019
    p.write_text("pattern: checkerboard\nsquares: [9, 7]\nsquare_m: 0.03\nmarker_m: 0.02\n")
    with pytest.raises(SceneError, match="board.yaml: marker_m: 'marker_m' is for charuco"):
        load_board(p)
    p.write_text("pattern: checkerboard\nsquares: [9, 7]\nsquare: 0.03\n")
    with pytest.raises(SceneError, match="board.yaml: square"):
        load_board(p)


def test_folder_arguments_are_one_line_errors(tmp_path, capsys):
    _write(tmp_path / "l" / "0.png", np.zeros((4, 4), np.uint8))
    out = tmp_path / "out"
    assert main(["calibrate", "stereo", "--left", str(tmp_path / "l"), "--right", str(tmp_path / "l"),
                 "--out", str(out)]) == 1
    assert "needs --left, --right and --board" in capsys.readouterr().err
    (tmp_path / "b.yaml").write_text(BOARD_YAML)
    assert main(["calibrate", "port", "--left", str(tmp_path / "l"), "--right", str(tmp_path / "l"),
                 "--board", str(tmp_path / "b.yaml"), "--out", str(out)]) == 1
    assert "needs --air RIG.yaml" in capsys.readouterr().err
    assert main(["calibrate", "stereo", "--left", str(tmp_path / "l"), "--right", str(tmp_path / "l"),
                 "--board", str(tmp_path / "b.yaml"), "--out", str(out)]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("bsl:")]
    assert len(err) == 1 and "0.png" in err[0]  # the file that cannot be used
    _write(tmp_path / "g" / "0.png", np.full((64, 80), 128, np.uint8))  # no board in it
    assert main(["calibrate", "stereo", "--left", str(tmp_path / "g"), "--right", str(tmp_path / "g"),
                 "--board", str(tmp_path / "b.yaml"), "--out", str(out)]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("bsl:")]
    assert len(err) == 1 and "view" in err[0]
    assert not out.exists()


# ----------------------------------------------------------------------------- rendered views as plain folders


def _board_scene(name: str, count: int, spp: int, no_medium: bool = False):
    d = load_scene(PACKAGE_DIR / name).model_dump(mode="json")
    d["sequence"]["board_poses"]["poses"] = d["sequence"]["board_poses"]["poses"][:count]
    d["render"].update(spp=spp, resolution_scale=0.5)
    if no_medium:  # the ports still refract into n_water; no volume to path-trace (about half the render time)
        d["water"] = None
    return scene_from_dict(d, PACKAGE_DIR / name)


def _plain_copy(ds, dst):
    """Just the PNGs, renamed (cam0/view_k.png, cam1/shot-k.png): no manifest, no truth."""
    (dst / "cam0").mkdir(parents=True)
    (dst / "cam1").mkdir()
    for f in sorted((ds / "left").glob("*.png")):
        shutil.copy(f, dst / "cam0" / f"view_{int(f.stem)}.png")
        shutil.copy(ds / "right" / f.name, dst / "cam1" / f"shot-{int(f.stem)}.png")
    return dst / "cam0", dst / "cam1" / "*.png"


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from renderer.render_dataset import render_dataset

    root = tmp_path_factory.mktemp("folders")
    render_dataset(_board_scene("calib_air.yaml", 8, 4), root / "air", progress=False)
    (root / "board.yaml").write_text(BOARD_YAML)
    return root


@pytest.mark.render
@pytest.mark.slow  # ~25 s on 2 busy cores (8 air views at 640x512, 4 spp)
def test_stereo_from_plain_folders(rendered, tmp_path, capsys):
    from calib.board_dataset import calibrate_stereo_dataset
    from bsl_dataset.reader import open_dataset
    from recon.rig import rig_from_spec
    from scenes.loader import load_rig

    left, right = _plain_copy(rendered / "air", tmp_path / "plain")
    out = tmp_path / "cal"
    assert main(["calibrate", "stereo", "--left", str(left), "--right", str(right), "--board",
                 str(rendered / "board.yaml"), "--out", str(out)]) == 0
    assert "8/8 views" in capsys.readouterr().out
    for f in ("rig_calibrated.yaml", "stereo_opencv.yaml", "camchain_kalibr.yaml"):
        assert (out / f).is_file()
    rig = load_rig(out / "rig_calibrated.yaml")
    ds = open_dataset(rendered / "air")
    truth = rig_from_spec(ds.scene.rig, 0.5)
    assert (rig.left.width, rig.left.height) == (640, 512)
    # 8 views at 4 spp (measured: fx -0.6 %, cy +2.9 px): within 1 % of the true focal lengths, 4 px of the
    # principal points, 1 mm of the baseline
    for cam in ("left", "right"):
        c, t = getattr(rig, cam), truth.camera(cam).K
        assert abs(c.fx_px - t[0, 0]) < 0.01 * t[0, 0] and abs(c.fy_px - t[1, 1]) < 0.01 * t[1, 1]
        assert abs(c.cx_px - t[0, 2]) < 4.0 and abs(c.cy_px - t[1, 2]) < 4.0
    np.testing.assert_allclose(rig.T_L_R.as_matrix()[:3, 3], truth.T_L_R[:3, 3], atol=1e-3)
    # the same code path as the dataset: the same numbers
    ref = calibrate_stereo_dataset(ds, progress=False, zero_tangent=True).calibration  # as the CLI
    np.testing.assert_allclose([rig.left.fx_px, rig.left.cx_px, rig.right.fy_px], [ref.K_L[0, 0], ref.K_L[0, 2],
                                                                                   ref.K_R[1, 1]], rtol=1e-9)
    np.testing.assert_allclose(rig.T_L_R.as_matrix(), ref.T_L_R, atol=1e-9)


@pytest.mark.render
@pytest.mark.slow  # ~50 s on 2 busy cores (8 views through the ports at 640x512, 4 spp)
def test_port_from_plain_folders_with_the_air_rig(tmp_path, capsys):
    from calib.board_dataset import calibrate_port_dataset
    from bsl_dataset.reader import open_dataset
    from calib.rig_files import rig_yaml_text
    from renderer.render_dataset import render_dataset
    from scenes.loader import load_rig

    water = tmp_path / "water"
    render_dataset(_board_scene("calib_water.yaml", 8, 4, no_medium=True), water, progress=False)
    left, right = _plain_copy(water, tmp_path / "plain")
    ds = open_dataset(water)
    air = tmp_path / "air_rig.yaml"  # the air stage's rig: here the true one, so the port is all that is fitted
    air.write_text(rig_yaml_text(ds.scene.rig))
    out = tmp_path / "cal"
    (tmp_path / "board.yaml").write_text(BOARD_YAML)
    assert main(["calibrate", "port", "--left", str(left), "--right", str(right), "--board",
                 str(tmp_path / "board.yaml"), "--air", str(air), "--out", str(out)]) == 0
    assert "port distance" in capsys.readouterr().out
    rig = load_rig(out / "rig_calibrated.yaml")
    ref = calibrate_port_dataset(ds, progress=False)
    for cam in ("left", "right"):
        p, t = getattr(rig, cam).port, getattr(ds.scene.rig, cam).port
        std_mm = ref.calibrations[cam].diagnostics.std["distance_mm"]
        # against the truth: within 3 sigma (1-sigma ~1.8 mm from 7-8 views), normal and water index close
        assert abs(p.distance_m - t.distance_m) * 1e3 < 3 * std_mm, (cam, p.distance_m, std_mm)
        n = np.asarray(p.normal) / np.linalg.norm(p.normal)
        assert np.degrees(np.arccos(np.clip(n @ np.asarray(t.normal), -1, 1))) < 1.0
        assert abs(p.n_water - t.n_water) < 0.005
        # and the same numbers as the dataset path with the same intrinsics
        q = ref.calibrations[cam].port
        assert p.distance_m == pytest.approx(q.distance_m, abs=1e-9)
        assert p.n_water == pytest.approx(q.n_water, abs=1e-9)
    assert (rig.left.fx_px, rig.T_L_R.as_matrix()[0, 3]) == (ds.scene.rig.left.fx_px,
                                                              ds.scene.rig.T_L_R.as_matrix()[0, 3])
