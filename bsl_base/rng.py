"""Seeds: every stochastic function takes an int seed or a numpy Generator."""
from __future__ import annotations

from numbers import Integral

import numpy as np


def as_generator(seed) -> np.random.Generator:
    """``seed`` as a numpy Generator (an int seeds a new one; a Generator is used as is)."""
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, Integral) and not isinstance(seed, bool):
        return np.random.default_rng(int(seed))
    raise TypeError(f"seed: expected an int or a numpy Generator, got {type(seed).__name__}")
