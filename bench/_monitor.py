"""bench/monitor: lag from a sample's stamp to its hand-over to rerun, and the max sustained rate.

One publisher process (a Zenoh router on a free port) plays the seed robot with wall-clock stamps
(``time.time_ns()``), so stamp -> logged is a real lag. Per rate stage it publishes every wheel's
state and setpoint plus odometry and truth each round (10 messages), status at 1/10 and cmd/twist at
1/5 of the round rate. The monitor runs in this process, first with rerun disabled (baseline: the
same Zenoh, decode, queue and batching work), then logging to an .rrd file.
A stage is sustained when the monitor received >= 99.5 % of what was published, p99 lag < 250 ms
and the queue was empty at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CFG = ROOT / "deploy" / "robots" / "seed-sim.toml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def publisher(endpoint: str) -> None:
    """Child process: router + FakeRobot; commands on stdin: ``run RATE SECONDS`` -> ``done N``."""
    import zenoh

    from omnirt.config import load_robot
    from omnirt.monitor import shape_from_config
    from omnirt.monitor._synthetic import FakeRobot

    from omnirt.deploy._keys import make_keys
    from omnirt.zconf import robot_router_config

    cfg = load_robot(str(CFG))
    if cfg.security.enabled:  # the robot's router, as the master's: the monitor signs in to it
        make_keys(cfg)
    with zenoh.open(robot_router_config(cfg, [endpoint])) as session:
        robot = FakeRobot(session, cfg.prefix, cfg.name, shape_from_config(cfg), incidents=False)
        print("ready", flush=True)
        for line in sys.stdin:
            parts = line.split()
            if parts[0] == "matched":
                print(f"matched {int(robot.matched())}", flush=True)
                continue
            if parts[0] != "run":
                break
            rate, seconds = float(parts[1]), float(parts[2])
            n_rounds = int(rate * seconds)
            period = 1.0 / rate
            sent = 0
            t0 = time.monotonic()
            for k in range(n_rounds):
                stamp = time.time_ns()
                robot.step(stamp, k * period)
                sent += 10
                if k % 10 == 0:
                    robot.status(stamp, k * period)
                    sent += 1
                if k % 5 == 0:
                    robot.twist(stamp)
                    sent += 1
                wait = t0 + (k + 1) * period - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            elapsed = time.monotonic() - t0
            print(f"done {sent} {elapsed:.3f}", flush=True)


def wait_matched(pub: subprocess.Popen[str], timeout_s: float = 30.0) -> None:
    """Until the monitor's subscriptions have reached the publisher (it answers ``matched 1``)."""
    assert pub.stdin is not None and pub.stdout is not None
    deadline = time.monotonic() + timeout_s
    while True:
        pub.stdin.write("matched\n")
        pub.stdin.flush()
        if pub.stdout.readline().strip() == "matched 1":
            return
        if time.monotonic() > deadline:
            raise SystemExit("monitor never matched the publisher")
        time.sleep(0.05)  # the publisher answers at once; this paces the asking


def run_stages(ep: str, pub: subprocess.Popen[str], label: str, sinks: list[object], rates: list[float], seconds: float, flush_s: float) -> tuple[float, list[tuple[float, float, float, float, bool]]]:
    import rerun as rr  # noqa: F401  (imported for its side effects on first use, outside the timing)

    from omnirt.config import load_robot
    from omnirt.monitor import Monitor

    assert pub.stdin is not None and pub.stdout is not None
    mon = Monitor(load_robot(str(CFG)), endpoint=ep, flush_s=flush_s)
    mon.start(sinks)  # type: ignore[arg-type]
    wait_matched(pub)
    # Warm-up (not reported): first rerun calls per entity, numpy/arrow code paths, Zenoh routes.
    pub.stdin.write("run 100 1\n")
    pub.stdin.flush()
    pub.stdout.readline()
    time.sleep(3 * flush_s)
    results = []
    max_ok = 0.0
    print(f"\n{label} (flush every {flush_s * 1e3:.0f} ms)")
    print(f"{'rounds/s':>9} {'msgs/s pub':>11} {'received':>9} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'max queue':>9}  sustained")
    for rate in rates:
        before = sum(mon.stats().received.values())
        mon.take_lags()
        mon._stats.max_queue = 0
        pub.stdin.write(f"run {rate} {seconds}\n")
        pub.stdin.flush()
        _, sent_s, elapsed_s = pub.stdout.readline().split()
        sent, elapsed = int(sent_s), float(elapsed_s)
        end = time.monotonic() + 5.0
        while sum(mon.stats().received.values()) - before < sent and time.monotonic() < end:
            time.sleep(0.01)
        end = time.monotonic() + 5.0
        while mon.stats().queue_depth and time.monotonic() < end:
            time.sleep(0.01)
        time.sleep(2 * flush_s)  # the last batch
        st = mon.stats()
        got = sum(st.received.values()) - before
        lags = mon.take_lags() / 1e6
        p50, p99, mx = (float(np.percentile(lags, q)) for q in (50, 99, 100)) if len(lags) else (float("nan"),) * 3
        ok = got >= 0.995 * sent and p99 < 250.0 and st.queue_depth == 0
        if ok:
            max_ok = max(max_ok, sent / elapsed)
        results.append((rate, p50, p99, sent / elapsed, ok))
        print(f"{rate:9.0f} {sent / elapsed:11.0f} {got / max(sent, 1) * 100:8.1f}% {p50:8.1f} {p99:8.1f} {mx:8.1f} {st.max_queue:9d}  {'yes' if ok else 'NO'}")
    mon.stop()
    return max_ok, results


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def memory(ep: str, pub: subprocess.Popen[str], hours: float, speedup: float, server_memory: str,
           chunk_s: float = 30.0) -> tuple[float, float]:
    """``omnirt monitor --serve`` (the CLI, a process) fed ``hours`` of the nominal load at
    ``speedup`` times its rate; its resident memory after each ``chunk_s`` of feeding.
    Returns (peak MB, last MB)."""
    assert pub.stdin is not None and pub.stdout is not None
    web, grpc = free_port(), free_port()
    mon = subprocess.Popen([sys.executable, "-m", "omnirt.monitor", str(CFG), "--connect", ep, "--serve",
                            "--web-port", str(web), "--grpc-port", str(grpc), "--server-memory", server_memory],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert mon.stdout is not None
        while "web viewer at" not in mon.stdout.readline():
            if mon.poll() is not None:
                raise SystemExit("the monitor exited")
        wait_matched(pub)
        total = hours * 3600 / speedup
        fed, peak, last = 0.0, 0.0, 0.0
        print(f"\nmonitor --serve --server-memory {server_memory}: {hours:g} h of the nominal load at {speedup:g}x "
              f"({100 * speedup:.0f} rounds/s, {total:.0f} s)")
        print(f"{'robot time':>11} {'RSS MB':>8}")
        while fed < total:
            step = min(chunk_s, total - fed)
            pub.stdin.write(f"run {100 * speedup} {step}\n")
            pub.stdin.flush()
            pub.stdout.readline()
            fed += step
            last = _rss_mb(mon.pid)
            peak = max(peak, last)
            print(f"{fed * speedup / 60:9.1f} m {last:8.0f}", flush=True)
        return peak, last
    finally:
        mon.terminate()
        try:
            mon.wait(timeout=30)
        except subprocess.TimeoutExpired:
            mon.kill()
            mon.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--memory", action="store_true",
                    help="instead: the served monitor's memory over --hours of the nominal load, fed --speedup times faster")
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--server-memory", default="64MB", help="with --memory: the monitor's --server-memory")
    ap.add_argument("--seconds", type=float, default=3.0, help="per rate stage")
    ap.add_argument("--rates", default="100,200,500,1000,2000,4000", help="rounds per second (10 messages each)")
    ap.add_argument("--flush-ms", default="20,50", help="logging-thread batch periods to measure (ms)")
    args = ap.parse_args()
    if len(sys.argv) > 1 and sys.argv[1] == "--publisher":
        return
    rates = [float(r) for r in args.rates.split(",")]
    sys.path.insert(0, str(ROOT / "tests"))
    from rig import throwaway_keys
    throwaway_keys()  # the robot's credentials for this run only (publisher and monitor share them)
    ep = f"tcp/127.0.0.1:{free_port()}"
    pub = subprocess.Popen([sys.executable, __file__, "--publisher", ep], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    import rerun as rr

    try:
        assert pub.stdout is not None
        assert pub.stdout.readline().strip() == "ready"
        if args.memory:
            peak, last = memory(ep, pub, args.hours, args.speedup, args.server_memory)
            print(f"\nsummary: monitor --serve over {args.hours:g} h of the nominal load: peak RSS {peak:.0f} MB, "
                  f"last {last:.0f} MB (goal <= 300 MB)")
            return
        print(f"monitor lag = wall clock when handed to rerun - sample stamp (wall clock); {args.seconds:.0f} s per stage")
        print("nominal load: 100 rounds/s = 4 wheels' state + setpoint, odom, truth at 100 Hz (+ status 10 Hz, cmd 20 Hz) = 1200 msgs/s")
        summary = []
        with tempfile.TemporaryDirectory() as tmp:
            for flush_ms in (float(f) for f in args.flush_ms.split(",")):
                fs = flush_ms / 1e3
                base, _ = run_stages(ep, pub, "baseline: rerun disabled", [], rates, args.seconds, fs)
                path = Path(tmp) / f"bench-{flush_ms:.0f}.rrd"
                full, res = run_stages(ep, pub, f"rerun -> {path.name}", [rr.FileSink(str(path))], rates, args.seconds, fs)
                size = path.stat().st_size / 1e6
                total_s = args.seconds * len(rates)
                nominal = res[0]
                summary.append((flush_ms, nominal[1], nominal[2], full, base, size, total_s))
        print("\nsummary")
        for flush_ms, p50, p99, full, base, size, total_s in summary:
            print(
                f"flush {flush_ms:.0f} ms: nominal p50 {p50:.1f} ms, p99 {p99:.1f} ms; max sustained {full:.0f} msgs/s with rerun "
                f"(baseline without rerun {base:.0f} msgs/s); .rrd {size:.1f} MB for {total_s:.0f} s of mixed rates"
            )
    finally:
        if pub.stdin is not None:
            pub.stdin.write("quit\n")
            pub.stdin.close()
        try:
            pub.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pub.kill()
            pub.wait()


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--publisher":
        publisher(sys.argv[2])
    else:
        main()
