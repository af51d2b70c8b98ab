"""Input checks shared by the kinematics modules: finite numbers, positive limits."""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["finite", "positive", "non_negative", "finite_vector", "limits_vector"]


def finite(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise ValueError naming ``name`` if it is NaN/inf."""
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return v


def positive(name: str, value: float) -> float:
    """Return ``value`` as a float if it is finite and > 0, else raise ValueError."""
    v = finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return v


def non_negative(name: str, value: float) -> float:
    """Return ``value`` as a float if it is finite and >= 0, else raise ValueError."""
    v = finite(name, value)
    if v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def finite_vector(name: str, values: Sequence[float], n: int) -> None:
    """Raise ValueError unless ``values`` holds exactly ``n`` finite numbers."""
    if len(values) != n:
        raise ValueError(f"{name} must have {n} entries (one per wheel), got {len(values)}")
    # One pass: NaN and inf both make the sum non-finite (inf - inf is NaN). Only a sum that
    # overflows past 1.8e308 is refused spuriously, and such values are out of range anyway.
    if not math.isfinite(sum(values)):
        bad = [i for i, v in enumerate(values) if not math.isfinite(v)]
        where = f"entries {bad}" if bad else "values too large (sum overflows)"
        raise ValueError(f"{name} must be finite numbers: {where} in {list(values)!r}")


def limits_vector(limits: float | Sequence[float], n: int) -> tuple[float, ...]:
    """A scalar limit expanded to ``n`` wheels, or a per-wheel one checked; each finite, > 0."""
    if isinstance(limits, (int, float)):
        lim = positive("wheel speed limit", limits)
        return (lim,) * n
    if len(limits) != n:
        raise ValueError(
            f"wheel speed limits must have {n} entries (one per wheel), got {len(limits)}"
        )
    return tuple(positive(f"wheel speed limit [{i}]", v) for i, v in enumerate(limits))
