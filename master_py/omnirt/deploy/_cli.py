"""``omnirt-deploy`` argument parsing and printing; the work is in the other modules."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path
from typing import TextIO

from .._args import Renamed, add_seconds, add_sim_speed
from ..config import ConfigError
from .._args import one_robot
from ..hints import deploy_command
from . import _runner
from ._firmware import FirmwareError, build_firmware
from ._paths import Tools
from ._plan import ROUTER_CHOICES, parse_endpoint
from ._runner import DeployError, StatusReport, versions_line
from ._state import NothingDeployed, StateError, load_state
from ._systemd import install

__all__ = ["main", "build_parser", "format_status"]

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2
_STATE_NAMES = {0: "starting", 1: "running", 2: "stopped (no command)", 3: "fault"}


def _fmt_uptime(s: float | None) -> str:
    if s is None:
        return "-"
    s = int(s)
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


def format_status(r: StatusReport) -> str:
    """The status table: processes, then wheels."""
    lines = [f"robot {r.robot}   endpoint {r.endpoint}   run dir {r.run_dir}", "",
             f"{'PROCESS':10} {'PID':>7}  {'STATE':5}  {'UPTIME':>8}  COMMAND"]
    for p in r.processes:
        cmd = " ".join(Path(a).name if i == 0 else a for i, a in enumerate(p.argv))
        lines.append(f"{p.name:10} {p.pid:>7}  {'up' if p.running else 'DOWN':5}  "
                     f"{_fmt_uptime(p.uptime_s):>8}  {cmd}")
    lines += ["", f"{'WHEEL':5}  {'NAME':14} {'HOST':6} HEALTH"]
    for w in r.wheels:
        lines.append(f"{w.number:<5}  {w.name:14} {w.host:6} {w.health}")
    state = _STATE_NAMES.get(r.master_state, str(r.master_state)) if r.master_state is not None else "-"
    lines.append(f"\nmaster state: {state}" + (f"   ({r.note})" if r.note else ""))
    lines.append(versions_line())
    lines += list(r.reflash)
    return "\n".join(lines)


def _run_dir_args(p: argparse.ArgumentParser, positional: bool) -> None:
    """The deployed robot: --robot FILE everywhere, and the file alone where no other word comes
    first (status, down); --run-dir DIR instead."""
    if positional:
        p.add_argument("robot_pos", nargs="?", metavar="ROBOT.toml", help="the deployed robot's config")
    p.add_argument("--robot", metavar="ROBOT.toml", help="the deployed robot's config")
    p.add_argument("--run-dir", type=Path, metavar="DIR",
                   help="run dir of the deployment (default: run/<robot>, or the only one there)")


def _config_args(p: argparse.ArgumentParser) -> None:
    """The robot file, positional or as --robot FILE (the spelling every omnirt tool takes)."""
    p.add_argument("config", nargs="?", metavar="ROBOT.toml", help="the robot file (or --robot FILE)")
    p.add_argument("--robot", dest="robot_file", metavar="FILE", help="the robot file")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="omnirt-deploy", description="start, check, stop and install the "
                                 "processes of an omnirt robot (docs/deploy.md)")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    p = sub.add_parser("up", help="validate a robot config, start its processes, wait until healthy")
    _config_args(p)
    p.add_argument("--sim", action="store_true", help="run the simulator in place of motors and encoders")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="with --sim: a fault of the simulated hardware (omnirt sim --fault; docs/sim.md), repeatable")
    p.add_argument("--qemu", action="store_true",
                   help="with --sim: the file's firmware boards run their own images in QEMU against the "
                        "simulator (at the rates an emulated UART carries; docs/hardware.md, QEMU)")
    p.add_argument("--no-master", dest="master", action="store_false",
                   help="everything but the master (for omnirt calibrate or wheel-test, which take its place)")
    add_sim_speed(p, "with --sim in lockstep: sim seconds per wall second (default 1, real time, so "
                     "teleop and the monitor see the robot's own speed; max: flat out, as tests run)", 1.0)
    p.add_argument("--run-dir", type=Path, metavar="DIR", help="default: $OMNIRT_RUN_DIR/<robot> or run/<robot>")
    p.add_argument("--listen", "--endpoint", dest="listen", metavar="tcp/HOST:PORT", action=Renamed, old=("--endpoint",),
                   help="the robot's router listens here, in place of the config's endpoint")
    p.add_argument("--timeout", type=float, default=_runner.DEFAULT_WAIT_S, metavar="S",
                   help=f"wait this long for every wheel to be healthy (default {_runner.DEFAULT_WAIT_S:g}; 0: don't wait)")
    p.add_argument("--router", choices=ROUTER_CHOICES, default="auto",
                   help="client-mode configs: start a router, use a running one, or start one only "
                        "when none listens (auto, default)")

    p = sub.add_parser("calibrate", help="check and fix motor/encoder directions and wheel numbering in one "
                                         "command: the robot up without its master, omnirt calibrate, down")
    _in_place_args(p, "a wiring fault of the simulated hardware (motor_inverted:2, swap:1:2, ...)", "the fix")
    p.add_argument("--assume-motion", choices=("ok",), help="hardware: take every body motion as expected "
                   "(wheels lifted), check only the encoders")

    p = sub.add_parser("characterize", help="fit each wheel's motor model and write the gains in one command: the "
                                            "robot up without its master, omnirt characterize, down")
    _in_place_args(p, "a fault of the simulated hardware (dead_motor:2, ...)", "the gains")
    p.add_argument("--lifted", action="store_true", help="the wheels off the ground (with --sim: the simulator's too)")
    p.add_argument("--qemu", action="store_true", help="with --sim: the file's firmware boards run their images in QEMU")
    p.add_argument("--wheel", type=int, action="append", metavar="N", help="with --lifted: only wheel N (repeatable)")
    p.add_argument("--bandwidth", type=float, metavar="HZ", help="closed-loop bandwidth for the PI gains (default 7)")
    p.add_argument("--plot", type=Path, metavar="FILE.png", help="also plot the data against the fitted models")
    p.add_argument("--rerun", nargs="?", const="", metavar="URL|FILE.rrd",
                   help="and send the same series to a rerun viewer (default: this machine's) or an .rrd file")

    p = sub.add_parser("status", help="processes and wheel health; non-zero exit when anything is down")
    _run_dir_args(p, positional=True)
    add_seconds(p, "how long to listen for status (default 2)", 2.0, old=("--look",))

    p = sub.add_parser("logs", help="print (or follow) the processes' logs")
    p.add_argument("process", nargs="?", help="one process (master, slave-1, sim, router); default all")
    p.add_argument("-n", type=int, default=20, metavar="N", help="last N lines (default 20)")
    p.add_argument("-f", "--follow", action="store_true", help="keep printing new lines (Ctrl-C stops)")
    _run_dir_args(p, positional=False)

    p = sub.add_parser("down", help="stop everything (master first), check nothing is left")
    _run_dir_args(p, positional=True)
    p.add_argument("--grace", type=float, default=_runner.DEFAULT_GRACE_S, metavar="S",
                   help="SIGTERM to SIGKILL delay")

    p = sub.add_parser("restart", help="restart one process with its original command line")
    p.add_argument("process")
    _run_dir_args(p, positional=False)
    p.add_argument("--timeout", type=float, default=_runner.DEFAULT_WAIT_S, metavar="S",
                   help="wait this long for every wheel to be healthy again (0: don't wait)")

    p = sub.add_parser("install", help="write systemd units and /etc/omnirt/<robot>.toml")
    _config_args(p)
    p.add_argument("--root", type=Path, metavar="DIR", help="write under DIR (nothing is enabled)")
    p.add_argument("--user", metavar="USER", help="User= of the services (default: the invoking user)")
    p.add_argument("--venv", type=Path, metavar="DIR", help="venv whose bin/omnirt the units run")
    p.add_argument("--slave-bin", type=Path, metavar="PATH", help="omnirt-slave the units run")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--router", dest="router", action="store_true", default=None,
                   help="also a router unit (default: when the config is in client mode)")
    g.add_argument("--no-router", dest="router", action="store_false")

    p = sub.add_parser("keys", help="make each part's credentials (usrpwd) outside the repository")
    _config_args(p)
    p.add_argument("--dir", type=Path, metavar="DIR", help="default: $OMNIRT_KEYS/<robot> or ~/.config/omnirt/keys/<robot>")
    p.add_argument("--rotate", action="store_true", help="new passwords for every part and a new TLS CA (the old ones and every "
                        "exported certificate stop working)")
    p.add_argument("--for", dest="part", metavar="PART", help="with --export: the part to export (e.g. teleop)")
    p.add_argument("--export", type=Path, metavar="FILE", help="write PART's user and password to FILE (0600), "
                   "and a TLS client certificate when the robot has a tls/ listener; for ros2 also FILE's .json5, "
                   "the session config rmw_zenoh reads (ZENOH_SESSION_CONFIG_URI)")
    p.add_argument("--host", metavar="NAME", help="with --for ros2: the robot's address in the session config when it "
                   "listens on a wildcard address (default: this machine's name)")

    p = sub.add_parser("firmware", help="build one board's MCU firmware and print its size and how to flash it")
    _config_args(p)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--board", metavar="NAME", help="the [[boards]] name")
    g.add_argument("--wheel", type=int, metavar="N", help="the board that carries wheel N")
    p.add_argument("--out", type=Path, metavar="DIR", help="default: build/firmware/<robot>/<board>")
    return ap


def _keys_cmd(args: argparse.Namespace) -> int:
    from ..config import load_robot
    from . import _keys
    cfg = load_robot(args.config)
    try:
        if args.export is not None or args.part is not None:
            if args.export is None or args.part is None:
                _err("keys: --for PART and --export FILE go together")
                return EXIT_USAGE
            files = _keys.export_part(cfg, args.part, args.export, args.dir, host=args.host)
            out = files[0]
            tls = " and TLS client certificate" if _keys.has_tls(cfg) else ""
            if args.part == "ros2":
                print(f"the ROS 2 part's session config for rmw_zenoh written to {files[1]} (mode 0600; its TLS "
                      "identity, if any, inline). Copy it to the ROS 2 machine and run there: export "
                      f"RMW_IMPLEMENTATION=rmw_zenoh_cpp ZENOH_SESSION_CONFIG_URI=$PWD/{files[1].name}")
            print(f"{args.part}'s credentials{tls} for {cfg.name} written to {out} (mode 0600); copy it to "
                  f"the other machine, set OMNIRT_CREDENTIALS={out.name} there, and remove it here")
            return EXIT_OK
        rep = _keys.make_keys(cfg, args.dir, rotate=args.rotate)
    except _keys.KeyError_ as e:
        _err(str(e))
        return EXIT_USAGE
    print(f"credentials of {cfg.name} in {rep.folder} (mode 0700; files 0600; never in the repository)")
    for part in _keys.parts_of(cfg):
        pw = _keys.read_password(rep.folder / f"{part}.pw")
        how = "new" if part in rep.created else "kept"
        print(f"  {part:16} {_keys.masked(pw):8} {how}")
    print(f"  users.txt        the routers' usrpwd dictionary")
    if _keys.has_tls(cfg):
        how = "new" if "tls-ca" in rep.created else "kept"
        print(f"  tls/             the robot's CA and its router's certificate (mutual TLS), {how}")
    return EXIT_OK


def _in_place_args(p: argparse.ArgumentParser, fault: str, writes: str) -> None:
    """What every tool run in the master's place takes (calibrate, characterize)."""
    _config_args(p)
    p.add_argument("--sim", action="store_true", help="on the simulator in place of motors and encoders")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC", help=f"with --sim: {fault}")
    p.add_argument("--yes", action="store_true", help=f"write {writes} without asking (needed without a terminal)")
    p.add_argument("--dry-run", action="store_true", help=f"show {writes}, write nothing")
    p.add_argument("--run-dir", type=Path, metavar="DIR", help="default: $OMNIRT_RUN_DIR/<robot> or run/<robot>")


def _calibrate_cmd(args: argparse.Namespace) -> int:
    argv = ["--yes"] if args.yes else []
    argv += ["--dry-run"] if args.dry_run else []
    argv += ["--assume-motion", args.assume_motion] if args.assume_motion else []
    return _in_masters_place(args, "calibrate", argv, "the master pushes the fixed config")


def _characterize_cmd(args: argparse.Namespace) -> int:
    argv = ["--yes"] if args.yes else []
    argv += ["--dry-run"] if args.dry_run else []
    argv += ["--lifted"] if args.lifted else []
    argv += [a for n in args.wheel or [] for a in ("--wheel", str(n))]
    argv += ["--bandwidth", str(args.bandwidth)] if args.bandwidth is not None else []
    argv += ["--plot", str(args.plot)] if args.plot else []
    argv += (["--rerun", args.rerun] if args.rerun else ["--rerun"]) if args.rerun is not None else []
    if args.qemu and args.sim:
        # The firmware in QEMU runs the derived file's loop (its rates and its 200 Hz wheel loop,
        # deploy/_qemu.py): characterize that robot, at the report rate its emulated UART carries,
        # and show the fit; its gains are for that loop, not the robot file's.
        from ..config import load_robot
        from ._paths import default_run_dir
        from ._qemu import QEMU_RATES, qemu_robot
        rdir = args.run_dir if args.run_dir is not None else default_run_dir(load_robot(args.config).name)
        derived, _ = qemu_robot(load_robot(args.config), rdir)
        argv = [a for a in argv if a != "--yes"] + ["--dry-run", "--report-hz", str(QEMU_RATES["report_hz"])]
        print(f"characterize --qemu: the firmware's loop in QEMU is {derived}'s; its fit is shown, nothing is "
              "written to the robot file", file=sys.stderr)
        return _in_masters_place(args, "characterize", argv, "", lifted=args.lifted, qemu=True, robot=derived)
    return _in_masters_place(args, "characterize", argv, "the master pushes the new gains", lifted=args.lifted)


def _in_masters_place(args: argparse.Namespace, tool: str, tool_args: list[str], then: str,
                      lifted: bool = False, qemu: bool = False, robot: Path | None = None) -> int:
    """``omnirt TOOL`` (calibrate, characterize) in one command: the tool first (it is the
    robot's router in router mode), then everything but the master (with --sim, the simulator
    with --fault, its wheels lifted with ``lifted``, the firmware boards in QEMU with ``qemu``),
    then down."""
    from ..config import load_robot
    from . import _proc
    from ._paths import default_run_dir
    if args.fault and not args.sim:
        _err(f"{tool}: --fault is a fault of the simulated hardware: give --sim too")
        return EXIT_USAGE
    cfg = load_robot(robot or args.config)
    tools = Tools.default()
    argv = [str(tools.omnirt), tool, "--robot", str(robot or args.config), *tool_args]
    rdir = args.run_dir if args.run_dir is not None else default_run_dir(cfg.name)
    _runner.refuse_running(rdir)  # the master must not run: the tool takes its place
    if cfg.security.enabled:  # the tool signs in before up runs: the credentials first, as up makes them
        from ._keys import make_keys
        keys = make_keys(cfg)
        if keys.created:
            _log(f"security: made credentials for {', '.join(keys.created)} in {keys.folder} "
                 f"({deploy_command()} keys ROBOT.toml --rotate replaces them)")
    proc = subprocess.Popen(argv)  # the terminal's: it asks the operator and prints the diff
    dep = None
    try:
        # the tool's session is up before the slaves look for it (they retry in any case)
        if cfg.zenoh.mode == "router":
            host, port = parse_endpoint(cfg.zenoh.slave_endpoint())
            if not _proc.wait_port_accepts(host, port, 30.0, gone=lambda: proc.poll() is not None):
                raise _runner.DeployError(f"omnirt {tool} does not listen on {host}:{port}"
                                          + (f" (it exited, status {proc.returncode})" if proc.poll() is not None
                                             else " after 30 s"))
        dep = _runner.up(args.config, sim=args.sim, run_dir=rdir, wait_healthy_s=0, log=_log,
                         sim_speed=None, master=False, sim_faults=args.fault, sim_lifted=lifted and args.sim,
                         qemu=qemu and args.sim)
        rc = proc.wait()
    except BaseException:
        proc.terminate()
        proc.wait(30)
        raise
    finally:
        if dep is not None:
            dep.down()
    if rc == 0 and then:
        print(f"{tool}: done; start the robot with {deploy_command()} up {args.config} ({then})")
    return rc


def _err(msg: str) -> None:
    print(f"omnirt-deploy: {msg}", file=sys.stderr)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _logs(run_dir: Path, process: str | None, n: int, follow: bool, out: TextIO) -> int:
    st = load_state(run_dir) if (run_dir / "deploy.json").exists() else None
    logdir = run_dir / "logs"
    if process is not None:
        files = [logdir / f"{process}.log"]
        if not files[0].exists():
            known = sorted(p.stem for p in logdir.glob("*.log"))
            _err(f"no log for {process!r} in {logdir}; known: {', '.join(known) or 'none'}")
            return EXIT_USAGE
    elif st is not None:
        files = [Path(p.log) for p in st.processes]
    else:
        files = sorted(logdir.glob("*.log"))
    if not files:
        _err(f"no logs in {logdir}")
        return EXIT_FAIL
    many = len(files) > 1
    for f in files:
        if many:
            print(f"==> {f.stem} <==", file=out)
        for line in _runner.tail(f, n):
            print(line, file=out)
    out.flush()
    if not follow:
        return EXIT_OK
    pos = {f: f.stat().st_size if f.exists() else 0 for f in files}
    try:
        while True:
            for f in files:
                size = f.stat().st_size if f.exists() else 0
                if size < pos[f]:  # truncated by a new `up`
                    pos[f] = 0
                if size > pos[f]:
                    with open(f, "r", encoding="utf-8", errors="replace") as fh:
                        fh.seek(pos[f])
                        chunk = fh.read()
                        pos[f] = fh.tell()
                    for line in chunk.splitlines():
                        print(f"{f.stem}: {line}" if many else line, file=out)
                    out.flush()
            time.sleep(0.2)
    except KeyboardInterrupt:
        return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``omnirt-deploy`` / ``python -m omnirt.deploy``; returns the exit code."""
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.cmd in ("up", "install", "firmware", "keys", "calibrate", "characterize"):
        args.config = one_robot(ap, args.config, args.robot_file, required=True, what=f"{args.cmd}: ")
    if args.cmd in ("status", "down", "logs", "restart"):
        pos = getattr(args, "robot_pos", None)
        if args.cmd == "logs" and args.process and args.process.endswith(".toml"):
            pos, args.process = args.process, None  # `logs ROBOT.toml`: the robot, every log
        args.robot = one_robot(ap, pos, args.robot, what=f"{args.cmd}: ")
    try:
        if args.cmd == "up":
            if args.listen is not None:
                try:
                    parse_endpoint(args.listen, "--listen")
                except ValueError as e:
                    _err(f"{e}\nnothing was started")
                    return EXIT_USAGE
            if args.fault and not args.sim:
                _err("up: --fault is a fault of the simulated hardware: give --sim too\nnothing was started")
                return EXIT_USAGE
            if args.qemu and not args.sim:
                _err("up: --qemu runs the robot's firmware against the simulator: give --sim too\nnothing was started")
                return EXIT_USAGE
            dep = _runner.up(args.config, sim=args.sim, run_dir=args.run_dir, endpoint=args.listen,
                             wait_healthy_s=args.timeout, router=args.router, log=_log,
                             sim_speed=args.sim_speed, master=args.master, sim_faults=args.fault, qemu=args.qemu)
            report = dep.status()
            print(format_status(report))
            if not args.master:
                print("no master: the wheels wait for omnirt calibrate or wheel-test (health is the master's to report)")
                return EXIT_OK
            return EXIT_OK if report.ok or args.timeout <= 0 else EXIT_FAIL
        if args.cmd == "calibrate":
            return _calibrate_cmd(args)
        if args.cmd == "characterize":
            return _characterize_cmd(args)
        if args.cmd == "status":
            report = _runner.status(_runner.resolve_run_dir(args.run_dir, args.robot), args.seconds)
            print(format_status(report))
            return EXIT_OK if report.ok else EXIT_FAIL
        if args.cmd == "logs":
            return _logs(_runner.resolve_run_dir(args.run_dir, args.robot), args.process, args.n,
                         args.follow, sys.stdout)
        if args.cmd == "down":
            try:  # nothing up is what down wants: the same answer with or without the file
                lines = _runner.down(_runner.resolve_run_dir(args.run_dir, args.robot), args.grace)
            except NothingDeployed as e:
                print(f"{e}: nothing to stop")
                return EXIT_OK
            for line in lines:
                print(line)
            return EXIT_OK
        if args.cmd == "restart":
            rdir = _runner.resolve_run_dir(args.run_dir, args.robot)
            _runner.restart(rdir, args.process, wait_healthy_s=args.timeout, log=_log)
            print(format_status(_runner.status(rdir)))
            return EXIT_OK
        if args.cmd == "install":
            base = Tools.default()
            venv_bin = args.venv / "bin" if args.venv else None
            tools = Tools(python=venv_bin / "python" if venv_bin else base.python,
                          omnirt=venv_bin / "omnirt" if venv_bin else base.omnirt,
                          slave=args.slave_bin or base.slave, build_firmware=base.build_firmware, ros2=base.ros2)
            res = install(args.config, root=args.root, user=args.user, tools=tools, router=args.router)
            print(f"config  {res.config}")
            for u in res.units:
                print(f"unit    {u}")
            for note in res.notes:
                print(note)
            return EXIT_OK
        if args.cmd == "keys":
            return _keys_cmd(args)
        if args.cmd == "firmware":
            fw = build_firmware(args.config, board=args.board, wheel=args.wheel, out_dir=args.out)
            if fw.output:
                print(fw.output)
            print(f"\nboard   {fw.board.name} ({fw.board.kind}), wheels {','.join(map(str, fw.board.wheels))}, "
                  f"link {fw.board.link}")
            print(f"image   {fw.bin}\nelf     {fw.elf}")
            if fw.sizes:
                flash = fw.sizes.get("text", 0) + fw.sizes.get("data", 0)
                ram = fw.sizes.get("data", 0) + fw.sizes.get("bss", 0)
                print("size    " + "  ".join(f"{k} {v}" for k, v in fw.sizes.items())
                      + (f"   (flash: text+data {flash / 1000:.1f} KB; RAM: data+bss {ram / 1000:.1f} KB, "
                         "as bench/run's firmware rows count them)" if "text" in fw.sizes else ""))
            print("flash with:")
            for c in fw.flash:
                print(f"  {c}")
            return EXIT_OK
    except ConfigError as e:
        _err(f"{e}\nnothing was started")
        return EXIT_USAGE
    except StateError as e:
        _err(str(e))
        return EXIT_FAIL
    except (DeployError, FirmwareError, RuntimeError, OSError) as e:
        _err(str(e))
        return EXIT_FAIL
    raise AssertionError(args.cmd)
