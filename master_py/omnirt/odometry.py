"""Wheel odometry: wheel position deltas integrated into a field pose by the SE(2) exponential."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from .kinematics import ChassisSpeeds, Geometry
from .kinematics._checks import finite

__all__ = ["Pose2d", "Odometry", "WheelRates"]


@dataclass(frozen=True, slots=True)
class Pose2d:
    """Pose of the body origin in the field frame: x, y (m), theta (rad, CCW from field +x)."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.x) and math.isfinite(self.y) and math.isfinite(self.theta)):
            raise ValueError(
                f"Pose2d fields must be finite, got x={self.x!r}, y={self.y!r}, "
                f"theta={self.theta!r}"
            )


def _wrap(angle: float) -> float:
    """Angle wrapped to [-pi, pi]."""
    return math.remainder(angle, math.tau)


class Odometry:
    """Dead reckoning from wheel encoders, optionally with a gyro for the heading.

    Each ``update`` takes the wheel rotations (rad, in wheel order) since the previous update,
    turns them into a body displacement twist (dx, dy, dtheta) through the geometry's
    least-squares forward map, and composes the pose with exp(twist) on SE(2): a constant twist
    traces the exact circular arc, whatever the step size. The pose is that of the body origin,
    whatever the geometry's center_of_rotation.

    Gyro: pass ``gyro_yaw`` (rad, any offset, wrapped or not) to replace the wheel-derived
    heading. The first reading after construction/reset is aligned to the current heading
    (or to ``reset(..., gyro_yaw=...)`` if given there).
    """

    __slots__ = ("_geometry", "_n", "_x", "_y", "_theta", "_distance", "_twist", "_gyro_offset")

    def __init__(self, geometry: Geometry, pose: Pose2d | None = None) -> None:
        if geometry.center_of_rotation != (0.0, 0.0):
            geometry = geometry.with_center_of_rotation(0.0, 0.0)
        self._geometry = geometry
        self._n = len(geometry.forward_columns)
        self._x = self._y = self._theta = 0.0
        self._distance = 0.0
        self._twist: ChassisSpeeds | None = None
        self._gyro_offset: float | None = None
        self.reset(pose)

    def reset(self, pose: Pose2d | None = None, gyro_yaw: float | None = None) -> None:
        """Set the pose (default origin), zero the distance and twist; align the gyro to
        ``gyro_yaw`` if given, else to its next reading."""
        p = pose if pose is not None else Pose2d()
        self._x, self._y, self._theta = p.x, p.y, _wrap(p.theta)
        self._distance = 0.0
        self._twist = None
        self._gyro_offset = None if gyro_yaw is None else self._theta - finite("gyro_yaw", gyro_yaw)

    @property
    def pose(self) -> Pose2d:
        """Current pose of the body origin in the field frame."""
        return Pose2d(self._x, self._y, self._theta)

    @property
    def distance(self) -> float:
        """Path length travelled by the body origin since the last reset (m)."""
        return self._distance

    @property
    def twist(self) -> ChassisSpeeds | None:
        """Body twist of the last update that was given a dt (None if none was)."""
        return self._twist

    def update(
        self,
        wheel_position_deltas_rad: Sequence[float],
        gyro_yaw: float | None = None,
        dt: float | None = None,
    ) -> Pose2d:
        """Integrate one step and return the new pose.

        wheel_position_deltas_rad: each wheel's rotation (rad) since the last update.
        gyro_yaw: absolute yaw reading (rad) replacing the wheel-derived heading change.
        dt: step duration (s, > 0); when given, ``twist`` is updated to the step's mean twist.
        Raises ValueError on a wrong count or any NaN/inf; the state is then left unchanged.
        """
        deltas = wheel_position_deltas_rad
        if len(deltas) != self._n:
            raise ValueError(
                f"wheel position deltas must have {self._n} entries (one per wheel), "
                f"got {len(deltas)}"
            )
        dx, dy, dth = self._geometry.forward_raw(deltas)
        if not math.isfinite(dx + dy + dth):
            raise ValueError(f"wheel position deltas must be finite numbers, got {list(deltas)!r}")
        if dt is not None and not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite number > 0 s, got {dt!r}")
        th0 = self._theta
        if gyro_yaw is not None:
            g = finite("gyro_yaw", gyro_yaw)
            if self._gyro_offset is None:
                self._gyro_offset = _wrap(th0 + dth) - g
            dth = _wrap(g + self._gyro_offset - th0)
        # exp on SE(2): body displacement (dx, dy) swept along an arc of angle dth.
        if abs(dth) < 1e-12:
            s, c = 1.0, 0.5 * dth
        else:
            half = math.sin(0.5 * dth)
            # c = (1 - cos(dth)) / dth, written as 2 sin^2(dth/2) / dth to avoid cancellation.
            s, c = math.sin(dth) / dth, 2.0 * half * half / dth
        bx, by = s * dx - c * dy, c * dx + s * dy
        ct, st = math.cos(th0), math.sin(th0)
        self._x += ct * bx - st * by
        self._y += st * bx + ct * by
        self._theta = _wrap(th0 + dth)
        self._distance += math.hypot(dx, dy)
        if dt is not None:
            self._twist = ChassisSpeeds(dx / dt, dy / dt, dth / dt)
        return Pose2d(self._x, self._y, self._theta)

    def twist_from_rates(self, wheel_rates_rad_s: Sequence[float]) -> ChassisSpeeds:
        """Body twist (forward map) of the given wheel speeds (rad/s, in wheel order)."""
        if len(wheel_rates_rad_s) != self._n:
            raise ValueError(
                f"wheel rates must have {self._n} entries (one per wheel), got {len(wheel_rates_rad_s)}"
            )
        return ChassisSpeeds(*self._geometry.forward_raw(wheel_rates_rad_s))



class WheelRates:
    """Each wheel's speed from its own reports: displacement over the reports' own stamps.

    A control period that happens to see no new report of a wheel, or two, must not read as a
    speed of 0 or twice the speed (which is what displacement over the control period gives
    when reports and control periods beat against each other). So each wheel's speed is the
    position change between two reports divided by the difference of the stamps the slave put
    on them, and it is held until the next report with a newer stamp. A report whose sequence
    number goes backwards (a restarted slave) starts the wheel afresh at speed 0.
    """

    __slots__ = ("_rad_per_count", "_ref", "rates")

    def __init__(self, rad_per_count: Sequence[float]) -> None:
        self._rad_per_count = list(rad_per_count)
        self._ref: list[tuple[int, int, int] | None] = [None] * len(self._rad_per_count)
        self.rates = [0.0] * len(self._rad_per_count)

    def observe(self, i: int, position: int, stamp_ns: int, seq: int) -> bool:
        """Take wheel i's newest report (position in counts, the slave's stamp, its seq).
        Returns False when the report starts the wheel afresh (its seq went back: the slave
        restarted, so its position count did too)."""
        ref = self._ref[i]
        if ref is None or seq < ref[2]:
            self._ref[i] = (position, stamp_ns, seq)
            self.rates[i] = 0.0
            return ref is None
        if stamp_ns <= ref[1]:
            return True  # nothing measured since the last report: the speed holds
        self.rates[i] = (position - ref[0]) * self._rad_per_count[i] / ((stamp_ns - ref[1]) * 1e-9)
        self._ref[i] = (position, stamp_ns, seq)
        return True

    def forget(self, i: int) -> None:
        """Wheel i is lost: its speed reads 0 until its next report (whose seq still tells
        whether the slave restarted meanwhile)."""
        self.rates[i] = 0.0
