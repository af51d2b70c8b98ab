"""The simulator on Zenoh: drives in, encoders, clock and ground truth out (DESIGN.md key space).

Lockstep: publish ``clock`` and every wheel's ``SimEncoder`` for tick k, wait (on a condition the
subscriber callbacks signal) until every slave's ``SimDrive`` for tick k is in, then step. Tick 0's
encoders are re-published until every slave has answered, so slaves may start after the sim.
A slave whose liveliness token (``wheel/<n>/alive``) was seen and then vanished is not waited
for: its motor driver is treated as off (the motor coasts), as on hardware when a motor
controller dies, and the world goes on, so the master sees that wheel's states stop in sim time.
When its token is back, the sim waits for it again from the next tick.
Other lockstep participants (the master, a path follower) join the barrier through
``<prefix>/<robot>/clock/sync/<name>``: each publishes a Clock whose ``tick`` is the next tick it
must act on, after finishing its work for the current one, and holds a liveliness token on the
same key. The sim does not step past a tick a live participant still has to act on, so their
periods land on exact ticks whatever the speed of the machine.
Realtime: step at wall-clock pace with the latest drive of each wheel; encoders every tick.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, TextIO

import zenoh

from omnirt.messages import BadLength, BadVersion, Clock, DecodeError, Odometry, SimDrive, SimEncoder

from ._world import World

__all__ = ["SimNode", "NodeStats", "EXIT_OK", "EXIT_MISSING_SLAVE"]

EXIT_OK = 0
EXIT_MISSING_SLAVE = 3
_TICK_MASK = 0xFFFFFFFF
_REPUBLISH_S = 0.05  # how often a stalled tick's encoders are re-sent (slaves joining or restarting)
_REALTIME_MAX_LAG_S = 0.1  # behind by more than this: skip ahead instead of racing to catch up


@dataclass
class NodeStats:
    """Counters reported at exit."""

    ticks: int = 0
    wall_s: float = 0.0
    cpu_s: float = 0.0  # process CPU time (all threads) during run
    bad_length: int = 0
    bad_version: int = 0
    bad_value: int = 0
    stale: int = 0  # lockstep drives for a tick other than the one being waited for
    drives: int = 0
    missing_reports: int = 0
    overruns: int = 0  # realtime ticks skipped because the sim fell behind
    missing: list[int] = field(default_factory=list)

    @property
    def bad(self) -> int:
        return self.bad_length + self.bad_version + self.bad_value


class SimNode:
    """Runs a ``World`` on an open Zenoh session.

    clock: "lockstep" or "realtime". on_missing: in lockstep, what to do when a slave has not
    answered within ``lockstep_timeout_s``: "wait" (report on ``log`` and keep waiting) or
    "exit" (report and return ``EXIT_MISSING_SLAVE``). duration: sim seconds to run (None: until
    ``request_stop``). truth_every: publish ``sim/truth`` every this many ticks.
    """

    def __init__(self, world: World, session: zenoh.Session, *, clock: str = "lockstep",
                 on_missing: str = "wait", lockstep_timeout_s: float | None = None,
                 duration: float | None = None, truth_every: int | None = None,
                 log: TextIO | None = None) -> None:
        if clock not in ("lockstep", "realtime"):
            raise ValueError(f"clock must be lockstep or realtime, got {clock!r}")
        if on_missing not in ("wait", "exit"):
            raise ValueError(f"on_missing must be wait or exit, got {on_missing!r}")
        cfg = world.cfg
        self.world = world
        self.session = session
        self.clock = clock
        self.lockstep = clock == "lockstep"
        self.on_missing = on_missing
        self.timeout_s = (cfg.timeouts.lockstep_timeout_ms / 1000.0 if lockstep_timeout_s is None
                          else lockstep_timeout_s)
        self.duration = duration
        self.truth_every = truth_every or max(1, round(1000 / (cfg.rates.report_hz * cfg.rates.sim_dt_ms)))
        self.log = log if log is not None else sys.stderr
        self.stats = NodeStats()
        n = world.wheel_count
        self._names = [w.name for w in cfg.wheels]
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._duty = [0.0] * n
        self._enabled = [False] * n
        self._wait_tick = -1
        self._answered = [False] * n
        self._remaining = n
        self._gone = [False] * n  # token seen, then vanished: not waited for
        self._parts: dict[str, int] = {}  # lockstep participant -> next tick it acts on
        self._part_alive: set[str] = set()  # participants whose liveliness token is up
        self._truth_seq = 0
        cc = zenoh.CongestionControl.BLOCK if self.lockstep else zenoh.CongestionControl.DROP
        self._enc_pub = [session.declare_publisher(cfg.key("sim", "wheel", i + 1, "encoder"),
                                                   express=False, congestion_control=cc)
                         for i in range(n)]
        self._clock_pub = session.declare_publisher(cfg.key("clock"), express=False, congestion_control=cc)
        self._truth_pub = session.declare_publisher(cfg.key("sim", "truth"), express=True,
                                                    congestion_control=cc)
        self._subs = [session.declare_subscriber(cfg.key("sim", "wheel", i + 1, "drive"), self._callback(i))
                      for i in range(n)]
        self._tokens = session.liveliness().declare_subscriber(cfg.key("wheel", "*", "alive"), self._on_token,
                                                               history=True)
        self._sync_sub = session.declare_subscriber(cfg.key("clock", "sync", "*"), self._on_sync)
        self._sync_tokens = session.liveliness().declare_subscriber(cfg.key("clock", "sync", "*"),
                                                                    self._on_sync_token, history=True)

    def _on_sync(self, sample: zenoh.Sample) -> None:
        """A participant finished its work and names the next tick it acts on."""
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        try:
            ack = Clock.decode(sample.payload.to_bytes())
        except DecodeError:
            with self._cond:
                self.stats.bad_value += 1
            return
        with self._cond:
            self._parts[name] = ack.tick
            self._cond.notify_all()

    def _on_sync_token(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind != zenoh.SampleKind.DELETE:
            with self._cond:
                self._part_alive.add(name)
                self._cond.notify_all()
            return
        with self._cond:
            self._part_alive.discard(name)
            if self._parts.pop(name, None) is not None:
                self._cond.notify_all()
        print(f"omnisim: lockstep participant {name} gone", file=self.log, flush=True)

    def _pending(self, tick: int) -> list[str]:
        """Participants that still have to act on ``tick`` (call with the lock held). Only a
        participant holding its liveliness token counts: a stray ack on clock/sync/<name> from
        no live participant must not stall the simulator forever."""
        return [name for name, nxt in self._parts.items() if nxt <= tick and name in self._part_alive]

    def _on_token(self, sample: zenoh.Sample) -> None:
        """A slave's liveliness token appeared or vanished."""
        try:
            i = int(str(sample.key_expr).split("/")[-2]) - 1
        except ValueError:
            return
        if not 0 <= i < len(self._gone):
            return
        gone = sample.kind == zenoh.SampleKind.DELETE
        with self._cond:
            if gone == self._gone[i]:
                return
            self._gone[i] = gone
            if gone:
                self._enabled[i] = False
                self._duty[i] = 0.0
                if self._wait_tick >= 0 and not self._answered[i]:
                    self._answered[i] = True
                    self._remaining -= 1
                    if self._remaining == 0:
                        self._cond.notify_all()
        print(f"omnisim: wheel {i + 1} ({self._names[i]}) slave {'gone: its motor coasts' if gone else 'back'}",
              file=self.log, flush=True)

    # ---- subscriber side (zenoh threads) ------------------------------------------------------

    def _callback(self, i: int) -> Callable[[zenoh.Sample], None]:
        def on_drive(sample: zenoh.Sample) -> None:
            self._on_drive(i, sample.payload.to_bytes())
        return on_drive

    def _on_drive(self, i: int, payload: bytes) -> None:
        """Validate and store one SimDrive for channel ``i``; never raises."""
        try:
            msg = SimDrive.decode(payload)
        except BadLength:
            with self._cond:
                self.stats.bad_length += 1
            return
        except BadVersion:
            with self._cond:
                self.stats.bad_version += 1
            return
        except DecodeError:
            with self._cond:
                self.stats.bad_value += 1
            return
        if msg.wheel != i + 1 or not -1.0 <= msg.duty <= 1.0 or msg.enabled > 1:
            with self._cond:
                self.stats.bad_value += 1
            return
        with self._cond:
            self.stats.drives += 1
            if self.lockstep:
                if msg.tick != self._wait_tick or self._answered[i]:
                    self.stats.stale += 1
                    return
                self._answered[i] = True
                self._remaining -= 1
                if self._remaining == 0:
                    self._cond.notify_all()
            self._duty[i] = msg.duty
            self._enabled[i] = msg.enabled == 1

    # ---- control ------------------------------------------------------------------------------

    def request_stop(self) -> None:
        """Ask ``run`` to return at the next tick boundary (safe from a signal handler)."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()

    def _stamp(self) -> int:
        return self.world.time_ns if self.lockstep else time.monotonic_ns()

    def _publish_encoders(self, only: list[int] | None = None) -> None:
        """This tick's encoders for every wheel, or for the wheel indexes in ``only``."""
        w = self.world
        tick = w.tick & _TICK_MASK
        stamp = self._stamp()
        ls = 1 if self.lockstep else 0
        for i, pub in enumerate(self._enc_pub):
            if only is not None and i not in only:
                continue
            pub.put(SimEncoder(i + 1, tick, stamp, w.encoder_raw(i + 1), ls).encode())

    def _publish_truth(self) -> None:
        t = self.world.truth()
        self._truth_pub.put(Odometry(self._truth_seq & _TICK_MASK, self._stamp(), t.x, t.y, t.theta,
                                     t.vx, t.vy, t.omega, t.distance).encode())
        self._truth_seq += 1

    def _apply_drives(self) -> None:
        with self._cond:
            drives = list(zip(self._duty, self._enabled))
        for i, (d, e) in enumerate(drives):
            self.world.set_duty(i + 1, d, e)

    def _end_tick(self) -> int | None:
        """Final tick to run to, from ``duration``."""
        if self.duration is None:
            return None
        return round(self.duration / self.world.dt)

    def run(self) -> int:
        """Run until ``duration`` elapses (sim time), ``request_stop``, or a missing slave with
        on_missing="exit". Returns the process exit code."""
        t0 = time.monotonic()
        c0 = time.process_time()
        try:
            self._publish_truth()
            code = self._run_lockstep() if self.lockstep else self._run_realtime()
        finally:
            self.stats.wall_s = time.monotonic() - t0
            self.stats.cpu_s = time.process_time() - c0
            self.stats.ticks = self.world.tick
        return code

    # ---- lockstep -----------------------------------------------------------------------------

    def _wait_all(self, tick: int) -> bool:
        """Block until every slave answered ``tick`` and every participant is past it.
        False when stopping or giving up."""
        cond = self._cond
        timeout = self.timeout_s
        deadline = time.monotonic() + timeout
        with cond:
            while (self._remaining or self._pending(tick)) and not self._stop.is_set():
                wait = min(deadline - time.monotonic(), _REPUBLISH_S)
                if wait > 0 and cond.wait(wait):
                    continue
                if (self._remaining == 0 and not self._pending(tick)) or self._stop.is_set():
                    break
                if time.monotonic() >= deadline:
                    missing = [i for i, a in enumerate(self._answered) if not a]
                    self._report_missing(tick, missing, self._pending(tick))
                    if self.on_missing == "exit":
                        return False
                    deadline = time.monotonic() + timeout
                if self._remaining:
                    waiting = [i for i, a in enumerate(self._answered) if not a]
                    cond.release()
                    try:
                        self._publish_encoders(waiting)
                    finally:
                        cond.acquire()
        return not self._stop.is_set()

    def _report_missing(self, tick: int, missing: list[int], parts: list[str] | None = None) -> None:
        self.stats.missing_reports += 1
        self.stats.missing = [i + 1 for i in missing]
        names = ", ".join([f"wheel {i + 1} ({self._names[i]})" for i in missing]
                          + [f"participant {p}" for p in parts or ()])
        what = "slave not present" if tick == 0 and missing else "no answer"
        print(f"omnisim: lockstep tick {tick}: {what} after {self.timeout_s * 1000:.0f} ms from {names}"
              f"{'; exiting' if self.on_missing == 'exit' else '; still waiting'}",
              file=self.log, flush=True)

    def _run_lockstep(self) -> int:
        w = self.world
        end = self._end_tick()
        dt_ns = w.dt_ns
        every = self.truth_every
        n = w.wheel_count
        while not self._stop.is_set() and (end is None or w.tick < end):
            tick = w.tick & _TICK_MASK
            with self._cond:
                self._wait_tick = tick
                self._answered = list(self._gone)
                self._remaining = n - sum(self._gone)
            self._clock_pub.put(Clock(tick, w.time_ns, dt_ns).encode())
            self._publish_encoders()
            if not self._wait_all(tick):
                return EXIT_OK if self._stop.is_set() else EXIT_MISSING_SLAVE
            self._apply_drives()
            w.step()
            if w.tick % every == 0:
                self._publish_truth()
        with self._cond:
            self._wait_tick = -1
        return EXIT_OK

    # ---- realtime -----------------------------------------------------------------------------

    def _run_realtime(self) -> int:
        w = self.world
        end = self._end_tick()
        every = self.truth_every
        dt = w.dt
        start = time.monotonic()
        base_tick = 0
        while not self._stop.is_set() and (end is None or w.tick < end):
            self._publish_encoders()
            self._apply_drives()
            w.step()
            if w.tick % every == 0:
                self._publish_truth()
            delay = start + (w.tick - base_tick) * dt - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -_REALTIME_MAX_LAG_S:
                self.stats.overruns += 1
                start, base_tick = time.monotonic(), w.tick
        return EXIT_OK

    def close(self) -> None:
        """Undeclare publishers and subscribers (the session stays open)."""
        for s in self._subs:
            s.undeclare()  # type: ignore[no-untyped-call]  # zenoh stub lacks annotations
        for p in [*self._enc_pub, self._clock_pub, self._truth_pub]:
            p.undeclare()  # type: ignore[no-untyped-call]

    def summary(self) -> str:
        """One line for stderr at exit."""
        s = self.stats
        sim_s = s.ticks * self.world.dt
        rtf = sim_s / s.wall_s if s.wall_s > 0 else 0.0
        return (f"omnisim: {s.ticks} ticks, {sim_s:.3f} s sim in {s.wall_s:.3f} s wall "
                f"({rtf:.2f}x real time, {s.ticks / s.wall_s if s.wall_s > 0 else 0.0:.0f} ticks/s, "
                f"cpu {s.cpu_s:.3f} s); "
                f"drives {s.drives}; bad payloads {s.bad} (length {s.bad_length}, version "
                f"{s.bad_version}, value {s.bad_value}); stale {s.stale}; overruns {s.overruns}")
