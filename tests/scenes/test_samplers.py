"""render.sampler: which Mitsuba sampler a render call of n spp uses (scenes.samplers), and the schema's errors.

That these rules are Mitsuba's own rounding is checked against the plugins in
tests/renderer/test_samplers_render.py."""
from __future__ import annotations

import pytest

from scenes.samplers import AUTO_SAMPLER, SAMPLERS, sampler_for, sampler_keeps, split_passes
from scenes.schema import RenderSpec


def test_auto_is_the_default_and_resolves_to_a_stratified_sampler_where_it_keeps_the_count():
    assert RenderSpec().sampler == "auto"
    assert AUTO_SAMPLER in SAMPLERS and AUTO_SAMPLER not in ("auto", "independent")
    assert AUTO_SAMPLER == "multijitter"
    for n in (1, 2, 3, 4, 6, 8, 9, 12, 15, 16, 20, 64, 4096, 65536):
        assert sampler_for("auto", n) == "multijitter", n
    for n in (5, 7, 10, 11, 13, 14, 17, 65533):
        assert sampler_for("auto", n) == "independent", n
    # a stripe-region render at 16 spp: background 1 and region 15 (= 16 - 1) both keep multijitter
    assert sampler_for("auto", 1) == sampler_for("auto", 15) == "multijitter"


def test_explicit_samplers_fall_back_to_independent_on_counts_they_would_round():
    assert [n for n in range(1, 70) if sampler_keeps("stratified", n)] == [k * k for k in range(1, 9)]
    assert [n for n in range(1, 300) if sampler_keeps("ldsampler", n)] == [4, 16, 64, 256]
    assert [n for n in range(1, 130) if sampler_keeps("orthogonal", n)] == [4, 9, 25, 49, 121]
    assert sampler_for("stratified", 15) == "independent" and sampler_for("stratified", 16) == "stratified"
    assert sampler_for("ldsampler", 1) == "independent"
    assert sampler_for("independent", 16) == "independent"
    with pytest.raises(ValueError, match="unknown sampler 'sobol'"):
        sampler_keeps("sobol", 4)


def test_pass_splits_keep_the_sampler_with_equal_passes():
    # fits: one pass
    assert split_passes("auto", 16, 100) == [(16, "multijitter")]
    # 65536 spp at <= 13107 spp per pass: 16 passes of 4096 (a power of 4 splits into powers of 4)
    assert split_passes("auto", 65536, 13107) == [(4096, "multijitter")] * 16
    assert split_passes("stratified", 65536, 13107) == [(4096, "stratified")] * 16
    assert split_passes("ldsampler", 1024, 300) == [(256, "ldsampler")] * 4
    # 16 spp at 3 per pass: 8 passes of 2 (multijitter keeps 2), stratified: 16 passes of 1
    assert split_passes("auto", 16, 3) == [(2, "multijitter")] * 8
    assert split_passes("stratified", 16, 3) == [(1, "stratified")] * 16
    # a count auto does not keep: independent passes as equal as possible (the old split)
    assert split_passes("auto", 10, 3) == [(3, "independent"), (3, "independent"), (2, "independent"),
                                           (2, "independent")]
    assert split_passes("independent", 16, 3) == [(3, "independent")] * 4 + [(2, "independent")] * 2
    for req, spp, cap in (("auto", 4097, 1000), ("stratified", 9801, 6553), ("orthogonal", 49, 10)):
        p = split_passes(req, spp, cap)
        assert sum(n for n, _ in p) == spp and all(n <= cap for n, _ in p)
        assert all(sampler_keeps(k, n) for n, k in p)


@pytest.mark.parametrize("sampler, spp, expected", [
    ("stratified", 15, "sampler 'stratified' needs spp a square (1, 4, 9, 16, 25, ...), got spp 15 (or use sampler 'auto')"),
    ("ldsampler", 9, "sampler 'ldsampler' needs spp a power of 4 (4, 16, 64, 256, ...), got spp 9"),
    ("orthogonal", 16, "sampler 'orthogonal' needs spp the square of a prime (4, 9, 25, 49, 121, ...), got spp 16"),
    ("multijitter", 10, "sampler 'multijitter' needs spp = a x b with b = floor(sqrt(spp))"),
])
def test_schema_rejects_a_count_the_sampler_would_round_in_one_line(sampler, spp, expected):
    from pydantic import ValidationError

    with pytest.raises(ValidationError) as e:
        RenderSpec(sampler=sampler, spp=spp)
    msg = e.value.errors()[0]["msg"]
    assert expected in msg and "\n" not in msg, msg
    RenderSpec(sampler="auto", spp=spp)  # auto takes any count


def test_scene_file_with_an_unknown_sampler_names_the_key(tmp_path):
    from scenes.loader import load_scene
    from tests.renderer.scenes_for_tests import PLANE

    import yaml

    raw = yaml.safe_load(PLANE.read_text())
    raw.setdefault("render", {})["sampler"] = "sobol"
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(Exception) as e:
        load_scene(p)
    msg = str(e.value)
    assert "render.sampler" in msg and "auto" in msg and len(msg.strip().splitlines()) == 1, msg
