"""``omnirt router``: a bare Zenoh router (router mode, listening, no scouting) for
client-mode robots and fleets, where no ``zenohd`` binary is installed.

It routes only; it holds no robot state. Exits cleanly on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import re
import sys

import zenoh

from ._signals import stop_on_signals
from .zconf import router_config

__all__ = ["main"]

_ENDPOINT_RE = re.compile(r"^tcp/[^/\s]+:\d{1,5}$")


def main(argv: list[str] | None = None) -> int:
    """Run until SIGINT/SIGTERM. 0 on a clean stop, 2 for bad arguments, 1 when Zenoh fails
    (e.g. the port is taken)."""
    p = argparse.ArgumentParser(prog="omnirt router", description="Zenoh router for client-mode "
                                "robots and fleets (docs/deploy.md)")
    p.add_argument("--listen", action="append", required=True, metavar="tcp/HOST:PORT",
                   help="endpoint to listen on (repeatable)")
    p.add_argument("--connect", action="append", default=[], metavar="tcp/HOST:PORT",
                   help="another router to link with (repeatable)")
    args = p.parse_args(argv)
    for ep in args.listen + args.connect:
        if not _ENDPOINT_RE.match(ep):
            print(f"omnirt router: {ep!r} is not an endpoint like tcp/127.0.0.1:7447", file=sys.stderr)
            return 2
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
