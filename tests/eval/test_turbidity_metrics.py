"""Turbidity study: the single-scattering model against a numerical quadrature,
the measurements against synthetic images with known answers, the outputs (the study's runs:
tests/bsl_studies/test_turbidity.py)."""
import json
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import erf

from eval.turbidity_metrics import (SheetSetup, Water, centreline_errors, hg_phase, plane_errors, single_scatter_model,
                                    stripe_contrast, write_outputs)

SETUP = SheetSetup(galvo_m=(0.0687, 0.0, 0.05), focal_px=625.0, n_water=1.337, power_w=0.4,
                   fan_rad=math.radians(35.0), sheet_sigma_rad=7e-4, albedo=0.5)
TURBID = Water("turbid", 0.366, 1.824, 0.924)


def glow_quadrature(water: Water, z: float, delta_px: float, s: SheetSetup) -> float:
    """Single scattering along the camera ray to the plane point delta px beyond the stripe, integrated
    numerically over the ray with the sheet's Gaussian profile (no closed form across the sheet)."""
    xg, _, zg = s.galvo_m
    fw = s.n_water * s.focal_px
    p_t = np.array([xg + delta_px * z / fw, 0.0, z])
    length = float(np.linalg.norm(p_t))
    d = p_t / length
    c = np.array(s.galvo_m)
    sig = s.sheet_sigma_rad

    def integrand(t):
        x = t * d
        v = x - c
        r = float(np.linalg.norm(v))
        if v[2] <= 0:
            return 0.0
        psi = math.asin(v[0] / r)                       # angle out of the sheet plane x = x_g
        intensity = s.power_w / s.fan_rad * math.exp(-0.5 * (psi / sig) ** 2) / (math.sqrt(2 * math.pi) * sig)
        cos_theta = float(v @ -d) / r
        return (math.exp(-water.c_per_m * t) * water.scattering_per_m * float(hg_phase(cos_theta, water.hg_g))
                * intensity * math.exp(-water.c_per_m * r) / r ** 2)

    t_star = xg / d[0]
    w = sig * float(np.linalg.norm(t_star * d - c)) / d[0]  # the peak's width along t
    val, _ = quad(integrand, t_star - 12 * w, t_star + 12 * w, points=[t_star], limit=200)
    return val / s.n_water ** 2


class TestModel:
    @pytest.mark.parametrize("z, delta", [(0.85, 6.0), (0.85, 16.0), (0.5, 10.0), (2.0, 12.0)])
    def test_glow_matches_quadrature(self, z, delta):
        model = single_scatter_model(TURBID, z, SETUP, offsets_px=(int(delta), int(delta)))["glow"]
        ref = glow_quadrature(TURBID, z, delta, SETUP)
        assert ref > 0
        assert model == pytest.approx(ref, rel=0.01)

    def test_peak_beer_lambert_and_n2(self):
        z = 0.85
        pure = Water("none", 0.0, 0.0, 0.0)
        a = single_scatter_model(pure, z, SETUP)["peak"]
        b = single_scatter_model(TURBID, z, SETUP)["peak"]
        path = (z - SETUP.galvo_m[2]) + math.hypot(SETUP.galvo_m[0], z)      # laser + camera path
        assert b / a == pytest.approx(math.exp(-TURBID.c_per_m * path), rel=1e-9)
        # radiance in water, from the line irradiance, spread over the stripe's pixel profile,
        # then / n^2 through the port; the brightest pixel averaged over sub-pixel phases
        fw = SETUP.n_water * SETUP.focal_px
        r_t = z - SETUP.galvo_m[2]
        integral = SETUP.albedo / math.pi * SETUP.power_w / (SETUP.fan_rad * r_t) * fw / z
        sigma_u = SETUP.sheet_sigma_rad * r_t * fw / z
        rng = np.random.default_rng(0)
        phase = rng.uniform(-0.5, 0.5, 20000)
        k = np.arange(-3, 4)[None, :]
        share = 0.5 * (erf((k - phase[:, None] + 0.5) / (math.sqrt(2) * sigma_u))
                       - erf((k - phase[:, None] - 0.5) / (math.sqrt(2) * sigma_u)))
        expected = integral * share.max(axis=1).mean() / SETUP.n_water ** 2
        assert a == pytest.approx(expected, rel=0.01)

    def test_no_water_no_glow_and_bad_range(self):
        out = single_scatter_model(Water("none", 0.1, 0.0, 0.9), 1.0, SETUP)
        assert out["glow"] == 0.0 and out["contrast"] is None
        with pytest.raises(ValueError, match="range_m"):
            single_scatter_model(TURBID, 0.04, SETUP)

    def test_contrast_falls_with_attenuation(self):
        cs = [single_scatter_model(Water("w", 0.2 * c, 0.8 * c, 0.924), 1.0, SETUP)["contrast"]
              for c in (0.5, 1.0, 2.0, 4.0)]
        assert all(a > b for a, b in zip(cs, cs[1:]))


def synthetic(H=120, W=200, u0=100.3, glow_right=0.4, glow_left=0.1, amp=10.0, sigma=0.9):
    """A near-vertical Gaussian stripe with constant backgrounds on each side, and its truth polyline."""
    v = np.arange(H, dtype=float)
    u = u0 + 0.01 * v
    k = np.arange(W, dtype=float)[None, :]
    s = math.sqrt(2) * sigma
    stripe = amp * sigma * math.sqrt(math.pi / 2) * (erf((k + 0.5 - u[:, None]) / s) - erf((k - 0.5 - u[:, None]) / s))
    bg = np.where(k - u[:, None] >= 3, glow_right, 0.0) + np.where(u[:, None] - k >= 3, glow_left, 0.0)
    truth = np.stack([u, v], axis=1)
    return stripe + bg, stripe, truth


class TestMeasurements:
    def test_stripe_contrast_known_image(self):
        img, stripe, truth = synthetic()
        rng = np.random.default_rng(1)
        gain, black, read = 50.0, 32.0, 2.0
        dn = np.rint(black + gain * img + rng.normal(0, read, img.shape))
        out = stripe_contrast(img, dn, truth, glow_side=1, black_level_dn=black)
        peak = np.median(np.stack([stripe[np.arange(len(truth)), np.round(truth[:, 0]).astype(int) + j]
                                   for j in (-1, 0, 1)]).max(axis=0))
        assert out["peak"] == pytest.approx(peak, rel=1e-6)
        assert out["glow"] == pytest.approx(0.4, abs=1e-6) and out["other"] == pytest.approx(0.1, abs=1e-6)
        assert out["contrast"] == pytest.approx(peak / 0.4, rel=1e-6)
        # SNR: height above the median flank level over the read noise (rounding adds 1/12 DN^2)
        height = gain * (peak + 0.4 - 0.25)
        assert out["snr"] == pytest.approx(height / math.sqrt(read ** 2 + 1 / 12), rel=0.12)
        flipped = stripe_contrast(img, dn, truth, glow_side=-1, black_level_dn=black)
        assert flipped["glow"] == pytest.approx(0.1, abs=1e-6)

    def test_stripe_contrast_no_background(self):
        img, _, truth = synthetic(glow_right=0.0, glow_left=0.0, sigma=0.4)     # no tail 6 px out
        out = stripe_contrast(img, np.rint(img * 10), truth)
        assert out["contrast"] is None and out["peak"] > 0
        none = stripe_contrast(img, img, np.full((5, 2), np.nan))
        assert none["rows"] == 0 and none["peak"] is None

    def test_centreline_errors(self):
        _, _, truth = synthetic()
        pts = truth[::2].copy()                               # every 2nd row
        pts[:, 0] += np.where(np.arange(len(pts)) % 2 == 0, 0.1, -0.1)
        pts = np.vstack([pts, [[5.0, 500.0]]])                # a point below the image: ignored
        out = centreline_errors(pts, truth, 120)
        assert out["kept"] == 60 and out["kept_fraction"] == pytest.approx(0.5)
        assert out["rms_px"] == pytest.approx(0.1, rel=1e-6) and abs(out["mean_px"]) < 1e-9
        assert out["p99_px"] == pytest.approx(0.1, rel=1e-6)
        empty = centreline_errors(np.zeros((0, 2)), truth, 120)
        assert empty["rms_px"] is None and empty["kept_fraction"] == 0.0

    def test_plane_errors(self):
        rng = np.random.default_rng(2)
        xy = rng.uniform(-0.2, 0.2, (4000, 2))
        z = 1.0 - 0.3e-3 + rng.normal(0, 0.1e-3, 4000)       # 0.3 mm towards the camera, 0.1 mm noise
        out = plane_errors(np.column_stack([xy, z]), (0, 0, 1.0), (0, 0, 1.0))
        assert out["bias_mm"] == pytest.approx(0.3, abs=0.01)
        assert out["plane_rms_mm"] == pytest.approx(0.1, rel=0.05)
        assert out["rms_to_truth_mm"] == pytest.approx(math.hypot(0.3, 0.1), rel=0.05)
        assert plane_errors(np.zeros((3, 3)), (0, 0, 1), (0, 0, 1))["bias_mm"] is None


def test_flatten_needs_two_stripes_for_a_plane_rms():
    """Known answer: stripes of points 8 mm in front of the true plane z = 1 m. Two stripes (two galvo
    angles) give a plane RMS of ~0 and the 8 mm bias; one stripe alone is a curve, so its plane RMS is not
    reported (a plane turned about it would hide the error), while bias and RMS to truth still are."""
    from eval.turbidity_metrics import METHODS, flatten

    t = np.linspace(-0.2, 0.2, 50)

    def frame(x_m):
        pts = np.column_stack([x_m + 0.1 * t ** 2, t, np.full_like(t, 1.0 - 8e-3)])    # a curved stripe
        c = {k: 1.0 for k in ("peak", "glow", "other", "contrast", "snr")}
        cl = {"kept": 50, "rows_truth": 50, "rms_px": 0.1, "p99_px": 0.2, "mean_px": 0.0}
        return {"contrast": c, "contrast_far": c, **{m: {"centreline": cl, "points": pts} for m in METHODS}}

    def cell(frames):
        model = {"peak": 1.0, "glow": 1.0, "contrast": 1.0}
        return {"water": Water("clear", 0.1, 0.05, 0.9), "range_m": 1.0, "settings": {}, "frames": frames,
                "model": model, "model_far": model, "plane": (np.array([0.0, 0.0, 1.0]), (0.0, 0.0, 1.0))}

    empty = frame(0.0)
    for m in METHODS:
        empty[m]["points"] = np.zeros((0, 3))
    two, one = flatten(cell([frame(-0.05), frame(0.05)])), flatten(cell([frame(-0.05), empty]))
    for m in METHODS:
        assert two[f"{m}_plane_rms_mm"] == pytest.approx(0.0, abs=1e-6)
        assert one[f"{m}_plane_rms_mm"] is None
        for r in (one, two):
            assert r[f"{m}_bias_mm"] == pytest.approx(8.0, rel=1e-6)
            assert r[f"{m}_rms_to_truth_mm"] == pytest.approx(8.0, rel=1e-6)


def row(**kw):
    from eval.turbidity_metrics import COLUMNS

    r = {k: 1.0 for k in COLUMNS}
    r.update(water="clear", integrator="sheet_volpath", width=64, height=48, spp=4, frames=1, range_m=0.5,
             c_range=0.0755, c_per_m=0.151, contrast=100.0, model_contrast=300.0, glow=0.01, other=0.01)
    r.update(kw)
    return r


def test_write_outputs_strict(tmp_path):
    rows = [row(), row(water="turbid", range_m=1.0, c_range=2.19, c_per_m=2.19, gray_centroid_rms_px=None,
                       steger_rms_px=float("nan"), contrast=2.0, model_contrast=10.0)]
    paths = write_outputs(rows, {"width": 64, "height": 48, "spp": 4, "integrator": "sheet_volpath"}, tmp_path)
    for name in ("table.csv", "table.json", "report.md", "error_vs_attenuation.png", "contrast_vs_attenuation.png"):
        assert paths[name].stat().st_size > 0
    data = json.loads(paths["table.json"].read_text(), parse_constant=lambda c: pytest.fail(f"non-strict {c}"))
    assert data["rows"][1]["gray_centroid_rms_px"] is None and data["rows"][1]["steger_rms_px"] is None
    lines = paths["table.csv"].read_text().splitlines()
    header = lines[0].split(",")
    assert lines[2].split(",")[header.index("steger_rms_px")] == ""
    report = paths["report.md"].read_text()
    assert "| turbid | 2.19 | 1.00 |" in report and "single-scattering" in report
    assert paths["error_vs_attenuation.png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_extend_band_continues_the_edge_radiance():
    """The cropped film's surround holds each row's median of the band's outer columns (no step at
    the band's edge), the band itself is unchanged; a band at the film's edge has no surround there."""
    from renderer.turbidity_cells import extend_band

    rng = np.random.default_rng(0)
    band = rng.uniform(1.0, 2.0, (4, 20)).astype(np.float32)
    full = extend_band(band, 5, 40, edge_px=8)
    assert full.shape == (4, 40) and full.dtype == np.float32
    np.testing.assert_array_equal(full[:, 5:25], band)
    np.testing.assert_allclose(full[:, :5], np.repeat(np.median(band[:, :8], axis=1, keepdims=True), 5, axis=1))
    np.testing.assert_allclose(full[:, 25:], np.repeat(np.median(band[:, -8:], axis=1, keepdims=True), 15, axis=1))
    np.testing.assert_array_equal(extend_band(band, 0, 20), band)
