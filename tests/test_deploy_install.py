"""omnirt-deploy install (systemd units that systemd-analyze accepts) and firmware (an image for
the wheel's board, its size and the flash command; refusals for non-MCU wheels)."""

from __future__ import annotations

import configparser
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy" / "omnirt-deploy"
ROBOTS = ROOT / "deploy" / "robots"
VENV_OMNIRT = ROOT / ".venv" / "bin" / "omnirt"
SLAVE = ROOT / "build" / "omnirt-slave"


def _cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(DEPLOY), *map(str, args)], capture_output=True, text=True,
                          env=dict(os.environ), timeout=600, check=False)


def _unit(path: Path) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    cp.read_string(path.read_text())
    return cp


def _verify(units: list[Path]) -> None:
    r = subprocess.run(["systemd-analyze", "verify", *map(str, units)], capture_output=True, text=True,
                       check=False, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    # verify only warns about unknown keys and bad values: none may appear for our units
    ours = [line for line in (r.stdout + r.stderr).splitlines() if "omnirt-" in line]
    assert ours == [], ours


def test_install_routerModeRobot_unitsVerifiedAndOrdered(tmp_path: Path) -> None:
    r = _cli("install", ROBOTS / "seed-sim.toml", "--root", tmp_path, "--user", "root")
    assert r.returncode == 0, r.stderr
    unit_dir = tmp_path / "etc" / "systemd" / "system"
    names = sorted(p.name for p in unit_dir.iterdir())
    assert names == sorted(["omnirt-seed.target", "omnirt-master-seed.service"]
                           + [f"omnirt-slave-seed-{n}.service" for n in range(1, 5)])
    assert (tmp_path / "etc" / "omnirt" / "seed.toml").read_text() == (ROBOTS / "seed-sim.toml").read_text()
    master = _unit(unit_dir / "omnirt-master-seed.service")
    assert master["Service"]["ExecStart"] == f"{VENV_OMNIRT} master --robot /etc/omnirt/seed.toml"
    for n in range(1, 5):
        s = _unit(unit_dir / f"omnirt-slave-seed-{n}.service")
        assert "omnirt-master-seed.service" in s["Unit"]["After"].split()
        assert "omnirt-master-seed.service" in s["Unit"]["Wants"].split()
        assert s["Unit"]["PartOf"] == "omnirt-seed.target"
        svc = s["Service"]
        assert svc["ExecStart"].startswith(f"{SLAVE} --robot seed --wheel {n} --connect tcp/127.0.0.1:7447")
        assert svc["Restart"] == "on-failure" and int(svc["RestartSec"]) > 0
        assert svc["KillSignal"] == "SIGTERM" and int(svc["TimeoutStopSec"]) > 0
        assert svc["User"] == "root"
    target = _unit(unit_dir / "omnirt-seed.target")
    assert len(target["Unit"]["Wants"].split()) == 5
    assert "nothing enabled" in r.stdout
    _verify(sorted(unit_dir.iterdir()))


def test_install_clientModeRobot_hasRouterUnit(tmp_path: Path) -> None:
    r = _cli("install", ROBOTS / "mecanum-sim.toml", "--root", tmp_path, "--user", "root")
    assert r.returncode == 0, r.stderr
    unit_dir = tmp_path / "etc" / "systemd" / "system"
    router = _unit(unit_dir / "omnirt-router-mecanum.service")
    assert router["Service"]["ExecStart"].endswith("-m omnirt.router --listen tcp/127.0.0.1:7449 "
                                                   "--robot /etc/omnirt/mecanum.toml")
    assert "OMNIRT_KEYS=" in router["Service"]["Environment"]  # where the credentials are (security on)
    master = _unit(unit_dir / "omnirt-master-mecanum.service")
    assert "omnirt-router-mecanum.service" in master["Unit"]["After"].split()
    _verify(sorted(unit_dir.iterdir()))


def test_install_ros2Dds_aUnitForTheRos2Node_afterTheMaster(tmp_path: Path) -> None:
    """[ros2] rmw = "dds": omnirt ros2-node from the ROS 2 environment comes back with the robot."""
    robot = tmp_path / "seed.toml"
    robot.write_text((ROBOTS / "seed-sim.toml").read_text() + '\n[ros2]\nenabled = true\nrmw = "dds"\n')
    r = _cli("install", robot, "--root", tmp_path, "--user", "root")
    assert r.returncode == 0, r.stderr
    unit_dir = tmp_path / "etc" / "systemd" / "system"
    node = _unit(unit_dir / "omnirt-ros2-node-seed.service")
    assert node["Service"]["ExecStart"] == (f"{ROOT / '.venv-ros2' / 'bin' / 'omnirt'} ros2-node --robot "
                                            "/etc/omnirt/seed.toml --connect tcp/127.0.0.1:7447")
    assert "omnirt-master-seed.service" in node["Unit"]["After"].split()
    assert node["Service"]["Restart"] == "on-failure"
    assert "omnirt-ros2-node-seed.service" in _unit(unit_dir / "omnirt-seed.target")["Unit"]["Wants"].split()
    _verify(sorted(unit_dir.iterdir()))


def test_install_mcuRobot_noSlaveUnits_aSerialRouterForItsBoard(tmp_path: Path) -> None:
    r = _cli("install", ROBOTS / "seed.toml", "--root", tmp_path, "--user", "root")
    assert r.returncode == 0, r.stderr
    unit_dir = tmp_path / "etc" / "systemd" / "system"
    assert sorted(p.name for p in unit_dir.iterdir()) == [
        "omnirt-master-seed.service", "omnirt-seed.target", "omnirt-serial-router-seed.service"]
    unit = (unit_dir / "omnirt-serial-router-seed.service").read_text()
    assert "-m omnirt.router --listen serial//dev/ttyACM0#baudrate=921600 --connect tcp/127.0.0.1:7447" in unit
    assert "After=omnirt-master-seed.service" in unit
    _verify(sorted(unit_dir.iterdir()))


def test_install_badConfig_writesNothing(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text((ROBOTS / "seed-sim.toml").read_text().replace('host = "linux"', 'host = "pc"'))
    r = _cli("install", bad, "--root", tmp_path / "root")
    assert r.returncode == 2
    assert f"{bad}: wheel_defaults.host" in r.stderr or f"{bad}: wheels[0].host" in r.stderr
    assert not (tmp_path / "root").exists()


def test_firmware_linuxBoard_refused(tmp_path: Path) -> None:
    r = _cli("firmware", ROBOTS / "seed-sim.toml", "--wheel", "1", "--out", tmp_path)
    assert r.returncode == 1
    assert "wheel 1 is a Linux process (omnirt-slave), not firmware" in r.stderr, r.stderr


def _robot_with_board(tmp_path: Path, board: str) -> Path:
    p = tmp_path / "r.toml"
    p.write_text((ROBOTS / "seed.toml").read_text().split("[[boards]]")[0] + board +
                 "\n[wheel_defaults]" + (ROBOTS / "seed.toml").read_text().split("[wheel_defaults]")[1])
    return p


def test_firmware_boardWithoutSerialLink_refusedWithTheReason(tmp_path: Path) -> None:
    path = _robot_with_board(tmp_path, '[[boards]]\nname = "base"\nkind = "nucleo-f446re"\nwheels = [1, 2, 3, 4]\n'
                                       'link = "tcp/192.168.7.1:7447"\n')
    r = _cli("firmware", path, "--board", "base", "--out", tmp_path / "out")
    assert r.returncode == 1
    assert "is not a serial line" in r.stderr and "no working link" in r.stderr, r.stderr
    assert not list((tmp_path / "out").glob("*.elf")) if (tmp_path / "out").exists() else True


def test_firmware_unknownBoardOrWheel_refused(tmp_path: Path) -> None:
    r = _cli("firmware", ROBOTS / "seed.toml", "--board", "front", "--out", tmp_path)
    assert r.returncode == 1 and "has no board 'front' (its boards: base)" in r.stderr
    r = _cli("firmware", ROBOTS / "seed.toml", "--wheel", "5", "--out", tmp_path)
    assert r.returncode == 1 and "wheels 1..4" in r.stderr


@pytest.mark.parametrize("how", [("--board", "base"), ("--wheel", "3")])
def test_firmware_board_buildsImageWithItsSettings_reportsSizeAndFlashing(tmp_path: Path, how: tuple[str, str]) -> None:
    r = _cli("firmware", ROBOTS / "seed.toml", *how, "--out", tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    binf, elf = tmp_path / "omnirt-fw-seed-base.bin", tmp_path / "omnirt-fw-seed-base.elf"
    assert binf.stat().st_size > 1000 and elf.is_file()
    assert "size    " in r.stdout and "flash " in r.stdout
    assert f"st-flash --reset write {binf} 0x08000000" in r.stdout
    assert "openocd -f interface/stlink.cfg -f target/stm32f4x.cfg" in r.stdout
    settings = (tmp_path / "omnirt-fw-seed-base.include" / "om_fw_settings.h").read_text()
    assert '#define OM_FW_LINK "serial/link#baudrate=921600"' in settings
    assert "#define OM_FW_WHEELS {1,2,3,4}" in settings and ".kp = 0.08f" in settings
    assert ".encoder_bits = 32u" in settings  # the HAL extends 16-bit timers


def test_install_linuxBoardOfFourWheels_oneUnitForTheBoard(tmp_path: Path) -> None:
    """A Linux board carrying four wheels is one omnirt-slave process under `up`, and so one
    unit under `install`, with the same command line (not a unit per wheel fighting over them)."""
    src = (ROBOTS / "seed-sim.toml").read_text()
    robot = tmp_path / "r.toml"
    robot.write_text(src.replace("[wheel_defaults]", '[[boards]]\nname = "base"\nkind = "linux"\n'
                                                      'wheels = [1, 2, 3, 4]\n\n[wheel_defaults]', 1))
    r = _cli("install", robot, "--root", tmp_path / "root", "--user", "root")
    assert r.returncode == 0, r.stderr
    unit_dir = tmp_path / "root" / "etc" / "systemd" / "system"
    assert sorted(p.name for p in unit_dir.iterdir()) == [
        "omnirt-board-seed-base.service", "omnirt-master-seed.service", "omnirt-seed.target"]
    svc = _unit(unit_dir / "omnirt-board-seed-base.service")["Service"]
    assert svc["ExecStart"].startswith(f"{SLAVE} --robot seed --wheels 1,2,3,4 --connect tcp/127.0.0.1:7447")
    assert "--user seed.board-base --password-file " in svc["ExecStart"]
    assert "--hal" not in svc["ExecStart"]  # the board's own motors, not the simulator
    _verify(sorted(unit_dir.iterdir()))
