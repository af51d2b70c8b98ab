"""The master's control step, pure: newest command -> watchdog -> limits -> mixing -> wheel speeds.

No Zenoh and no clock here: the caller passes times (ns of the master's clock) and the heading,
so the same code runs at 100 Hz on hardware and in lockstep with the simulator, and is tested
without processes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

from .config import RobotConfig
from .kinematics import (
    ChassisLimiter,
    ChassisSpeeds,
    DesaturatePolicy,
    Geometry,
    WheelGeometry,
    desaturate_chassis,
    field_to_body,
    polar_to_chassis,
)
from .messages import TWIST_FRAME_FIELD, Polar, Twist

__all__ = ["SOURCE_NONE", "SOURCE_TWIST", "SOURCE_POLAR", "geometry_from_config", "ControlCore"]

SOURCE_NONE = 0
SOURCE_TWIST = 1
SOURCE_POLAR = 2


def geometry_from_config(cfg: RobotConfig) -> Geometry:
    """The kinematic model of the robot config's wheels, in wheel-number order."""
    wheels = [WheelGeometry(w.x, w.y, math.radians(w.drive_deg), w.radius, math.radians(w.roller_deg))
              for w in cfg.wheels]
    return Geometry(wheels, cfg.center_of_rotation)


@dataclass(frozen=True, slots=True)
class _Command:
    chassis: ChassisSpeeds
    field_frame: bool
    source: int
    received_ns: int


class ControlCore:
    """Turns commands into wheel setpoints (rad/s), one ``step`` per control period.

    Policy at the command door: a translation faster than ``limits.max_speed`` is scaled down to
    it (direction kept) and |omega| is clamped to ``limits.max_omega``, the way a full joystick
    deflection should behave; NaN/inf never get here (the decoder rejects them).
    The command watchdog: a command older than ``timeouts.cmd_watchdog_ms`` counts as zero, and
    the acceleration limiter brings the base to a stop.
    """

    def __init__(self, cfg: RobotConfig, geometry: Geometry | None = None) -> None:
        self._cfg = cfg
        self.geometry = geometry if geometry is not None else geometry_from_config(cfg)
        lim = cfg.limits
        self._limiter = ChassisLimiter(lim.max_accel, lim.max_alpha, lim.max_jerk or None)
        self._wheel_limits = tuple(w.max_speed for w in cfg.wheels)
        self._watchdog_ns = cfg.timeouts.cmd_watchdog_ms * 1_000_000
        # Lever arm of the seed's V_theta: the mean wheel distance from the centre (m).
        self._lever = sum(math.hypot(w.x, w.y) for w in cfg.wheels) / len(cfg.wheels)
        self._cmd: _Command | None = None
        self._fresh_after_ns: int | None = None
        self._last_step_ns: int | None = None
        self.output = ChassisSpeeds()
        self.target = ChassisSpeeds()

    # -- commands -----------------------------------------------------------------------------

    def _clamp(self, c: ChassisSpeeds) -> ChassisSpeeds:
        lim = self._cfg.limits
        speed = math.hypot(c.vx, c.vy)
        k = lim.max_speed / speed if speed > lim.max_speed else 1.0
        w = max(-lim.max_omega, min(lim.max_omega, c.omega))
        return ChassisSpeeds(c.vx * k, c.vy * k, w)

    def command_twist(self, msg: Twist, now_ns: int) -> None:
        """Take a cmd/twist (body or field frame) received at ``now_ns``."""
        chassis = self._clamp(ChassisSpeeds(msg.vx, msg.vy, msg.omega))
        self._cmd = _Command(chassis, msg.frame == TWIST_FRAME_FIELD, SOURCE_TWIST, now_ns)

    def command_polar(self, msg: Polar, now_ns: int) -> None:
        """Take a seed-style cmd/polar. Raises ValueError (and keeps the previous command) when
        v_d or v_theta is outside [-full_scale, full_scale] or full_scale <= 0.
        Full scale means limits.max_speed for V_d, and for V_theta the rim speed max_speed at the
        wheels' lever arm (the seed's V_theta is in the same units as V_d)."""
        max_omega = min(self._cfg.limits.max_omega, self._cfg.limits.max_speed / self._lever)
        chassis = polar_to_chassis(msg.theta_deg, msg.v_d, msg.v_theta, msg.full_scale,
                                   self._cfg.limits.max_speed, max_omega)
        self._cmd = _Command(self._clamp(chassis), False, SOURCE_POLAR, now_ns)

    def require_fresh_command(self, now_ns: int) -> None:
        """Ignore every command received up to ``now_ns`` (after a wheel was lost, the robot
        resumes only on a command sent after it is back)."""
        self._fresh_after_ns = now_ns

    def source(self, now_ns: int) -> int:
        """SOURCE_* of the command in force, SOURCE_NONE when there is none or it is stale."""
        c = self._live(now_ns)
        return c.source if c is not None else SOURCE_NONE

    def cmd_age_ms(self, now_ns: int) -> float:
        """Age of the newest command (ms), -1 when none was ever received."""
        return -1.0 if self._cmd is None else (now_ns - self._cmd.received_ns) / 1e6

    def _live(self, now_ns: int) -> _Command | None:
        c = self._cmd
        if c is None or now_ns - c.received_ns > self._watchdog_ns:
            return None
        if self._fresh_after_ns is not None and c.received_ns <= self._fresh_after_ns:
            return None
        return c

    # -- the step -----------------------------------------------------------------------------

    def step(self, now_ns: int, heading: float, hold: bool = False) -> tuple[float, ...]:
        """One control period: wheel speeds (rad/s, wheel order) within every wheel's limit.

        heading: odometry heading (rad) for field-frame commands. hold: stop now (a wheel is
        lost and the policy is stop_all) — the limiter is reset to rest, so nothing ramps."""
        dt = 0.0 if self._last_step_ns is None else max(0.0, (now_ns - self._last_step_ns) / 1e9)
        self._last_step_ns = now_ns
        if hold:
            self._limiter.reset()
            self.target = self.output = ChassisSpeeds()
            return (0.0,) * len(self._wheel_limits)
        c = self._live(now_ns)
        if c is None:
            target = ChassisSpeeds()
        elif c.field_frame:
            target = field_to_body(c.chassis, heading)
        else:
            target = c.chassis
        self.target = target
        limited = self._limiter.step(target, dt)
        policy = cast(DesaturatePolicy, self._cfg.limits.desaturation)
        wheels = desaturate_chassis(self.geometry, limited, self._wheel_limits, policy)
        achieved = self.geometry.to_chassis_speeds(wheels)
        if abs(achieved.vx - limited.vx) + abs(achieved.vy - limited.vy) + abs(achieved.omega - limited.omega) > 1e-9:
            # Desaturation cut the twist: the limiter continues from what the wheels can do.
            self._limiter.reset(achieved)
        self.output = achieved
        return wheels
