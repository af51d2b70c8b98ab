"""What to run for a robot config: the process list, their command lines and the endpoints.

Pure functions of (config, options, tools): nothing is started here, so ``up`` can print or
check the whole plan before the first process exists.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Sequence
from pathlib import Path

from ._keys import keys_dir
from ..security import user_of
from ..config import BoardConfig, ConfigError, RobotConfig, local_endpoint
from ._paths import Tools
from ._qemu import QEMU_KIND, qemu_exe, qemu_paths

__all__ = ["ProcessSpec", "Plan", "make_plan", "parse_endpoint", "local_endpoint", "STOP_ORDER",
           "ROUTER_CHOICES", "ros2_node_process", "board_processes", "sim_stands_in", "serial_router_argv", "on_serial_router", "process_name"]

_ENDPOINT_RE = re.compile(r"^tcp/(\[[0-9A-Fa-f:]+\]|[^:/\s\[\]#]+):(\d{1,5})(#iface=[A-Za-z0-9_.:-]{1,15})?$")

ROUTER_CHOICES = ("auto", "start", "external")

# ``down`` stops kinds in this order: the master first (it sends zero setpoints on SIGTERM
# while the slaves still listen), then the slaves, the simulator, the router last.
STOP_ORDER = ("ros2", "master", "slave", "sim", "router")  # ros2: omnirt ros2-node, a command source


@dataclass(frozen=True)
class ProcessSpec:
    """One process to run: a unique name (log file stem), its kind and its command line."""

    name: str
    kind: str  # one of STOP_ORDER
    argv: tuple[str, ...]
    wheel: int = 0  # first wheel number for slaves
    wheels: tuple[int, ...] = ()  # every wheel a slave process (a board) carries
    ready_file: str = ""  # a path the process makes once the next ones may start (up waits for it)


@dataclass(frozen=True)
class Plan:
    robot: str
    endpoint: str  # where the router listens (as configured or --endpoint)
    connect: str  # what local processes connect to (wildcard host replaced by loopback)
    owns_port: bool  # we start the listener (master in router mode, or our router)
    processes: tuple[ProcessSpec, ...]  # in start order

    @property
    def host_port(self) -> tuple[str, int]:
        return parse_endpoint(self.endpoint)

    @property
    def connect_host_port(self) -> tuple[str, int]:
        return parse_endpoint(self.connect)


def parse_endpoint(endpoint: str, what: str = "--endpoint") -> tuple[str, int]:
    """``tcp/HOST:PORT`` → (host, port); brackets stripped from IPv6 hosts. Raises ValueError."""
    m = _ENDPOINT_RE.match(endpoint)
    if not m or not 0 < int(m.group(2)) < 65536:
        raise ValueError(f"{what}: must be an endpoint like tcp/127.0.0.1:7447 "
                         f"(tcp/HOST:PORT, port 1..65535), got {endpoint!r}")
    return m.group(1).strip("[]"), int(m.group(2))


def make_plan(cfg: RobotConfig, cfg_path: Path, tools: Tools, *, sim: bool,
              endpoint: str | None = None, router: str = "auto",
              external_router_up: bool = False, sim_speed: float | None = None,
              sim_listen: str | None = None, master: bool = True, sim_faults: Sequence[str] = (),
              sim_lane_listen: str | None = None, run_dir: Path | None = None, sim_lifted: bool = False) -> Plan:
    """The processes for ``cfg``: [router], master, [serial router], one slave process per Linux
    board (every board with ``sim``: the simulator stands in for the MCU boards too), [sim].

    A board on a serial link reaches the robot through the serial router (``omnirt router``
    listening on the SBC's end of every such link, joined to the robot's router); under ``sim``
    only Linux boards that name their own end of the line (``device``) use it, the stand-ins for
    MCU boards join over TCP. A Linux board on a serial line takes its sim HAL over TCP.

    sim_listen: with ``sim``, the simulator hosts its own router there (apart from the robot's),
    started before the slaves, and their sim HAL joins it: the robot's router carries none of the
    simulated motors' and encoders' traffic. sim_lane_listen: with ``sim``, the slaves' sim HAL
    joins the simulator's lane itself there (``omnirt sim --lane-listen``): no router at all
    between them. sim_speed: the simulator's lockstep pace.
    sim_faults: ``omnirt sim --fault`` specs (the simulated hardware's faults). master=False:
    everything but the master (calibrate and wheel-test run in its place; in router mode the
    tool is then the robot's router).

    router: in client mode, "start" runs ``omnirt router`` on the connect endpoint, "external"
    uses one already running, "auto" starts one unless ``external_router_up``. Raises ValueError
    for a bad option, ConfigError for a config that cannot be deployed.
    """
    if router not in ROUTER_CHOICES:
        raise ValueError(f"--router: must be one of {', '.join(ROUTER_CHOICES)}, got {router!r}")
    if endpoint is not None:
        parse_endpoint(endpoint)
        cfg = cfg.with_endpoint(endpoint)
    z = cfg.zenoh
    ep = z.listen[0] if z.mode == "router" else z.connect[0]
    field = "zenoh.listen[0]" if z.mode == "router" else "zenoh.connect[0]"
    try:
        parse_endpoint(ep, field)
    except ValueError as e:
        raise ConfigError(cfg.path, field, str(e).split(": ", 1)[1]) from None
    try:
        # Where this machine's processes join: the robot's own listener as loopback reaches it
        # (a robot may listen on lo and on its Wi-Fi interface, named), or its router.
        connect = z.slave_endpoint()
    except ValueError as e:
        raise ConfigError(cfg.path, field.split("[")[0], str(e)) from None
    cfg_arg = str(cfg_path.resolve())
    procs: list[ProcessSpec] = []
    start_router = z.mode == "client" and (router == "start" or (router == "auto" and not external_router_up))
    if start_router:
        procs.append(ProcessSpec("router", "router",
                                 (str(tools.python), "-m", "omnirt.router", "--listen", ep, "--robot", cfg_arg)))
    if master:
        procs.append(ProcessSpec("master", "master", (
            str(tools.omnirt), "master", "--robot", cfg_arg,
            # the file's own listeners (all of them) unless --endpoint overrode them
            *(("--listen", ep) if z.mode == "router" and endpoint is not None else ()),
            *(("--connect", connect) if z.mode == "client" else ()))))
    hal = sim_lane_listen or (local_endpoint(sim_listen) if sim_listen else None)
    serial_links, slaves = board_processes(cfg, cfg_arg, tools, connect, sim=sim, sim_connect=hal)
    bridges, qemus = qemu_processes(cfg, cfg_arg, tools, connect, run_dir) if sim else ([], [])
    procs.extend(bridges)  # each makes its board's pty before the serial router opens it
    if serial_links:
        procs.append(ProcessSpec("serial-router", "router",
                                 serial_router_argv(cfg_arg, tools, serial_links, connect)))
    sims: list[ProcessSpec] = []
    if sim:
        pace = ("--sim-speed", f"{sim_speed:g}") if sim_speed is not None else ()
        own = (("--listen", sim_listen) if sim_listen else ()) + \
            (("--lane-listen", sim_lane_listen) if sim_lane_listen else ())
        faults = tuple(a for f in sim_faults for a in ("--fault", f)) + (("--lifted",) if sim_lifted else ())
        sims.append(ProcessSpec("sim", "sim", (str(tools.omnirt), "sim", "--robot", cfg_arg, "--connect", connect,
                                               *own, *pace, *faults)))
    # The simulator first when the slaves' sim HAL joins its router, else last, as before.
    procs.extend([*sims, *slaves] if hal else [*slaves, *qemus, *sims])
    node = ros2_node_process(cfg, cfg_arg, tools, connect)
    if node is not None:
        procs.append(node)
    return Plan(robot=cfg.name, endpoint=ep, connect=connect,
                owns_port=(z.mode == "router" and master) or start_router, processes=tuple(procs))


def ros2_node_process(cfg: RobotConfig, cfg_arg: str, tools: Tools, connect: str) -> ProcessSpec | None:
    """``omnirt ros2-node`` from the ROS 2 environment, for ``[ros2] rmw = "dds"`` (else None)."""
    if not (cfg.ros2.enabled and cfg.ros2.rmw == "dds"):
        return None
    return ProcessSpec("ros2-node", "ros2", (str(tools.ros2), "ros2-node", "--robot", cfg_arg, "--connect", connect))


def board_processes(cfg: RobotConfig, cfg_arg: str, tools: Tools, connect: str, *,
                    sim: bool, sim_connect: str | None = None) -> tuple[list[str], list[ProcessSpec]]:
    """The serial links the serial router listens on, and one ``omnirt-slave`` per board that
    runs as a Linux process (every board under ``sim``: the simulator stands in for the MCU
    boards too; their sim HAL joins ``sim_connect``, default ``connect``). ``up`` and ``install``
    both build their processes here."""
    serial_links: list[str] = []
    slaves: list[ProcessSpec] = []
    for b in cfg.boards:
        on_serial = b.serial and (b.kind != "linux" or bool(b.device))
        if on_serial_router(b, sim):
            serial_links.append(b.link)
        if b.kind != "linux" and not (sim and sim_stands_in(b)):
            continue  # firmware on its board (or in QEMU, see qemu_processes) connects by itself
        if b.kind == "linux" and on_serial:
            board_connect = f"serial/{b.device}#baudrate={b.baudrate}"
        elif b.link.startswith("tcp/"):
            board_connect = local_endpoint(b.link)
        else:
            board_connect = connect
        wheel_arg = ["--wheel", str(b.wheels[0])] if len(b.wheels) == 1 else ["--wheels", ",".join(map(str, b.wheels))]
        argv = [str(tools.slave), "--robot", cfg.name, *wheel_arg, "--connect", board_connect,
                "--prefix", cfg.prefix, "--config", cfg_arg]
        if b.messages == "board":
            argv += ["--board", b.name]
        creds = keys_dir(cfg) / f"board-{b.name}.pw"
        if cfg.security.enabled and creds.exists():  # omnirt-deploy keys made this board's credentials
            argv += ["--user", user_of(cfg, f"board-{b.name}"), "--password-file", str(creds)]
        if sim:
            argv += ["--hal", "sim"]
            hal = sim_connect or connect
            if board_connect != hal:
                argv += ["--sim-connect", hal]
        slaves.append(ProcessSpec(process_name(b), "slave", tuple(argv), wheel=b.wheels[0], wheels=b.wheels))
    return serial_links, slaves


def qemu_processes(cfg: RobotConfig, cfg_arg: str, tools: Tools, connect: str,
                   run_dir: Path | None) -> tuple[list[ProcessSpec], list[ProcessSpec]]:
    """For each QEMU board under the simulator: its bridge (the link pty for the serial router
    and the wheel USART to the simulator) and QEMU running the board's image from the run
    folder (``up`` builds it there first; see _qemu)."""
    bridges: list[ProcessSpec] = []
    qemus: list[ProcessSpec] = []
    for b in cfg.boards:
        if b.kind != QEMU_KIND:
            continue
        if run_dir is None:
            raise ValueError(f"board {b.name}: a QEMU board needs the run folder for its sockets and image")
        q = qemu_paths(run_dir, b.name)
        bridges.append(ProcessSpec(f"bridge-{b.name}", "sim", (
            str(tools.omnirt), "qemu-bridge", "--robot", cfg_arg, "--board", b.name, "--socket", str(q["sim_sock"]),
            "--link-socket", str(q["link_sock"]), "--link-tty", str(q["tty"]), "--connect", connect),
            ready_file=str(q["tty"])))  # the pty the serial router opens
        elf = q["fw"] / f"omnirt-fw-{cfg.name}-{b.name}.elf"
        qemus.append(ProcessSpec(f"qemu-{b.name}", "slave", (
            qemu_exe() or "qemu-system-arm", "-M", "netduinoplus2", "-nographic", "-monitor", "none",
            "-kernel", str(elf),
            "-chardev", f"socket,id=link,path={q['link_sock']},server=on,wait=off", "-serial", "chardev:link",
            "-chardev", f"socket,id=wheels,path={q['sim_sock']},server=on,wait=off", "-serial", "chardev:wheels"),
            wheel=b.wheels[0], wheels=b.wheels))
    return bridges, qemus


def sim_stands_in(b: BoardConfig) -> bool:
    """Whether, under ``sim``, a Linux slave process on the simulator replaces board ``b``: every
    firmware board but a QEMU one, whose own image runs (Linux boards run under sim as they are,
    with the sim HAL)."""
    return b.kind not in ("linux", QEMU_KIND)


def on_serial_router(b: BoardConfig, sim: bool) -> bool:
    """Whether the serial router listens on ``b``'s link: a board on a serial line (a Linux
    board only when it names its own end, ``device``); under ``sim`` only Linux boards, the
    stand-ins for MCU boards joining over TCP, and QEMU boards (their firmware is real)."""
    return b.serial and (b.kind != "linux" or bool(b.device)) and not (sim and sim_stands_in(b))


def process_name(b: BoardConfig) -> str:
    """The name of ``b``'s omnirt-slave process (its log, its unit): ``slave-<n>`` for a wheel
    of a file without [[boards]], else ``board-<name>``."""
    return f"slave-{b.wheels[0]}" if b.implied else f"board-{b.name}"


def serial_router_argv(cfg_arg: str, tools: Tools, links: list[str], connect: str) -> tuple[str, ...]:
    """``omnirt router`` listening on the boards' serial lines, joined to the robot's router."""
    argv = [str(tools.python), "-m", "omnirt.router"]
    for link in links:
        argv += ["--listen", link]
    return (*argv, "--connect", connect, "--robot", cfg_arg, "--as", "serial-router")
