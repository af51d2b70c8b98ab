"""ChassisLimiter: acceleration (and optional jerk) limiting of a commanded body twist."""

from __future__ import annotations

import math

from ._chassis import ChassisSpeeds
from ._checks import positive

__all__ = ["ChassisLimiter"]

_Vec = tuple[float, float]


def _step_channel(
    v: _Vec, a: _Vec, target: _Vec, dt: float, amax: float, jmax: float | None
) -> tuple[_Vec, _Vec]:
    """Move velocity ``v`` toward ``target`` for ``dt`` seconds with |accel| <= amax and, if
    ``jmax`` is given, |d accel| <= jmax*dt per step. Returns (new velocity, acceleration used).

    The velocity change is limited as a vector, so it moves along the straight segment toward
    the target: a translation keeps its direction of travel instead of bending toward an axis.
    """
    ex, ey = target[0] - v[0], target[1] - v[1]
    d = math.hypot(ex, ey)
    if jmax is None:
        if d <= amax * dt:
            return target, (ex / dt, ey / dt)
        k = amax / d
        return (v[0] + ex * k * dt, v[1] + ey * k * dt), (ex * k, ey * k)
    # Wanted accel along the error: as large as allowed, but no larger than what can still be
    # ramped back to zero (at jmax, in whole steps) before the error is used up, nor than what
    # closes the error in this very step.
    # a^2/(2 jmax) + a*dt/2 = d solved for a, written without the cancellation of sqrt(.) - h.
    h = 0.5 * jmax * dt
    q = 2.0 * jmax * d
    m = min(amax, d / dt, q / (math.sqrt(h * h + q) + h))
    if d > 0.0:
        dx, dy = ex / d * m - a[0], ey / d * m - a[1]
    else:
        dx, dy = -a[0], -a[1]
    dn = math.hypot(dx, dy)
    lim = jmax * dt
    if dn > lim:
        dx, dy = dx * (lim / dn), dy * (lim / dn)
    elif m * dt >= d:
        # The wanted accel closes the error this step and is reachable: land exactly.
        return target, (ex / dt, ey / dt)
    ax, ay = a[0] + dx, a[1] + dy
    return (v[0] + ax * dt, v[1] + ay * dt), (ax, ay)


class ChassisLimiter:
    """Rate limiter for body twists: translation acceleration as a vector (m/s^2), angular
    acceleration separately (rad/s^2), optional jerk limits (m/s^3, rad/s^3).

    ``step(target, dt)`` returns the next twist to command. Its change from the previous output
    never exceeds the limits, and the translation moves straight toward the target velocity
    (so starting from rest it keeps the commanded direction of travel).
    """

    __slots__ = ("_amax", "_alpha", "_jerk", "_ajerk", "_v", "_a", "_w", "_aw")

    def __init__(
        self,
        max_accel: float,
        max_alpha: float,
        max_jerk: float | None = None,
        max_alpha_jerk: float | None = None,
        initial: ChassisSpeeds | None = None,
    ) -> None:
        self._amax = positive("max_accel", max_accel)
        self._alpha = positive("max_alpha", max_alpha)
        self._jerk = None if max_jerk is None else positive("max_jerk", max_jerk)
        self._ajerk = None if max_alpha_jerk is None else positive("max_alpha_jerk", max_alpha_jerk)
        self._v: _Vec = (0.0, 0.0)
        self._a: _Vec = (0.0, 0.0)
        self._w: _Vec = (0.0, 0.0)
        self._aw: _Vec = (0.0, 0.0)
        self.reset(initial if initial is not None else ChassisSpeeds())

    def reset(self, current: ChassisSpeeds | None = None) -> None:
        """Forget the history: the base is at ``current`` (default rest) with zero acceleration."""
        c = current if current is not None else ChassisSpeeds()
        self._v = (c.vx, c.vy)
        self._w = (c.omega, 0.0)
        self._a = (0.0, 0.0)
        self._aw = (0.0, 0.0)

    @property
    def current(self) -> ChassisSpeeds:
        """The last twist returned by ``step`` (or set by ``reset``)."""
        return ChassisSpeeds(self._v[0], self._v[1], self._w[0])

    @property
    def acceleration(self) -> tuple[float, float, float]:
        """Acceleration applied in the last step: (ax m/s^2, ay m/s^2, alpha rad/s^2)."""
        return (self._a[0], self._a[1], self._aw[0])

    def step(self, target: ChassisSpeeds, dt: float) -> ChassisSpeeds:
        """Advance ``dt`` seconds (finite, >= 0) toward ``target``; returns the limited twist."""
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"dt must be a finite number >= 0 s, got {dt!r}")
        if dt == 0.0:
            return self.current
        self._v, self._a = _step_channel(
            self._v, self._a, (target.vx, target.vy), dt, self._amax, self._jerk
        )
        self._w, self._aw = _step_channel(
            self._w, self._aw, (target.omega, 0.0), dt, self._alpha, self._ajerk
        )
        return ChassisSpeeds(self._v[0], self._v[1], self._w[0])


