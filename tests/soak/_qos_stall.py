"""zenoh-qos-stall [--qos on|off] [--cut SECONDS] [--trials N] - reproduce, with zenoh-python
alone, the router stall docs/reliability.md describes (eclipse-zenoh 1.10.2, found by the fault
campaign; the reason zw offers QoS). Needs root (network namespaces) and ./setup.sh's venv.

Per trial: a namespace with a veth pair to the host (tests/test_faults_network.py's Netns); in
this process a router session on the host end, publishing ``stall/down`` at 100 Hz (reliable,
express: like the master's setpoints), and a second session flooding ``stall/flood`` at 1 kHz
(congestion control DROP: like the realtime sim's encoders); in the namespace a client process
subscribed to both, with QoS on or off in its config. The link is cut (every packet dropped on
both veth ends, TCP connection and sessions kept) for ``--cut`` seconds, then mended; the trial
stalled when the client gets no ``stall/down`` sample 4 to 6 s after the mend.

Seen on 2026-12-16: QoS off stalls 3 of 3 with a 1 s cut, QoS on never. Prints one line per
trial and a summary; exits 0 either way (it measures, it does not judge), 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # tests/: Netns and free_port

import zenoh  # noqa: E402

from rig import free_port  # noqa: E402
from test_faults_network import Netns  # noqa: E402

_CLIENT = r"""
import json, sys, threading, time, zenoh
ep, qos = sys.argv[1], sys.argv[2] == "on"
conf = {"mode": "client", "connect": {"endpoints": [ep]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"unicast": {"qos": {"enabled": qos}}}}
n = [0]
lock = threading.Lock()
def on_down(_s):
    with lock:
        n[0] += 1
with zenoh.open(zenoh.Config.from_json5(json.dumps(conf))) as s:
    subs = [s.declare_subscriber("stall/down", on_down), s.declare_subscriber("stall/flood", lambda _s: None)]
    while True:
        time.sleep(0.25)
        with lock:
            print(f"{time.monotonic():.3f} {n[0]}", flush=True)
"""


def _session(conf: dict[str, object]) -> zenoh.Session:
    base = {"scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps({**base, **conf})))


def _publish(pub: zenoh.Publisher, hz: float, stop: threading.Event) -> None:
    period, nxt, seq = 1.0 / hz, time.monotonic(), 0
    while not stop.is_set():
        pub.put(seq.to_bytes(4, "little"))
        seq += 1
        nxt += period
        stop.wait(max(0.0, nxt - time.monotonic()))


def _count_at(lines: list[str], t: float) -> int:
    """The client's down-sample count in its last report at or before monotonic time t."""
    best = 0
    for ln in lines:
        parts = ln.split()
        if len(parts) == 2 and float(parts[0]) <= t:
            best = int(parts[1])
    return best


def trial(qos: str, cut_s: float) -> str:
    with Netns() as net:
        ep = f"tcp/{net.host_ip}:{free_port()}"
        stop = threading.Event()
        router = _session({"mode": "router", "listen": {"endpoints": [ep]}})
        flood = _session({"mode": "client", "connect": {"endpoints": [ep]}})
        client = subprocess.Popen(["ip", "netns", "exec", net.ns, sys.executable, "-c", _CLIENT, ep, qos],
                                  stdout=subprocess.PIPE, text=True)
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(iter(client.stdout.readline, "")),  # type: ignore[union-attr]
                                  daemon=True)
        reader.start()
        pubs = [threading.Thread(target=_publish, args=(router.declare_publisher("stall/down", express=True), 100.0, stop)),
                threading.Thread(target=_publish, args=(flood.declare_publisher(
                    "stall/flood", congestion_control=zenoh.CongestionControl.DROP), 1000.0, stop))]
        try:
            for p in pubs:
                p.start()
            deadline = time.monotonic() + 20
            while _count_at(lines, time.monotonic()) < 100:
                if time.monotonic() > deadline or client.poll() is not None:
                    return "no flow before the cut"
                time.sleep(0.1)
            net.cut()
            time.sleep(cut_s)  # the cut's length is the experiment's input
            net.mend()
            t_mend = time.monotonic()
            time.sleep(6.5)
            got = _count_at(lines, t_mend + 6) - _count_at(lines, t_mend + 4)
            return f"{'STALL' if got < 10 else 'ok'} ({got / 2:.0f} samples/s 4-6 s after the mend)"
        finally:
            stop.set()
            for p in pubs:
                p.join(5)
            client.terminate()
            client.wait(5)
            flood.close()
            router.close()


def main() -> int:
    ap = argparse.ArgumentParser(prog="zenoh-qos-stall", description=__doc__.split("\n\n")[0])
    ap.add_argument("--qos", choices=("on", "off"), default="off", help="the client's QoS setting (default off)")
    ap.add_argument("--cut", type=float, default=1.0, help="seconds the link is cut (default 1)")
    ap.add_argument("--trials", type=int, default=3, help="how many trials (default 3)")
    a = ap.parse_args()
    if not 0.1 <= a.cut <= 9.0 or a.trials < 1:
        ap.error("--cut must be 0.1..9 s (under the 10 s lease) and --trials >= 1")
    if os.geteuid() != 0:
        ap.error("needs root (network namespaces)")
    stalled = 0
    for i in range(a.trials):
        verdict = trial(a.qos, a.cut)
        stalled += verdict.startswith("STALL")
        print(f"trial {i + 1}: QoS {a.qos}, {a.cut:g} s cut: {verdict}", flush=True)
    print(f"QoS {a.qos}, {a.cut:g} s cut: {stalled} of {a.trials} stalled (eclipse-zenoh {importlib.metadata.version('eclipse-zenoh')})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
