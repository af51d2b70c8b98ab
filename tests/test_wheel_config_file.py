"""One spelling of the wheel config in the robot file (issue 18, item 2): schemas/messages.toml
names the robot-file key of every WheelConfig field and flag bit (``file``, ``file_flags``);
omnirt-slave --config reads exactly those keys (om_cfgfile_keys.inc, generated) and the master
builds its WheelConfig from the same ones. Every key set to a value of its own in one robot file:
the C slave's start-up config and the master's message must both carry each value."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from omnirt import messages as M
from omnirt._tomledit import set_value
from omnirt.config import load_robot
from omnirt.master import wheel_config_message
from conftest import BUILD, ROOT

SEED_SIM = ROOT / "deploy" / "robots" / "seed-sim.toml"

# A value of its own for every key the schema names, inside the limits both sides check.
VALUES: dict[str, str] = {
    "pid.kp": "0.125", "pid.ki": "2.5", "pid.kd": "0.0625", "pid.kv": "0.03125", "pid.ks": "0.015625",
    "pid.d_filter_hz": "90.5", "pid.i_limit": "0.375", "pid.duty_limit": "0.875", "pid.accel_limit": "350.5",
    "pid.speed_filter_hz": "150.25", "pid.stall_duty": "0.625", "pid.stall_ms": "275",
    "wheels.max_speed": "28.5", "wheels.counts_per_rev": "24000.0", "wheels.encoder_bits": "16",
    "timeouts.setpoint_ramp_ms": "180", "timeouts.setpoint_disable_ms": "420",
    "rates.report_hz": "50", "rates.pid_hz": "500",
    "wheels.invert_motor": "true", "wheels.invert_encoder": "true", "timeouts.setpoint_ramp_pid": "true",
}


def _set_in_table(text: str, table: str, key: str, value: str) -> str:
    """``key = value`` in ``[table]``: the existing line replaced, else inserted after the header."""
    head = re.search(rf"^\[{table}\]\s*$", text, flags=re.M)
    assert head is not None, table
    end = re.search(r"^\[", text[head.end():], flags=re.M)
    body_end = head.end() + (end.start() if end else len(text) - head.end())
    body = text[head.end():body_end]
    line = re.compile(rf"^{key}\s*=.*$", flags=re.M)
    body = line.sub(f"{key} = {value}", body, count=1) if line.search(body) else f"\n{key} = {value}" + body
    return text[:head.end()] + body + text[body_end:]


def _robot(tmp_path: Path) -> Path:
    text = SEED_SIM.read_text()
    for file_key, value in VALUES.items():
        table, key = file_key.split(".")
        text = set_value(text, 1, key, value) if table == "wheels" else _set_in_table(text, table, key, value)
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


def test_schema_namesEveryFileKey_andTheTestSetsEachOne() -> None:
    keys = set(M.WheelConfig.FILE_KEYS.values()) | set(M.WheelConfig.FILE_FLAGS.values())
    assert keys == set(VALUES)
    assert set(M.WheelConfig.FILE_KEYS) == set(M.WheelConfig.LIMITS) - {"flags"}
    generated = (ROOT / "slave_c" / "app" / "om_cfgfile_keys.inc").read_text()
    for file_key in VALUES:
        table, key = file_key.split(".")
        assert f'{{"{table}", "{key}", ' in generated, file_key


@pytest.mark.skipif(not (BUILD / "omnirt-slave").exists(), reason="omnirt-slave not built")
def test_everyFileKey_readTheSameByTheSlaveAndTheMaster(tmp_path: Path) -> None:
    path = _robot(tmp_path)
    cfg = load_robot(path)
    msg = wheel_config_message(cfg, 1)
    r = subprocess.run([str(BUILD / "omnirt-slave"), "--robot", cfg.name, "--wheel", "1", "--config", str(path),
                        "--print-config"], capture_output=True, text=True, timeout=10, check=False)
    assert r.returncode == 0, r.stderr
    slave = {m.group(1): float(m.group(2)) for m in re.finditer(r"^wheel 1 (\w+) (\S+)$", r.stdout, flags=re.M)}
    for field, file_key in M.WheelConfig.FILE_KEYS.items():
        want = float(VALUES[file_key])
        assert getattr(msg, field) == pytest.approx(want, rel=1e-6), (field, "master")
        assert slave[field] == pytest.approx(want, rel=1e-6), (field, "slave", r.stdout)
    bits = sum(bit for bit, k in M.WheelConfig.FILE_FLAGS.items() if VALUES[k] == "true")
    assert msg.flags == bits and slave["flags"] == bits, (msg.flags, slave["flags"])


@pytest.mark.skipif(not (BUILD / "omnirt-slave").exists(), reason="omnirt-slave not built")
def test_slave_ignoresKeysThatAreNotTheWheelConfigs(tmp_path: Path) -> None:
    """[limits] max_speed is the chassis' (m/s), not a wheel's: the slave does not take it."""
    path = tmp_path / "robot.toml"
    path.write_text(_set_in_table(SEED_SIM.read_text(), "limits", "max_speed", "0.5"))
    r = subprocess.run([str(BUILD / "omnirt-slave"), "--robot", "seed", "--wheel", "1", "--config", str(path),
                        "--print-config"], capture_output=True, text=True, timeout=10, check=False)
    assert r.returncode == 0, r.stderr
    assert "wheel 1 max_speed 32\n" in r.stdout, r.stdout
