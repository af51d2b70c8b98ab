"""Shared fixtures: free ports, child processes that are always cleaned up, a Zenoh router."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterator, Sequence

import pytest
import zenoh

from omnirt.config import load_robot
from omnirt.deploy._keys import make_keys
from omnirt.security import Credentials
from omnirt.zconf import client_config, robot_router_config, router_config
from rig import Series, free_port

ROOT = Path(__file__).resolve().parent.parent

# Every robot's credentials (omnirt-deploy keys) for this run: a private folder outside the
# repository, which every process the tests start inherits, removed at the end.
_KEYS = tempfile.mkdtemp(prefix="omnirt-test-keys-")
os.environ["OMNIRT_KEYS"] = _KEYS

# Each pytest-xdist worker picks its listeners' ports from a range of its own (omnirt's free_port
# reads OMNIRT_PORTS; the processes a test starts inherit it): with the kernel's pick, two workers
# could both be handed a port between one's check and its listener's bind. Nine blocks of 1400
# below the kernel's ephemeral ports (32768 up), so no outgoing connection holds one either; the
# ninth is for a run without workers. A worker sets its own whatever it inherited: the workers
# are started from the controlling process, which has read this file too.
_worker = os.environ.get("PYTEST_XDIST_WORKER", "")
_is_worker = _worker.startswith("gw") and _worker[2:].isdigit()
_block = min(int(_worker[2:]), 7) if _is_worker else 8
_ports = f"{20000 + 1400 * _block}-{20000 + 1400 * _block + 1399}"
if _is_worker:
    os.environ["OMNIRT_PORTS"] = _ports
else:
    os.environ.setdefault("OMNIRT_PORTS", _ports)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    shutil.rmtree(_KEYS, ignore_errors=True)
BUILD = Path(os.environ.get("OMNIRT_BUILD", ROOT / "build"))
PYTHON = sys.executable
OMNIRT = [PYTHON, "-m", "omnirt.cli"]


def wait_for(pred: Callable[[], bool], timeout: float, what: str, interval: float = 0.01) -> None:
    """Poll ``pred`` until true; fail naming ``what`` after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(interval)


class Procs:
    """Child processes of one test, each in its own process group, killed at teardown."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: list[tuple[str, subprocess.Popen[bytes]]] = []

    def start(self, name: str, argv: Sequence[str], env: dict[str, str] | None = None,
              stdin: int | None = subprocess.DEVNULL) -> subprocess.Popen[bytes]:
        log = open(self.log_dir / f"{name}.log", "wb")
        e = dict(os.environ)
        e.update(env or {})
        p = subprocess.Popen(list(argv), stdout=log, stderr=subprocess.STDOUT, stdin=stdin,
                             start_new_session=True, env=e, cwd=ROOT)
        log.close()
        self.procs.append((name, p))
        return p

    def log(self, name: str) -> str:
        f = self.log_dir / f"{name}.log"
        return f.read_text(errors="replace") if f.exists() else ""

    def stop(self, p: subprocess.Popen[bytes], sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        """Signal the process and wait for it; SIGKILL if it does not exit in time."""
        if p.poll() is None:
            try:
                os.kill(p.pid, sig)
            except ProcessLookupError:
                pass
            try:
                return p.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                return p.wait(5)
        return int(p.returncode)

    def cleanup(self) -> None:
        for _, p in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    continue
        deadline = time.monotonic() + 5
        for _, p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(5)
            # the group may hold grandchildren
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


@pytest.fixture
def procs(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Procs]:
    ps = Procs(tmp_path)
    try:
        yield ps
    finally:
        ps.cleanup()
        rep = getattr(request.node, "rep_call", None)
        if rep is not None and rep.failed:
            for name, _ in ps.procs:
                sys.stderr.write(f"\n----- {name} log (tail) -----\n{ps.log(name)[-3000:]}\n")


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    outcome = yield
    rep = outcome.get_result()  # type: ignore[attr-defined]
    setattr(item, "rep_" + rep.when, rep)


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def router(endpoint: str) -> Iterator[zenoh.Session]:
    """A Python Zenoh router listening on ``endpoint`` (stands in for the master's)."""
    with zenoh.open(router_config([endpoint])) as s:
        yield s


@pytest.fixture
def robot_router(endpoint: str) -> Iterator[zenoh.Session]:
    """The seed robot's router on ``endpoint``, with the robot's security (deploy/robots/seed-sim.toml
    has it on): the seed robot's tools sign in to it; this session (the router's own) is not
    filtered, so it may play any part."""
    cfg = load_robot(ROOT / "deploy" / "robots" / "seed-sim.toml")
    make_keys(cfg)
    with zenoh.open(robot_router_config(cfg, [endpoint])) as s:
        yield s


@pytest.fixture
def client_session() -> Callable[[str], zenoh.Session]:
    """Open client sessions to an endpoint (signed in with the credentials given, if any); all
    closed at teardown."""
    opened: list[zenoh.Session] = []

    def open_(ep: str, creds: Credentials | None = None) -> zenoh.Session:
        s = zenoh.open(client_config(ep, creds=creds))
        opened.append(s)
        return s

    yield open_  # type: ignore[misc]
    for s in opened:
        s.close()  # type: ignore[no-untyped-call]


# One implementation of "collect decoded samples of a key" for every test.
Collector = Series
