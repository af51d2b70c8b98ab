"""The master process: Zenoh session (embedded router by default), control loop, odometry,
slave supervision, configuration push and telemetry.

    omnirt master --robot deploy/robots/seed-sim.toml [--listen tcp/HOST:PORT] [--clock auto]

Zenoh callbacks only decode, validate and store; the loop thread does all the work at the
configured rate, so a flood on any key cannot stall the control period (bad payloads are
dropped and counted in Status.rx_rejected).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

import zenoh

from . import messages as M
from ._args import add_clock, add_endpoint_alias, add_robot, parse_with_robot
from .config import ConfigError, RobotConfig, check_endpoint, load_robot
from .boards import BoardStates, board_setpoint, wheel_config_message
from .control import ControlCore
from .odometry import Odometry, WheelRates
from .supervisor import Supervisor
from ._signals import stop_on_signals
from .timesource import MonotonicTime, SimTime, TimeSource
from .security import CredentialsError, is_loopback
from .door import SessionError, log_refusals, open_robot_router, zenoh_reason
from .zconf import master_config, on_link_thread, put_congestion

__all__ = ["wheel_config_message", "Master", "main"]

log = logging.getLogger("omnirt.master")

INBOX_MAX = 10_000  # commands and states queued between two control steps, at most
CONFIG_RESEND_S = 0.5  # re-push a config the slave has not echoed yet (it may start later)


class _LoopStats:
    """Control-period statistics over one status interval, on the master's clock."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.overruns = 0
        self._reset()

    def _reset(self) -> None:
        self.n = 0
        self.sum_ns = 0
        self.worst_dev_ns = 0

    def record(self, dt_ns: int, compute_ns: int) -> None:
        self.n += 1
        self.sum_ns += dt_ns
        self.worst_dev_ns = max(self.worst_dev_ns, abs(dt_ns - self.period_ns))
        if compute_ns > self.period_ns:
            self.overruns += 1

    def take(self) -> tuple[float, float]:
        """(mean period µs, worst deviation µs) since the last take."""
        mean = self.sum_ns / self.n / 1e3 if self.n else 0.0
        dev = self.worst_dev_ns / 1e3
        self._reset()
        return mean, dev


# Lockstep: how long a step waits for another participant's ack that must be on its way (wall time).
PARTICIPANT_WAIT_S = 1.0


class Master:
    """The control loop of one robot on an open Zenoh session."""

    def __init__(self, cfg: RobotConfig, session: zenoh.Session, clock: TimeSource) -> None:
        self.cfg = cfg
        self.session = session
        self.clock = clock
        self.core = ControlCore(cfg)
        self.odom = Odometry(self.core.geometry)
        self.sup = Supervisor(cfg, lockstep=isinstance(clock, SimTime))
        self.rejected = 0
        self._lock = threading.Lock()
        self._n = len(cfg.wheels)
        self._configs = [wheel_config_message(cfg, w.number) for w in cfg.wheels]
        self._config_sent_at = [0.0] * self._n
        self._reported_refusal = [0] * self._n
        self._last_pos: list[int | None] = [None] * self._n
        self._rad_per_count = [2 * math.pi / w.counts_per_rev for w in cfg.wheels]
        self._rates = WheelRates(self._rad_per_count)
        self._theta = 0.0  # unwrapped heading (rad)
        self._wrapped = 0.0
        self._seq = 0
        self._odom_seq = 0
        self._status_seq = 0
        self._state_count = 0
        self._state_count_t = time.monotonic()
        self._state_rate = 0.0
        self._hold = False
        # Lockstep: the tick each other participant acts on next, from its acks (see _await_others).
        self._lockstep = isinstance(clock, SimTime)
        self._points: dict[str, int] = {}
        # Commands and acks are taken on the Zenoh thread that reads their link, in the order
        # they came (direct callbacks), into this inbox; the step applies them. Through
        # zenoh-python's default callbacks each subscriber has a thread of its own, and a
        # participant's ack could then be seen before the twist it sent first. _rx guards only
        # the inbox and _points and is never held across a Zenoh call or a wait.
        self._rx = threading.Condition()
        self._inbox: list[tuple[str, Any, int]] = []
        self._inbox_dropped = 0
        # Lockstep: each wheel's newest state stamp received, whether its token is up, and the
        # stamp at which a wait for its next report was given up (see _await_states).
        self._seen: list[int | None] = [None] * self._n
        self._alive = [True] * self._n
        self._vain: list[int | None] = [None] * self._n
        self._report_ns = [1_000_000_000 // cfg.report_hz_of(w.number) for w in cfg.wheels]
        self.waits_in_vain = 0
        self._config_mtime = self._mtime()
        self._config_checked = time.monotonic()
        period_ns = 1_000_000_000 // cfg.rates.control_hz
        self.stats = _LoopStats(period_ns)
        k = cfg.keys
        cc = put_congestion(self._lockstep)
        self._pub_sp = [session.declare_publisher(k.wheel_setpoint(w.number), express=True,
                                                  congestion_control=cc)
                        for w in cfg.wheels]
        # Boards on board messages: one BoardSetpoint out and one BoardState in per period.
        self._boards = BoardStates(cfg.boards)
        self._pub_board_sp = {name: session.declare_publisher(k.board_setpoint(name), express=True,
                                                              congestion_control=cc)
                              for name in self._boards.boards}
        self._pub_cfg = [session.declare_publisher(k.wheel_config(w.number), congestion_control=cc)
                         for w in cfg.wheels]
        self._pub_odom = session.declare_publisher(k.odom(), congestion_control=cc)
        self._pub_status = session.declare_publisher(k.status(), congestion_control=cc)
        self._subs = [
            session.declare_subscriber(k.cmd_twist(), on_link_thread(self._on_twist)),
            session.declare_subscriber(k.cmd_polar(), on_link_thread(self._on_polar)),
            session.declare_subscriber(k.wheel_state("*"), self._on_state),
            session.declare_subscriber(k.board_state("*"), self._on_board_state),
            session.liveliness().declare_subscriber(k.wheel_alive("*"), self._on_token, history=True),
        ]
        if self._lockstep:
            self._subs += [session.declare_subscriber(k.clock_sync("*"), on_link_thread(self._on_ack)),
                           session.liveliness().declare_subscriber(k.clock_sync("*"),
                                                                   on_link_thread(self._on_participant))]
        self.ros: Any = None
        self.ros_step_ns = 0  # time the ROS face took in the newest control step
        if cfg.ros2.enabled and cfg.ros2.rmw == "zenoh":  # rmw "dds": omnirt ros2-node carries it
            from .ros2 import RosFace
            self._ros_seq = 0
            self.ros = RosFace(session, cfg, self._on_ros_twist, self._reject, lockstep=self._lockstep)

    # -- callbacks (Zenoh threads): decode, validate, store -----------------------------------

    def _reject(self, what: str, err: Exception) -> None:
        with self._lock:
            self._reject_locked(what, err)

    def _reject_locked(self, what: str, err: Exception) -> None:
        self.rejected += 1
        n = self.rejected
        if n <= 10 or n % 1000 == 0:
            log.warning("dropped %s: %s (%d rejected so far)", what, err, n)

    def _command(self, kind: str, msg: Any) -> None:
        """Queue a command, a wheel state (or, kind "reject", a (what, error) to count) as it
        arrives; called on Zenoh threads, so it never waits for the control loop. A flood
        beyond INBOX_MAX before the loop takes them is dropped and counted as rejected."""
        with self._rx:
            if len(self._inbox) >= INBOX_MAX:
                self._inbox_dropped += 1
                return
            self._inbox.append((kind, msg, self.clock.now_ns()))

    def _take_inbox(self) -> None:
        """Apply the queued commands and wheel states in arrival order (with the lock held)."""
        with self._rx:
            inbox, self._inbox = self._inbox, []
            dropped, self._inbox_dropped = self._inbox_dropped, 0
        if dropped:
            self._reject_locked("samples", OverflowError(f"{dropped} beyond the {INBOX_MAX} queued for one period"))
            self.rejected += dropped - 1
        for kind, msg, at in inbox:
            if kind == "state":
                if msg.wheel in self._boards.wheels:
                    self._boards.slow(msg)  # its fast fields come in the board's BoardState
                    continue
                if not self.sup.on_state(msg, at):
                    self.rejected += 1
                self._state_count += 1
            elif kind == "reject":
                self._reject_locked(*msg)
            elif kind == "polar":
                try:
                    self.core.command_polar(msg, at)
                except ValueError as e:  # out of [-full_scale, full_scale]: the previous one stays
                    self._reject_locked("a Polar command", e)
            else:
                self.core.command_twist(msg, at)

    def _on_twist(self, sample: zenoh.Sample) -> None:
        try:
            msg = M.Twist.decode(sample.payload.to_bytes())
        except M.DecodeError as e:
            self._command("reject", (str(sample.key_expr), e))
            return
        self._command("twist", msg)

    def _on_ack(self, sample: zenoh.Sample) -> None:
        """Another lockstep participant's ack: the tick it acts on next."""
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        if name == "master":
            return
        try:
            ack = M.Clock.decode(sample.payload.to_bytes())
        except M.DecodeError as e:
            self._command("reject", (str(sample.key_expr), e))
            return
        with self._rx:
            self._points[name] = ack.stamp_ns
            self._rx.notify_all()

    def _on_participant(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.DELETE and name != "master":
            with self._rx:
                self._points.pop(name, None)  # gone: acts on nothing more
                self._rx.notify_all()

    def _on_ros_twist(self, vx: float, vy: float, omega: float) -> None:
        """A ROS 2 cmd_vel (body frame), into the same command path and watchdog as cmd/twist."""
        with self._rx:
            self._ros_seq = (self._ros_seq + 1) & 0xFFFFFFFF
            seq = self._ros_seq
        now = self.clock.now_ns()
        self._command("twist", M.Twist(seq=seq, stamp_ns=now, frame=0, vx=vx, vy=vy, omega=omega))

    def _on_polar(self, sample: zenoh.Sample) -> None:
        try:
            msg = M.Polar.decode(sample.payload.to_bytes())
        except M.DecodeError as e:
            self._command("reject", (str(sample.key_expr), e))
            return
        self._command("polar", msg)  # its range is checked where it is applied

    def _on_state(self, sample: zenoh.Sample) -> None:
        """A wheel's state, queued for the loop. (On the subscriber's own thread: taken on the
        link's Zenoh thread, each would wait there for the interpreter while the loop steps;
        tried so, the master's rx threads took twice the CPU per tick.)"""
        try:
            msg = M.WheelState.decode(sample.payload.to_bytes())
            number = int(str(sample.key_expr).split("/")[-2])
        except (M.DecodeError, ValueError) as e:
            self._command("reject", ("wheel state", e))
            return
        if msg.wheel != number:
            self._command("reject", ("wheel state", ValueError(f"wheel field {msg.wheel} on the key of wheel {number}")))
            return
        self._command("state", msg)
        if 1 <= number <= self._n:
            with self._rx:
                seen = self._seen[number - 1]
                if seen is None or msg.stamp_ns > seen:
                    self._seen[number - 1] = msg.stamp_ns
                    self._rx.notify_all()

    def _on_board_state(self, sample: zenoh.Sample) -> None:
        try:
            name = str(sample.key_expr).split("/")[-2]
            with self._lock:
                states = self._boards.decode(name, sample.payload.to_bytes())
        except ValueError as e:  # DecodeError, or a board or slot this robot does not have
            self._reject("board state", e)
            return
        with self._lock:
            now = self.clock.now_ns()
            for st in states:
                if not self.sup.on_state(st, now):
                    self.rejected += 1
                self._state_count += 1

    def _on_token(self, sample: zenoh.Sample) -> None:
        try:
            number = int(str(sample.key_expr).split("/")[-2])
        except ValueError:
            return
        if not 1 <= number <= self._n:
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._rx:  # first: a step waiting for this wheel's report stops waiting
            self._alive[number - 1] = alive
            # Gone or back (a restart, a router that came back): its reports are waited for
            # again once it has sent one, not by the schedule of before.
            self._vain[number - 1] = self._seen[number - 1]
            self._rx.notify_all()
        with self._lock:
            if alive:
                self.sup.on_token(number, True)
            elif self.sup.mark_lost(number):
                self._wheel_event(number, "lost", "liveliness token gone")

    # -- the loop -----------------------------------------------------------------------------

    def _wheel_event(self, number: int, event: str, why: str = "") -> None:
        """Called with the lock held."""
        name = self.cfg.wheels[number - 1].name
        now = self.clock.now_ns()
        if event == "lost":
            log.error("wheel %d (%s) lost%s", number, name, f": {why}" if why else "")
            if self.cfg.timeouts.lost_policy == "stop_all":
                self._hold = True
        else:
            log.info("wheel %d (%s) %s", number, name, "is up" if event == "up" else "is back")
            self._config_sent_at[number - 1] = 0.0  # push its config again now
            if event == "back":
                self.core.require_fresh_command(now)
            if self._hold and self.sup.lost_mask() == 0:
                self._hold = False
                self.core.require_fresh_command(now)
                log.info("all wheels back: the robot resumes on the next command")

    def _mtime(self) -> float:
        try:
            return os.stat(self.cfg.path).st_mtime
        except OSError:
            return 0.0

    def _maybe_reload(self) -> None:
        """Config pushed on change: reload the robot file when it changes; a bad file is
        reported and the running configuration stays."""
        t = time.monotonic()
        if t - self._config_checked < 1.0:
            return
        self._config_checked = t
        mtime = self._mtime()
        if mtime == self._config_mtime:
            return
        self._config_mtime = mtime
        try:
            new = load_robot(self.cfg.path)
        except ConfigError as e:
            log.error("config change refused, keeping the running one: %s", e)
            return
        if len(new.wheels) != self._n or new.name != self.cfg.name:
            log.error("config change refused: wheel count or name changed (restart the master)")
            return
        new = replace(new, zenoh=self.cfg.zenoh)
        with self._lock:
            self.cfg = new
            self._configs = [wheel_config_message(new, w.number) for w in new.wheels]
            self._config_sent_at = [0.0] * self._n
        log.info("config %s reloaded; pushing it to the wheels", new.path)

    def _push_configs(self) -> None:
        t = time.monotonic()
        for i, c in enumerate(self._configs):
            s = self.sup.wheels[i].state
            echoed = s is not None and s.config_id == c.config_id
            refused = s is not None and s.config_refused_id == c.config_id
            if refused and self._reported_refusal[i] != c.config_id:
                self._reported_refusal[i] = c.config_id
                log.error("wheel %d refused config %d (error %d); it keeps its previous config",
                          i + 1, c.config_id, s.config_error if s else 0)
            if echoed or refused or t - self._config_sent_at[i] < CONFIG_RESEND_S:
                continue
            self._config_sent_at[i] = t
            self._pub_cfg[i].put(c.encode())

    def _odometry(self, now_ns: int) -> None:
        """Pose from each wheel's newest position; twist from each wheel's speed over its own
        reports' stamps (WheelRates), never from displacement over the control period."""
        deltas = []
        for i, w in enumerate(self.sup.wheels):
            s = w.state
            if s is None:
                deltas.append(0.0)
                continue
            if w.lost:
                self._rates.forget(i)
            elif not self._rates.observe(i, s.position, s.stamp_ns, s.seq):
                self._last_pos[i] = None  # a restarted slave counts from 0 again: no jump
            last = self._last_pos[i]
            self._last_pos[i] = s.position
            deltas.append(0.0 if last is None else (s.position - last) * self._rad_per_count[i])
        before = self.odom.pose.theta
        pose = self.odom.update(deltas)
        self._theta += math.remainder(pose.theta - before, math.tau)
        tw = self.odom.twist_from_rates(self._rates.rates)
        self._odom_seq += 1
        msg = M.Odometry(seq=self._odom_seq, stamp_ns=now_ns, x=pose.x, y=pose.y, theta=self._theta,
                         vx=tw.vx, vy=tw.vy, omega=tw.omega, distance=self.odom.distance)
        self._pub_odom.put(msg.encode())
        if self.ros is not None:
            t0 = time.perf_counter_ns()
            joints = []
            for i, w in enumerate(self.sup.wheels):
                s = w.state
                joints.append((0.0, 0.0) if s is None else (s.position * self._rad_per_count[i], s.omega_measured))
            stamp = now_ns if isinstance(self.clock, SimTime) else time.time_ns()
            self.ros.publish(now_ns, stamp, msg, joints)
            self.ros_step_ns = time.perf_counter_ns() - t0

    def _await_others(self, now_ns: int) -> None:
        """Lockstep (with the lock held): what another participant (a path follower) sends when it
        acts, it sends before its ack, on the same link; and the simulator passed its tick only
        after that ack (or after it left). So a participant whose known next tick is behind this
        step has acted and its ack is on the way, and with it its twist; but the clock came from
        the simulator, and it can overtake both. The step waits until that ack is in (or the
        participant is gone); the twist is then in the inbox before it (both are taken in link
        order), so the step never runs on the twist before: else the trajectory would depend on
        the machine's load. At most PARTICIPANT_WAIT_S of wall time; a participant still behind
        then is taken for gone until it acks again (counted in waits_in_vain)."""
        if not self._lockstep:
            return

        def behind() -> list[str]:
            return [p for p, t in self._points.items() if t < now_ns]
        self._wait_rx(behind, lambda p: self._points.pop(p, None))

    def _wait_rx(self, pending: Callable[[], list[Any]], give_up: Callable[[Any], object]) -> None:
        """Wait until ``pending()`` (read under the rx lock) is empty, at most PARTICIPANT_WAIT_S
        of wall time; then count a wait in vain and ``give_up`` each one still pending."""
        with self._rx:
            if not pending():
                return
            if not self._rx.wait_for(lambda: not pending(), timeout=PARTICIPANT_WAIT_S):
                self.waits_in_vain += 1
                for x in pending():
                    give_up(x)

    def _await_states(self, now_ns: int) -> None:
        """Lockstep (with the lock held): the step at T runs on each wheel's newest state stamped
        before T (``Supervisor.settle``), and a slave reports every report period of sim time, so
        the report due before T exists: the slave sent it before its drive of that tick, and the
        simulator stepped on. But it comes on the slave's own link, and the clock that started
        this step on the simulator's: it can be late, and the step would then run on the report
        before. So the step waits for it, for every configured wheel that is not lost, whose
        token is up and that is not a board's, once it has reported since its token last came or
        went. At most PARTICIPANT_WAIT_S of wall time; a wheel still silent then is not waited for
        again until it reports (counted in waits_in_vain)."""
        if not self._lockstep:
            return
        due = [i for i, w in enumerate(self.sup.wheels)
               if not w.lost and w.state is not None and w.state.config_id == self._configs[i].config_id
               and i + 1 not in self._boards.wheels]
        if not due:
            return

        def missing() -> list[int]:
            out = []
            for i in due:
                seen, vain = self._seen[i], self._vain[i]
                if (seen is not None and self._alive[i] and (vain is None or seen > vain)
                        and seen + self._report_ns[i] < now_ns):
                    out.append(i)
            return out
        self._wait_rx(missing, lambda i: self._vain.__setitem__(i, self._seen[i]))

    def step(self, now_ns: int, dt_ns: int) -> None:
        """One control period (called by ``run`` on the master's clock)."""
        t0 = time.perf_counter_ns()
        with self._lock:
            self._await_others(now_ns)
            self._await_states(now_ns)
            self._take_inbox()
            self.sup.settle(now_ns)
            for number, event in self.sup.check(now_ns):
                self._wheel_event(number, event)
            self._push_configs()
            wheels = self.core.step(now_ns, self._theta, hold=self._hold or not self.sup.all_seen())
            self._odometry(now_ns)
            self._seq = (self._seq + 1) & 0xFFFFFFFF or 1
            seq = self._seq
            states = [w.state for w in self.sup.wheels]
        omegas: dict[int, float] = {}
        flag_of: dict[int, int] = {}
        for i, omega in enumerate(wheels):
            s = states[i]
            flags = M.SETPOINT_ENABLE
            if s is not None and s.faults & M.FAULT_WATCHDOG_DISABLE:
                flags |= M.SETPOINT_CLEAR_FAULTS  # a fresh master clears the watchdog latch
            number = i + 1
            if number in self._boards.wheels:
                omegas[number], flag_of[number] = omega, flags
                continue
            self._pub_sp[i].put(M.WheelSetpoint(seq=seq, stamp_ns=now_ns, omega=omega, flags=flags).encode())
        for name, pub in self._pub_board_sp.items():
            pub.put(board_setpoint(self._boards.boards[name], seq, now_ns, omegas, flag_of).encode())
        self.stats.record(dt_ns, time.perf_counter_ns() - t0)

    def status(self, now_ns: int) -> M.Status:
        with self._lock:
            self._take_inbox()  # also while sim time stands still: count what came
            refused = configured = 0
            for i, w in enumerate(self.sup.wheels):
                if w.state is not None and w.state.config_refused_id == self._configs[i].config_id:
                    refused |= 1 << i
                if w.state is not None and w.state.config_id == self._configs[i].config_id:
                    configured |= 1 << i
            lost = self.sup.lost_mask()
            faulted = self.sup.faulted_mask()
            healthy = configured & ~(lost | faulted | refused)
            t = time.monotonic()
            if t - self._state_count_t >= 0.5:
                self._state_rate = self._state_count / (t - self._state_count_t)
                self._state_count = 0
                self._state_count_t = t
            source = self.core.source(now_ns)
            all_wheels = (1 << self._n) - 1
            if (lost and self.sup.all_seen()) or faulted or refused:
                state = M.STATUS_FAULT
            elif configured != all_wheels:
                state = M.STATUS_STARTING
            else:
                state = M.STATUS_RUNNING if source else M.STATUS_STOPPED
            mean, dev = self.stats.take()
            self._status_seq += 1
            return M.Status(seq=self._status_seq, stamp_ns=now_ns, state=state, wheel_count=self._n,
                            wheels_healthy=healthy, wheels_lost=lost, wheels_config_refused=refused,
                            wheels_faulted=faulted, cmd_source=source, cmd_age_ms=self.core.cmd_age_ms(now_ns),
                            loop_period_us=mean, loop_jitter_us=dev, loop_overruns=self.stats.overruns,
                            rx_rejected=self.rejected + getattr(self.clock, "rejected", 0),  # + bad clocks
                            state_rate_hz=self._state_rate)

    def publish_status(self, now_ns: int) -> None:
        self._pub_status.put(self.status(now_ns).encode())

    def run(self, stop: threading.Event) -> None:
        """The loop: a control step every period of the master's clock, a Status every
        1/status_hz. While sim time stands still (lockstep with a stalled simulator) the
        supervision and Status keep going on wall time."""
        period = self.stats.period_ns
        status_every = max(1, self.cfg.rates.control_hz // self.cfg.rates.status_hz)
        last_wall_status = time.monotonic()
        # Periods on exact multiples of the period: in lockstep they land on sim ticks.
        nxt = (self.clock.now_ns() // period + 1) * period
        self.clock.join("master")
        last: int | None = None
        k = 0
        try:
            while not stop.is_set():
                if self.clock.wait_until(nxt, stop, max_wall_s=0.1):
                    now = self.clock.now_ns()
                    self.step(now, 0 if last is None else now - last)
                    last = now
                    # Never try to catch up on missed periods: schedule from now.
                    nxt = nxt + period if now - nxt < period else (now // period + 1) * period
                    k += 1
                    if k % status_every == 0:
                        self.publish_status(now)
                        last_wall_status = time.monotonic()
                    self.clock.ack(nxt)
                    self._maybe_reload()
                    continue
                # Sim time stands still: tell the simulator again where we are (an ack may have
                # been lost while a link was congested or a router restarted), and keep the
                # supervision and Status going on wall time.
                self.clock.ack(nxt)
                if time.monotonic() - last_wall_status >= 1.0 / self.cfg.rates.status_hz:
                    with self._lock:
                        now = self.clock.now_ns()
                        self._take_inbox()  # the states that came while sim time stood still
                        for number, event in self.sup.check(now):
                            self._wheel_event(number, event)
                    self.publish_status(self.clock.now_ns())
                    last_wall_status = time.monotonic()
                self._maybe_reload()
        finally:
            self.clock.leave()

    def stop_wheels(self) -> None:
        """Zero setpoints with the enable bit cleared: the slaves stop their motors now."""
        now = self.clock.now_ns()
        self._seq = (self._seq + 1) & 0xFFFFFFFF or 1
        for i, pub in enumerate(self._pub_sp):
            if i + 1 not in self._boards.wheels:
                pub.put(M.WheelSetpoint(seq=self._seq, stamp_ns=now, omega=0.0, flags=0).encode())
        for name, bpub in self._pub_board_sp.items():
            board = self._boards.boards[name]
            zero = {n: 0.0 for n in board.wheels}
            bpub.put(board_setpoint(board, self._seq, now, zero, {n: 0 for n in board.wheels}).encode())

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()  # type: ignore[no-untyped-call]
        if self.ros is not None:
            self.ros.close()


def _parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="omnirt master", description="Run the master of one robot.")
    add_robot(ap, "robot config (TOML)")
    ap.add_argument("--listen", metavar="LOCATOR", help="the embedded router listens here (zenoh.mode = router)")
    ap.add_argument("--connect", metavar="LOCATOR", help="join (client mode) or link to (router mode) this router")
    add_endpoint_alias(ap, "--listen (router mode) or --connect (client mode)")
    add_clock(ap, "omnirt master")
    ap.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return parse_with_robot(ap, argv)


def main(argv: list[str] | None = None) -> int:
    args = _parse(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s master %(levelname)s %(message)s")
    try:
        cfg = load_robot(args.robot)
        if args.endpoint:
            cfg = cfg.with_endpoint(check_endpoint(args.endpoint))
        if args.listen:
            cfg = cfg.with_listen(check_endpoint(args.listen, "--listen"))
        if args.connect:
            cfg = cfg.with_connect(check_endpoint(args.connect, "--connect"))
    except (ConfigError, ValueError) as e:
        print(f"omnirt master: {e}", file=sys.stderr)
        return 2
    with stop_on_signals() as stop:
        use_sim = args.clock == "lockstep" or (args.clock == "auto" and cfg.sim.clock == "lockstep")
        if not cfg.security.enabled and cfg.zenoh.mode == "router" and not all(
                is_loopback(ep) for ep in cfg.zenoh.listen):
            log.warning("security is off ([security] enabled = false in %s) and the router listens on %s: "
                        "anyone who can reach that port can drive the robot", cfg.path, ",".join(cfg.zenoh.listen))
        try:
            if cfg.zenoh.mode == "router":
                if cfg.security.enabled:
                    log_refusals()  # the embedded router writes each refused sign-in to this log
                session = open_robot_router(cfg, "omnirt master")
            else:
                session = zenoh.open(master_config(cfg))
        except SessionError as e:
            print(e, file=sys.stderr)
            return e.code
        except CredentialsError as e:
            print(f"omnirt master: {e}", file=sys.stderr)
            return 2
        except zenoh.ZError as e:
            print(f"omnirt master: cannot join the robot's router ({', '.join(cfg.zenoh.connect)}): "
                  f"{zenoh_reason(e)}", file=sys.stderr)
            return 1
        with session:
            clock: Any = SimTime(session, cfg.keys.clock()) if use_sim else MonotonicTime()
            master = Master(cfg, session, clock)
            log.info("robot %s: %d wheels, %s %s, %s time, control %d Hz, security %s", cfg.name, len(cfg.wheels),
                     cfg.zenoh.mode, ",".join(cfg.zenoh.listen if cfg.zenoh.mode == "router" else cfg.zenoh.connect),
                     "lockstep (sim)" if use_sim else "realtime (monotonic)", cfg.rates.control_hz,
                     "on (sign-in, default-deny access control)" if cfg.security.enabled else "OFF")
            try:
                master.run(stop)
            finally:
                master.stop_wheels()
                master.close()
                log.info("stopped: zero setpoints sent%s", f"; lockstep participants waited for in vain "
                         f"{master.waits_in_vain}" if use_sim else "")
    return 0


if __name__ == "__main__":
    sys.exit(main())
