"""Bring a robot's processes up, look at them, stop them: the engine behind ``omnirt-deploy``
and the API the demo and the integration tests use (``up``/``status``/``down``/``restart``)."""

from __future__ import annotations

import os
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import zenoh

from .. import messages as M
from ..config import ZW_LOCATOR_MAX, ConfigError, RobotConfig, load_robot
from ..hints import deploy_command
from ..security import Credentials, CredentialsError, credentials
from . import _proc
from ._health import HealthSnapshot, StatusWatch
from ._keys import KeyError_, make_keys
from ._firmware import FirmwareError, build_firmware
from ._paths import Tools, default_run_base, default_run_dir
from ._qemu import QEMU_KIND, qemu_exe, qemu_paths, qemu_robot
from ._plan import STOP_ORDER, Plan, ProcessSpec, make_plan, parse_endpoint, sim_stands_in
from ._state import (DeployState, NothingDeployed, ProcRecord, StateError, WheelRecord, load_state,
                     remove_state, save_state, state_path)

__all__ = ["DeployError", "Deployment", "ProcStatus", "WheelStatus", "StatusReport", "up", "down",
           "status", "restart", "resolve_run_dir", "tail", "log_path", "DEFAULT_WAIT_S",
           "DEFAULT_GRACE_S", "refuse_running"]

DEFAULT_WAIT_S = 30.0  # until every wheel is healthy
DEFAULT_GRACE_S = 5.0  # SIGTERM → SIGKILL
_LISTEN_WAIT_S = 20.0  # for the router/master to accept connections
_TAIL_LINES = 15

Log = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


class DeployError(RuntimeError):
    """Something could not be started, checked or stopped; ``str()`` says what and why."""


@dataclass(frozen=True)
class ProcStatus:
    name: str
    kind: str
    pid: int
    running: bool
    uptime_s: float | None
    log: str
    argv: tuple[str, ...]


@dataclass(frozen=True)
class WheelStatus:
    number: int
    name: str
    host: str
    health: str  # healthy | unhealthy | lost | unknown


@dataclass(frozen=True)
class StatusReport:
    robot: str
    run_dir: Path
    endpoint: str
    processes: tuple[ProcStatus, ...]
    wheels: tuple[WheelStatus, ...]
    master_state: int | None  # Status.state, None when no status was seen
    note: str = ""  # why wheel health is unknown
    reflash: tuple[str, ...] = ()  # boards that report in a message version this checkout does not read

    @property
    def down(self) -> list[str]:
        return [p.name for p in self.processes if not p.running]

    @property
    def unhealthy(self) -> list[int]:
        return [w.number for w in self.wheels if w.health != "healthy"]

    @property
    def ok(self) -> bool:
        return not self.down and not self.unhealthy


def log_path(run_dir: Path, name: str) -> Path:
    return run_dir / "logs" / f"{name}.log"


def tail(path: Path | str, n: int) -> list[str]:
    """The last ``n`` lines of a text file (empty when it does not exist)."""
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as f:
            return [line.rstrip("\n") for line in deque(f, maxlen=n)]
    except FileNotFoundError:
        return []


def resolve_run_dir(run_dir: Path | str | None = None, robot_toml: Path | str | None = None) -> Path:
    """The run dir named by ``run_dir``, by a robot config (its name), or else the only one
    with a state file under the default base. Raises DeployError when ambiguous, NothingDeployed
    when there is none."""
    if run_dir is not None:
        return Path(run_dir)
    if robot_toml is not None:
        return default_run_dir(load_robot(robot_toml).name)
    base = default_run_base()
    found = sorted(p.parent for p in base.glob("*/deploy.json")) if base.is_dir() else []
    if len(found) == 1:
        return found[0]
    if not found:
        raise NothingDeployed(f"nothing deployed under {base}")
    raise DeployError(f"several deployments under {base}: {', '.join(p.name for p in found)}; "
                      "give --run-dir DIR or ROBOT.toml")


def _running(p: ProcRecord) -> bool:
    return _proc.is_running(p.pid, p.start_ticks)


def _spawn(spec: ProcessSpec, run_dir: Path, *, append: bool) -> ProcRecord:
    log = log_path(run_dir, spec.name)
    with open(log, "a" if append else "w", encoding="utf-8") as f:
        f.write(f"=== omnirt-deploy {time.strftime('%Y-%m-%d %H:%M:%S')}: {' '.join(spec.argv)}\n")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    st = _proc.spawn_detached(spec.argv, log, cwd=run_dir, env=env)
    return ProcRecord(name=spec.name, kind=spec.kind, argv=list(spec.argv), pid=st.pid, pgid=st.pgid,
                      start_ticks=st.start_ticks, started_at=time.time(), log=str(log), wheel=spec.wheel,
                      wheels=list(spec.wheels))


def _log_tails(st: DeployState, names: Iterable[str], n: int = _TAIL_LINES) -> str:
    out = []
    for name in names:
        p = st.proc(name)
        if p is None:
            continue
        lines = tail(p.log, n)
        state = "running" if _running(p) else "NOT RUNNING"
        out.append(f"--- {name} (pid {p.pid}, {state}), last {len(lines)} lines of {p.log}:")
        out += [f"    {line}" for line in lines] or ["    (empty)"]
    return "\n".join(out)


def _wheel_status(st: DeployState, snap: HealthSnapshot | None) -> tuple[WheelStatus, ...]:
    n = len(st.wheels)
    healthy = snap.healthy(n) if snap else set()
    lost = snap.lost(n) if snap else set()
    seen = snap is not None and snap.status is not None
    return tuple(WheelStatus(w.number, w.name, w.host,
                             "unknown" if not seen else "healthy" if w.number in healthy
                             else "lost" if w.number in lost else "unhealthy")
                 for w in st.wheels)


# What the master and the boards exchange; every part started from this checkout speaks these.
BOARD_MESSAGES = (M.WheelSetpoint, M.WheelState, M.WheelConfig, M.WheelTest, M.BoardSetpoint, M.BoardState)


def versions_line() -> str:
    return "messages: " + ", ".join(f"{c.__name__} v{c.VERSION}" for c in BOARD_MESSAGES)


def _reflash_lines(st: DeployState, snap: HealthSnapshot | None) -> list[str]:
    """A line per board that reports in a version this checkout does not read, naming the fix."""
    if snap is None or not snap.foreign:
        return []
    try:
        cfg: RobotConfig | None = load_robot(st.config)
    except ConfigError:
        cfg = None
    out = []
    for who, msg, v in snap.foreign:
        kind, _, name = who.partition(" ")
        board = name
        if kind == "wheel" and cfg is not None and name.isdigit() and any(w.number == int(name) for w in cfg.wheels):
            board = cfg.board_of(int(name)).name
        ours = getattr(M, msg).VERSION
        out.append(f"{who} sends {msg} v{v}, this checkout reads v{ours}: board {board} runs firmware built from "
                   f"another schema; reflash it ({deploy_command()} firmware --robot {st.config} --board {board}, "
                   "then flash as it prints)")
    return out


def _all_healthy(n: int) -> Callable[[HealthSnapshot], bool]:
    return lambda snap: len(snap.healthy(n)) == n


def _slave_name(st: DeployState, wheel: int) -> str | None:
    return next((p.name for p in st.processes
                 if p.kind == "slave" and (p.wheel == wheel or wheel in p.wheels)), None)


def _wait_healthy(st: DeployState, timeout_s: float, log: Log, fresh_wheel: int = 0) -> None:
    """Wait until the master reports every wheel healthy; DeployError naming the rest.
    fresh_wheel: also wait for a WheelState of that wheel (from a just restarted slave, so that
    a Status from before its restart does not count)."""
    n = len(st.wheels)
    log(f"waiting up to {timeout_s:g} s for {n} wheels to report healthy on {st.status_key}")

    def died() -> bool:
        return any(not _running(p) for p in st.processes)

    healthy = _all_healthy(n)
    extra = st.keys.wheel_state(fresh_wheel) if fresh_wheel else None
    try:
        with StatusWatch(st.connect, st.status_key, connect_timeout_s=min(timeout_s, 10.0),
                         extra_key=extra, creds=_monitor_creds(st), versions_of=st.keys) as watch:
            snap = watch.wait(lambda s: healthy(s) and (extra is None or s.extra > 0), timeout_s,
                              abort=died)
    except zenoh.ZError as e:
        raise DeployError(f"cannot open a Zenoh session to {st.connect}: {e}\n"
                          + _log_tails(st, [p.name for p in st.processes])) from None
    if len(snap.healthy(n)) == n and (extra is None or snap.extra > 0):
        return
    dead = [p.name for p in st.processes if not _running(p)]
    lines = []
    if dead:
        lines.append(f"exited during start-up: {', '.join(dead)}")
    if snap.status is None:
        lines.append(f"no status from the master on {st.status_key} within {timeout_s:g} s")
        names = dead + [p.name for p in st.processes if p.kind == "master" and p.name not in dead]
    else:
        names = list(dead)
        if extra is not None and snap.extra == 0:
            lines.append(f"no state from the restarted slave on {extra}")
            names.append(_slave_name(st, fresh_wheel) or "")
        for w in _wheel_status(st, snap):
            if w.health != "healthy":
                slave = _slave_name(st, w.number)
                where = slave or f"{w.host} board"
                lines.append(f"wheel {w.number} ({w.name}, {where}) is {w.health}")
                if slave and slave not in names:
                    names.append(slave)
        names += [p.name for p in st.processes if p.kind == "master" and p.name not in names]
    lines += _reflash_lines(st, snap)
    raise DeployError("\n".join(lines) + "\n" + _log_tails(st, names))


class Deployment:
    """A running deployment in ``run_dir`` (its deploy.json). Use as a context manager to
    bring it down on exit."""

    def __init__(self, run_dir: Path | str) -> None:
        self.run_dir = Path(run_dir)

    @property
    def state(self) -> DeployState:
        return load_state(self.run_dir)

    @property
    def endpoint(self) -> str:
        """What a client on this machine connects to."""
        return self.state.connect

    def status(self, look_s: float = 2.0) -> StatusReport:
        return status(self.run_dir, look_s)

    def down(self, grace_s: float = DEFAULT_GRACE_S) -> list[str]:
        return down(self.run_dir, grace_s)

    def restart(self, name: str, wait_healthy_s: float = DEFAULT_WAIT_S) -> ProcRecord:
        return restart(self.run_dir, name, wait_healthy_s=wait_healthy_s)

    def __enter__(self) -> "Deployment":
        return self

    def __exit__(self, *exc: object) -> None:
        if state_path(self.run_dir).exists():
            self.down()


def refuse_running(run_dir: Path) -> None:
    """DeployError when a deployment in ``run_dir`` still has a live process."""
    _refuse_duplicate(run_dir)


def _refuse_duplicate(run_dir: Path) -> None:
    try:
        old = load_state(run_dir)
    except StateError:
        if state_path(run_dir).exists():
            raise
        return
    live = [f"{p.name} (pid {p.pid})" for p in old.processes if _running(p)]
    if live:
        raise DeployError(f"robot {old.robot!r} is already up from {run_dir} ({', '.join(live)}); "
                          f"run `{deploy_command()} down --run-dir {run_dir}` first")


def _monitor_creds(st: DeployState) -> Credentials | None:
    """The monitor's credentials for the deployed robot (deploy watches its Status as the monitor)."""
    try:
        return credentials(load_robot(st.config), "monitor")
    except (ConfigError, CredentialsError) as e:
        raise DeployError(f"cannot watch {st.robot}'s status: {e}") from None


def _lane_built() -> bool:
    """Whether ``omnirt sim`` finds its C lane (it looks in the same place, OMNISIM_LANE first)."""
    from omnisim import lane_library
    return lane_library() is not None


def _lane_locator(rdir: Path) -> str:
    """Where the sim's lane listens for the slaves: a Unix socket in the run folder (one kernel
    hop, a file only this user may open; the sim removes it at exit), or TCP on loopback when
    the folder's path is too long for a zw locator."""
    sock = rdir.resolve() / "sim-lane.sock"
    if len(str(sock).encode()) <= ZW_LOCATOR_MAX:  # what the slaves' zw client can dial
        return f"unixsock-stream/{sock}"
    return f"tcp/127.0.0.1:{_proc.free_port()}"


def up(cfg_path: Path | str, sim: bool = True, run_dir: Path | str | None = None,
       endpoint: str | None = None, wait_healthy_s: float = DEFAULT_WAIT_S, *, router: str = "auto",
       tools: Tools | None = None, grace_s: float = DEFAULT_GRACE_S, log: Log = _quiet,
       sim_speed: float | None = None, sim_router: bool = True, master: bool = True,
       sim_faults: Sequence[str] = (), sim_lane: bool | str | None = None, qemu: bool = False,
       sim_lifted: bool = False) -> Deployment:
    """Validate ``cfg_path``, start its processes detached, wait until every wheel is healthy.

    sim: run the simulator (and sim-HAL slaves for every wheel). sim_speed: its lockstep pace
    (sim seconds per wall second; None: flat out, as tests want; the CLI's default is 1).
    sim_router: the simulator hosts its own router for its motors' and encoders' traffic (False:
    that traffic goes through the robot's router, as before; benchmarks compare the two).
    sim_lane: the slaves' sim HAL joins the simulator's lane directly instead (no router between
    them at all), and sim_router is moot; None (the default): whenever the sim runs lockstep and
    its C lane (build/libomsimlane.so) is there; a string: the lane listens on that locator
    (default: a Unix socket in the run folder, see ``_lane_locator``; benchmarks compare TCP).
    master=False: everything but the master (calibrate runs in its place); nothing waits for
    health then, since the master is what reports it. sim_faults: the simulated hardware's faults;
    sim_lifted: its wheels off the ground (omnirt sim --lifted). endpoint: ``tcp/HOST:PORT``
    replacing the config's router endpoint. router: client-mode configs only, see ``make_plan``.
    qemu: with ``sim``, the file's firmware boards run their images in QEMU against the simulator
    (a derived file in the run folder, see _qemu).
    Raises ConfigError (nothing started), DeployError (what was started is stopped again).
    """
    cfg_file = Path(cfg_path)
    cfg: RobotConfig = load_robot(cfg_file)
    tools = tools or Tools.default()
    rdir = Path(run_dir) if run_dir is not None else default_run_dir(cfg.name)
    _refuse_duplicate(rdir)
    if qemu:
        if not sim:
            raise DeployError("--qemu runs the robot's firmware against the simulator: give --sim too")
        if qemu_exe() is None:
            raise DeployError("--qemu: qemu-system-arm not found (./setup.sh installs Debian's qemu-system-arm)")
        try:
            cfg_file, qemu_boards = qemu_robot(cfg, rdir)
        except ValueError as e:
            raise DeployError(str(e)) from None
        log(f"--qemu: board{'s' if len(qemu_boards) > 1 else ''} {', '.join(qemu_boards)} of {cfg.path} run their "
            f"firmware in QEMU; they run {cfg_file} (control and reports at 50 Hz, the wheel loop at 200 Hz, "
            "the simulator in real time: what an emulated UART carries)")
        cfg = load_robot(cfg_file)
        sim_lane, sim_router = False, False  # the bridge meets the simulator on the robot's router
    if cfg.security.enabled:  # the parts' credentials: made on the first up, kept after
        try:
            keys = make_keys(cfg)
        except KeyError_ as e:
            raise DeployError(str(e)) from None
        if keys.created:
            log(f"security: made credentials for {', '.join(keys.created)} in {keys.folder} "
                f"({deploy_command()} keys ROBOT.toml --rotate replaces them)")
    for b in cfg.boards if sim else ():
        if b.kind == QEMU_KIND:  # the image QEMU boots, built for this file
            try:
                fw = build_firmware(cfg_file, board=b.name, out_dir=qemu_paths(rdir, b.name)["fw"])
            except FirmwareError as e:
                raise DeployError(str(e)) from None
            log(f"built {fw.elf}")
    try:
        # The slaves on the sim's lane, or else the sim's own router, on a port of loopback: the
        # 1 kHz motor and encoder traffic never passes through the master's router (docs/sim.md).
        if sim_lane is None:
            sim_lane = sim and sim_router and cfg.sim.clock == "lockstep" and _lane_built()
        sim_listen = f"tcp/127.0.0.1:{_proc.free_port()}" if sim and sim_router and not sim_lane else None
        sim_lane_listen = (sim_lane if isinstance(sim_lane, str) else _lane_locator(rdir)) if sim and sim_lane else None
        pre = make_plan(cfg, cfg_file, tools, sim=sim, endpoint=endpoint, router=router, sim_speed=sim_speed,
                        sim_listen=sim_listen, master=master, sim_faults=sim_faults, sim_lane_listen=sim_lane_listen, run_dir=rdir,
                        sim_lifted=sim_lifted)
    except ValueError as e:
        raise DeployError(str(e)) from None
    log(cfg.layout())
    log(versions_line() + " (every part started here; a board flashed before speaks its own: status names it)")
    if sim:
        for b in cfg.boards:
            if sim_stands_in(b):
                log(f"--sim: board {b.name} ({b.kind}{', ' + b.link if b.link else ''}) is not used: its wheels "
                    f"{', '.join(map(str, b.wheels))} run as Linux slave processes on the simulator")
    external_up = False
    if cfg.zenoh.mode == "client" and router != "start":
        external_up = _proc.port_accepts(*pre.connect_host_port)
        if router == "external" and not external_up:
            raise DeployError(f"--router external: no router accepts connections at {pre.connect}")
    plan: Plan = make_plan(cfg, cfg_file, tools, sim=sim, endpoint=endpoint, router=router,
                           external_router_up=external_up, sim_speed=sim_speed, sim_listen=sim_listen,
                           sim_lane_listen=sim_lane_listen, run_dir=rdir,
                           master=master, sim_faults=sim_faults, sim_lifted=sim_lifted)
    problems = tools.missing(need_slave=any(p.kind == "slave" for p in plan.processes),
                             need_ros2=any(p.kind == "ros2" for p in plan.processes))
    if problems:
        raise DeployError("cannot deploy, nothing started:\n  " + "\n  ".join(problems))
    if plan.owns_port and _proc.port_in_use(*plan.host_port):
        raise DeployError(f"{plan.endpoint}: port {plan.host_port[1]} is already in use (another robot "
                          "or deployment?); stop it or choose another with --endpoint")
    if external_up:
        log(f"using the router already listening at {plan.connect}")

    (rdir / "logs").mkdir(parents=True, exist_ok=True)
    st = DeployState(robot=cfg.name, prefix=cfg.prefix, config=str(cfg_file.resolve()),
                     endpoint=plan.endpoint, connect=plan.connect, sim=sim, owns_port=plan.owns_port,
                     created_at=time.time(),
                     wheels=[WheelRecord(w.number, w.name, w.host) for w in cfg.wheels])
    # The process whose listening port the others connect to: wait for it before starting them.
    listener = ("router" if any(p.kind == "router" for p in plan.processes)
                else "master" if plan.owns_port else None)
    try:
        for spec in plan.processes:
            rec = _spawn(spec, rdir, append=False)
            st.processes.append(rec)
            save_state(rdir, st)  # after each start: a crash here still leaves a stoppable record
            log(f"started {spec.name:9} pid {rec.pid}")
            if spec.ready_file:  # what the next processes need from it (a bridge's pty)
                ready = Path(spec.ready_file)
                deadline = time.monotonic() + _LISTEN_WAIT_S
                while not ready.exists() and time.monotonic() < deadline and _running(rec):
                    time.sleep(0.05)
                if not ready.exists():
                    raise DeployError(f"{spec.name} made no {ready}\n" + _log_tails(st, [spec.name]))
            if spec.name == listener:
                host, port = plan.connect_host_port
                if not _proc.wait_port_accepts(host, port, _LISTEN_WAIT_S, [(rec.pid, rec.start_ticks)]):
                    raise DeployError(f"{spec.name} does not accept connections on {plan.connect}\n"
                                      + _log_tails(st, [spec.name]))
        if wait_healthy_s > 0 and master:
            _wait_healthy(st, wait_healthy_s, log)
    except BaseException as e:
        msg = str(e) if isinstance(e, DeployError) else f"{type(e).__name__}: {e}"
        try:
            down(rdir, grace_s)
        except DeployError as e2:
            msg += f"\nand stopping what was started failed: {e2}"
        if isinstance(e, (DeployError, OSError)):
            raise DeployError(f"up {cfg.name} failed (everything started was stopped):\n{msg}") from None
        raise
    return Deployment(rdir)


def status(run_dir: Path | str, look_s: float = 2.0) -> StatusReport:
    """Processes (alive and the same process as started) and wheel health (a short look at the
    master's status, when the master runs). Raises StateError when nothing is deployed."""
    rdir = Path(run_dir)
    st = load_state(rdir)
    procs = tuple(ProcStatus(p.name, p.kind, p.pid, r, _proc.uptime_s(p.start_ticks) if r else None,
                             p.log, tuple(p.argv))
                  for p in st.processes for r in (_running(p),))
    snap: HealthSnapshot | None = None
    note = ""
    master = next((p for p in procs if p.kind == "master"), None)
    if master is None or not master.running:
        note = "master not running"
    elif look_s > 0:
        n = len(st.wheels)
        try:
            with StatusWatch(st.connect, st.status_key, connect_timeout_s=min(look_s, 2.0),
                             creds=_monitor_creds(st), versions_of=st.keys) as watch:
                # Return on the first all-healthy Status; otherwise look for the whole look_s.
                snap = watch.wait(_all_healthy(n), look_s)
        except zenoh.ZError as e:
            note = f"cannot reach {st.connect}: {e}"
        if snap is not None and snap.status is None:
            note = f"no status on {st.status_key} within {look_s:g} s"
    return StatusReport(st.robot, rdir, st.connect, procs, _wheel_status(st, snap),
                        snap.status.state if snap and snap.status else None, note, tuple(_reflash_lines(st, snap)))


def down(run_dir: Path | str, grace_s: float = DEFAULT_GRACE_S) -> list[str]:
    """Stop everything ``up`` started, master first (zero setpoints), then slaves, sim, router;
    SIGTERM, SIGKILL after ``grace_s``. Verifies no process and no listening port is left, then
    removes the state file. Returns report lines; raises DeployError when something remains."""
    rdir = Path(run_dir)
    st = load_state(rdir)
    lines: list[str] = []
    for kind in STOP_ORDER:
        group = [p for p in st.processes if p.kind == kind]
        if not group:
            continue
        live = [p for p in group if _running(p)]
        killed = _proc.stop_group([(p.pid, p.pgid, p.start_ticks) for p in group], grace_s)
        for p in group:
            how = ("was not running" if p not in live else
                   f"killed (SIGKILL after {grace_s:g} s)" if p.pid in killed else "stopped")
            lines.append(f"{p.name:9} pid {p.pid:<7} {how}")
    left = [f"{p.name} (pid {p.pid})" for p in st.processes if _running(p)]
    left += [f"pid {m} in group of {p.name}" for p in st.processes
             if p.pgid > 1 and p.pgid != os.getpgrp() for m in _proc.group_members(p.pgid)]
    if st.owns_port:
        host, port = parse_endpoint(st.endpoint)
        deadline = time.monotonic() + 2.0
        while _proc.port_in_use(host, port) and time.monotonic() < deadline:
            time.sleep(0.05)
        if _proc.port_in_use(host, port):
            left.append(f"port {port} on {host} still listening")
    if left:
        raise DeployError(f"down {st.robot}: still there after stopping: {', '.join(left)} "
                          f"(state kept in {state_path(rdir)})")
    remove_state(rdir)
    if st.owns_port or not _proc.port_in_use(*parse_endpoint(st.endpoint)):
        lines.append(f"{st.robot}: all processes stopped, {st.endpoint} released")
    else:  # a router this deployment joined and did not start
        lines.append(f"{st.robot}: all processes stopped; the router at {st.endpoint} was not started by this "
                     "deployment and is left running")
    return lines


def restart(run_dir: Path | str, name: str, *, wait_healthy_s: float = DEFAULT_WAIT_S,
            grace_s: float = DEFAULT_GRACE_S, log: Log = _quiet) -> ProcRecord:
    """Stop process ``name`` (if it runs) and start it again with the same command line; then
    wait until every wheel is healthy again (``wait_healthy_s`` 0: do not wait)."""
    rdir = Path(run_dir)
    st = load_state(rdir)
    old = st.proc(name)
    if old is None:
        raise DeployError(f"no process {name!r} in {rdir}; known: {', '.join(p.name for p in st.processes)}")
    _proc.stop_group([(old.pid, old.pgid, old.start_ticks)], grace_s)
    if _running(old):
        raise DeployError(f"{name} (pid {old.pid}) does not stop")
    listener = st.owns_port and (old.kind == "router" or (old.kind == "master" and not st.proc("router")))
    if listener:
        host, port = parse_endpoint(st.endpoint)
        deadline = time.monotonic() + grace_s
        while _proc.port_in_use(host, port) and time.monotonic() < deadline:
            time.sleep(0.05)
    spec = ProcessSpec(old.name, old.kind, tuple(old.argv), old.wheel, tuple(old.wheels))
    new = _spawn(spec, rdir, append=True)
    st.processes[st.processes.index(old)] = new
    save_state(rdir, st)
    log(f"restarted {name}: pid {new.pid}")
    if listener:
        host, port = parse_endpoint(st.connect)
        if not _proc.wait_port_accepts(host, port, _LISTEN_WAIT_S, [(new.pid, new.start_ticks)]):
            raise DeployError(f"{name} does not accept connections on {st.connect}\n" + _log_tails(st, [name]))
    if wait_healthy_s > 0:
        try:
            _wait_healthy(st, wait_healthy_s, log, fresh_wheel=new.wheel if new.kind == "slave" else 0)
        except DeployError as e:
            raise DeployError(f"restart {name}: {e}") from None
    return new


