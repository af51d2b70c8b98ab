"""Slave supervision, pure: which wheels report in time, which are lost, faulted or refused config.

A wheel is lost when its WheelState has not arrived for ``wheel_lost_periods`` report periods
(master clock), or at once when its liveliness token vanishes. It is back when states arrive
again. Times are ns of the master's clock, passed in by the caller. In lockstep "arrived" is
judged by the states' own stamps, not by when they came (see ``settle``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .config import RobotConfig
from .messages import FAULT_ENCODER_STALL, FAULT_HAL, FAULT_WATCHDOG_DISABLE, WheelState

__all__ = ["WheelHealth", "Supervisor", "SERIOUS_FAULTS"]

# Lockstep: states kept per wheel until their period (a wheel reports once per period or two).
AHEAD_MAX = 8
# Faults that make a wheel unhealthy. The watchdog ramp is a transient, not a fault of the wheel.
SERIOUS_FAULTS = FAULT_WATCHDOG_DISABLE | FAULT_ENCODER_STALL | FAULT_HAL


@dataclass(slots=True)
class WheelHealth:
    number: int
    name: str
    state: WheelState | None = None
    last_rx_ns: int | None = None
    token: bool = False
    lost: bool = True  # until the first state arrives
    was_up: bool = False
    states: int = field(default=0)
    ahead: list[WheelState] = field(default_factory=list)  # lockstep: stamped at or after the period


class Supervisor:
    """Tracks every wheel; ``check`` returns the status changes as human-readable events."""

    def __init__(self, cfg: RobotConfig, lockstep: bool = False) -> None:
        """lockstep: states take effect at ``settle``, by their stamps (see there)."""
        self.wheels = [WheelHealth(w.number, w.name) for w in cfg.wheels]
        self.lockstep = lockstep
        # Lost after wheel_lost_periods of the wheel's own report period (set per board).
        self._timeout_ns = [cfg.timeouts.wheel_lost_periods * 1_000_000_000 // cfg.report_hz_of(w.number)
                            for w in cfg.wheels]

    def on_state(self, msg: WheelState, now_ns: int) -> bool:
        """Record a state; False if it names a wheel this robot does not have."""
        if not 1 <= msg.wheel <= len(self.wheels):
            return False
        w = self.wheels[msg.wheel - 1]
        if self.lockstep:
            if len(w.ahead) >= AHEAD_MAX:
                del w.ahead[0]
            w.ahead.append(msg)
        else:
            w.state = msg
            w.last_rx_ns = now_ns
        w.states += 1
        return True

    def settle(self, now_ns: int) -> None:
        """Lockstep: the period at ``now_ns`` sees, per wheel, its newest state stamped before
        ``now_ns``; later ones wait for the next period. A slave reports on the tick the master
        steps on, and whether that report beats the simulator's clock to the master is a race
        between processes: without this the trajectory would depend on the machine's load, not
        only on the inputs. For the same reason a state counts as received at its stamp, not at its
        arrival: the period at which a silent wheel is lost must not depend on how late its last
        states came. (No-op on a real clock: there every state counts on arrival.)"""
        for w in self.wheels:
            if not w.ahead:
                continue
            due = [m for m in w.ahead if m.stamp_ns < now_ns]
            if due:
                w.state = due[-1]
                w.last_rx_ns = w.state.stamp_ns
                w.ahead = [m for m in w.ahead if m.stamp_ns >= now_ns]

    def on_token(self, number: int, alive: bool) -> None:
        if 1 <= number <= len(self.wheels):
            self.wheels[number - 1].token = alive

    def check(self, now_ns: int) -> list[tuple[int, str]]:
        """Update lost flags; returns (wheel number, event) for each change: 'up' (first
        state), 'lost' or 'back'."""
        events = []
        for w, timeout in zip(self.wheels, self._timeout_ns):
            lost = w.last_rx_ns is None or now_ns - w.last_rx_ns > timeout
            if lost != w.lost:
                events.append((w.number, "lost" if lost else ("back" if w.was_up else "up")))
                w.lost = lost
                w.was_up = w.was_up or not lost
        return events

    def mark_lost(self, number: int) -> bool:
        """Liveliness said the wheel is gone: lost now, without waiting for the timeout.
        Returns True when this is a change."""
        w = self.wheels[number - 1]
        w.token = False
        w.last_rx_ns = None
        w.ahead.clear()  # lockstep: what it said before it went counts no more
        if w.lost:
            return False
        w.lost = True
        return True

    # -- masks for Status (bit n-1 for wheel n) ----------------------------------------------

    def _mask(self, pred: object) -> int:
        m = 0
        for w in self.wheels:
            if pred(w):  # type: ignore[operator]
                m |= 1 << (w.number - 1)
        return m

    def lost_mask(self) -> int:
        return self._mask(lambda w: w.lost)

    def faulted_mask(self) -> int:
        return self._mask(lambda w: w.state is not None and (w.state.faults & SERIOUS_FAULTS) != 0)

    def all_seen(self) -> bool:
        return all(w.state is not None for w in self.wheels)
