"""Every camera model through the path ``bsl render`` takes: both cameras, the two-camera ``batch``
sensor, stripe-region sampling and ``--full-frame``, several resolutions, fx / fy ratios and tilted ports.

The rendered stripe of each camera is compared with its own ground truth (``gt/<frame>.npz``
``uv_left`` / ``uv_right``: refractive ray casting of the laser sheet, :mod:`renderer.groundtruth`),
which Mitsuba does not produce. The per-row peak of the image (independent of the truth's
position: the whole row is searched) must lie within 0.1 px of the true stripe in the median at
320x256 and cover most of the image lines (rows, or columns for a horizontal stripe). At 160x128
the sheet (0.7 mrad) is 0.1 px wide, so a line's centroid is quantised towards a pixel centre and
a near-vertical stripe's median can keep up to ~0.2 px of it (docs/notes.md, session 11): the
bound there is 0.3 px. No water, no sensor noise, 4 spp, galvo +5 deg.
"""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from bsl.cli import main
from bsl_dataset.reader import open_dataset
from bsl_dataset.self_check import stripe_offset
from tests.renderer.scenes_for_tests import plane_scene

pytestmark = pytest.mark.render

SPP = 4
CASES = {  # id: (resolution scale, fy / fx, port normal, full frame, horizontal stripe[, distortion])
    "square 160x128 stripe": (0.125, 1.0, (0.0, 0.0, 1.0), False, False),
    "fx/fy 1.003 160x128 stripe": (0.125, 1 / 1.003, (0.0, 0.0, 1.0), False, False),
    "fx/fy 1.003 320x256 full frame": (0.25, 1 / 1.003, (0.0, 0.0, 1.0), True, False),
    "fx/fy 0.97 tilted port 320x256 stripe": (0.25, 1 / 0.97, (0.08, -0.05, 1.0), False, False),
    "fx/fy 1.003 tilted port 320x256 horizontal stripe": (0.25, 1 / 1.003, (0.08, -0.05, 1.0), False, True),
    "square tilted port 160x128 full frame": (0.125, 1.0, (0.08, -0.05, 1.0), True, False),
    "fx/fy 1.003 radtan lens 320x256 stripe": (0.25, 1 / 1.003, (0.0, 0.0, 1.0), False, False,
                                                (-0.12, 0.05, 0.001, -0.0005, 0.0)),
}


def _scene_file(tmp_path, scale, fy_over_fx, normal, horizontal, distortion=None):
    d = plane_scene(0.85, water=None, scale=scale, spp=SPP, angles=(5.0,), noise=False).model_dump(mode="json")
    for cam in ("left", "right"):
        d["rig"][cam]["fy_px"] = d["rig"][cam]["fx_px"] * fy_over_fx
        d["rig"][cam]["port"]["normal"] = list(normal)
        if distortion is not None:
            d["rig"][cam]["distortion"] = list(distortion)
    if horizontal:  # the sheet turned 90 deg about the optical axis: the stripe's position checks fy
        d["rig"]["laser"]["pose"]["rotation_deg"] = [0.0, 0.0, 90.0]
    f = tmp_path / "scene.yaml"
    f.write_text(yaml.safe_dump(d))
    return f


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_both_cameras_render_on_their_true_stripe(tmp_path, capsys, case):
    scale, fy_over_fx, normal, full_frame, horizontal, *distortion = CASES[case]
    out = tmp_path / "ds"
    scene = _scene_file(tmp_path, scale, fy_over_fx, normal, horizontal, *distortion)
    args = ["render", str(scene), "--out", str(out), "-q"]
    assert main(args + (["--full-frame"] if full_frame else [])) == 0, capsys.readouterr().err
    ds = open_dataset(out)
    truth = ds.truth(0)
    for cam in ("left", "right"):
        img = ds.image(cam, 0).astype(np.float64) - ds.black_level(cam)
        chk = stripe_offset(img, truth[f"uv_{cam}"], median_lines=1)  # no water: no fireflies to remove
        msg = f"{case} {cam}: {chk}"
        print(msg)
        assert chk["axis"] == ("columns" if horizontal else "rows"), msg
        assert chk["lines"] >= 0.6 * (img.shape[1] if horizontal else img.shape[0]), msg
        assert abs(chk["median_offset_px"]) < (0.3 if scale < 0.25 else 0.1), msg


def test_the_realistic_camera_renders_on_its_true_stripe(tmp_path, capsys):
    """Speckle, lens and fixed pattern on (the defaults a user gets), fx/fy 1.003 and a tilted port at
    640x512, through ``bsl render``: both cameras' image stripes stay on their truth (median within
    0.1 px) and the render's own self-check (``log/000000.json``) agrees."""
    import json

    d = yaml.safe_load(_scene_file(tmp_path, 0.5, 1 / 1.003, (0.08, -0.05, 1.0), False).read_text())
    d["render"].update(speckle=True, optics=True, fixed_pattern=True)
    scene = tmp_path / "realistic.yaml"
    scene.write_text(yaml.safe_dump(d))
    out = tmp_path / "ds"
    assert main(["render", str(scene), "--out", str(out), "-q"]) == 0, capsys.readouterr().err
    ds = open_dataset(out)
    truth = ds.truth(0)
    log = json.loads((out / "log" / "000000.json").read_text())
    for cam in ("left", "right"):
        img = ds.image(cam, 0).astype(np.float64) - ds.black_level(cam)
        chk = stripe_offset(img, truth[f"uv_{cam}"])
        print(f"realistic {cam}: {chk}")
        assert chk["lines"] >= 0.6 * img.shape[0] and abs(chk["median_offset_px"]) < 0.1
        assert abs(log["stripe_check"][cam]["median_offset_px"]) < 0.1
