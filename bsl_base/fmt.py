"""Number formatting for tables and reports: one helper, never ``-0.000``.

A value that rounds to zero at the printed precision is printed without a
minus sign (``+0.000`` under a ``+`` spec, ``0.000`` otherwise), so the text
does not depend on the sign of a zero, which differs between CPUs / BLAS
builds. Non-finite values print as ``nan`` / ``inf`` / ``-inf`` or as
``missing`` when given.
"""
from __future__ import annotations

import math

__all__ = ["fmt_num"]


def fmt_num(x, spec: str = ".3f", missing: str | None = None) -> str:
    """``format(x, spec)`` without a negative zero.

    Parameters
    ----------
    x : float-like (or None)
    spec : a format spec for floats (``".3f"``, ``"+.4f"``, ``".2e"``, ``"9.4f"``).
    missing : text for None and non-finite values (default: Python's ``nan``, ``inf``).

    Returns
    -------
    str : e.g. ``fmt_num(-0.0004, "+.3f") == "+0.000"``, ``fmt_num(-0.0004) == "0.000"``.
    """
    if x is None:
        return "-" if missing is None else missing
    v = float(x)
    if not math.isfinite(v):
        return format(v, spec) if missing is None else missing
    s = format(v, spec)
    if math.copysign(1.0, v) < 0 and v > -1 and float(format(v, spec.lstrip("+-")).strip().rstrip("%")) == 0.0:
        s = format(0.0, spec)  # a negative value that rounds to zero: print the positive zero
    return s
