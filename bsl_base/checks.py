"""Input checks every stage repeats: a finite number > 0, finite strictly increasing times.

The predicates answer True / False; the caller raises its own error type with
its own message (``require_positive_finite`` raises for a group of named
fields with one message shape).
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Iterable

import numpy as np

__all__ = ["is_positive_finite", "require_positive_finite", "strictly_increasing"]


def is_positive_finite(v) -> bool:
    """True if ``v`` is a real number (int, float or numpy scalar; not a bool), finite and > 0."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def require_positive_finite(error: type[Exception], fields: Iterable[tuple[str, object]],
                            expected: str = "a finite value > 0") -> None:
    """Raise ``error(f"{name}: expected {expected}, got {value!r}")`` for the first ``(name, value)`` of
    ``fields`` that is not :func:`is_positive_finite`."""
    for name, v in fields:
        if not is_positive_finite(v):
            raise error(f"{name}: expected {expected}, got {v!r}")


def strictly_increasing(t) -> bool:
    """True if every value of the 1-D array ``t`` is finite and each is larger than the one before."""
    t = np.asarray(t)
    return bool(np.all(np.isfinite(t)) and not np.any(np.diff(t) <= 0))
