"""The run's time grid as the checks see it: whole numbers of communication steps."""

from __future__ import annotations

import math

__all__ = ["whole_steps", "GRID_TOL"]

GRID_TOL = 1e-9
"""Relative tolerance of a whole number of steps."""


def whole_steps(span: float, step: float) -> int | None:
    """``span / step`` when it is a whole number (within 1e-9 relative), else None
    (also when the ratio is not finite: a step too small for the span)."""
    try:
        ratio = span / step
    except (ZeroDivisionError, OverflowError):
        return None
    if not math.isfinite(ratio):
        return None
    count = round(ratio)
    return count if abs(ratio - count) <= GRID_TOL * max(1.0, abs(ratio)) else None
