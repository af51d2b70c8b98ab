"""zw's usrpwd authentication against the real eclipse-zenoh router (issue: only the robot's own
parts may drive it, item 2): omnirt-slave with its credentials opens a session to a router that
holds a usrpwd dictionary (its liveliness token arrives); a wrong password, an unknown user and
no credentials are refused, and the slave says so and keeps retrying without crashing; its
credentials do no harm against a router without authentication.
"""

from __future__ import annotations

import json
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from conftest import Procs, free_port, wait_for
from omnirt.zconf import client_config, router_config
from rig import BUILD

PASSWORD = "Zq8v-3nT1-pX6w-Lr0e-aM5k"  # a long random password, as omnirt-deploy keys makes


def auth_router(work: Path, endpoint: str) -> zenoh.Session:
    dictionary = work / "users.txt"
    dictionary.write_text(f"wheel1:{PASSWORD}\nobserver:observer-password-1\n")
    dictionary.chmod(0o600)
    conf = router_config([endpoint])
    conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(dictionary)))
    return zenoh.open(conf)


def password_file(work: Path, name: str, text: str, mode: int = 0o600) -> Path:
    p = work / name
    p.write_text(text + "\n")
    p.chmod(mode)
    return p


class Tokens:
    """The wheel tokens the router sees (our observer session, on the router itself)."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.alive: set[str] = set()
        self._cond = threading.Condition()
        self._sub = session.liveliness().declare_subscriber(key, self._on, history=True)

    def _on(self, sample: zenoh.Sample) -> None:
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(str(sample.key_expr))
            else:
                self.alive.discard(str(sample.key_expr))
            self._cond.notify_all()

    def wait(self, pred: object, timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: pred(self.alive), timeout)  # type: ignore[operator]


@pytest.fixture
def router(tmp_path: Path) -> Iterator[tuple[str, zenoh.Session, Tokens]]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    r = auth_router(tmp_path, ep)
    try:
        yield ep, r, Tokens(r, "omni/auth/wheel/*/alive")
    finally:
        r.close()  # type: ignore[no-untyped-call]


def slave(procs: Procs, name: str, ep: str, *extra: str) -> object:
    return procs.start(name, [str(BUILD / "omnirt-slave"), "--robot", "auth", "--wheel", "1", "--connect", ep,
                              "--hal", "sim", "--clock", "realtime", "--log-level", "info", *extra])


def test_zwAuth_rightCredentials_sessionOpens(tmp_path: Path, router: tuple[str, zenoh.Session, Tokens]) -> None:
    ep, _, tokens = router
    procs = Procs(tmp_path)
    try:
        pw = password_file(tmp_path, "wheel1.pw", PASSWORD)
        slave(procs, "slave", ep, "--user", "wheel1", "--password-file", str(pw))
        assert tokens.wait(lambda alive: "omni/auth/wheel/1/alive" in alive, 15), "the slave's token never arrived"
        log = (tmp_path / "slave.log").read_text()
        assert "authentication refused" not in log
    finally:
        procs.cleanup()


@pytest.mark.parametrize("case", ["wrong password", "unknown user", "no credentials"])
def test_zwAuth_refused_clearErrorKeepsRetrying(tmp_path: Path, router: tuple[str, zenoh.Session, Tokens],
                                                 case: str) -> None:
    ep, _, tokens = router
    procs = Procs(tmp_path)
    try:
        args: list[str] = []
        if case == "wrong password":
            args = ["--user", "wheel1", "--password-file", str(password_file(tmp_path, "pw", PASSWORD + "x"))]
        elif case == "unknown user":
            args = ["--user", "intruder", "--password-file", str(password_file(tmp_path, "pw", PASSWORD))]
        p = slave(procs, "slave", ep, *args)
        log = tmp_path / "slave.log"
        wait_for(lambda: "authentication refused by " + ep in log.read_text(), 15, "the slave to report the refusal")
        # It keeps trying, with back-off: the second refusal is logged too; it never joined.
        wait_for(lambda: "(2 times)" in log.read_text(), 15, "a second attempt, refused as well")
        assert not tokens.alive, tokens.alive
        assert p.poll() is None  # type: ignore[attr-defined]
    finally:
        procs.cleanup()


def test_zwAuth_credentialsAgainstAnOpenRouter_stillConnect(tmp_path: Path) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    r = zenoh.open(router_config([ep]))
    procs = Procs(tmp_path)
    try:
        tokens = Tokens(r, "omni/auth/wheel/*/alive")
        pw = password_file(tmp_path, "wheel1.pw", PASSWORD)
        slave(procs, "slave", ep, "--user", "wheel1", "--password-file", str(pw))
        assert tokens.wait(lambda alive: bool(alive), 15)
    finally:
        procs.cleanup()
        r.close()  # type: ignore[no-untyped-call]


@pytest.mark.parametrize("mode,needle", [(0o644, "readable by others"), (0o600, "empty password")])
def test_zwAuth_badPasswordFile_exit2(tmp_path: Path, mode: int, needle: str) -> None:
    pw = password_file(tmp_path, "pw", PASSWORD if mode != 0o600 else "", mode)
    r = subprocess.run([str(BUILD / "omnirt-slave"), "--robot", "auth", "--wheel", "1", "--connect",
                        "tcp/127.0.0.1:9", "--user", "wheel1", "--password-file", str(pw)],
                       capture_output=True, text=True, timeout=10, check=False)
    assert r.returncode == 2 and needle in r.stderr, r.stderr
    assert PASSWORD not in r.stderr + r.stdout
