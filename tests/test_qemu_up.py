"""One command runs the robot's own firmware in QEMU against the simulator (issue 29, item 10):
``deploy/omnirt-deploy up deploy/robots/seed.toml --sim --qemu``. It took a hand-made robot file
with 11 edits, a socat relay and six processes pieced together from tests/test_firmware_qemu.py.
Here: the seed robot's board file, one `up`, the figure-eight with `omnirt drive`, one `down`."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import OMNIRT, ROOT, free_port
from omnirt.config import load_robot
from omnirt.deploy._qemu import QEMU_KIND
from omnirt.router import serial_router_binary
from rig import robot_copy
from test_firmware_qemu import PATH_RMS_M

pytestmark = [pytest.mark.realtime, pytest.mark.qemu]

DEPLOY = str(ROOT / "deploy" / "omnirt-deploy")
SEED = ROOT / "deploy" / "robots" / "seed.toml"


def _run(*argv: str, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(argv), capture_output=True, text=True, timeout=timeout, cwd=ROOT, check=False)


def test_upSimQemu_theSeedBoardsFirmwareDrivesTheFigureEight(tmp_path: Path) -> None:
    assert shutil.which("qemu-system-arm"), "qemu-system-arm is not installed: ./setup.sh installs it"
    assert serial_router_binary().exists(), f"{serial_router_binary()} missing: ./setup.sh builds it"
    port = free_port()
    robot = robot_copy(tmp_path, src=SEED, edit=lambda t: t.replace(":7447", f":{port}"))
    run_dir = tmp_path / "run"
    up = _run(DEPLOY, "up", str(robot), "--sim", "--qemu", "--run-dir", str(run_dir))
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        assert "run their firmware in QEMU" in up.stderr and "healthy" in up.stdout, up.stderr
        derived = load_robot(run_dir / "seed-qemu.toml")
        assert [b.kind for b in derived.boards] == [QEMU_KIND]
        assert derived.zenoh.listen == (f"tcp/127.0.0.1:{port}",)
        assert (run_dir / "fw" / "base" / "omnirt-fw-seed-base.elf").is_file()
        # The user's robot file drives it (the same robot, keys and port).
        drive = _run(*OMNIRT, "drive", str(robot), "--path", "figure8", "--json")
        assert drive.returncode == 0, drive.stderr
        summary = json.loads(drive.stdout)
        print(f"\nfigure-eight, up --sim --qemu: RMS vs truth {100 * summary['rms_error_truth_m']:.2f} cm")
        assert summary["rms_error_truth_m"] <= PATH_RMS_M, summary
        assert summary["distance_m"] > 2.5, summary
    finally:
        down = _run(DEPLOY, "down", "--run-dir", str(run_dir))
    assert down.returncode == 0, down.stdout + down.stderr
    assert not (run_dir / "qemu-base.tty").exists()  # the bridge removed its pty's name


def test_upQemu_withoutSim_orWithoutFirmwareBoards_refusedNothingStarted(tmp_path: Path) -> None:
    r = _run(DEPLOY, "up", str(SEED), "--qemu", "--run-dir", str(tmp_path / "a"))
    assert r.returncode == 2 and "give --sim too" in r.stderr, r.stderr
    linux = robot_copy(tmp_path)
    r = _run(DEPLOY, "up", str(linux), "--sim", "--qemu", "--run-dir", str(tmp_path / "b"))
    assert r.returncode == 1 and "has none" in r.stderr, r.stderr
    assert not (tmp_path / "b" / "deploy.json").exists()


def test_characterizeQemu_theFirmwaresWheelFitted_kvAndKsAgainstTheMotor(tmp_path: Path) -> None:
    """Issue 31: `omnirt-deploy characterize --sim --qemu --lifted --wheel 1`, the seed board's own
    firmware in QEMU end to end (50 Hz reports over the emulated UART): kV within 3 % and kS within
    20 % of the simulator's analytical values. kA is not held: 20 ms report periods against a
    14 ms time constant, with the bridge's timing, resolve it only roughly (docs/tuning.md)."""
    from test_characterize import analytical
    port = free_port()
    robot = robot_copy(tmp_path, src=SEED, edit=lambda t: t.replace(":7447", f":{port}"))
    r = _run(DEPLOY, "characterize", "--robot", str(robot), "--sim", "--qemu", "--lifted", "--wheel", "1",
             "--run-dir", str(tmp_path / "run"), timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "nothing is written to the robot file" in r.stdout + r.stderr
    line = next(ln.split() for ln in r.stdout.splitlines() if ln.startswith("1 "))
    ks, kv = float(line[2]), float(line[3])
    want_ks, want_kv, _ = analytical(load_robot(SEED))
    assert abs(kv / want_kv - 1) <= 0.03 and abs(ks / want_ks - 1) <= 0.20, (line, want_ks, want_kv)
