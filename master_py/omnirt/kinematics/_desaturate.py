"""Desaturation: wheel speeds brought within their limits by uniform scaling, never clamping."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

from ._chassis import ChassisSpeeds
from ._checks import finite_vector, limits_vector
from ._geometry import Geometry

__all__ = ["desaturate", "desaturate_chassis", "DesaturatePolicy", "DESATURATE_POLICIES"]

DesaturatePolicy = Literal["keep_direction", "keep_rotation", "keep_translation"]
DESATURATE_POLICIES: tuple[DesaturatePolicy, ...] = (
    "keep_direction",
    "keep_rotation",
    "keep_translation",
)

# Scaled results land this far (relative) inside the limit so rounding can never push a wheel
# over it. 1e-12 of a wheel speed is physically nothing.
_MARGIN = 1.0 - 1e-12


def desaturate(
    wheel_speeds: Sequence[float],
    limits: float | Sequence[float],
    policy: DesaturatePolicy = "keep_direction",
    *,
    geometry: Geometry | None = None,
) -> tuple[float, ...]:
    """Scale wheel speeds (rad/s) so none exceeds its limit (rad/s, scalar or per wheel).

    "keep_direction": if any |w_i| > limit_i, all wheels are scaled by the same factor, so the
    body twist keeps its direction (translation and rotation shrink together); otherwise the
    speeds are returned unchanged. "keep_rotation" / "keep_translation" split the twist and need
    ``geometry`` (see desaturate_chassis). Raises ValueError on NaN/inf, wrong length, limits
    <= 0, or an unknown policy. Never returns NaN.
    """
    n = len(wheel_speeds)
    finite_vector("wheel speeds", wheel_speeds, n)
    lims = limits_vector(limits, n)
    if policy == "keep_direction":
        return _scale_into(tuple(wheel_speeds), lims)
    if policy in ("keep_rotation", "keep_translation"):
        if geometry is None:
            raise ValueError(f"desaturate policy {policy!r} needs the geometry (geometry=...)")
        if geometry.wheel_count != n:
            raise ValueError(
                f"geometry has {geometry.wheel_count} wheels but {n} wheel speeds were given"
            )
        return desaturate_chassis(geometry, geometry.to_chassis_speeds(wheel_speeds), lims, policy)
    raise ValueError(f"unknown desaturate policy {policy!r}; use one of {DESATURATE_POLICIES}")


def desaturate_chassis(
    geometry: Geometry,
    chassis: ChassisSpeeds,
    limits: float | Sequence[float],
    policy: DesaturatePolicy = "keep_direction",
) -> tuple[float, ...]:
    """Inverse map then desaturation in one call: body twist -> wheel speeds (rad/s) within limits.

    "keep_direction": uniform scaling of the whole twist (as ``desaturate``).
    "keep_rotation": omega first (scaled down only if it alone saturates a wheel), then the
    largest fraction k in [0, 1] of the translation that still fits; the translation keeps its
    direction. "keep_translation": the same with the roles swapped.
    """
    rows = geometry.inverse_rows
    n = len(rows)
    if isinstance(limits, float) and limits > 0.0 and limits < float("inf"):
        lims: tuple[float, ...] = (limits,) * n
    else:
        lims = limits_vector(limits, n)
    vx, vy, w = chassis.vx, chassis.vy, chassis.omega
    if policy == "keep_direction":
        return _scale_into(tuple([a * vx + b * vy + c * w for a, b, c in rows]), lims)
    if policy == "keep_rotation":
        first = tuple([c * w for _, _, c in rows])
        second = tuple([a * vx + b * vy for a, b, _ in rows])
    elif policy == "keep_translation":
        first = tuple([a * vx + b * vy for a, b, _ in rows])
        second = tuple([c * w for _, _, c in rows])
    else:
        raise ValueError(f"unknown desaturate policy {policy!r}; use one of {DESATURATE_POLICIES}")
    first = _scale_into(first, lims)
    k = 1.0
    for f, s, lim in zip(first, second, lims):
        # Largest k with |f + k*s| <= lim, given |f| <= lim already.
        if s > 0.0:
            k = min(k, (lim - f) / s)
        elif s < 0.0:
            k = min(k, (lim + f) / -s)
    if k >= 1.0:
        return tuple([f + s for f, s in zip(first, second)])
    k = max(0.0, k) * _MARGIN
    # A last uniform pass absorbs the rounding of f + k*s (it moves nothing by more than 1e-12).
    return _scale_into(tuple([f + k * s for f, s in zip(first, second)]), lims)


def _scale_into(speeds: tuple[float, ...], lims: tuple[float, ...]) -> tuple[float, ...]:
    """Uniformly scale ``speeds`` into ``lims`` if any exceeds its limit, else return them."""
    worst = 0.0
    for s, lim in zip(speeds, lims):
        r = abs(s) / lim
        if r > worst:
            worst = r
    if worst <= 1.0:
        return speeds
    k = _MARGIN / worst
    return tuple([s * k for s in speeds])
