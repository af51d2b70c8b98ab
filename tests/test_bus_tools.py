"""omnirt echo / omnirt topics (issue: first-day defects, item 9): look at the bus as `ros2 topic
echo` and `ros2 topic list`/`hz` do, against the lockstep simulator and four C slaves."""

from __future__ import annotations

import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from conftest import OMNIRT, ROOT
from omnirt import messages as M
from omnirt.bus import describe, message_type
from omnirt.zconf import part_config
from rig import Rig, robot_copy


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    work = tmp_path_factory.mktemp("bus")
    with Rig(robot_copy(work), work) as rig:
        rig.push_configs()
        yield rig


def run(rig: Rig, *args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*OMNIRT, *args, "--robot", str(rig.cfg_path), "--connect", rig.endpoint],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT, check=False)


def test_echo_wheelState_decodedByKey(robot: Rig) -> None:
    r = run(robot, "echo", "wheel/2/state", "--count", "3")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 3, r.stdout
    for line in lines:
        assert line.startswith("wheel/2/state: WheelState wheel=2 seq="), line
        assert "omega_measured=" in line and "config_id=" in line


def test_echo_wildcard_everyWheelsEncoder(robot: Rig) -> None:
    r = run(robot, "echo", "sim/wheel/*/encoder", "--count", "40")
    assert r.returncode == 0, r.stderr
    keys = {line.split(":", 1)[0] for line in r.stdout.splitlines()}
    assert keys == {f"sim/wheel/{n}/encoder" for n in (1, 2, 3, 4)}, keys
    assert all("SimEncoder " in line for line in r.stdout.splitlines())


def test_echo_badPayload_shownAndCounted_notFatal(robot: Rig) -> None:
    """A payload that does not decode is a line of its own, never a crash."""
    s = zenoh.open(part_config(robot.cfg, "teleop", robot.endpoint))  # cmd/ is teleop's to put
    pub = s.declare_publisher(robot.cfg.keys.cmd_twist())
    stop = threading.Event()

    def flood() -> None:
        seq = 0
        while not stop.is_set():
            seq += 1
            pub.put(b"\x01\x02\x03" if seq % 2 else M.Twist(seq=seq, vx=0.1).encode())
            stop.wait(0.02)  # pacing the publisher, not a synchronisation
    t = threading.Thread(target=flood, daemon=True)
    t.start()
    try:
        r = run(robot, "echo", "cmd/twist", "--count", "6")
    finally:
        stop.set()
        t.join(5)
    pub.undeclare()  # type: ignore[no-untyped-call]
    s.close()  # type: ignore[no-untyped-call]
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert any("! undecodable Twist (3 bytes)" in x and "length 3, expected" in x for x in lines), r.stdout
    assert any("Twist seq=" in x and "vx=0.1" in x for x in lines), r.stdout


def test_echo_rate_countsWhatCame(robot: Rig) -> None:
    """--rate counts each message that came, whatever the machine's speed: 30 put at once show as
    30 in all, and the once-a-second rate counts at most those 30 (a rate in wall-clock Hz of a
    lockstep stream, or of a burst, depends on how fast the machine runs)."""
    s = robot.session
    assert s is not None
    key = "odom"  # no master here: only these 30 are on it (and the test's role may put it)
    p = subprocess.Popen([*OMNIRT, "echo", key, "--rate", "--seconds", "60", "--robot", str(robot.cfg_path),
                          "--connect", robot.endpoint], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         cwd=ROOT)
    try:
        pub = s.declare_publisher(robot.cfg.keys.odom(), congestion_control=zenoh.CongestionControl.BLOCK)
        for _ in range(3000):  # until the router routes to echo's subscriber (an event, polled)
            if pub.matching_status.matching:
                break
            threading.Event().wait(0.01)
        assert pub.matching_status.matching, "echo's subscriber never matched"
        for i in range(30):
            pub.put(M.Odometry(seq=i + 1, x=0.01 * i).encode())
        assert p.stdout is not None
        seen = []
        for line in p.stdout:
            seen.append(line)
            if " in all" in line and line.startswith(f"{key}: "):
                if int(line.split(", ")[-1].split()[0]) == 30:
                    break
        else:
            raise AssertionError(f"no line counting 30 in all: {seen}")
        hz = int(line.split()[1])  # those of the second before the line: all, some or none of
        assert 0 <= hz <= 30, line  # the 30, as the machine's load placed the line after them
        pub.undeclare()  # type: ignore[no-untyped-call]
    finally:
        p.terminate()
        p.wait(10)
        assert p.stdout is not None and p.stderr is not None
        p.stdout.close()
        p.stderr.close()


def test_topics_listsTheRobotsKeysWithTypes(robot: Rig) -> None:
    r = run(robot, "topics", "--seconds", "1.5")
    assert r.returncode == 0, r.stderr
    rows = {line.split()[0]: line.split()[1] for line in r.stdout.splitlines()[1:]}
    for n in (1, 2, 3, 4):
        assert rows.get(f"wheel/{n}/state") == "WheelState", r.stdout
        assert rows.get(f"sim/wheel/{n}/encoder") == "SimEncoder", r.stdout
        assert rows.get(f"sim/wheel/{n}/drive") == "SimDrive", r.stdout
    assert rows.get("clock") == "Clock"


def test_noRobotUp_clearErrorExit1_asDriveAndTeleopSay(tmp_path: Path) -> None:
    cfg = robot_copy(tmp_path)
    r = subprocess.run([*OMNIRT, "echo", "odom", "--robot", str(cfg), "--connect", "tcp/127.0.0.1:9"],
                       capture_output=True, text=True, timeout=30, cwd=ROOT, check=False)
    assert r.returncode == 1 and "no router at tcp/127.0.0.1:9" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and ".rs:" not in r.stderr


def test_keyTable_coversEveryMessage() -> None:
    """Every message of the schema has a key echo can decode it on."""
    keys = {"cmd/twist", "cmd/polar", "wheel/1/setpoint", "wheel/1/state", "wheel/1/config", "wheel/1/test",
            "board/base/setpoint", "board/base/state", "board/base/imu", "odom", "status", "sim/wheel/1/encoder",
            "sim/wheel/1/drive", "clock", "clock/sync/master"}
    assert {message_type(k) for k in keys} == set(M.MESSAGES)
    assert message_type("clock/sync/master") == "Clock"  # each lockstep participant's ack (was "?")
    ok, line = describe("odom", M.Odometry(seq=7, x=1.5).encode())
    assert ok and line.startswith("Odometry seq=7 ") and "x=1.5" in line


def test_describe_namesEnumsMasksAndFaults_besideTheNumber() -> None:
    """echo status read ``state=2 wheels_healthy=15``; a user wants the names the schema gives."""
    ok, line = describe("status", M.Status(state=M.STATUS_STOPPED, wheel_count=4, wheels_healthy=0b1011,
                                           wheels_lost=0b0100, cmd_source=1).encode())
    assert ok, line
    fields_ = dict(kv.split("=", 1) for kv in line.split()[1:])
    assert fields_["state"] == "stopped(2)" and fields_["cmd_source"] == "twist(1)", line
    assert fields_["wheels_healthy"] == "1,2,4" and fields_["wheels_lost"] == "3", line
    assert fields_["wheels_faulted"] == "none" and fields_["wheel_count"] == "4", line
    ok, line = describe("wheel/2/state", M.WheelState(wheel=2, mode=M.MODE_DISABLED,
                                                      faults=M.FAULT_WATCHDOG_DISABLE | M.FAULT_HAL).encode())
    fields_ = dict(kv.split("=", 1) for kv in line.split()[1:])
    assert fields_["mode"] == "disabled(3)" and fields_["faults"] == "watchdog_disable|hal", line
    ok, line = describe("board/base/state", M.BoardState(mode_1=M.MODE_TEST).encode())
    assert ok and "mode_1=test(4)" in line, line
