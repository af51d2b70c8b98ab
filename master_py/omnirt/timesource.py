"""Where a process takes its time from: its own monotonic clock, or the simulator's ``clock``.

In lockstep the simulator publishes a Clock every tick and the master's periods are counted in
sim time: a slow machine runs slower, never differently (DESIGN.md, Clocks).
"""

from __future__ import annotations

import threading
import time
from typing import Protocol

import zenoh

from .messages import Clock, DecodeError

__all__ = ["TimeSource", "MonotonicTime", "SimTime"]


class TimeSource(Protocol):
    def now_ns(self) -> int:
        """Current time (ns) on this source's clock."""
        ...

    def wait_until(self, t_ns: int, stop: threading.Event, max_wall_s: float) -> bool:
        """Block until ``t_ns`` or at most ``max_wall_s`` of wall time or ``stop``.
        Returns True when ``t_ns`` was reached."""
        ...


class MonotonicTime:
    """The process's own monotonic clock (realtime operation)."""

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def wait_until(self, t_ns: int, stop: threading.Event, max_wall_s: float) -> bool:
        delay = (t_ns - time.monotonic_ns()) / 1e9
        if delay > 0:
            stop.wait(min(delay, max_wall_s))
        return time.monotonic_ns() >= t_ns


class SimTime:
    """Sim time from ``<prefix>/<robot>/clock`` (lockstep). Before the first tick it is 0."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._cond = threading.Condition()
        self._now = 0
        self._started = False
        self.rejected = 0
        self._sub = session.declare_subscriber(key, self._on_clock)

    def _on_clock(self, sample: zenoh.Sample) -> None:
        try:
            c = Clock.decode(sample.payload.to_bytes())
        except DecodeError:
            self.rejected += 1
            return
        with self._cond:
            if c.stamp_ns > self._now or not self._started:
                self._now = c.stamp_ns
                self._started = True
                self._cond.notify_all()

    @property
    def started(self) -> bool:
        return self._started

    def now_ns(self) -> int:
        return self._now

    def wait_until(self, t_ns: int, stop: threading.Event, max_wall_s: float) -> bool:
        deadline = time.monotonic() + max_wall_s
        with self._cond:
            while self._now < t_ns and not stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.05))
            return self._now >= t_ns

    def close(self) -> None:
        self._sub.undeclare()  # type: ignore[no-untyped-call]
