"""Lens distortion end to end: rendered (ideal film + resampling) board
corners land on the distorted ground-truth pixels."""
from __future__ import annotations

import numpy as np
import pytest

from calib.detect import detect_board
from renderer.mitsuba_scene import MitsubaStereo
from renderer.render_dataset import prepare, render_frame
from scenes.loader import PACKAGE_DIR, load_scene, scene_from_dict

pytestmark = pytest.mark.render


def _scene(dist):
    d = load_scene(PACKAGE_DIR / "calib_air.yaml").model_dump(mode="json")
    for cam in ("left", "right"):
        d["rig"][cam]["distortion"] = list(dist)
    bp = d["sequence"]["board_poses"]
    bp["poses"] = bp["poses"][:2]  # the scene's first two listed views
    d["render"].update(spp=16, resolution_scale=0.5)
    return scene_from_dict(d, PACKAGE_DIR / "calib_air.yaml")


def test_distorted_render_matches_distorted_ground_truth():
    from bsl_dataset.codecs import decode_png16  # noqa: F401  (PNG bytes decoded below)
    import cv2

    scene = _scene((-0.35, 0.12, 0.001, -0.0005, 0.0))
    prep = prepare(scene)
    assert set(prep.resamplers) == {"left", "right"}
    stereo = MitsubaStereo(prep.scene_dict)
    files, _, _ = render_frame(stereo, prep, 0)
    img = cv2.imdecode(np.frombuffer(files["left/000000.png"], np.uint8), cv2.IMREAD_UNCHANGED)
    assert img.shape == (512, 640)
    gt = np.load(__import__("io").BytesIO(files["gt/000000.npz"]))
    det = detect_board(img, prep.scene.targets[0].board(), black_level=32)
    assert det
    uv_true = gt["corners_uv_left"][det.ids]
    err = np.linalg.norm(det.uv - uv_true, axis=1)
    print(f"distorted render: {len(err)} corners, RMS {np.sqrt(np.mean(err ** 2)):.3f} px")
    assert np.sqrt(np.mean(err ** 2)) < 0.3
    # the same corners through an undistorted model would be far off: distortion is really rendered
    from recon.camera import PinholeCamera

    cam = prep.rig.left
    P = gt["corners_L"][det.ids]
    uv_ideal = PinholeCamera(cam.K, cam.width, cam.height).project(P)
    err_ideal = np.linalg.norm(det.uv - uv_ideal, axis=1)
    print(f"against the undistorted model: RMS {np.sqrt(np.mean(err_ideal ** 2)):.3f} px")
    assert np.sqrt(np.mean(err_ideal ** 2)) > 5 * np.sqrt(np.mean(err ** 2))
