"""Entity paths of the monitor's recording: one place, shared by the logger and the blueprint."""

from __future__ import annotations

__all__ = [
    "TIMELINE",
    "TOP",
    "top_robot",
    "top_trail",
    "TOP_CMD",
    "TOP_PATH",
    "wheel_speed",
    "wheel_master_setpoint",
    "wheel_duty",
    "CHASSIS",
    "chassis",
    "LOOP_TIMING",
    "LOOP_OVERRUNS",
    "RATES",
    "MONITOR",
    "LOG",
    "LOG_STATUS",
    "log_wheel",
]

TIMELINE = "robot_time"  # duration timeline: stamp_ns of each message (robot clock; sim time in lockstep)

TOP = "top"
TOP_CMD = "top/cmd"
TOP_PATH = "top/path"

CHASSIS = "chassis"
LOOP_TIMING = "loop/timing"
LOOP_OVERRUNS = "loop/counters"
RATES = "rates"
MONITOR = "monitor"
LOG = "log"
LOG_STATUS = "log/status"


def top_robot(source: str) -> str:
    """Transform3D to the pose (source "odom" or "truth"); children ``footprint`` and ``wheels``
    are static drawings in the body frame."""
    return f"{TOP}/{source}/robot"


def top_trail(source: str) -> str:
    """Trail segments live under this path: ``.../seg<k>`` closed ones, ``.../head`` the growing one."""
    return f"{TOP}/{source}/trail"


def wheel_speed(n: int) -> str:
    """Three series from WheelState: setpoint, target (after slew), measured; rad/s."""
    return f"wheels/{n}/speed/state"


def wheel_master_setpoint(n: int) -> str:
    """The master's WheelSetpoint.omega as sent, rad/s (same view as wheel_speed)."""
    return f"wheels/{n}/speed/master"


def wheel_duty(n: int) -> str:
    """Two series: duty and PID integrator, both in duty units."""
    return f"wheels/{n}/duty"


def chassis(component: str, source: str) -> str:
    """component: vx, vy or omega; source: cmd, odom or truth. Body frame."""
    return f"{CHASSIS}/{component}/{source}"


def log_wheel(n: int) -> str:
    return f"{LOG}/wheel{n}"
