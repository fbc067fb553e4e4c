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
