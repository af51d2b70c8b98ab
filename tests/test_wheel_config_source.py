"""One source for the wheel configuration (issue: first-day defects, item 2): every WheelConfig
field's default and range live in schemas/messages.toml, and the slave (C, generated
om_wheel_config_defaults/_check_limits) and the robot file's checks (Python, config.py through
messages.WheelConfig.LIMITS) are generated from it. These tests hold the two sides to each
other: the slave's built-in configuration is the schema's defaults, a robot file that leaves the
PID out gets the same, and for every field each side accepts and refuses the same boundary
values, naming the same field.
"""

from __future__ import annotations

import math
import struct
import subprocess
import tomllib
from pathlib import Path

import pytest

from omnirt import messages as M
from omnirt.config import ConfigError, parse_robot
from omnirt.master import wheel_config_message
from rig import BUILD, SEED_SIM


def slave_config(*args: str) -> tuple[int, dict[str, float], str]:
    """omnirt-slave --print-config: (exit code, wheel 1's fields, stderr)."""
    r = subprocess.run([str(BUILD / "omnirt-slave"), "--robot", "x", "--wheel", "1", "--print-config", *args],
                       capture_output=True, text=True, timeout=10, check=False)
    fields = {}
    for line in r.stdout.splitlines():
        _, _, name, value = line.split()
        fields[name] = float(value)
    return r.returncode, fields, r.stderr


def f32(v: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", v))[0])


def test_slaveBuiltInConfig_isTheSchemaDefaults() -> None:
    rc, got, err = slave_config()
    assert rc == 0, err
    want = M.WheelConfig.defaults()
    for name, lim in M.WheelConfig.LIMITS.items():
        assert got[name] == pytest.approx(f32(float(getattr(want, name))), rel=1e-7), name
    assert got["config_id"] == 0


def test_robotFileWithoutPid_getsTheSchemaDefaults_asTheSlave(tmp_path: Path) -> None:
    """Leave [pid] out of a robot file: the master pushes what the slave runs before any push."""
    text = SEED_SIM.read_text()
    start = text.index("\n[pid]\n")
    end = text.index("\n[", start + 1)
    doc = tomllib.loads(text[:start] + text[end:])
    cfg = parse_robot(doc, "no-pid.toml")
    msg = wheel_config_message(cfg, 1)
    rc, got, err = slave_config()
    assert rc == 0, err
    for name in ("kp", "ki", "kd", "kv", "ks", "d_filter_hz", "i_limit", "duty_limit", "accel_limit",
                 "speed_filter_hz", "stall_duty", "stall_ms"):
        assert f32(float(getattr(msg, name))) == pytest.approx(got[name], rel=1e-7), name


def _boundaries(name: str, lim: M.Limit) -> list[float]:
    """Values on and just past each end of a field's range (or its choices, or its mask)."""
    is_int = isinstance(lim.default, int)
    step = 1 if is_int else None
    out: list[float] = []
    if lim.choices:
        out += [*lim.choices, min(lim.choices) - 1, max(lim.choices) + 1]
    if lim.mask is not None:
        out += [lim.mask, lim.mask + 1]
    if lim.lo is not None:
        lo = lim.lo
        out += [lo, lo - step if step else math.nextafter(f32(lo), -math.inf) if lo != 0 else -1e-3]
        if lim.lo_open:
            out.append(lo + step if step else lo + 1e-3)
    if lim.hi is not None:
        hi = lim.hi
        out += [hi, hi + step if step else hi * 1.001 + 1e-3]
    return [v for v in out if not (is_int and (v < 0 or v > 65535))]


CASES = [(name, v) for name, lim in M.WheelConfig.LIMITS.items() for v in _boundaries(name, lim)
         if name not in ("flags",)]  # flags are not a key of their own in a config file


@pytest.mark.parametrize("name,value", CASES, ids=[f"{n}={v:g}" for n, v in CASES])
def test_slaveAndSchema_acceptAndRefuseTheSameValues(tmp_path: Path, name: str, value: float) -> None:
    """The C check (omnirt-slave --print-config on a flat file with this one field) and the
    generated Python check agree on every boundary value, and name the same field."""
    lim = M.WheelConfig.LIMITS[name]
    text = f"{name} = {int(value) if isinstance(lim.default, int) else repr(float(value))}\n"
    if name == "ramp_ms" and value >= M.WheelConfig.LIMITS["disable_ms"].default:
        text += "disable_ms = 60000\n"  # keep disable_ms > ramp_ms: this case is about the range
    f = tmp_path / "wheel.cfg"
    f.write_text(text)
    rc, _, err = slave_config("--config", str(f))
    msg = M.WheelConfig.defaults()
    for line in text.splitlines():
        k, _, v = line.partition(" = ")
        setattr(msg, k, f32(float(v)) if isinstance(getattr(msg, k), float) else int(v))
    py = msg.limit_error()
    if py is None:
        assert rc == 0, f"the schema accepts {name} = {value}, the slave refused: {err}"
    else:
        assert rc == 2, f"the schema refuses {name} = {value} ({py[1]}), the slave accepted it"
        assert py[0] in err, err


def test_disableNotAfterRamp_bothRefuseNamingDisable(tmp_path: Path) -> None:
    f = tmp_path / "wheel.cfg"
    f.write_text("ramp_ms = 300\ndisable_ms = 300\n")
    rc, _, err = slave_config("--config", str(f))
    assert rc == 2 and "disable_ms" in err, err
    msg = M.WheelConfig.defaults()
    msg.ramp_ms = msg.disable_ms = 300
    assert msg.limit_error() is not None and msg.limit_error()[0] == "disable_ms"  # type: ignore[index]
    text = SEED_SIM.read_text().replace("setpoint_disable_ms = 500", "setpoint_disable_ms = 200", 1)
    with pytest.raises(ConfigError, match="setpoint_disable_ms"):
        parse_robot(tomllib.loads(text), "r.toml")


def test_pidHz_goesOverTheWire_andTheSlaveReadsItFromTheFile(tmp_path: Path) -> None:
    """pid_hz travels in WheelConfig (a firmware board refuses another rate: test_om_wheel), and
    the slave's own configuration from the same file carries it too."""
    text = SEED_SIM.read_text().replace("pid_hz = 1000", "pid_hz = 500", 1)
    f = tmp_path / "r.toml"
    f.write_text(text)
    cfg = parse_robot(tomllib.loads(text), str(f))
    assert wheel_config_message(cfg, 1).pid_hz == 500
    rc, got, err = slave_config("--config", str(f))
    assert rc == 0 and got["pid_hz"] == 500, err
