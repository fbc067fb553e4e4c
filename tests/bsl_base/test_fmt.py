"""bsl_base.fmt.fmt_num: the printed value parses back to the rounded number, and a zero has no minus sign."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bsl_base.fmt import fmt_num


@pytest.mark.parametrize("spec", [".3f", "+.3f", ".4f", "+.5f", "9.4f", ".2e", "+.2e", ".0f"])
def test_values_round_trip_and_zero_has_no_minus(spec):
    rng = np.random.default_rng(0)
    values = np.concatenate([rng.normal(0, 1e-3, 200), rng.normal(0, 10, 200), [-0.0, 0.0, -1e-12, 1e-12]])
    for v in values:
        s = fmt_num(v, spec)
        assert math.isclose(float(s), float(format(v, spec)), abs_tol=0.0)  # same number as Python prints
        if float(s) == 0.0:
            assert "-" not in s.split("e")[0], (v, spec, s)
            assert s.strip().startswith("+") == ("+" in spec)
        else:
            assert s == format(v, spec)
        if spec[0].isdigit():
            assert len(s) == len(format(v, spec))  # width kept


def test_negative_zero_cases_and_missing():
    assert fmt_num(-0.0004, "+.3f") == "+0.000"
    assert fmt_num(-0.0004) == "0.000"
    assert fmt_num(-0.0, "+.2e") == "+0.00e+00"
    assert fmt_num(-0.0006) == "-0.001"
    assert fmt_num(float("nan")) == "nan" and fmt_num(float("nan"), missing="-") == "-"
    assert fmt_num(None) == "-" and fmt_num(float("-inf"), ".1f") == "-inf"
