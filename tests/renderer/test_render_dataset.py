"""Dataset rendering: determinism, resume, layout, ground truth files."""
from __future__ import annotations

import json

import numpy as np
import pytest

from renderer.dataset import decode_png16, read_manifest, verify_dataset
from renderer.render_dataset import render_dataset
from tests.renderer.scenes_for_tests import plane_scene

pytestmark = pytest.mark.render


def _tiny(seed=0):
    return plane_scene(1.0, water="clear", scale=0.125, spp=4, angles=(-5.0, 5.0), seed=seed)


def test_layout_and_manifest(tmp_path):
    out = tmp_path / "ds"
    stats = render_dataset(_tiny(), out, progress=False)
    assert stats.frames_rendered == 2
    m = read_manifest(out)
    assert m["complete"] and m["seed"] == 0 and m["versions"]["mitsuba"]
    for rel in ("left/000000.png", "right/000001.png", "gt/000000.npz", "gt/pointmap_left.npy",
                "scene.yaml", "cameras.json", "poses_gt.tum"):
        assert rel in m["files"], rel
    assert verify_dataset(out) == []
    img = decode_png16(out / "left/000000.png")
    assert img.shape == (128, 160) and img.dtype == np.uint16
    gt = np.load(out / "gt/000001.npz")
    n, off = gt["sheet_plane"][:3], gt["sheet_plane"][3]
    pts = gt["points_L"]
    assert np.abs(pts @ n - off).max() < 1e-9  # stripe points lie on the sheet
    assert np.abs(pts[:, 2] - 1.0).max() < 1e-9  # and on the plane z = 1 m
    pm = np.load(out / "gt/pointmap_left.npy")
    assert pm.shape == (128, 160, 3) and np.nanmax(np.abs(pm[..., 2] - 1.0)) < 1e-6
    cams = json.loads((out / "cameras.json").read_text())
    assert cams["left"]["width"] == 160


def test_same_seed_same_bytes_and_different_seed_differs(tmp_path):
    render_dataset(_tiny(), tmp_path / "a", progress=False)
    render_dataset(_tiny(), tmp_path / "b", progress=False)
    render_dataset(_tiny(seed=1), tmp_path / "c", progress=False)
    for rel in ("left/000000.png", "right/000001.png"):
        a, b, c = ((tmp_path / d / rel).read_bytes() for d in "abc")
        assert a == b
        assert a != c


def test_interrupted_run_resumes(tmp_path):
    out = tmp_path / "ds"
    render_dataset(_tiny(), out, progress=False)
    first = (out / "right/000001.png").read_bytes()
    (out / "right/000001.png").unlink()  # as if killed while writing frame 1
    stats = render_dataset(_tiny(), out, progress=False)
    assert (stats.frames_rendered, stats.frames_skipped) == (1, 1)
    assert (out / "right/000001.png").read_bytes() == first
    assert verify_dataset(out) == []


def test_other_scene_in_out_folder_is_refused(tmp_path):
    from renderer.dataset import DatasetError

    out = tmp_path / "ds"
    render_dataset(_tiny(), out, progress=False)
    with pytest.raises(DatasetError, match="different"):
        render_dataset(_tiny(seed=5), out, progress=False)
