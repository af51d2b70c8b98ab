"""``omnirt demo``: the main job. The simulated seed robot (sim + four C slaves + the master with
its embedded router, in lockstep) drives a figure-eight, headless, and prints a summary.

    omnirt demo [--robot deploy/robots/seed-sim.toml] [--path figure8] [--save demo.rrd]

The processes are started and stopped through the deploy code (``omnirt.deploy.up``), exactly
as ``deploy/omnirt-deploy up --sim`` does.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

import zenoh

from .config import ConfigError, check_endpoint, load_robot
from .drive import load_path, run_path
from ._signals import stop_on_signals
from .trajectory import BUILTIN_PATHS, PathError
from .zconf import client_config

__all__ = ["main"]

DEFAULT_ROBOT = Path(__file__).resolve().parents[2] / "deploy" / "robots" / "seed-sim.toml"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="omnirt demo", description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("--robot", default=str(DEFAULT_ROBOT), help="robot config (default: the seed robot in the sim)")
    ap.add_argument("--path", default="figure8", help=f"{', '.join(BUILTIN_PATHS)} or a CSV file")
    ap.add_argument("--speed", type=float, default=0.5, help="peak path speed (m/s)")
    ap.add_argument("--size", type=float, default=1.0, help="path size (m)")
    ap.add_argument("--endpoint", help="router endpoint (default: the config's)")
    ap.add_argument("--save", help="also write a rerun recording (.rrd) of the run")
    ap.add_argument("--run-dir", help="where the processes' logs go (default: a temporary folder)")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    from . import deploy  # the launcher pulls in more; only the demo needs it

    try:
        cfg = load_robot(args.robot)
        endpoint = check_endpoint(args.endpoint) if args.endpoint else None
        path = load_path(args.path, args.speed, args.size)
    except (ConfigError, PathError) as e:
        print(f"omnirt demo: {e}", file=sys.stderr)
        return 2
    with stop_on_signals() as stop:
        run_dir = Path(args.run_dir) if args.run_dir else Path(tempfile.mkdtemp(prefix="omnirt-demo-"))
        print(f"omnirt demo: starting {cfg.name} in the simulator (sim + {len(cfg.wheels)} C slaves + master); "
              f"logs in {run_dir / 'logs'}", flush=True)
        try:
            dep = deploy.up(args.robot, sim=True, run_dir=run_dir / cfg.name, endpoint=endpoint,
                            log=lambda m: print(f"  {m}", flush=True))
        except (ConfigError, deploy.DeployError) as e:
            print(f"omnirt demo: {e}", file=sys.stderr)
            return 1
        with dep:
            ep = dep.endpoint
            with zenoh.open(client_config(ep)) as session:
                print(f"omnirt demo: driving a {path.name} ({path.duration:.1f} s of robot time)", flush=True)
                try:
                    summary = run_path(session, cfg, ep, path, cfg.sim.clock == "lockstep", stop, args.save)
                except TimeoutError as e:
                    print(f"omnirt demo: {e}", file=sys.stderr)
                    return 1
    print(json.dumps(asdict(summary)) if args.json else summary.table())
    if args.save:
        print(f"recording: {args.save} (open it with: .venv/bin/rerun {args.save})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
