"""No stripe points past the laser fan's end (issue 23 item 7).

A synthetic stripe with a known line (Gaussian profile, sigma 1 px, 400 DN, u = 100 + 0.1 (v - 128))
that ends sharply at row 200, as the fan's edge ends the sheet; past it, rows 201-206 hold the
water's glow: a weaker (60 DN), wider (sigma 2.5 px) ridge 2.5 px off the sheet's line, as measured
on a turbid tilted-port render (docs/notes.md). Sensor-like noise: 30 DN black level, Gaussian
sigma 2 DN, integer DN. The truth is the analytic line and its end, not the extractor.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from recon.centreline import CentrelineParams, extract_centreline

H, W, END = 256, 200, 200


def _line_u(v):
    return 100.0 + 0.1 * (np.asarray(v, float) - 128.0)


def _image(seed=0, glow=True, glow_rows=6, glow_offset_px=2.5):
    v = np.arange(H, dtype=float)[:, None]
    u = np.arange(W, dtype=float)[None, :]
    img = 30.0 + np.random.default_rng(seed).normal(0.0, 2.0, (H, W))
    stripe = 400.0 * np.exp(-0.5 * (u - _line_u(v)) ** 2)
    img += np.where((v >= 20) & (v <= END), stripe, 0.0)
    if glow:
        ridge = 60.0 * np.exp(-0.5 * ((u - _line_u(v) - glow_offset_px) / 2.5) ** 2)
        img += np.where((v > END) & (v <= END + glow_rows), ridge, 0.0)
    return np.clip(np.round(img), 0, 4095).astype(np.uint16)


@pytest.mark.parametrize("method", ["gray_centroid", "steger"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_points_past_the_fan_end(method, seed):
    c = extract_centreline(_image(seed), method, axis="rows")
    v, u = c.uv[:, 1], c.uv[:, 0]
    past = v > END
    assert not past.any(), f"points past the fan's end: rows {v[past]}, off the line {u[past] - _line_u(v[past])}"
    inside = (v >= 24) & (v <= END - 4)
    assert np.count_nonzero(inside) == END - 4 - 24 + 1  # the rule costs no line of the stripe itself
    err = np.abs(u[inside] - _line_u(v[inside]))
    assert np.median(err) < 0.05 and np.max(err) < 0.5  # the last lines average along a slanted stripe


def test_without_the_rule_the_glow_is_taken_for_a_stripe():
    """The scene does exercise the rule: with it off the grey centroid reports the glow rows (Steger's
    along-line gradient test already rejects them)."""
    params = dataclasses.replace(CentrelineParams(), end_fraction=None)
    c = extract_centreline(_image(0), "gray_centroid", params=params, axis="rows")
    assert np.count_nonzero(c.uv[:, 1] > END) >= 5


def test_a_stripe_that_ends_without_glow_keeps_its_last_lines():
    c = extract_centreline(_image(0, glow=False), "gray_centroid", axis="rows")
    v = c.uv[:, 1]
    assert v.max() >= END - 1 and v.min() <= 21


def test_end_fraction_is_validated():
    with pytest.raises(ValueError, match="end_fraction"):
        CentrelineParams(end_fraction=1.5)


def test_detect_axis_is_not_fooled_by_fireflies():
    """A vertical stripe (100 DN) with two saturated Monte-Carlo fireflies on the columns the axis
    test samples but off its rows (as on a turbid 640x512 16-spp render, where it chose 'columns'
    and the extractor then found no stripe at all)."""
    from recon.centreline import detect_axis

    v = np.arange(512, dtype=float)[:, None]
    u = np.arange(640, dtype=float)[None, :]
    img = 30.0 + np.random.default_rng(0).normal(0.0, 2.0, (512, 640)) + 100.0 * np.exp(-0.5 * (u - 300.0) ** 2)
    img[[101, 333], [40, 500]] = 4095.0   # rows 1 mod 4, columns 0 mod 4
    img = np.round(img).astype(np.uint16)
    assert detect_axis(img) == "rows"
    assert len(extract_centreline(img).uv) > 500
    assert detect_axis(np.ascontiguousarray(img.T)) == "columns"
