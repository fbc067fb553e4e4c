"""render.sampler at render time: every render call (full frame, pass, stripe region) uses a sampler
that keeps its count, renders are deterministic for a seed, and a stratified render estimates the same
radiance as a converged independent one.

Unbiasedness is a two-sample z test on per-render means (as tests/renderer/test_stripe_sampling.py):
K renders per estimator with different seeds, each render's mean over a pixel set is one i.i.d.
sample; the reference is the independent sampler at 16x the spp (whose mean over pixels is
independent of the code under test: Mitsuba's sampler and the scene only)."""
from __future__ import annotations

import numpy as np
import pytest

from tests.renderer.scenes_for_tests import plane_scene

pytestmark = pytest.mark.render


def _mitsuba():
    from renderer.variant import set_variant

    return set_variant("auto", 0)


def test_count_rules_are_mitsubas_rounding():
    from scenes.samplers import sampler_keeps

    mi = _mitsuba()
    for kind in ("independent", "stratified", "multijitter", "ldsampler", "orthogonal"):
        for n in range(1, 70):
            kept = int(mi.load_dict({"type": kind, "sample_count": n}).sample_count()) == n
            assert kept == sampler_keeps(kind, n), (kind, n)


def _stereo(sampler="auto", spp=16, scale=0.0625, water=None, ambient=0.05):
    from renderer.mitsuba_scene import MitsubaStereo
    from renderer.render_dataset import prepare
    from renderer.scene_builder import laser_to_world

    prep = prepare(plane_scene(0.85, water=water, scale=scale, spp=spp, angles=(0.0,), ambient=ambient,
                               sampler=sampler))
    stereo = MitsubaStereo(prep.scene_dict)
    stereo.set_laser_pose(laser_to_world(prep.T_W_L, prep.rig, 0.0))
    return prep, stereo


def _spy(monkeypatch, stereo):
    """Record (spp, Mitsuba sampler class) of every mi.render and every sampler render_pixels loads."""
    calls = []
    mi = stereo.mi
    real_render, real_load = mi.render, mi.load_dict

    def render(*a, **k):
        calls.append(("render", k["spp"], str(k["sensor"].sampler()).split("[")[0]))
        return real_render(*a, **k)

    def load_dict(d, *a, **k):
        out = real_load(d, *a, **k)
        if isinstance(d, dict) and "sample_count" in d and len(d) == 2:
            calls.append(("pixels", d["sample_count"], str(out).split("[")[0]))
        return out

    monkeypatch.setattr(mi, "render", render)
    monkeypatch.setattr(mi, "load_dict", load_dict)
    return calls


def test_auto_picks_the_sampler_per_render_call(monkeypatch):
    """Full frame at 16 spp: multijitter; a count it does not keep (10): independent; a pass-split
    render: equal multijitter passes; a stripe-region frame: 1-spp multijitter background and the
    region at the full 16 spp, multijitter (not 15 independent)."""
    from renderer.stripe_sampling import StripeSampling, region_plan, render_stripe_pair

    _, stereo = _stereo("auto")
    assert stereo.sampler_kind == "auto"
    calls = _spy(monkeypatch, stereo)
    stereo.render("left", 16, 1)
    stereo.render("left", 10, 1)
    px = 80 * 64
    stereo.render("left", 16, 1, max_samples_per_pass=3 * px)
    assert calls == [("render", 16, "MultijitterSampler"), ("render", 10, "IndependentSampler")] + \
        [("render", 2, "MultijitterSampler")] * 8
    del calls[:]
    assert region_plan("auto", 16, 1) == (1, 16, 0)
    assert region_plan("independent", 16, 1) == (1, 15, 1)
    assert region_plan("auto", 10, 1) == (1, 9, 1)        # 10 not kept, 9 is: blended by counts
    mask = np.zeros((64, 80), bool)
    mask[:, 35:45] = True
    render_stripe_pair(stereo, {"left": mask, "right": mask}, 16, 5, StripeSampling())
    assert calls == [("render", 1, "MultijitterSampler"), ("pixels", 16, "MultijitterSampler")]


def test_explicit_independent_keeps_the_old_estimator(monkeypatch):
    from renderer.stripe_sampling import StripeSampling, render_stripe_pair

    _, stereo = _stereo("independent")
    calls = _spy(monkeypatch, stereo)
    stereo.render("left", 16, 1)
    mask = np.zeros((64, 80), bool)
    mask[:, 35:45] = True
    render_stripe_pair(stereo, {"left": mask, "right": mask}, 16, 5, StripeSampling())
    assert calls == [("render", 16, "IndependentSampler"), ("render", 1, "IndependentSampler"),
                     ("pixels", 15, "IndependentSampler")]


def test_auto_renders_are_deterministic_for_a_seed():
    from renderer.stripe_sampling import StripeSampling, render_stripe_pair

    _, stereo = _stereo("auto")
    px = 80 * 64
    mask = np.zeros((64, 80), bool)
    mask[10:50, 30:50] = True
    a = [stereo.render("left", 16, 3), stereo.render("left", 16, 3, max_samples_per_pass=3 * px),
         render_stripe_pair(stereo, {"left": mask, "right": mask}, 16, 9, StripeSampling())["left"]]
    b = [stereo.render("left", 16, 3), stereo.render("left", 16, 3, max_samples_per_pass=3 * px),
         render_stripe_pair(stereo, {"left": mask, "right": mask}, 16, 9, StripeSampling())["left"]]
    for x, y in zip(a, b):
        assert x.tobytes() == y.tobytes()
    assert a[0].tobytes() != stereo.render("left", 16, 4).tobytes()


def _z(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float((a.mean() - b.mean()) / np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b)))


def test_stratified_renders_have_the_mean_of_a_converged_independent_render():
    """In air (the path tracer: fast to compile), ambient light plus the stripe, 80x64: per-render means
    over the stripe band and over the whole image of 8 renders per sampler at 16 spp (multijitter, auto's
    choice, also as 15 spp, a 5 x 3 grid, and through render_pixels, the stripe-region path; ldsampler)
    equal those of 8 independent renders at 256 spp within |z| < 4.5 (t with ~14 dof: p ~ 1e-3 per
    comparison). Measured z (band): multijitter 0.53, ldsampler 1.26, multijitter 15 0.77,
    render_pixels 0.20. Mitsuba's ``stratified`` fails this (48 renders: band mean +12 %, z ~ 10): see
    the next test."""
    from renderer.groundtruth import true_stripe
    from renderer.stripe_sampling import render_pixels, stripe_mask

    prep, ref = _stereo("independent")
    st = true_stripe(prep.rig, prep.T_W_L, 0.0, prep.caster)
    band = stripe_mask(st.uv_left, 80, 64, 2)
    assert 50 < band.sum() < 1500
    K = 8
    ref_imgs = [ref.render("left", 256, 1000 + k) for k in range(K)]
    lit = np.mean(ref_imgs, axis=0)[band].mean()
    assert lit > 5 * np.mean(ref_imgs, axis=0)[~band].mean()  # the band holds the stripe
    ref_band = [im[band].mean() for im in ref_imgs]
    ref_all = [im.mean() for im in ref_imgs]
    cases = {"multijitter": ("auto", 16), "ldsampler": ("ldsampler", 16), "multijitter 15": ("multijitter", 15)}
    zs = {}
    for name, (sampler, spp) in cases.items():
        _, stereo = _stereo(sampler, spp=16 if spp == 15 else spp)
        imgs = [stereo.render("left", spp, 2000 + k) for k in range(K)]
        zs[name] = (_z([im[band].mean() for im in imgs], ref_band), _z([im.mean() for im in imgs], ref_all))
    # the pixel-list path (stripe-region sampling) with multijitter at 16 spp
    _, stereo = _stereo("auto")
    v, u = np.nonzero(band)
    W = 2 * 80  # batch film: left | right
    pix = [render_pixels(stereo, v.astype(np.int64) * W + u, 16, 3000 + k) for k in range(K)]
    zs["render_pixels"] = (_z([p.mean() for p in pix], ref_band), 0.0)
    print("z (band, image):", {k: (round(a, 2), round(b, 2)) for k, (a, b) in zs.items()})
    for name, (zb, za) in zs.items():
        assert abs(zb) < 4.5 and abs(za) < 4.5, (name, zb, za)


def test_mitsubas_stratified_sampler_correlates_its_dimensions_and_auto_does_not():
    """Why ``auto`` is not ``stratified``: Mitsuba 3's stratified sampler permutes dimension d with seed
    ``s + d`` (no scrambling of the seed), so consecutive dimensions are correlated: an estimator coupling
    two dimensions (pixel position and light sample) is biased (+12 % on the stripe band of the previous
    scene). Over 16 spp x 20000 pixels, the larger |corr| of two consecutive 2D and two 1D dimensions
    is measured 0.045 for stratified (SE 0.0018), 0.004 for multijitter, 0.010 for ldsampler (not
    asserted), 0.005 for independent."""
    mi = _mitsuba()

    def corr(kind):
        s = mi.load_dict({"type": kind, "sample_count": 16})
        s.set_samples_per_wavefront(16)
        s.seed(123, 16 * 20000)
        a, b = np.array(s.next_2d())[0], np.array(s.next_2d())[0]
        c, d = np.array(s.next_1d()), np.array(s.next_1d())
        return max(abs(np.corrcoef(a, b)[0, 1]), abs(np.corrcoef(c, d)[0, 1]))

    se = 1 / np.sqrt(16 * 20000)
    assert corr("stratified") > 10 * se
    for kind in ("multijitter", "independent"):
        assert corr(kind) < 5 * se, kind
