"""Only the robot's own parts may drive it (issue 17): the robot's router signs every session in
(usrpwd, the credentials of omnirt-deploy keys) and enforces the access control generated from
the key table per role (omnirt.security), default deny.

Real processes: the simulated robot through omnirt.deploy (master with its embedded router, four
C slaves signed in as their boards, the simulator as sim), then sessions as a stranger and as the
robot's own parts doing what their role does not allow. What the wheels did is read from their
own WheelStates; what reached a receiver from a monitor session subscribed to the robot's keys.
"""

from __future__ import annotations

import dataclasses
import json
import threading
from pathlib import Path
from typing import Any

import pytest
import zenoh

from omnirt import messages as M
from omnirt.config import load_robot
from omnirt.deploy._keys import keys_dir, make_keys, read_password
from omnirt.master import wheel_config_message
from omnirt.security import (ROLE_KEYS, Credentials, CredentialsError, acl_config, credentials,
                             key_table_markdown, role_keys, user_of)
from omnirt.zconf import client_config, part_config, robot_router_config
from conftest import OMNIRT, Procs, wait_for
from rig import MS, ROOT, SEED_SIM, free_port, robot_copy
from test_faults_kit import FaultRig, wait_wall


class Heard:
    """Every sample on a key expression, raw (key, payload), as a receiver gets them."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._lock = threading.Lock()
        self.got: list[tuple[str, bytes]] = []
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, s: zenoh.Sample) -> None:
        with self._lock:
            self.got.append((str(s.key_expr), s.payload.to_bytes()))

    def payloads(self) -> list[bytes]:
        with self._lock:
            return [p for _, p in self.got]


def _creds(cfg_path: Path, part: str) -> Credentials:
    c = credentials(load_robot(cfg_path), part)
    assert c is not None
    return c


# -- the table and what is generated from it -----------------------------------------------------


def test_keyTable_isTheOneInTheDocs() -> None:
    doc = (ROOT / "docs" / "security.md").read_text()
    assert key_table_markdown() in doc, "docs/security.md: paste omnirt.security.key_table_markdown()"


def test_acl_defaultDeny_eachBoardOnlyItsOwnWheels(tmp_path: Path) -> None:
    cfg = load_robot(robot_copy(tmp_path))
    acl = acl_config(cfg)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    users = {u for s in acl["subjects"] for u in s["usernames"]}
    assert users == {user_of(cfg, p) for p in set(ROLE_KEYS) - {"board", "ros2-node"} | {f"board-{b.name}" for b in cfg.boards}}
    # (ros2-node is a part only of a robot with [ros2] rmw = "dds": tests/test_ros2_e2e.py)
    assert "seed.board-wheel1" in users  # robot-qualified: unique on a fleet's router
    w1 = role_keys(cfg, "board-wheel1")
    assert w1["pub"] == [cfg.keys.wheel_state(1), cfg.keys.board_state("wheel1"), cfg.keys.board_imu("wheel1"),
                         cfg.keys.sim_drive(1)]
    assert cfg.keys.wheel_setpoint(1) in w1["sub"] and cfg.keys.wheel_setpoint(2) not in w1["sub"]
    everything = [k for keys in w1.values() for k in keys]
    assert not any("/2/" in k or k.endswith("**") for k in everything), everything
    # Only the tools that take the master's place publish setpoints (characterize: zero ones, to
    # stop the wheels) and configs (wheel-test: none); only those and the master configs.
    for role, rows in ROLE_KEYS.items():
        sets = any(k.endswith("/setpoint") for k in rows["pub"])
        assert sets == (role in ("master", "calibrate", "wheel-test", "characterize")), role
        assert any(k.endswith("/config") for k in rows["pub"]) == (role in ("master", "calibrate", "characterize")), role


def test_credentials_missing_sayWhatToRun(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OMNIRT_KEYS", str(tmp_path / "nokeys"))
    path = tmp_path / "r.toml"
    path.write_text(SEED_SIM.read_text())
    cfg = load_robot(path)
    with pytest.raises(CredentialsError, match=r"run (deploy/)?omnirt-deploy keys .*r\.toml"):
        credentials(cfg, "drive")
    off = dataclasses.replace(cfg, security=dataclasses.replace(cfg.security, enabled=False))
    assert credentials(off, "drive") is None


def test_credentials_fromAnExportedFile(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A laptop's teleop: omnirt-deploy keys --for teleop --export FILE, then OMNIRT_CREDENTIALS=FILE."""
    from omnirt.deploy._keys import export_part
    cfg = load_robot(robot_copy(tmp_path))
    want = read_password(keys_dir(cfg) / "teleop.pw")
    out, = export_part(cfg, "teleop", tmp_path / "teleop.toml")
    monkeypatch.setenv("OMNIRT_CREDENTIALS", str(out))
    monkeypatch.setenv("OMNIRT_KEYS", str(tmp_path / "elsewhere"))  # the laptop has no keys folder
    assert credentials(cfg, "teleop") == Credentials("seed.teleop", want)
    other = dataclasses.replace(cfg, name="other")
    with pytest.raises(CredentialsError, match="not 'other'"):
        credentials(other, "teleop")


# -- the robot's router enforcing them -----------------------------------------------------------


@pytest.fixture
def secured(tmp_path: Path) -> FaultRig:  # type: ignore[misc]
    with FaultRig(tmp_path, client=False) as rig:
        assert rig.cfg.security.enabled  # the shipped file's default
        yield rig


def test_strangers_refusedAtOpen(secured: FaultRig) -> None:
    rig = secured
    ep = rig.endpoint
    good = _creds(rig.cfg_path, "teleop")
    for label, creds in [("no credentials", None), ("a wrong password", Credentials(good.user, "wrong")),
                         ("an unknown user", Credentials("seed.mallory", good.password)),
                         ("another part's password", Credentials("seed.master", good.password))]:
        with pytest.raises(zenoh.ZError):
            zenoh.open(client_config(ep, 1.0, creds)).close()  # type: ignore[no-untyped-call]
        print(f"{label}: refused")
    zenoh.open(client_config(ep, 3.0, good)).close()  # type: ignore[no-untyped-call]


def test_teleopCannotPutSetpointsOrConfigs_theWheelDoesNotMove(secured: FaultRig) -> None:
    rig = secured
    cfg = rig.cfg
    st = rig.states[0]
    tele = zenoh.open(part_config(cfg, "teleop", rig.endpoint))
    try:
        mine_seq, mine_omega = 0x7A000000, 5.25
        cfg_msg = dataclasses.replace(wheel_config_message(cfg, 1), config_id=0x5EC0_0001)
        n0 = len(st.snapshot())
        t_end = rig.clock.now + 300 * MS
        while rig.clock.now < t_end:
            tele.put(cfg.keys.wheel_setpoint(1),
                     M.WheelSetpoint(seq=mine_seq, stamp_ns=rig.clock.now, omega=mine_omega,
                                     flags=M.SETPOINT_ENABLE).encode())
            tele.put(cfg.keys.wheel_config(1), cfg_msg.encode())
            rig.clock.wait_until(rig.clock.now + 10 * MS)
        # The wheel reports on: 20 more states, none running our setpoint or config.
        xs = st.wait(lambda xs: len(xs) >= n0 + 20, 30, "wheel 1 reporting")[n0:]
        assert not [x for x in xs if x.setpoint_seq == mine_seq or x.omega_setpoint == mine_omega]  # type: ignore[attr-defined]
        assert not [x for x in xs if mine_seq in (x.config_id, x.config_refused_id)]  # type: ignore[attr-defined]
        assert all(abs(x.omega_target) < 1e-6 for x in xs), "the idle robot's wheel moved"  # type: ignore[attr-defined]
        assert all(x.rx_bad_value == 0 and x.rx_stale == 0 for x in xs)  # type: ignore[attr-defined]
    finally:
        tele.close()  # type: ignore[no-untyped-call]


def test_boardCannotSpoofAnotherWheel_strangersGarbageReachesNoReceiver(secured: FaultRig) -> None:
    rig = secured
    cfg = rig.cfg
    mon = zenoh.open(part_config(cfg, "monitor", rig.endpoint))
    w1 = zenoh.open(part_config(cfg, "board-wheel1", rig.endpoint))
    tele = zenoh.open(part_config(cfg, "teleop", rig.endpoint))
    try:
        heard = Heard(mon, cfg.keys.everything())
        # First each sender's own, allowed sample until the monitor hears it: the router then
        # knows the monitor's subscription, so whatever it lets through later does reach it.
        for sender, key in ((w1, cfg.keys.wheel_state(1)), (tele, cfg.keys.cmd_twist())):
            hello = b"hello from " + key.encode()
            wait_wall(lambda: sender.put(key, hello) is None and hello in heard.payloads(), 10,  # type: ignore[func-returns-value]
                      f"the monitor hearing {key}")
        w1.put(cfg.keys.wheel_state(2), b"spoof: wheel 1 as wheel 2")
        w1.put(cfg.keys.wheel_setpoint(1), b"spoof: wheel 1 as the master")
        w1.put(cfg.keys.cmd_twist(), b"spoof: wheel 1 as teleop")
        # teleop's garbage on every key it does not own (the receivers would count it as bad)
        owned = {cfg.keys.cmd_twist(), cfg.keys.cmd_polar()}
        others = [cfg.keys.expand(f"wheel/{n}/{leaf}") for n in (1, 2, 3, 4) for leaf in ("setpoint", "config", "state", "test")]
        others += [cfg.keys.expand(k) for k in ("clock", "clock/sync/master", "sim/truth", "odom", "status", "path",
                                                   "sim/wheel/1/encoder", "sim/wheel/1/drive")]
        assert not owned & set(others)
        for k in others:
            tele.put(k, b"garbage from teleop")
        # The controls, last from each session (one session's samples arrive in order): what
        # each may put does pass, so everything before it has been routed, or dropped.
        w1_own = b"own: wheel 1's state"
        tele_own = M.Twist(seq=1, stamp_ns=rig.clock.now, vx=0.0, vy=0.0, omega=0.0).encode()
        w1.put(cfg.keys.wheel_state(1), w1_own)
        tele.put(cfg.keys.cmd_twist(), tele_own)
        wait_wall(lambda: {w1_own, tele_own} <= set(heard.payloads()), 10, "both controls")
        got = heard.payloads()
        # The monitor may hear every key of the robot: nothing it did not hear reached anyone.
        assert not [p for p in got if p.startswith((b"spoof", b"garbage"))], got
    finally:
        for s in (tele, w1, mon):
            s.close()  # type: ignore[no-untyped-call]


def test_securityOff_masterWarnsWhenListeningBeyondLoopback(tmp_path: Path, procs: Procs) -> None:
    port = free_port()
    path = robot_copy(tmp_path, port=port, edit=lambda t: t.replace(
        "tcp/127.0.0.1:", "tcp/0.0.0.0:", 1).replace("connect = []", "connect = []\nall_interfaces = true", 1)
        + "\n[security]\nenabled = false\n")
    assert not load_robot(path).security.enabled
    procs.start("master", [*OMNIRT, "master", "--robot", str(path), "--clock", "realtime"])
    wait_for(lambda: "security is off" in procs.log("master"), 30, "the master's warning")
    assert "anyone who can reach that port can drive the robot" in procs.log("master")


def _other_address() -> str:
    """This machine's IPv4 address on an interface other than loopback (the test machines have one)."""
    import socket
    from omnirt.config import interface_address
    for _, name in socket.if_nameindex():
        if name != "lo":
            try:
                return interface_address(name)
            except ValueError:
                continue
    raise AssertionError("no network interface with an IPv4 address besides lo on this machine")


def test_namedInterface_onlyThatInterfaceReachesTheRouter(client_session: Any) -> None:
    """A robot that listens on ``#iface=lo`` (seed.toml's own-parts listener) is reached from this
    machine's loopback and not from its other address: what the robot's Wi-Fi would be."""
    port = free_port()
    cfg = load_robot(SEED_SIM)
    make_keys(cfg)
    with zenoh.open(robot_router_config(cfg, [f"tcp/0.0.0.0:{port}#iface=lo"])):
        teleop = credentials(cfg, "teleop")
        client_session(f"tcp/127.0.0.1:{port}", teleop)  # opens
        with pytest.raises(zenoh.ZError):
            zenoh.open(client_config(f"tcp/{_other_address()}:{port}", 1.0, teleop)).close()  # type: ignore[no-untyped-call]


def test_securityValue_badType_namesFileAndField(tmp_path: Path) -> None:
    from omnirt.config import ConfigError
    path = tmp_path / "robot.toml"
    path.write_text(SEED_SIM.read_text() + '\n[security]\nenabled = "yes"\n')
    with pytest.raises(ConfigError, match=r"security\.enabled") as e:
        load_robot(path)
    assert str(path) in str(e.value)


# -- TLS for tools off the robot -----------------------------------------------------------------


def _with_tls_listener(tls_port: int) -> Any:
    """A FaultRig edit: the robot's router also listens with mutual TLS on ``tls_port``."""
    import re

    def edit(text: str) -> str:
        return re.sub(r'listen = \["(tcp/127\.0\.0\.1:\d+)"\]', rf'listen = ["\1", "tls/127.0.0.1:{tls_port}"]',
                      text, count=1)
    return edit


def test_tls_laptopWithExportedCertificate_drivesTheRobot_othersRefused(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A laptop's drive over the robot's TLS listener, with what `omnirt-deploy keys --for drive
    --export FILE` wrote: it signs in and the robot moves as it says. Refused: no client
    certificate, a certificate of another robot's CA, plain TCP to the TLS port, the right
    certificate with a wrong password."""
    import subprocess
    from omnirt.deploy._tls import client_identity, make_tls
    from omnirt.security import TlsIdentity
    from rig import Pacer

    tls_port = free_port()
    tls_ep = f"tls/127.0.0.1:{tls_port}"
    with FaultRig(tmp_path, client=False, edit=_with_tls_listener(tls_port)) as rig:
        cfg = rig.cfg
        assert tls_ep in cfg.zenoh.listen
        laptop = tmp_path / "laptop-drive.toml"
        r = subprocess.run([str(ROOT / "deploy" / "omnirt-deploy"), "keys", str(rig.cfg_path), "--for", "drive",
                            "--export", str(laptop)], capture_output=True, text=True, timeout=60, check=False)
        assert r.returncode == 0, r.stderr
        assert oct(laptop.stat().st_mode & 0o777) == "0o600"
        assert "BEGIN PRIVATE KEY" in laptop.read_text() and "BEGIN PRIVATE KEY" not in r.stdout + r.stderr
        monkeypatch.setenv("OMNIRT_CREDENTIALS", str(laptop))
        mine = credentials(cfg, "drive")
        assert mine is not None and mine.tls is not None

        other = tmp_path / "other-robot-keys"
        other.mkdir(mode=0o700)
        make_tls(cfg, other)
        rogue = dataclasses.replace(mine, tls=TlsIdentity(*client_identity(cfg, other, "drive")))

        def no_cert() -> zenoh.Config:  # the robot's CA, the right password, no certificate of its own
            import base64
            import json
            return zenoh.Config.from_json5(json.dumps({
                "mode": "client", "connect": {"endpoints": [tls_ep], "timeout_ms": 1500, "exit_on_failure": True},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
                "transport": {"auth": {"usrpwd": {"user": mine.user, "password": mine.password}},
                              "link": {"tls": {"root_ca_certificate_base64": base64.b64encode(
                                  mine.tls.ca.encode()).decode(), "verify_name_on_connect": False}}}}))
        for label, conf in [
                ("a certificate of another robot's CA", lambda: client_config(tls_ep, 1.5, rogue)),
                ("the right certificate, a wrong password",
                 lambda: client_config(tls_ep, 1.5, dataclasses.replace(mine, password="wrong"))),
                ("plain TCP to the TLS port", lambda: client_config(f"tcp/127.0.0.1:{tls_port}", 1.5, mine)),
                ("no client certificate", no_cert)]:
            with pytest.raises(zenoh.ZError):
                zenoh.open(conf()).close()  # type: ignore[no-untyped-call]
            print(f"{label}: refused")
        with pytest.raises(CredentialsError, match="a TLS link needs the robot's certificates"):
            client_config(tls_ep, 1.0, dataclasses.replace(mine, tls=None))

        # The laptop drives: a lockstep participant on its own TLS session, so its twists keep
        # pace with the simulated robot.
        with zenoh.open(client_config(tls_ep, 10.0, mine)) as s:
            twist = s.declare_publisher(cfg.keys.cmd_twist())
            x0 = rig.truth.wait(lambda xs: bool(xs), 30, "truth")[-1].x  # type: ignore[attr-defined]
            pacer = Pacer(s, cfg, "drive")
            try:
                t = pacer.start(rig.clock)
                end = t + 2_000 * MS
                seq = 0
                while t < end:
                    seq += 1
                    twist.put(M.Twist(seq=seq, stamp_ns=t, vx=0.3, vy=0.0, omega=0.0).encode())
                    t = pacer.advance(t + 50 * MS)
            finally:
                pacer.close()
            moved = rig.truth.snapshot()[-1].x - x0  # type: ignore[attr-defined]
        print(f"driven over TLS: {moved:.3f} m in 2 s at 0.3 m/s")
        assert 0.4 < moved < 0.65, moved  # ≈ 0.6 m less the ramp up; nothing else drives it


def test_ros2Export_writesTheSessionConfigRmwZenohReads_tlsInline(tmp_path: Path) -> None:
    """keys --for ros2 --export: the JSON5 session config (ZENOH_SESSION_CONFIG_URI) eclipse-zenoh
    loads as is, with the ros2 part's sign-in, and for a robot whose Wi-Fi is TLS-only, the TLS
    endpoint with mutual TLS, the identity inline (one file to copy), no name check (as omnirt's
    own tools: --host may be any address), and a client that keeps retrying while the robot is away."""
    import base64
    from omnirt.deploy._keys import export_part
    seed = ROOT / "deploy" / "robots" / "seed.toml"
    cfg = load_robot(robot_copy(tmp_path, src=seed, edit=lambda t: t + "\n[ros2]\nenabled = true\n"))
    files = export_part(cfg, "ros2", tmp_path / "ros2.toml", host="192.168.4.1")
    conf_file = files[1]
    assert conf_file.suffix == ".json5" and len(files) == 2
    assert all(f.stat().st_mode & 0o777 == 0o600 for f in files)
    conf = zenoh.Config.from_file(str(conf_file))  # as rmw_zenoh loads it
    got = {k: json.loads(conf.get_json(k)) for k in (
        "connect/endpoints", "mode", "transport/auth/usrpwd/user", "transport/auth/usrpwd/password",
        "transport/link/tls/enable_mtls", "transport/link/tls/verify_name_on_connect", "connect/exit_on_failure",
        "transport/link/tls/root_ca_certificate_base64")}
    assert got["connect/endpoints"] == ["tls/192.168.4.1:7447"] and got["mode"] == "client"
    assert got["transport/auth/usrpwd/user"] == "seed.ros2"
    assert got["transport/auth/usrpwd/password"] == read_password(keys_dir(cfg) / "ros2.pw")
    assert got["transport/link/tls/enable_mtls"] is True and got["transport/link/tls/verify_name_on_connect"] is False
    assert got["connect/exit_on_failure"] is False
    assert "BEGIN CERTIFICATE" in base64.b64decode(got["transport/link/tls/root_ca_certificate_base64"]).decode()
