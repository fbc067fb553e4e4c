"""`bsl calibrate` on rendered data: results, and degenerate input as one clear error."""
from __future__ import annotations

import pytest

from bsl.cli import main
from renderer.render_dataset import render_dataset
from scenes.loader import PACKAGE_DIR, load_scene, scene_from_dict

pytestmark = pytest.mark.render


def _board_scene(count: int, scale: float = 0.5):
    """The bundled air scene's first ``count`` listed poses, rendered at ``scale``."""
    d = load_scene(PACKAGE_DIR / "calib_air.yaml").model_dump(mode="json")
    d["sequence"]["board_poses"]["poses"] = d["sequence"]["board_poses"]["poses"][:count]
    d["render"].update(spp=16, resolution_scale=scale)
    return scene_from_dict(d, PACKAGE_DIR / "calib_air.yaml")


def _one_error_line(capsys) -> str:
    err = [line for line in capsys.readouterr().err.strip().splitlines() if line.startswith("bsl:")]
    assert len(err) == 1, err
    return err[0]


def test_stereo_on_rendered_boards(tmp_path, capsys):
    ds = tmp_path / "air"
    render_dataset(_board_scene(8), ds, progress=False)
    assert main(["calibrate", "stereo", str(ds), "--out", str(tmp_path / "cal")]) == 0
    out = capsys.readouterr().out
    assert "reprojection RMS" in out
    for f in ("rig_calibrated.yaml", "stereo_opencv.yaml", "camchain_kalibr.yaml"):
        assert (tmp_path / "cal" / f).is_file()
    from scenes.loader import load_rig

    rig = load_rig(tmp_path / "cal" / "rig_calibrated.yaml")
    # calibrated at the rendered 640x512 (fx 625 px); 8 views: within a fraction of a percent of the truth
    assert (rig.left.width, rig.left.height) == (640, 512)
    assert abs(rig.left.fx_px - 625.0) < 0.005 * 625.0
    assert abs(rig.T_L_R.as_matrix()[0, 3] - 0.1373) < 1e-3


def test_too_few_boards_is_one_clear_error(tmp_path, capsys):
    ds = tmp_path / "air2"
    render_dataset(_board_scene(2, scale=0.25), ds, progress=False)
    assert main(["calibrate", "stereo", str(ds), "--out", str(tmp_path / "c")]) == 1
    line = _one_error_line(capsys)
    assert "view" in line or "board" in line


def test_dataset_without_board_is_one_clear_error(tmp_path, capsys):
    from tests.renderer.scenes_for_tests import plane_scene

    ds = tmp_path / "laser"
    render_dataset(plane_scene(1.0, scale=0.125, spp=1), ds, progress=False)
    assert main(["calibrate", "stereo", str(ds), "--out", str(tmp_path / "c")]) == 1
    assert "no board target" in _one_error_line(capsys)
