"""omnirt-deploy keys (issue: only the robot's own parts may drive it, item 1): a user and a long
random password per part, outside the repository, never printed in full; kept unless rotated;
one part exported for a laptop; the boards' credentials used by `up` and `firmware`, and good
for a router holding the generated dictionary."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import threading
from pathlib import Path

import pytest
import zenoh

from conftest import OMNIRT, ROOT, Procs, free_port, wait_for
from omnirt.config import load_robot
from omnirt.deploy._keys import parts_of
from omnirt.zconf import router_config
from rig import BUILD, SEED_SIM, robot_copy

SEED = ROOT / "deploy" / "robots" / "seed.toml"


def keys(env_dir: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, OMNIRT_KEYS=str(env_dir))
    return subprocess.run([*OMNIRT, "deploy", "keys", *args], capture_output=True, text=True, timeout=60,
                          cwd=ROOT, env=env, check=False)


def mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_keys_onePerPart_private_neverPrintedInFull(tmp_path: Path) -> None:
    r = keys(tmp_path, str(SEED))
    assert r.returncode == 0, r.stderr
    d = tmp_path / "seed"
    cfg = load_robot(SEED)
    assert mode(d) == 0o700
    for part in parts_of(cfg):
        f = d / f"{part}.pw"
        assert mode(f) == 0o600, part
        pw = f.read_text().strip()
        assert len(pw) >= 32
        assert pw not in r.stdout + r.stderr, f"{part}'s password printed"
        assert f"  {part} " in r.stdout
    assert "board-base" in parts_of(cfg) and "serial-router" in parts_of(cfg)
    users = (d / "users.txt").read_text().splitlines()
    assert mode(d / "users.txt") == 0o600 and len(users) == len(parts_of(cfg))
    # kept unless rotated
    before = (d / "teleop.pw").read_text()
    assert keys(tmp_path, str(SEED)).returncode == 0
    assert (d / "teleop.pw").read_text() == before
    assert keys(tmp_path, str(SEED), "--rotate").returncode == 0
    assert (d / "teleop.pw").read_text() != before


def test_keys_exportOnePart_forALaptop(tmp_path: Path) -> None:
    assert keys(tmp_path, str(SEED)).returncode == 0
    out = tmp_path / "laptop-teleop.toml"
    r = keys(tmp_path, str(SEED), "--for", "teleop", "--export", str(out))
    assert r.returncode == 0, r.stderr
    assert mode(out) == 0o600
    pw = (tmp_path / "seed" / "teleop.pw").read_text().strip()
    assert f'password = "{pw}"' in out.read_text() and 'user = "seed.teleop"' in out.read_text()
    r = keys(tmp_path, str(SEED), "--for", "nobody", "--export", str(out))
    assert r.returncode == 2 and "not a part of seed" in r.stderr


def test_keys_insideTheRepository_refused(tmp_path: Path) -> None:
    r = keys(tmp_path, str(SEED), "--dir", str(ROOT / "build" / "keys-here"))
    assert r.returncode == 2 and "inside the repository" in r.stderr, r.stderr
    assert not (ROOT / "build" / "keys-here").exists()


def test_keys_usedByUpAndFirmware(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OMNIRT_KEYS", str(tmp_path / "k"))
    board = '\n[[boards]]\nname = "base"\nkind = "linux"\nwheels = [1, 2, 3, 4]\n'
    path = robot_copy(tmp_path, edit=lambda t: t.replace("\n[pid]\n", board + "\n[pid]\n", 1))
    assert keys(tmp_path / "k", str(path)).returncode == 0
    from omnirt.deploy._paths import Tools
    from omnirt.deploy._plan import make_plan
    plan = make_plan(load_robot(path), path, Tools.default(), sim=True)
    slave = next(p for p in plan.processes if p.name == "board-base").argv
    assert slave[slave.index("--user") + 1] == "seed.board-base"  # robot-qualified: unique in a fleet
    assert slave[slave.index("--password-file") + 1] == str(tmp_path / "k" / "seed" / "board-base.pw")
    # firmware: the board's credentials baked into a private header under the build folder
    assert keys(tmp_path / "k", str(SEED)).returncode == 0
    from omnirt.deploy._firmware import build_firmware
    fw = build_firmware(SEED, board="base", out_dir=tmp_path / "fw")
    header = next((tmp_path / "fw").glob("*.include/om_fw_settings.h"))
    assert mode(header) == 0o600
    assert '#define OM_FW_AUTH_USER "seed.board-base"' in header.read_text()
    assert fw.bin.is_file()


def test_keys_generatedDictionaryAndBoardCredentials_openASession(tmp_path: Path) -> None:
    """The router that holds users.txt lets the board in with its generated credentials."""
    assert keys(tmp_path, str(SEED_SIM)).returncode == 0
    d = tmp_path / "seed"
    ep = f"tcp/127.0.0.1:{free_port()}"
    conf = router_config([ep])
    conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(d / "users.txt")))
    r = zenoh.open(conf)
    procs = Procs(tmp_path)
    alive = threading.Event()
    try:
        tok = r.liveliness().declare_subscriber("omni/seed/wheel/*/alive",
                                                lambda s: alive.set() if s.kind == zenoh.SampleKind.PUT else None)
        procs.start("slave", [str(BUILD / "omnirt-slave"), "--robot", "seed", "--wheel", "1", "--connect", ep,
                              "--hal", "sim", "--clock", "realtime", "--user", "seed.board-wheel1",
                              "--password-file", str(d / "board-wheel1.pw")])
        assert alive.wait(15), (tmp_path / "slave.log").read_text()
        tok.undeclare()  # type: ignore[no-untyped-call]
    finally:
        procs.cleanup()
        r.close()  # type: ignore[no-untyped-call]
