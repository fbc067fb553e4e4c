"""Errors of the calibration stage."""
from __future__ import annotations

from bsl_base.errors import BslError


class CalibrationError(BslError):
    """Calibration input is unusable or the problem is degenerate (one line: what to fix)."""
