"""The render's self-check (:mod:`bsl_dataset.self_check`): the image stripe against its own truth.

Synthetic stripes with a known sub-pixel centre (a Gaussian profile, analytic), then the render
path: a frame whose truth is moved by a known amount is reported by ``bsl render`` (one warning
line) and by ``bsl verify`` (exit 1).
"""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
import yaml

from bsl_dataset.self_check import OFFSET_WARN_PX, frame_log, log_problems, stripe_offset


def _stripe(H=128, W=160, u0=70.3, slope=0.05, sigma=1.2, bg=0.0, noise=0.0, seed=0):
    v = np.arange(H, dtype=float)
    u = u0 + slope * (v - H / 2)
    cols = np.arange(W, dtype=float)
    img = np.exp(-0.5 * ((cols[None, :] - u[:, None]) / sigma) ** 2) * 1000.0 + bg
    img += np.random.default_rng(seed).normal(0.0, noise, img.shape) if noise else 0.0
    return img, np.column_stack([u, v])


def test_a_stripe_on_its_truth_has_no_offset():
    img, uv = _stripe()
    c = stripe_offset(img, uv)
    assert c["lines"] == c["lines_true"] == 128 and c["axis"] == "rows"
    assert abs(c["median_offset_px"]) < 0.01


@pytest.mark.parametrize("shift", [-7.4, 0.6, 25.0])
def test_a_shifted_truth_gives_its_shift(shift):
    img, uv = _stripe(noise=5.0, bg=50.0)
    c = stripe_offset(img, uv + [shift, 0.0])
    assert c["median_offset_px"] == pytest.approx(-shift, abs=0.02)


def test_horizontal_stripe_is_checked_along_columns():
    img, uv = _stripe(H=160, W=128)
    c = stripe_offset(img.T, uv[:, ::-1] + [0.0, 2.0])
    assert c["axis"] == "columns" and c["lines"] == 160
    assert c["median_offset_px"] == pytest.approx(-2.0, abs=0.02)


def test_no_stripe_and_no_truth():
    img, uv = _stripe()
    c = stripe_offset(np.random.default_rng(1).normal(0, 1, img.shape), uv)
    assert c["lines"] < 10  # noise alone: hardly a line passes the 8-sigma test
    empty = stripe_offset(img, np.full((5, 2), np.nan))
    assert empty["lines_true"] == 0 and np.isnan(empty["median_offset_px"])


def test_log_problems_name_the_camera_and_offset():
    img, uv = _stripe()
    log = frame_log({"left": img, "right": img}, {"left": 0, "right": 0},
                    {"uv_left": uv, "uv_right": uv + [3.0, 0.0]})
    lines = log_problems(json.loads(json.dumps(log)), "frame 000002")
    assert len(lines) == 1 and "right" in lines[0] and "frame 000002" in lines[0]
    assert float(re.search(r"lies ([-+0-9.]+) px", lines[0]).group(1)) == pytest.approx(-3.0, abs=0.05)
    assert log["threshold_px"] == OFFSET_WARN_PX
    assert frame_log({"left": img}, {"left": 0}, {})["stripe_check"] is None  # laser off: nothing checked


@pytest.mark.render
def test_render_and_verify_report_a_frame_that_disagrees_with_its_truth(tmp_path, capsys, monkeypatch):
    """The truth of the left camera moved by 4 px (as a renderer bug would move the image): the
    render warns in one line, ``bsl verify`` exits 1 naming the frame's log; the right camera
    and a correct render stay silent."""
    import renderer.render_dataset as rd
    from bsl.cli import main
    from tests.renderer.scenes_for_tests import plane_scene

    d = plane_scene(0.85, water=None, scale=0.125, spp=4, angles=(0.0, 5.0), noise=False).model_dump(mode="json")
    scene = tmp_path / "scene.yaml"
    scene.write_text(yaml.safe_dump(d))
    good = tmp_path / "good"
    assert main(["render", str(scene), "--out", str(good), "-q"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main(["verify", str(good)]) == 0
    capsys.readouterr()

    truth = rd.frame_truth

    def moved(prep, i):
        gt = truth(prep, i)
        if i == 1:
            gt["uv_left"] = gt["uv_left"] + [4.0, 0.0]
        return gt

    monkeypatch.setattr(rd, "frame_truth", moved)
    bad = tmp_path / "bad"
    assert main(["render", str(scene), "--out", str(bad), "-q"]) == 0
    err = capsys.readouterr().err
    warnings = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(warnings) == 1 and "frame 000001" in warnings[0] and "left" in warnings[0], err
    assert main(["verify", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "log/000001.json" in out and "right" not in out, out
    assert float(re.search(r"lies ([-+0-9.]+) px", out).group(1)) == pytest.approx(-4.0, abs=0.3), out
