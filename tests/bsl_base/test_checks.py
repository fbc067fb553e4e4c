"""bsl_base.checks: the positive/finite and increasing-times predicates every stage uses."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bsl_base.checks import is_positive_finite, require_positive_finite, strictly_increasing


def test_is_positive_finite():
    for ok in (1, 0.5, 1e-300, np.float64(2.0), np.float32(3.0), np.int64(4)):
        assert is_positive_finite(ok), ok
    for bad in (0, -1, 0.0, -0.0, math.nan, math.inf, -math.inf, True, False, None, "1.0", [1.0], np.array([1.0])):
        assert not is_positive_finite(bad), bad


def test_require_positive_finite_names_the_first_bad_field():
    require_positive_finite(ValueError, (("a", 1.0), ("b", 2)))
    with pytest.raises(KeyError, match=r"b: expected a finite value > 0, got nan"):
        require_positive_finite(KeyError, (("a", 1.0), ("b", math.nan), ("c", -1)))
    with pytest.raises(ValueError, match=r"^c: expected > 0 m, got 'x'$"):
        require_positive_finite(ValueError, (("c", "x"),), "> 0 m")


def test_strictly_increasing():
    assert strictly_increasing([0.0, 1.0, 1.5]) and strictly_increasing([3.0]) and strictly_increasing([])
    for bad in ([0.0, 0.0], [1.0, 0.5], [0.0, math.nan, 2.0], [0.0, math.inf], [math.nan]):
        assert not strictly_increasing(bad), bad
