"""zw over eclipse-zenoh's serial link, against the real router: the project's serial router
(omnirt-router, eclipse-zenoh 1.10 from crates.io with its serial transport) listens on one end
of a relayed pseudo-terminal cable and on TCP; zw-echo, the zw client, is on the other end; a
zenoh-python client on TCP pings it. Then the line is corrupted, cut and the client restarted:
every time, a fresh session and the echo again. Waits are on events (the echo coming back), with
generous bounds; the recovery times are printed (the figures are bench/run's)."""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Iterator

import pytest
import zenoh

from conftest import BUILD, Procs, free_port, wait_for
from omnirt.router import serial_router_binary
from omnirt.zconf import client_config
from serial_relay import Relay

ROUTER = serial_router_binary()


class Pinger:
    """Puts numbered pings on t/ping and records the pongs."""

    def __init__(self, s: zenoh.Session) -> None:
        self.s = s
        self.lock = threading.Lock()
        self.got: dict[int, bytes] = {}
        self.n = 0
        self.sub = s.declare_subscriber("t/pong", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        with self.lock:
            self.got[int.from_bytes(data[:4], "little")] = data

    def ping(self, size: int = 16) -> int:
        self.n += 1
        body = self.n.to_bytes(4, "little") + bytes((self.n + i) & 0xFF for i in range(size - 4))
        self.s.put("t/ping", body)
        return self.n

    def answered(self, i: int) -> bool:
        with self.lock:
            return i in self.got

    def echo_works(self, timeout: float = 0.3) -> bool:
        """One ping answered within ``timeout`` (wall time: a probe, asserted on only by repetition)."""
        i = self.ping()
        t = time.monotonic() + timeout
        while time.monotonic() < t:
            if self.answered(i):
                return True
            time.sleep(0.005)
        return False


@pytest.fixture
def line(procs: Procs) -> Iterator[tuple[Relay, Pinger, str]]:
    if not ROUTER.exists():
        pytest.fail(f"{ROUTER} missing: ./setup.sh builds the serial router")
    relay = Relay()
    port = free_port()
    procs.start("router", [str(ROUTER), "--listen", f"serial/{relay.b_path}#baudrate=921600",
                           "--listen", f"tcp/127.0.0.1:{port}", "--log", "info"])
    s = zenoh.open(client_config(f"tcp/127.0.0.1:{port}", connect_timeout_s=20))
    try:
        yield relay, Pinger(s), f"serial/{relay.a_path}#baudrate=921600"
    finally:
        s.close()  # type: ignore[no-untyped-call]
        relay.close()


def start_echo(procs: Procs, locator: str, name: str = "echo") -> object:
    return procs.start(name, [str(BUILD / "zw-echo"), "-e", locator, "--in", "t/ping", "--out", "t/pong",
                              "--lease-ms", "1000"])


def sessions(procs: Procs, name: str = "echo") -> int:
    return procs.log(name).count("zw-echo: ready")


def test_zwOverSerial_echoesSmallAndFragmentedMessages(procs: Procs, line: tuple[Relay, Pinger, str]) -> None:
    relay, p, loc = line
    start_echo(procs, loc)
    wait_for(lambda: p.echo_works(), 30, "the first echo over the serial line")
    # 200 small pings and 5 of 4 kB (fragmented: the serial MTU is 1500 bytes), each answered
    # intact. The line is a datagram link: what a dropped link loses is gone, so a ping still
    # unanswered after a round is sent again (a busy machine can stall the relay mid-frame, and
    # eclipse-zenoh's serial reader then drops the link; zw opens a fresh session).
    pending = [16] * 200 + [4000] * 5
    for _ in range(6):
        sent = [(p.ping(size), size) for size in pending]
        try:
            wait_for(lambda: all(p.answered(i) for i, _ in sent), 10, "every ping answered")
        except AssertionError:
            pass
        for i, size in sent:
            if p.answered(i):
                want = i.to_bytes(4, "little") + bytes((i + k) & 0xFF for k in range(size - 4))
                assert p.got[i] == want, f"ping {i} ({size} bytes) came back changed"
        pending = [size for i, size in sent if not p.answered(i)]
        if not pending:
            break
    assert not pending, f"{len(pending)} pings never answered in 6 rounds"
    ab, ba = relay.counts()
    assert ab > 200 * 20 and ba > 200 * 20  # the echo crossed the line both ways
    print(f"\nsessions opened: {sessions(procs)}")


@pytest.mark.parametrize("direction", ["ab", "ba"])
def test_zwOverSerial_byteFlipped_freshSession_echoAgain(procs: Procs, line: tuple[Relay, Pinger, str],
                                                         direction: str) -> None:
    relay, p, loc = line
    start_echo(procs, loc)
    wait_for(lambda: p.echo_works(), 30, "the first echo")
    relay.flip_one(direction)
    t0 = time.monotonic()
    # Traffic to carry the flip: pings until the flipped byte has gone by.
    wait_for(lambda: p.ping() > 0 and relay.flipped[direction] == 1, 10, "a byte flipped")
    wait_for(lambda: sessions(procs) >= 2, 20, "a fresh session after the corrupted frame")
    wait_for(lambda: p.echo_works(), 20, "the echo again")
    print(f"\nbyte flipped {direction}: echo again after {time.monotonic() - t0:.2f} s (wall)")


def test_zwOverSerial_cablePulledOneSecond_freshSession_echoAgain(procs: Procs, line: tuple[Relay, Pinger, str]) -> None:
    relay, p, loc = line
    start_echo(procs, loc)
    wait_for(lambda: p.echo_works(), 30, "the first echo")
    relay.set_dropping(True)
    t_cut = time.monotonic()
    wait_for(lambda: relay.dropped > 0 and time.monotonic() - t_cut >= 1.0, 10, "a second without the line")
    relay.set_dropping(False)
    t_back = time.monotonic()
    wait_for(lambda: p.echo_works(), 20, "the echo after the cable is back")
    print(f"\ncable back: echo again after {time.monotonic() - t_back:.2f} s (wall)")
    # Neither side can tell a 1 s cut from a dead peer within its 1 s lease: a fresh session.
    assert sessions(procs) >= 2


def test_zwOverSerial_clientKilledAndRestarted_echoAgain(procs: Procs, line: tuple[Relay, Pinger, str]) -> None:
    relay, p, loc = line
    first = start_echo(procs, loc)
    wait_for(lambda: p.echo_works(), 30, "the first echo")
    procs.stop(first, signal.SIGKILL)  # type: ignore[arg-type]
    assert not p.echo_works(0.5)
    start_echo(procs, loc, "echo2")
    wait_for(lambda: p.echo_works(), 20, "the echo from the restarted client")
    assert sessions(procs, "echo2") == 1
