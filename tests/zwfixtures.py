"""Fixtures for the zw (C Zenoh client) interop tests: binaries, ports, child
processes that are always killed, Python-side zenoh sessions and a router in a
subprocess that can be killed and restarted on the same port."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest
import zenoh

from rig import free_port

ROOT = Path(__file__).resolve().parent.parent
BUILD = Path(os.environ.get("OMNIRT_BUILD", ROOT / "build"))


def zw_bin(name: str) -> str:
    """Path of a built zw example (zw-pub, zw-sub, zw-echo); skip if not built."""
    p = BUILD / name
    if not p.exists():
        pytest.skip(f"{p} not built (set OMNIRT_BUILD)")
    return str(p)


def zenoh_conf(mode: str, port: int, lease_ms: int | None = None) -> zenoh.Config:
    """Listening session config: multicast scouting and gossip off."""
    c: dict[str, Any] = {
        "mode": mode,
        "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    if lease_ms is not None:
        c["transport"] = {"link": {"tx": {"lease": lease_ms}}}
    return zenoh.Config.from_json5(json.dumps(c))


def wait_for(pred: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.1f} s waiting for {what}")
        time.sleep(0.01)


class Samples:
    """Thread-safe sink for zenoh samples with bounded waits."""

    def __init__(self) -> None:
        self.q: queue.Queue[Any] = queue.Queue()

    def __call__(self, sample: Any) -> None:
        self.q.put(sample)

    def get(self, timeout: float = 10.0) -> Any:
        try:
            return self.q.get(timeout=timeout)
        except queue.Empty:
            raise AssertionError(f"no sample within {timeout} s") from None

    def none_within(self, seconds: float) -> bool:
        try:
            self.q.get(timeout=seconds)
            return False
        except queue.Empty:
            return True


class Child:
    """A child process in its own process group with captured output."""

    def __init__(self, argv: list[str], log: Path) -> None:
        self.argv = argv
        self.log_path = log
        self._out = open(log, "wb")
        self.p = subprocess.Popen(argv, stdout=self._out, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, start_new_session=True)

    def text(self) -> str:
        self._out.flush()
        return self.log_path.read_bytes().decode(errors="replace")

    def lines(self) -> list[str]:
        return self.text().splitlines()

    def wait_line(self, pred: Callable[[str], bool], timeout: float, what: str) -> str:
        found: list[str] = []

        def check() -> bool:
            found[:] = [ln for ln in self.lines() if pred(ln)]
            if not found and self.p.poll() is not None:
                raise AssertionError(f"{self.argv[0]} exited ({self.p.returncode}) before {what}:"
                                     f"\n{self.text()}")
            return bool(found)

        wait_for(check, timeout, what)
        return found[0]

    def signal(self, sig: int) -> None:
        if self.p.poll() is None:
            os.killpg(self.p.pid, sig)

    def wait(self, timeout: float = 10.0) -> int:
        return self.p.wait(timeout=timeout)

    def kill(self) -> None:
        if self.p.poll() is None:
            try:
                os.killpg(self.p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.p.wait(timeout=10)
        self._out.close()


class Children:
    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.all: list[Child] = []

    def start(self, name: str, argv: list[str]) -> Child:
        c = Child(argv, self.log_dir / f"{name}-{len(self.all)}.log")
        self.all.append(c)
        return c

    def kill_all(self) -> None:
        for c in self.all:
            c.kill()


@pytest.fixture
def children(tmp_path: Path) -> Iterator[Children]:
    ch = Children(tmp_path)
    try:
        yield ch
    finally:
        ch.kill_all()


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture(params=["router", "peer"])
def master(request: pytest.FixtureRequest, port: int) -> Iterator[tuple[Any, int]]:
    """An in-process zenoh-python session listening on a free port, in router and peer mode."""
    s = zenoh.open(zenoh_conf(request.param, port))
    try:
        yield s, port
    finally:
        s.close()


# A router in its own process: publishes "<prefix>/tick" = "<gen>-<n>" every 50 ms.
_ROUTER_SCRIPT = r"""
import json, sys, time, zenoh
port, lease, gen = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
c = {"mode": "router", "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
     "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
     "transport": {"link": {"tx": {"lease": lease}}}}
s = zenoh.open(zenoh.Config.from_json5(json.dumps(c)))
print("router ready", flush=True)
n = 0
while True:
    s.put("demo/restart/tick", f"{gen}-{n}")
    n += 1
    time.sleep(0.05)
"""


def start_router_process(children: Children, port: int, gen: str, lease_ms: int = 1000) -> Child:
    c = children.start(f"router-{gen}", [sys.executable, "-c", _ROUTER_SCRIPT, str(port),
                                         str(lease_ms), gen])
    c.wait_line(lambda ln: "router ready" in ln, 20, "router start")
    return c
