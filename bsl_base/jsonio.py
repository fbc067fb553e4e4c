"""Strict JSON for every file the project writes (``jq``, JavaScript and most readers reject NaN).

A value that is not finite (NaN, +-inf: no estimate, a metric with no
samples, an infinite clearance) is written as ``null``; numpy scalars and
arrays become plain numbers and lists; ``json.dumps`` runs with
``allow_nan=False``, so nothing non-standard can slip through.
"""
from __future__ import annotations

import json
import math
from pathlib import Path, PurePath

import numpy as np

from bsl_base.atomic import atomic_write_bytes

__all__ = ["jsonable", "dumps_strict", "write_json_strict"]


def jsonable(obj):
    """``obj`` with non-finite floats as None, numpy values as Python ones, tuples as lists, paths as str."""
    if isinstance(obj, dict):
        return {k if isinstance(k, str) else str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, PurePath):
        return str(obj)
    return obj


def dumps_strict(obj, **kwargs) -> str:
    """``json.dumps`` of :func:`jsonable` ``(obj)`` with ``allow_nan=False`` (kwargs: indent, sort_keys, ...)."""
    return json.dumps(jsonable(obj), allow_nan=False, **kwargs)


def write_json_strict(path, obj, *, indent: int | None = None, sort_keys: bool = False,
                      newline: bool = True) -> Path:
    """Write :func:`dumps_strict` ``(obj)`` (and a final newline unless ``newline=False``) to ``path``
    atomically (:func:`bsl_base.atomic.atomic_write_bytes`); returns ``path`` as a Path."""
    path = Path(path)
    text = dumps_strict(obj, indent=indent, sort_keys=sort_keys) + ("\n" if newline else "")
    atomic_write_bytes(path, text.encode())
    return path
