"""``omnirt sim``: run the simulator for one robot config on the master's Zenoh router."""

from __future__ import annotations

import argparse
import stat
import sys
from pathlib import Path

import zenoh

from omnirt import zconf
from omnirt._args import Renamed, add_seconds, add_sim_speed
from omnirt._signals import stop_on_signals
from omnirt.config import ConfigError, RobotConfig, check_endpoint, load_robot, local_endpoint
from omnirt.security import Credentials, CredentialsError, credentials

from ._faults import FAULT_KINDS, FaultError, parse_faults
from ._lane import LANE_LOCATORS, Lane, LaneError, find_library, parse_lane_locator
from ._world import World
from ._zenoh import client_config
from .node import SimNode

__all__ = ["main", "build_parser"]

EXIT_USAGE = 2
EXIT_ZENOH = 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="omnirt sim", description="pymunk simulator standing in for the "
                                "motors and encoders of one robot (docs/design.md, docs/sim.md)")
    p.add_argument("--robot", required=True, metavar="FILE", help="robot config (TOML)")
    p.add_argument("--clock", choices=("lockstep", "realtime"), help="default: the config's sim.clock")
    p.add_argument("--connect", "--endpoint", dest="endpoint", metavar="LOCATOR", action=Renamed, old=("--endpoint",),
                   help="router to join (default: the config's slave endpoint; --endpoint is the old spelling)")
    p.add_argument("--listen", metavar="LOCATOR",
                   help="host the simulator's own router here, apart from the robot's: the slaves' sim "
                        "HAL (omnirt-slave --sim-connect) and the sim's lane meet on it, so the robot's "
                        "router (the master's) carries none of the 1 kHz motor and encoder traffic; the "
                        "clock and truth still go to --connect")
    p.add_argument("--lane-listen", metavar="LOCATOR",
                   help="lockstep: take the slaves' sim HAL sessions (omnirt-slave --sim-connect) on the "
                        "lane itself, tcp/IPv4:PORT or unixsock-stream/PATH (what deploy uses: one "
                        "kernel hop, a socket file only this user may open): their encoders and drives "
                        "then pass no router at all, one hop each way (needs the C lane, "
                        "build/libomsimlane.so; only zw clients join it, without sign-in: keep a TCP "
                        "one on loopback)")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help=f"inject a fault, repeatable: {', '.join(FAULT_KINDS)} (docs/sim.md)")
    p.add_argument("--seed", type=int, help="RNG seed for encoder noise (default: sim.seed)")
    p.add_argument("--lifted", action="store_true", help="the wheels are off the ground: each turns against its own "
                   "inertia and friction only, the chassis stays put (omnirt characterize --lifted)")
    add_seconds(p, "stop after S seconds of sim time", old=("--duration",))
    p.add_argument("--on-missing", choices=("wait", "exit"), default="wait",
                   help="lockstep: when a slave misses the timeout, report and keep waiting (default) "
                        "or report and exit with status 3")
    p.add_argument("--lockstep-timeout-ms", type=int, metavar="MS",
                   help="default: the config's timeouts.lockstep_timeout_ms")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="how long to retry connecting to the router (default 10)")
    add_sim_speed(p, "lockstep: at most X sim seconds per wall second (1 = real time, for driving "
                     "or watching it; 0.5 half speed); max (default) runs flat out, as tests do", None)
    p.add_argument("--quiet", action="store_true", help="no summary line at exit")
    return p


def _unix_path_problem(path: str) -> str:
    """Why the lane cannot listen at this Unix socket path ("" when it can try)."""
    p = Path(path)
    if not p.parent.is_dir():
        return f"no folder {p.parent}"
    if p.is_symlink() or (p.exists() and not stat.S_ISSOCK(p.stat().st_mode)):
        return "a file that is not a socket is in the way (a socket left by a killed simulator is replaced)"
    return ""


def main(argv: list[str] | None = None) -> int:
    """Entry point. Returns 0 on a clean stop (duration, SIGINT, SIGTERM), 3 when a lockstep slave
    went missing with --on-missing exit, 2 for bad arguments or config, 1 for a Zenoh failure."""
    args = build_parser().parse_args(argv)
    try:
        cfg = load_robot(args.robot)
        faults = parse_faults(args.fault, len(cfg.wheels))
        imu = [f for f in faults if f.kind.startswith("imu_")]
        if imu:
            # The IMU model exists (omnisim._imu) but no board delivers its samples yet.
            raise FaultError(f"fault {imu[0].kind}: the simulator's IMU is not delivered to a board yet "
                             "(docs/fusion.md, 'Not built yet')")
    except (ConfigError, FaultError) as e:
        print(f"omnisim: {e}", file=sys.stderr)
        return EXIT_USAGE
    if args.seconds is not None and not args.seconds > 0:
        print("omnisim: --seconds must be > 0", file=sys.stderr)
        return EXIT_USAGE
    if args.lockstep_timeout_ms is not None and args.lockstep_timeout_ms <= 0:
        print("omnisim: --lockstep-timeout-ms must be > 0", file=sys.stderr)
        return EXIT_USAGE
    lockstep = (args.clock or cfg.sim.clock) == "lockstep"
    if lockstep and find_library() is None:  # before any session: a bad option changes nothing
        print("omnisim: the lockstep clock needs the C lane (build/libomsimlane.so; ./setup.sh builds it, "
              "OMNISIM_LANE=PATH names another)", file=sys.stderr)
        return EXIT_USAGE
    if args.lane_listen:
        parsed = parse_lane_locator(args.lane_listen)
        why = ("needs the lockstep clock" if not lockstep else
               f"want {LANE_LOCATORS}, e.g. tcp/127.0.0.1:7450" if parsed is None else
               _unix_path_problem(parsed[1]) if parsed[0] == "unix" else "")
        if why:
            print(f"omnisim: --lane-listen {args.lane_listen}: {why}", file=sys.stderr)
            return EXIT_USAGE
    endpoint = args.endpoint or cfg.zenoh.slave_endpoint()
    world = World.from_config(cfg, faults=faults, seed=args.seed, lifted=args.lifted)
    try:
        creds = credentials(cfg, "sim")
    except CredentialsError as e:
        print(f"omnisim: {e}", file=sys.stderr)
        return EXIT_USAGE
    own_router: zenoh.Session | None = None  # --listen: the simulator's own router
    lane_endpoint = endpoint
    what, bad = "--connect", endpoint
    try:
        conf = client_config(endpoint, args.connect_timeout, creds)
        if args.listen:
            what, bad = "--listen", args.listen
            check_endpoint(args.listen, "--listen")
            lane_endpoint = local_endpoint(args.listen)
            router_conf = zconf.robot_router_config(cfg, [args.listen])
    except (zenoh.ZError, ConfigError, ValueError, CredentialsError) as e:
        why = str(e).split(" at /", 1)[0]  # zenoh's message ends with its Rust source line: not the user's
        print(f"omnisim: {what}: bad endpoint {bad!r}: {why}", file=sys.stderr)
        return EXIT_USAGE
    if not args.listen:  # a router needs Zenoh's default runtime (zconf.LEAN_RUNTIME says why)
        zconf.use_lean_runtime()  # the sim's tick is a few small messages: one Zenoh thread (zconf)
    try:
        if args.listen:
            own_router = zenoh.open(router_conf)
        session = zenoh.open(conf)
    except zenoh.ZError as e:
        where = f"listen on {args.listen}" if args.listen and own_router is None else f"connect to {endpoint}"
        print(f"omnisim: cannot {where}: {e}", file=sys.stderr)
        if own_router is not None:
            own_router.close()  # type: ignore[no-untyped-call]
        return EXIT_ZENOH
    try:
        return _run(args, cfg, world, session, creds, lane_endpoint, endpoint if args.listen else None, own_router)
    finally:
        if own_router is not None:
            own_router.close()  # type: ignore[no-untyped-call]


def _run(args: argparse.Namespace, cfg: RobotConfig, world: World, session: zenoh.Session,
         creds: Credentials | None, lane_endpoint: str, control: str | None, own_router: zenoh.Session | None) -> int:
    """Run the node on open sessions until it stops; returns the exit code. lane_endpoint: the
    router of the motors' traffic; control: the robot's, when that is another (--listen)."""
    hal_session: zenoh.Session | None = None
    with session:
        clock = args.clock or cfg.sim.clock
        lane = None
        if clock == "lockstep":  # the lane carries the tick's traffic and runs the ticks
            lib = find_library()
            assert lib is not None  # main() checked
            try:
                lane = Lane(lib, lane_endpoint, cfg.prefix, cfg.name, len(cfg.wheels), args.connect_timeout,
                            *((creds.user, creds.password) if creds is not None else ()), control=control)
            except OSError as e:  # there but not loadable (another build's leftover)
                print(f"omnisim: cannot load {lib} ({e})", file=sys.stderr)
                return EXIT_USAGE
            except LaneError as e:
                print(f"omnisim: {e}", file=sys.stderr)
                return EXIT_ZENOH
            if args.lane_listen:
                try:
                    lane.listen(args.lane_listen)
                except LaneError as e:
                    print(f"omnisim: {e}", file=sys.stderr)
                    lane.close()
                    return EXIT_USAGE
        elif own_router is not None:  # realtime: encoders and drives on a session of the simulator's own router
            hal_session = zenoh.open(client_config(lane_endpoint, args.connect_timeout, creds))
        try:
            node = SimNode(world, session, clock=clock, on_missing=args.on_missing,
                           lockstep_timeout_s=(None if args.lockstep_timeout_ms is None
                                               else args.lockstep_timeout_ms / 1000.0),
                           duration=args.seconds, lane=lane, speed=args.sim_speed, hal_session=hal_session)
        except LaneError as e:
            print(f"omnisim: {e}", file=sys.stderr)
            if lane is not None:
                lane.close()
            if hal_session is not None:
                hal_session.close()  # type: ignore[no-untyped-call]
            return EXIT_ZENOH

        try:
            with stop_on_signals(then=node.request_stop):
                code = node.run()
        finally:
            node.close()
            if hal_session is not None:
                hal_session.close()  # type: ignore[no-untyped-call]
        if not args.quiet:
            print(node.summary(), file=sys.stderr, flush=True)
    return code
