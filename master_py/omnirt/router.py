"""``omnirt router``: a bare Zenoh router (router mode, listening, no scouting) for
client-mode robots, fleets, and boards on serial lines.

With only ``tcp/`` locators it is eclipse-zenoh's Python router in this process. A ``serial/``
locator needs the serial transport, which the Python wheel lacks: then it runs
``omnirt-router`` (router/, built from crates.io by ./setup.sh) in its place, with the same
arguments. It routes only; it holds no robot state. Exits cleanly on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

import zenoh

from ._signals import stop_on_signals
from .zconf import router_config

__all__ = ["main", "serial_router_binary", "check_locator", "SERIAL_LOCATOR_RE"]

_ENDPOINT_RE = re.compile(r"^tcp/[^/\s]+:\d{1,5}$")
# serial/<device>[#baudrate=<N>[;...]]: the device is a path (/dev/ttyACM0) or a port name (COM3).
SERIAL_LOCATOR_RE = re.compile(r"^serial/(?P<dev>[^#\s]+)(#(?P<params>[^\s]*))?$")


def check_locator(loc: str) -> str | None:
    """Why ``loc`` is not a locator omnirt's links take (None when it is one)."""
    if _ENDPOINT_RE.match(loc):
        port = int(loc.rsplit(":", 1)[1])
        return None if 1 <= port <= 65535 else "its port must be 1..65535"
    m = SERIAL_LOCATOR_RE.match(loc)
    if not m:
        return "not a locator like tcp/127.0.0.1:7447 or serial//dev/ttyACM0#baudrate=921600"
    for part in filter(None, (m.group("params") or "").split(";")):
        key, _, value = part.partition("=")
        if key == "baudrate" and not (value.isdigit() and int(value) > 0):
            return f"baudrate must be a positive whole number, got {value!r}"
    return None


def serial_router_binary() -> Path:
    """``$OMNIRT_ROUTER_BIN`` or this checkout's build/router/release/omnirt-router."""
    env = os.environ.get("OMNIRT_ROUTER_BIN")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "build" / "router" / "release" / "omnirt-router"


def main(argv: list[str] | None = None) -> int:
    """Run until SIGINT/SIGTERM. 0 on a clean stop, 2 for bad arguments, 1 when Zenoh fails
    (e.g. the port is taken)."""
    p = argparse.ArgumentParser(prog="omnirt router", description="Zenoh router for client-mode "
                                "robots, fleets and serial boards (docs/deploy.md)")
    p.add_argument("--listen", action="append", required=True, metavar="LOCATOR",
                   help="tcp/HOST:PORT or serial/DEVICE#baudrate=N to listen on (repeatable)")
    p.add_argument("--connect", action="append", default=[], metavar="tcp/HOST:PORT",
                   help="another router to link with (repeatable)")
    p.add_argument("--lease-ms", type=int, default=None,
                   help="link lease (ms) of the serial router (default 1000: a dead board or "
                        "line is noticed within a second)")
    args = p.parse_args(argv)
    for ep in args.listen + args.connect:
        why = check_locator(ep)
        if why:
            print(f"omnirt router: {ep!r}: {why}", file=sys.stderr)
            return 2
    if any(ep.startswith("serial/") for ep in args.listen + args.connect):
        exe = serial_router_binary()
        if not os.access(exe, os.X_OK):
            print(f"omnirt router: a serial locator needs {exe} (the serial router): build it with "
                  "./setup.sh", file=sys.stderr)
            return 1
        cmd = [str(exe)]
        for ep in args.listen:
            cmd += ["--listen", ep]
        for ep in args.connect:
            cmd += ["--connect", ep]
        if args.lease_ms is not None:
            cmd += ["--lease-ms", str(args.lease_ms)]
        sys.stderr.flush()
        os.execv(exe, cmd)  # same pid: signals and the exit status are the serial router's
    with stop_on_signals() as stop:
        try:
            session = zenoh.open(router_config(args.listen, args.connect))
        except zenoh.ZError as e:
            print(f"omnirt router: cannot listen on {', '.join(args.listen)}: {e}", file=sys.stderr)
            return 1
        with session:
            print(f"omnirt router: listening on {', '.join(args.listen)} (zid {session.info.zid()})",
                  file=sys.stderr, flush=True)
            stop.wait()
        print("omnirt router: stopped", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
