"""bench/zenoh_rtt: zw (C client) vs zenoh-python client, over a Python router session."""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

ROOT = Path(__file__).resolve().parent.parent
BUILD = Path(os.environ.get("OMNIRT_BUILD", ROOT / "build"))

PY_ECHO = r"""
import json, sys, time, zenoh
ep, kin, kout = sys.argv[1], sys.argv[2], sys.argv[3]
c = {"mode": "client", "connect": {"endpoints": [ep]},
     "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}
s = zenoh.open(zenoh.Config.from_json5(json.dumps(c)))
pub = s.declare_publisher(kout)
sub = s.declare_subscriber(kin, lambda smp: pub.put(smp.payload))
print("ready", flush=True)
while True:
    time.sleep(1)
"""

PY_PUB = r"""
import json, sys, time, zenoh
ep, key, n, size = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
c = {"mode": "client", "connect": {"endpoints": [ep]},
     "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}
s = zenoh.open(zenoh.Config.from_json5(json.dumps(c)))
pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
t0 = time.monotonic()
while not pub.matching_status.matching and time.monotonic() - t0 < 10:
    time.sleep(0.01)
payload = bytes(size)
for _ in range(n):
    pub.put(payload)
time.sleep(1.0)  # let the tail drain before closing
s.close()
"""


def _zenoh_version() -> str:
    try:
        from importlib.metadata import version
        return version("eclipse-zenoh")
    except Exception:  # noqa: BLE001 - only cosmetic
        return "?"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def router(port: int) -> Any:
    c = {"mode": "router", "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
         "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(c)))


def spawn(argv: list[str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)


def stop(p: subprocess.Popen[bytes]) -> bytes:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    out = p.stdout.read() if p.stdout else b""
    return out


def wait_matching(pub: Any, what: str, timeout: float = 15.0) -> None:
    t0 = time.monotonic()
    while not pub.matching_status.matching:
        if time.monotonic() - t0 > timeout:
            raise SystemExit(f"zenoh_rtt: no subscriber for {what}")
        time.sleep(0.01)


def ping_pong(s: Any, kin: str, kout: str, n: int, size: int) -> list[float]:
    """n sequential round trips; returns RTTs in microseconds."""
    ev = threading.Event()
    box: dict[str, bytes] = {}

    def on_pong(smp: Any) -> None:
        box["p"] = smp.payload.to_bytes()
        ev.set()

    sub = s.declare_subscriber(kout, on_pong)
    pub = s.declare_publisher(kin)
    wait_matching(pub, kin)
    rtts: list[float] = []
    pad = bytes(max(0, size - 8))
    for i in range(n + n // 10):  # the first 10 % warm up
        msg = i.to_bytes(8, "little") + pad
        ev.clear()
        t0 = time.perf_counter()
        pub.put(msg)
        if not ev.wait(2.0):
            raise SystemExit(f"zenoh_rtt: echo {i} lost on {kin}")
        dt = time.perf_counter() - t0
        if box.get("p") != msg:
            raise SystemExit("zenoh_rtt: echo payload mismatch")
        if i >= n // 10:
            rtts.append(dt * 1e6)
    pub.undeclare()
    sub.undeclare()
    return rtts


def pct(xs: list[float], q: float) -> float:
    ys = sorted(xs)
    return ys[min(len(ys) - 1, int(q * len(ys)))]


def rate_into_python(s: Any, key: str, argv: list[str], n: int) -> tuple[int, float]:
    """Count samples on key while argv publishes n of them; (received, msg/s)."""
    lock = threading.Lock()
    st = {"n": 0, "t0": 0.0, "t1": 0.0}

    def on(_smp: Any) -> None:
        now = time.perf_counter()
        with lock:
            if st["n"] == 0:
                st["t0"] = now
            st["n"] += 1
            st["t1"] = now

    sub = s.declare_subscriber(key, on)
    p = spawn(argv)
    try:
        p.wait(timeout=120)
    finally:
        stop(p)
    time.sleep(0.5)
    sub.undeclare()
    span = st["t1"] - st["t0"]
    return int(st["n"]), (st["n"] - 1) / span if span > 0 else 0.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pings", type=int, default=2000)
    ap.add_argument("--rate-n", type=int, default=100000)
    ap.add_argument("--size", type=int, default=16)
    a = ap.parse_args()
    for b in ("zw-echo", "zw-pub", "zw-sub"):
        if not (BUILD / b).exists():
            print(f"zenoh_rtt: {BUILD / b} missing: build slave_c first", file=sys.stderr)
            return 2
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    s = router(port)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        c_echo = spawn([str(BUILD / "zw-echo"), "-e", ep, "--in", "bench/c/ping",
                        "--out", "bench/c/pong"])
        procs.append(c_echo)
        py_echo = spawn([sys.executable, "-c", PY_ECHO, ep, "bench/py/ping", "bench/py/pong"])
        procs.append(py_echo)
        rtt_c = ping_pong(s, "bench/c/ping", "bench/c/pong", a.pings, a.size)
        rtt_py = ping_pong(s, "bench/py/ping", "bench/py/pong", a.pings, a.size)
        stop(c_echo)
        stop(py_echo)

        n_cpy, r_cpy = rate_into_python(
            s, "bench/rate/c",
            [str(BUILD / "zw-pub"), "-e", ep, "-k", "bench/rate/c", "--size", str(a.size),
             "-n", str(a.rate_n), "-i", "0"], a.rate_n)
        n_pypy, r_pypy = rate_into_python(
            s, "bench/rate/py",
            [sys.executable, "-c", PY_PUB, ep, "bench/rate/py", str(a.rate_n), str(a.size)],
            a.rate_n)

        # Python (router session) -> C subscriber
        sub = spawn([str(BUILD / "zw-sub"), "-e", ep, "-k", "bench/rate/toc", "--quiet"])
        procs.append(sub)
        pub = s.declare_publisher("bench/rate/toc", congestion_control=zenoh.CongestionControl.BLOCK)
        wait_matching(pub, "bench/rate/toc")
        payload = bytes(a.size)
        t0 = time.perf_counter()
        for _ in range(a.rate_n):
            pub.put(payload)
        t_send = time.perf_counter() - t0
        time.sleep(1.0)
        out = stop(sub).decode(errors="replace")
        pub.undeclare()
        n_pyc, ms = 0, 0
        for ln in out.splitlines():
            if ln.startswith("received "):
                parts = ln.split()
                n_pyc, ms = int(parts[1]), int(parts[4])
        r_pyc = (n_pyc - 1) / (ms / 1000.0) if ms > 0 else 0.0
    finally:
        for p in procs:
            stop(p)
        s.close()

    p50c, p99c = pct(rtt_c, 0.50), pct(rtt_c, 0.99)
    p50p, p99p = pct(rtt_py, 0.50), pct(rtt_py, 0.99)
    print(f"zenoh_rtt: {a.pings} round trips, {a.size}-byte payloads, router = zenoh-python "
          f"{_zenoh_version()} (router mode)")
    print()
    print(f"{'ping-pong echo':<28}{'p50 us':>10}{'p99 us':>10}{'mean us':>10}")
    print(f"{'C zw-echo':<28}{p50c:>10.0f}{p99c:>10.0f}{statistics.fmean(rtt_c):>10.0f}")
    print(f"{'zenoh-python client echo':<28}{p50p:>10.0f}{p99p:>10.0f}{statistics.fmean(rtt_py):>10.0f}")
    print(f"{'ratio C / Python':<28}{p50c / p50p:>10.2f}{p99c / p99p:>10.2f}")
    print()
    print(f"{'one-way rate':<34}{'received':>10}{'msg/s':>12}")
    print(f"{'C zw-pub -> Python router':<34}{n_cpy:>10}{r_cpy:>12.0f}")
    print(f"{'Python client -> Python router':<34}{n_pypy:>10}{r_pypy:>12.0f}")
    print(f"{'Python router -> C zw-sub':<34}{n_pyc:>10}{r_pyc:>12.0f}")
    print(f"(Python router put loop alone: {a.rate_n / t_send:.0f} msg/s)")
    print()
    print(f"ratio C->Py / PyClient->Py rate: {r_cpy / r_pypy if r_pypy else 0:.2f}; "
          f"goal >= 20000 msg/s from C: {'met' if r_cpy >= 20000 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
