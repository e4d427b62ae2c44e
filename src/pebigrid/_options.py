"""Checks of scalar options shared by every module: each returns the value as a float or
raises :class:`~pebigrid.errors.OptionError` naming the option and what it got."""

from __future__ import annotations

import math

from .errors import OptionError

__all__ = ["positive", "non_negative"]


def _number(name: str, value, wanted: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise OptionError(f"{name} must be {wanted}, got {value!r}") from None
    if not math.isfinite(v):
        raise OptionError(f"{name} must be {wanted} (finite), got {value!r}")
    return v


def positive(name: str, value) -> float:
    """``value`` as a finite float > 0."""
    v = _number(name, value, "a positive number")
    if not v > 0:
        raise OptionError(f"{name} must be a positive number, got {value!r}")
    return v


def non_negative(name: str, value) -> float:
    """``value`` as a finite float >= 0."""
    v = _number(name, value, "a number >= 0")
    if not v >= 0:
        raise OptionError(f"{name} must be a number >= 0, got {value!r}")
    return v
