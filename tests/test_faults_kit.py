"""Shared pieces of the fault campaign (tests/test_faults_*.py); holds no tests itself.

A ``FaultRig`` is the whole robot started through ``omnirt.deploy.up`` (master, four C slaves,
lockstep sim, and in client mode an ``omnirt router``) plus this process's own Zenoh client
session recording every key it needs. Every time is sim time unless a name says wall.
"""

from __future__ import annotations

import os
import re
import signal
import statistics
import threading
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Callable, Sequence

import zenoh

from omnirt import deploy
from omnirt import messages as M
from omnirt.config import RobotConfig, load_robot, local_endpoint
from omnirt.deploy._keys import make_keys
from omnirt.drive import _first_period
from omnirt.timesource import SimTime
from omnirt.zconf import part_config
from conftest import Procs
from rig import MS, SEED_SIM, Pacer, Series, SimClock, free_port, robot_copy

UP_TIMEOUT_S = 120.0  # a loaded machine runs the lockstep sim slowly, never differently


def client_mode(port: int) -> Callable[[str], str]:
    """Edit for ``robot_copy``: the master becomes a client of an external router on ``port``."""
    ep = f"tcp/127.0.0.1:{port}"

    def edit(text: str) -> str:
        out = (text.replace('mode = "router"', 'mode = "client"', 1)
               .replace(f'listen = ["{ep}"]', "listen = []", 1)
               .replace("connect = []", f'connect = ["{ep}"]', 1))
        assert 'mode = "client"' in out and f'connect = ["{ep}"]' in out
        return out
    return edit


class FaultRig:
    """Deployment + recording session; a context manager that always brings everything down."""

    def __init__(self, work: Path, *, client: bool, edit: Callable[[str], str] | None = None,
                 sim_lane: bool | None = None, sim_speed: float | None = None) -> None:
        """sim_lane: as deploy.up's (None: the slaves join the sim's lane when it is built); a test
        that watches or forges the sim's encoders and drives on a router needs False. sim_speed:
        the lockstep's pace (None: flat out)."""
        self.work = work
        self.sim_lane = sim_lane
        self.sim_speed = sim_speed
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        edits = [f for f in (client_mode(self.port) if client else None, edit) if f is not None]

        def edit_all(text: str) -> str:
            for f in edits:
                text = f(text)
            return text
        self.cfg_path = robot_copy(work, port=self.port, edit=edit_all)
        self.cfg: RobotConfig = load_robot(self.cfg_path)
        self.dep: deploy.Deployment | None = None
        self.session: zenoh.Session | None = None
        self._hal: zenoh.Session | None = None

    def __enter__(self) -> "FaultRig":
        try:
            self.dep = deploy.up(self.cfg_path, sim=True, run_dir=self.work / "run",
                                 wait_healthy_s=UP_TIMEOUT_S, sim_lane=self.sim_lane, sim_speed=self.sim_speed)
            self.open_session()
        except BaseException:
            self.__exit__()
            raise
        return self

    def open_session(self) -> None:
        s = self.session = zenoh.open(part_config(self.cfg, "drive", self.endpoint))
        k = self.cfg.keys
        n = len(self.cfg.wheels)
        self.clock = SimClock(s, k.clock())
        self.truth = Series(s, k.sim_truth(), M.Odometry.decode)
        self.status = Series(s, k.status(), M.Status.decode)
        self.setpoints = [Series(s, k.wheel_setpoint(i), M.WheelSetpoint.decode) for i in range(1, n + 1)]
        self.states = [Series(s, k.wheel_state(i), M.WheelState.decode) for i in range(1, n + 1)]
        self._twist = s.declare_publisher(k.cmd_twist(), express=True)  # as omnirt drive's: with its acks
        self._cmd_seq = 0

    def __exit__(self, *exc: object) -> None:
        if self._hal is not None:
            self._hal.close()  # type: ignore[no-untyped-call]
            self._hal = None
        if self.session is not None:
            try:
                self.session.close()  # type: ignore[no-untyped-call]
            except Exception:  # noqa: BLE001 - closing a session to a dead router
                pass
            self.session = None
        if self.dep is not None:
            try:
                self.dep.down(grace_s=3.0)
            except Exception:  # noqa: BLE001 - kill the leftovers below whatever went wrong
                pass
            kill_leftovers(self.work / "run")
            self.dep = None

    # -- processes -------------------------------------------------------------------------------

    def proc(self, name: str) -> deploy.ProcRecord:  # type: ignore[name-defined]
        assert self.dep is not None
        p = self.dep.state.proc(name)
        assert p is not None, name
        return p

    @property
    def sim_endpoint(self) -> str:
        """Where the simulated motors' and encoders' traffic runs: the sim's own router
        (``omnirt sim --listen``, as ``up --sim`` starts it), else the robot's."""
        argv = self.proc("sim").argv
        assert "--lane-listen" not in argv, "the slaves are on the sim's lane: no router carries their traffic " \
            "(FaultRig(sim_lane=False) to watch it)"
        return local_endpoint(argv[argv.index("--listen") + 1]) if "--listen" in argv else self.endpoint

    def hal_session(self) -> zenoh.Session:
        """A session on ``sim_endpoint`` (as the monitor) to watch SimDrives and SimEncoders."""
        if self._hal is None:
            self._hal = zenoh.open(part_config(self.cfg, "monitor", self.sim_endpoint))
        return self._hal

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        os.kill(self.proc(name).pid, sig)

    def log(self, name: str) -> str:
        return (self.work / "run" / "logs" / f"{name}.log").read_text(errors="replace")

    # -- commands --------------------------------------------------------------------------------

    def command(self, vx: float = 0.0, vy: float = 0.0, omega: float = 0.0) -> None:
        self._cmd_seq += 1
        self._twist.put(M.Twist(seq=self._cmd_seq, stamp_ns=self.clock.now, vx=vx, vy=vy, omega=omega).encode())

    def hold(self, duration_s: float, vx: float = 0.0, vy: float = 0.0, omega: float = 0.0, *,
             until: Callable[[], bool] | None = None, then: Callable[[], None] | None = None,
             until_max_s: float = 3.0) -> int:
        """A body twist every 50 ms of sim time for ``duration_s``, and on while ``until()`` is
        false (at most ``until_max_s`` more); ``then()`` runs while the simulator still holds the
        last tick, so what it does (kill a process) falls on that tick however slow the machine.
        Returns the end time."""
        assert self.session is not None
        pacer = Pacer(self.session, self.cfg, "drive")  # commands keep pace with sim time
        try:
            t = pacer.start(self.clock)
            end = t + int(duration_s * 1e9)
            last = end + int(until_max_s * 1e9)
            while t < end or (until is not None and not until() and t < last):
                self.command(vx, vy, omega)
                t = pacer.advance(t + 50 * MS)
            if then is not None:
                then()
        finally:
            pacer.close()
        return t


def realtime_robot(tmp: Path, endpoint: str) -> tuple[Path, RobotConfig]:
    """The seed sim robot on ``endpoint`` with realtime clocks (tests whose slave must keep its own
    time while its link is faulty), written to ``tmp``."""
    text = SEED_SIM.read_text().replace("tcp/127.0.0.1:7447", endpoint).replace('clock = "lockstep"', 'clock = "realtime"', 1)
    path = tmp / "seed-rt.toml"
    path.write_text(text)
    cfg = load_robot(path)
    if cfg.security.enabled:
        make_keys(cfg)
    return path, cfg


def watch_wheel(s: zenoh.Session, cfg: RobotConfig, wheel: int) -> tuple[Series, Series]:
    """The master's Status and ``wheel``'s WheelState, recorded from once every wheel is healthy."""
    status = Series(s, cfg.keys.status(), M.Status.decode)
    state = Series(s, cfg.keys.wheel_state(wheel), M.WheelState.decode)
    status.wait(lambda xs: bool(xs) and xs[-1].wheels_healthy == 0xF, 60, "every wheel healthy")  # type: ignore[attr-defined]
    return status, state


def driving(xs: Sequence[object]) -> bool:
    """The last WheelState says running, with a target above 1 rad/s."""
    return bool(xs) and xs[-1].mode == M.MODE_RUNNING and abs(xs[-1].omega_target) > 1  # type: ignore[attr-defined]


def driving_since(state: Series, n0: int, t_mono: float, timeout: float, what: str) -> list[object]:
    """Wait for a WheelState after index ``n0``, stamped after ``t_mono`` (realtime: the slave's
    clock is CLOCK_MONOTONIC, as is time.monotonic()), that says running with a target above
    1 rad/s; a backlog queued before ``t_mono`` does not count. Returns the states."""
    t_ns = int(t_mono * 1e9)
    return state.wait(lambda xs: any(x.stamp_ns > t_ns and x.mode == M.MODE_RUNNING  # type: ignore[attr-defined]
                                     and abs(x.omega_target) > 1 for x in xs[n0:]), timeout, what)  # type: ignore[attr-defined]


def assert_all_alive(procs: Procs) -> None:
    """Every process the test started still runs."""
    for name, p in procs.procs:
        assert p.poll() is None, f"{name} died: {procs.log(name)[-1500:]}"


class TeleopStream:
    """A teleop-like command stream for realtime tests: a body twist every 50 ms of wall time from
    a thread (pacing, not an event wait), for as long as the context lasts."""

    def __init__(self, session: zenoh.Session, cfg: RobotConfig, vx: float = 0.0, vy: float = 0.0,
                 omega: float = 0.0) -> None:
        self._pub = session.declare_publisher(cfg.keys.cmd_twist())
        self._twist = (vx, vy, omega)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        seq = 0
        vx, vy, omega = self._twist
        while not self._stop.is_set():
            seq += 1
            self._pub.put(M.Twist(seq=seq, stamp_ns=time.monotonic_ns(), vx=vx, vy=vy, omega=omega).encode())
            self._stop.wait(0.05)

    def __enter__(self) -> "TeleopStream":
        self._t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._t.join(5)


class Commander:
    """Publishes a twist every 50 ms of sim time from a thread until stopped (keeps the command
    watchdog fed while the test waits on something else).

    In lockstep it is a lockstep participant, as ``omnirt drive`` is: its commands fall half a
    control period after the master's steps, and the simulator holds each one's tick until it is
    sent, so the master has it at its next step whatever the machine's load. (Sending on the
    sim's clock alone, a busy machine let sim time run on between a tick and the command: a
    resume measured in sim time then depended on scheduling.)"""

    def __init__(self, rig: FaultRig, vx: float = 0.0, vy: float = 0.0, omega: float = 0.0) -> None:
        self.rig, self.twist = rig, (vx, vy, omega)
        self.stop = threading.Event()
        self.sent: list[int] = []  # sim time of every command
        self._first_sent = threading.Event()  # set with the first command (or when _run ends)
        self._t = threading.Thread(target=self._run, daemon=True)
        assert rig.session is not None
        self._time = SimTime(rig.session, rig.cfg.keys.clock()) if rig.cfg.sim.clock == "lockstep" else None

    def _first(self, period: int) -> int:
        """Join the barrier on a tick the simulator holds for us: omnirt drive's first period."""
        assert self._time is not None
        self._time.join("drive")  # the key this session's role may ack on (security: default-deny)
        return _first_period(self._time, period, self.stop, wait_s=60.0)

    def _run(self) -> None:
        try:
            self._run_commands()
        finally:
            self._first_sent.set()

    def _run_commands(self) -> None:
        if self._time is None:
            self._run_on_clock()
            return
        st = self._time
        t = self._first(1_000_000_000 // self.rig.cfg.rates.control_hz)
        while not self.stop.is_set():
            try:
                self.rig.command(*self.twist)
            except Exception:  # noqa: BLE001 - the session may be reconnecting
                pass
            self.sent.append(t)
            self._first_sent.set()
            t += 50 * MS
            st.ack(t)
            while not st.wait_until(t, self.stop, 0.5) and not self.stop.is_set():
                st.ack(t)

    def _run_on_clock(self) -> None:
        clock = self.rig.clock
        t = clock.now
        while not self.stop.is_set():
            try:
                self.rig.command(*self.twist)
            except Exception:  # noqa: BLE001 - the session may be reconnecting
                pass
            self.sent.append(clock.now)
            self._first_sent.set()
            with clock._cond:  # noqa: SLF001 - wait on sim time, or on stop
                clock._cond.wait_for(lambda: clock.now >= t + 50 * MS or self.stop.is_set(), timeout=0.5)
                t = clock.now

    def __enter__(self) -> "Commander":
        """Start commanding; back once the first command is out (in lockstep: once this is in the
        barrier, so sim time waits for its commands from then on). Before that a flat-out
        simulator could run on for any length of sim time, as the machine's load decides."""
        self._t.start()
        if not self._first_sent.wait(90.0) or not self.sent:
            self.__exit__(None, None, None)
            raise AssertionError("the commander never got its first command out (is the simulator running?)")
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        with self.rig.clock._cond:  # noqa: SLF001
            self.rig.clock._cond.notify_all()
        self._t.join(5)
        if self._time is not None:
            self._time.close()  # leaves the barrier: the simulator waits for it no more


def kill_leftovers(run_dir: Path) -> None:
    """SIGKILL whatever of a deployment still runs (after ``down`` failed or was skipped)."""
    try:
        st = deploy.Deployment(run_dir).state
    except Exception:  # noqa: BLE001 - no state file: nothing left
        return
    for p in st.processes:
        for kill in (lambda: os.killpg(p.pgid, signal.SIGKILL), lambda: os.kill(p.pid, signal.SIGKILL)):
            try:
                kill()
            except (ProcessLookupError, PermissionError):
                pass


def first(xs: Sequence[object], pred: Callable[[object], bool]) -> object | None:
    return next((x for x in xs if pred(x)), None)


def stats(xs: Sequence[float]) -> tuple[float, float, float]:
    """(min, median, max)."""
    return min(xs), statistics.median(xs), max(xs)


_SLAVE_LINE = re.compile(r"^omnirt-slave\[[\d,]+\] \w (\d+)\.(\d{6}) (.*)$")


def slave_log_events(text: str, what: str) -> list[float]:
    """CLOCK_MONOTONIC times (s) of the slave log lines containing ``what``."""
    out = []
    for line in text.splitlines():
        m = _SLAVE_LINE.match(line)
        if m and what in m.group(3):
            out.append(int(m.group(1)) + int(m.group(2)) / 1e6)
    return out


_MASTER_LINE = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}) master \w+ (.*)$")


def master_log_events(text: str, what: str) -> list[float]:
    """Unix times (s) of the master log lines containing ``what`` (logging's asctime, ms)."""
    out = []
    for line in text.splitlines():
        m = _MASTER_LINE.match(line)
        if m and what in m.group(2):
            out.append(datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S,%f").timestamp())
    return out


def wait_wall(pred: Callable[[], bool], timeout: float, what: str) -> float:
    """Poll ``pred`` (10 ms) until true; returns the wall time it took; fails naming ``what``."""
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(0.01)
    return time.monotonic() - t0


@dataclass
class Report:
    """Figures a test measured, printed in its output (pytest -s, or on failure) and appended
    to $OMNIRT_FAULT_REPORT when set (docs/reliability.md quotes them)."""

    lines: list[str]

    def add(self, line: str) -> None:
        self.lines.append(line)
        print(line)
        path = os.environ.get("OMNIRT_FAULT_REPORT")
        if path:
            with open(path, "a") as fh:
                fh.write(line + "\n")
