"""bench/serial: the serial link, measured (issue: Zenoh over a UART).

1. Setpoint-sized echo round trip through the serial router (omnirt-router), the zw client on
   the far end of a relayed pseudo-terminal cable, against the same zw client on TCP to the same
   router, in the same run: what the serial path adds (goal: ≤ 1 ms p50 on a pty).
2. The line's load: the realtime seed robot with one board carrying all four wheels on the
   line, driving, for a few seconds: bytes per second each way (counted by the relay) against
   what the line carries at 115200 and at 921600 baud (10 bits a byte: 8N1), at 100 Hz control
   and reports and at 50 Hz, on a message per wheel and on board messages (one BoardSetpoint
   and one BoardState per period, each wheel's full WheelState every 500 ms).
A pty ignores the baud rate: these are the bytes a real UART would have to carry.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "bench"), str(ROOT / "tests")]

import zenoh  # noqa: E402

import _zenoh_rtt as rtt  # noqa: E402
from omnirt import messages as M  # noqa: E402
from omnirt.router import serial_router_binary  # noqa: E402
from omnirt.zconf import client_config  # noqa: E402

BUILD = Path(os.environ.get("OMNIRT_BUILD", ROOT / "build"))
SEED = ROOT / "deploy" / "robots" / "seed-sim.toml"

Row = Callable[[str, str, str], None]


def echo_serial_vs_tcp(row: Row, n: int) -> None:
    from serial_relay import Relay
    port = rtt.free_port()
    procs = []
    with Relay() as relay:
        try:
            procs.append(rtt.spawn([str(serial_router_binary()), "--listen", f"serial/{relay.b_path}#baudrate=921600",
                                    "--listen", f"tcp/127.0.0.1:{port}"]))
            s = zenoh.open(client_config(f"tcp/127.0.0.1:{port}", 20))
            try:
                procs.append(rtt.spawn([str(BUILD / "zw-echo"), "-e", f"serial/{relay.a_path}#baudrate=921600",
                                        "--in", "bench/ser/ping", "--out", "bench/ser/pong", "--lease-ms", "1000"]))
                procs.append(rtt.spawn([str(BUILD / "zw-echo"), "-e", f"tcp/127.0.0.1:{port}",
                                        "--in", "bench/tcp/ping", "--out", "bench/tcp/pong"]))
                # Interleave the two so that both see the same machine.
                ser: list[float] = []
                tcp: list[float] = []
                for _ in range(5):
                    ser += rtt.ping_pong(s, "bench/ser/ping", "bench/ser/pong", n // 5, M.WheelSetpoint.SIZE)
                    tcp += rtt.ping_pong(s, "bench/tcp/ping", "bench/tcp/pong", n // 5, M.WheelSetpoint.SIZE)
            finally:
                s.close()  # type: ignore[no-untyped-call]
        finally:
            for p in procs:
                rtt.stop(p)
    ps = (rtt.pct(ser, 0.5), rtt.pct(ser, 0.99))
    pt = (rtt.pct(tcp, 0.5), rtt.pct(tcp, 0.99))
    row("setpoint-sized echo RTT via the serial router: zw over a pty (921600 set; p50 / p99)",
        f"{ps[0]:.0f} / {ps[1]:.0f} µs",
        f"+{ps[0] - pt[0]:.0f} µs p50 over TCP (goal ≤ 1000 µs); one way ≈ half")
    row("the same, zw on TCP to the same router (baseline)", f"{pt[0]:.0f} / {pt[1]:.0f} µs", "1")


def _line_load(tmp: Path, hz: int, seconds: float, messages: str) -> tuple[float, float]:
    """(up, down) bytes per second on the line: the seed robot, one board of four wheels on the
    line, realtime, control and reports at ``hz``, driving forward."""
    from rig import Rig, robot_copy, wheel_state_series
    from serial_relay import Relay
    from test_faults_kit import TeleopStream, driving
    work = tmp / f"line-{hz}-{messages}"
    work.mkdir()
    with Relay() as relay:
        board = (f'\n[[boards]]\nname = "base"\nkind = "linux"\nwheels = [1, 2, 3, 4]\n'
                 f'link = "serial/{relay.b_path}#baudrate=921600"\ndevice = "{relay.a_path}"\n'
                 f'messages = "{messages}"\n')
        path = robot_copy(work, edit=lambda t: t.replace("\n[pid]\n", board + "\n[pid]\n", 1)
                          .replace('clock = "lockstep"', 'clock = "realtime"', 1)
                          .replace("control_hz = 100", f"control_hz = {hz}", 1)
                          .replace("report_hz = 100", f"report_hz = {hz}", 1))
        with Rig(path, work, with_master=True) as rig:
            assert rig.session is not None
            st = wheel_state_series(rig.session, rig.cfg)[0]
            with TeleopStream(rig.session, rig.cfg, vx=0.3):
                st.wait(driving, 30, "driving")
                a0, b0 = relay.counts()
                t0 = time.monotonic()
                time.sleep(seconds)  # a measuring window, not a synchronisation
                a1, b1 = relay.counts()
                dt = time.monotonic() - t0
    return (a1 - a0) / dt, (b1 - b0) / dt


def line_load(row: Row, tmp: Path, seconds: float) -> None:
    for messages, hz in (("wheel", 100), ("wheel", 50), ("board", 100), ("board", 50)):
        up, down = _line_load(tmp, hz, seconds, messages)
        what = "a message per wheel" if messages == "wheel" else "board messages"
        row(f"serial line load, 4 wheels on one board, {what}, control + reports at {hz} Hz (up / down)",
            f"{up / 1000:.1f} / {down / 1000:.1f} kB/s",
            f"{max(up, down) / 115200 * 10 * 100:.0f} % of 115200 baud, {max(up, down) / 921600 * 10 * 100:.0f} % of 921600")


def main() -> int:
    from rig import throwaway_keys
    throwaway_keys()
    import tempfile

    def row(what: str, fig: str, ratio: str = "") -> None:
        print(f"| {what} | {fig} | {ratio} |", flush=True)

    quick = "--quick" in sys.argv
    print("| what | measured | vs baseline (same run) |")
    print("|---|---|---|")
    echo_serial_vs_tcp(row, 500 if quick else 2500)
    with tempfile.TemporaryDirectory(prefix="omnirt-bench-serial-") as d:
        line_load(row, Path(d), 2 if quick else 5)
    return 0


if __name__ == "__main__":
    sys.exit(main())
