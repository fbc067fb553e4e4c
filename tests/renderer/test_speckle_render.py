"""Speckle in the render path (``render.speckle``, :func:`renderer.render_dataset.render_images`): the
rendered stripe against its own ground truth, with speckle and without.

Plane at 0.85 m, 640x512 (9.6 um pixels, k = 6 fine samples per pixel and axis at f/8), 4 spp, no
water, no sensor noise, galvo +5 deg. Truth: the refractive ray casting of the laser sheet
(:mod:`renderer.groundtruth`). Expected from the theory the model is tested against
(tests/renderer/test_speckle.py): with speckle each row's centre scatters by a few hundredths of
a pixel to a tenth (Dorsch's lambda N / pi = 0.12 px at 9.6 um, less after the pixel's 9.6 um
average along the stripe), without bias; without it the Monte-Carlo noise alone is < 0.02 px.
"""
from __future__ import annotations

import numpy as np
import pytest

from eval.stripe import row_centroid_errors
from renderer.mitsuba_scene import MitsubaStereo
from renderer.render_dataset import prepare, render_images
from tests.renderer.scenes_for_tests import plane_scene

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def frames():
    out = {}
    for speckle in (False, True):
        prep = prepare(plane_scene(0.85, water=None, scale=0.5, spp=4, angles=(5.0,), noise=False, speckle=speckle))
        stereo = MitsubaStereo(prep.scene_dict)
        out[speckle] = (prep, [render_images(stereo, prep, 0)[0] for _ in range(2)])
    return out


def test_speckle_scatters_the_stripe_centre_without_bias(frames):
    """The same Monte-Carlo samples with and without speckle (same seeds): the per-row centroid
    difference is the speckle's alone."""
    prep, (ideal, _) = frames[False]
    speckled = frames[True][1][0]
    st = prep.stripe_at(0)
    for name in ("left", "right"):
        uv = getattr(st, f"uv_{name}")
        e0, e1 = row_centroid_errors(ideal[name][1], uv), row_centroid_errors(speckled[name][1], uv)
        common, i0, i1 = np.intersect1d(e0.rows, e1.rows, return_indices=True)
        d = e1.errors_px[i1] - e0.errors_px[i0]
        print(f"{name}: ideal {e0.summary()}; speckle - ideal: RMS {np.sqrt(np.mean(d ** 2)):.4f}, "
              f"mean {d.mean():+.4f} px over {len(common)} rows")
        assert len(common) > 400
        assert 0.04 < np.sqrt(np.mean(d ** 2)) < 0.15
        assert abs(d.mean()) < 0.02


def test_static_frame_same_speckle_each_camera_its_own(frames):
    prep, (a, b) = frames[True]
    ideal = frames[False][1][0]
    for name in ("left", "right"):
        assert np.array_equal(a[name][1], b[name][1])  # the same frame rendered again: the same speckle
    # the speckle modulation of each camera: image over the ideal image, on the stripe's pixels
    mods = {}
    for name in ("left", "right"):
        L, I = a[name][1].astype(float), ideal[name][1].astype(float)
        lit = I > 0.3 * I.max()
        mods[name] = (L[lit] / I[lit], lit)
        assert np.std(mods[name][0]) > 0.1  # speckled
    # the two cameras see the stripe on other pixels: compare the row profiles of the modulation
    prof = {}
    for name in ("left", "right"):
        L, I = a[name][1].astype(float), ideal[name][1].astype(float)
        rows = np.arange(40, I.shape[0] - 40)
        prof[name] = L[rows].sum(axis=1) / np.maximum(I[rows].sum(axis=1), 1e-12)
    r = np.corrcoef(prof["left"] - prof["left"].mean(), prof["right"] - prof["right"].mean())[0, 1]
    print(f"row-energy modulation, left vs right: r = {r:+.3f}")
    assert abs(r) < 0.2


def test_the_lens_blurs_without_moving_the_stripe():
    """``render.optics``: the Airy pattern at f/8 (first zero 4.4 um, 0.45 px at 9.6 um) and the plane
    0.85 m away in focus: the stripe widens (its rows' second moment grows by about the Airy's) and its
    centre stays on the truth (|mean| < 0.02 px)."""
    out = {}
    for optics in (False, True):
        prep = prepare(plane_scene(0.85, water=None, scale=0.5, spp=4, angles=(5.0,), noise=False, optics=optics))
        out[optics] = (prep, render_images(MitsubaStereo(prep.scene_dict), prep, 0)[0])
    prep = out[True][0]
    uv = prep.stripe_at(0).uv_left
    e0 = row_centroid_errors(out[False][1]["left"][1], uv)
    e1 = row_centroid_errors(out[True][1]["left"][1], uv)
    print(f"pinhole {e0.summary()}; lens {e1.summary()}")
    assert abs(e1.mean_px) < 0.02 and len(e1.rows) > 400

    def width(img):
        rows = np.arange(100, 400)
        u = np.arange(img.shape[1], dtype=float)
        w = img[rows].astype(float)
        c = (w * u).sum(1) / w.sum(1)
        return np.sqrt(np.median((w * (u[None] - c[:, None]) ** 2).sum(1) / w.sum(1)))

    w0, w1 = width(out[False][1]["left"][1]), width(out[True][1]["left"][1])
    print(f"stripe rms width {w0:.3f} -> {w1:.3f} px")
    assert w1 > w0 + 0.05
