"""The bench's helpers (tests/benchmarks/bench_turbid): equal-noise spp on noise ladders with a
known power law, and the cost per sample from frames rendered side by side."""
import numpy as np
import pytest

from tests.benchmarks.bench_turbid import cost_per_sample, equal_noise_spp


@pytest.mark.parametrize("slope", [0.5, 0.28, 1.0])
def test_interpolates_a_power_law_exactly_between_bracketing_runs(slope):
    ladder = [(n, 0.5 * n ** -slope) for n in (16, 64, 256, 1024)]
    target = 0.5 * 300.0 ** -slope
    spp, how = equal_noise_spp(ladder, target)
    assert spp == pytest.approx(300.0, rel=1e-9)
    assert how == "interpolated between 256 and 1024 spp"


def test_beyond_the_ladder_extrapolates_as_inverse_sqrt():
    spp, how = equal_noise_spp([(64, 0.091), (256, 0.062)], 0.031)
    assert spp == pytest.approx(1024.0)
    assert how.startswith("extrapolated from 256 spp as 1/sqrt(spp)")


def test_volpath_already_as_good_and_no_figure():
    spp, _ = equal_noise_spp([(64, 0.04)], 0.08)
    assert spp == pytest.approx(16.0)
    assert np.isnan(equal_noise_spp([(64, float("nan"))], 0.05)[0])


def test_cost_per_sample_pairs_frames_rendered_side_by_side():
    # the machine slows by 3x for the second pair: each pair's ratio is still 1.5x per sample
    med, lo, hi = cost_per_sample([1.5, 4.5, 1.5], 16, [4.0, 12.0, 4.0], 64)
    assert (med, lo, hi) == pytest.approx((1.5, 1.5, 1.5))
    med, lo, hi = cost_per_sample([1.0, 2.0, 3.0], 16, [1.0, 1.0, 1.0], 16)
    assert (med, lo, hi) == pytest.approx((2.0, 1.0, 3.0))


def test_far_extrapolation_is_flagged():
    _, near = equal_noise_spp([(64, 0.091), (256, 0.062)], 0.057)
    _, far = equal_noise_spp([(16, 0.45)], 0.057)
    assert "not a measurement" not in near
    assert "not a measurement" in far
