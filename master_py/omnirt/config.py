"""Robot configuration: one TOML file per robot, loaded into a typed, validated object.

Every error names the file and the field (``ConfigError``), and a bad file changes nothing:
callers load first and start processes only from a returned ``RobotConfig``.
Units are SI except where a field name says otherwise (``*_deg``, ``*_ms``, ``*_hz``).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, TypeVar

from . import messages as M
from .hints import deploy_command
from .robot import (_SERIAL_RE, _WILDCARD_HOSTS, BoardConfig, ChassisConfig, ConfigError, LimitsConfig,
                    ImuConfig, MotorConfig, PidConfig, RatesConfig, RobotConfig, Ros2Config, SecurityConfig, SimConfig,
                    TimeoutsConfig, WheelSpec, ZenohConfig, _reached_by_loopback, interface_address,
                    local_endpoint, split_endpoint)

__all__ = [
    "ConfigError",
    "WheelSpec",
    "BoardConfig",
    "BOARD_KINDS",
    "MAX_WHEELS_PER_BOARD",
    "PidConfig",
    "LimitsConfig",
    "RatesConfig",
    "TimeoutsConfig",
    "ChassisConfig",
    "MotorConfig",
    "SimConfig",
    "ZenohConfig",
    "RobotConfig",
    "load_robot",
    "parse_robot",
    "check_endpoint",
    "local_endpoint",
    "interface_address",
    "split_endpoint",
]

_NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,32}$")
_ENDPOINT_RE = re.compile(r"^tcp/[^:/\s#]+:\d{1,5}(#iface=[A-Za-z0-9_.:-]{1,15})?$")
# What the robot's routers listen on and its tools join: TCP, or TLS (tools off the robot; its
# certificates from omnirt-deploy keys). Boards speak TCP or serial only.
_LISTEN_RE = re.compile(r"^(tcp|tls)/[^:/\s#]+:\d{1,5}(#iface=[A-Za-z0-9_.:-]{1,15})?$")

# What a board can be: a Linux process (omnirt-slave), or firmware for one of these boards
# (slave_c/boards/<kind>.h, docs/hardware.md).
BOARD_KINDS = ("linux", "nucleo-f446re", "nucleo-f401re", "blackpill-f411", "qemu-netduinoplus2")
MAX_WHEELS_PER_BOARD = 4
# The longest locator the C client zw can dial (slave_c's ZW_MAX_LOCATOR_LEN; a test holds them
# equal): a Unix socket path for the slaves is at most this long.
ZW_LOCATOR_MAX = 95
ZENOH_PORT = 7447  # Zenoh's own default port: a robot file's listener when it names none
DEFAULT_LISTEN = f"tcp/127.0.0.1:{ZENOH_PORT}"
# A wheel's motor driver input, by what the firmware's three outputs per slot carry (the order is
# slave_c's om_drive_mode_t): PWM + DIR + EN; IN1 = PWM, IN2 = DIR (+ EN); PWM + IN1 = DIR, IN2 = EN.
DRIVE_MODES = ("pwm_dir", "in1_in2", "pwm_in1_in2")
DRIVE_WIRING = {  # the slot's pins -> the driver's inputs (docs/hardware.md, "Motor drivers")
    "pwm_dir": "PWM pin -> PWM/EN, DIR -> DIR/PH, EN -> EN/nSLEEP (DRV8876/DRV8874 in PH/EN mode)",
    "in1_in2": "PWM pin -> IN1/RPWM, DIR -> IN2/LPWM, EN -> R_EN+L_EN (DRV8871: EN unused; BTS7960)",
    "pwm_in1_in2": "PWM pin -> PWMx/ENA, DIR -> IN1, EN -> IN2 (TB6612FNG with STBY high; L298N)",
}
BOARD_MESSAGES = ("wheel", "board")  # BoardConfig.messages

T = TypeVar("T")


class _Reader:
    """Typed access to one TOML table, with errors that name file and dotted field."""

    def __init__(self, file: str, table: Mapping[str, Any], where: str) -> None:
        self.file = file
        self.table = table
        self.where = where

    def _name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def err(self, key: str, msg: str) -> ConfigError:
        return ConfigError(self.file, self._name(key), msg)

    def sub(self, key: str) -> "_Reader":
        v = self.table.get(key, {})
        if not isinstance(v, dict):
            raise self.err(key, "must be a table")
        return _Reader(self.file, v, self._name(key))

    def _get(self, key: str, default: T | None) -> Any:
        if key in self.table:
            return self.table[key]
        if default is None:
            raise self.err(key, "is required")
        return default

    def num(self, key: str, default: float | None = None, *, lo: float | None = None,
            hi: float | None = None, lo_open: bool = False) -> float:
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(key, f"must be a number, got {v!r}")
        f = float(v)
        if not math.isfinite(f):
            raise self.err(key, f"must be finite, got {v!r}")
        if lo is not None and (f < lo or (lo_open and f == lo)):
            raise self.err(key, f"must be {'>' if lo_open else '>='} {lo:g}, got {v!r}")
        if hi is not None and f > hi:
            raise self.err(key, f"must be <= {hi:g}, got {v!r}")
        return f

    def wire_num(self, key: str, field: str | None = None, *, required: bool = False) -> float:
        """A number that becomes the WheelConfig message's <field> (default: the key): default and range
        from schemas/messages.toml, exactly what the slave accepts."""
        lim = M.WheelConfig.LIMITS[field or key]
        return self.num(key, None if required else float(lim.default), lo=lim.lo, hi=lim.hi, lo_open=lim.lo_open)

    def wire_int(self, key: str, field: str | None = None) -> int:
        """An integer that becomes the WheelConfig message's <field>: default, range and choices from the schema."""
        lim = M.WheelConfig.LIMITS[field or key]
        v = self.int_(key, int(lim.default), lo=None if lim.lo is None else int(lim.lo),
                      hi=None if lim.hi is None else int(lim.hi))
        if lim.choices and v not in lim.choices:
            raise self.err(key, f"must be {' or '.join(map(str, lim.choices))}, got {v}")
        return v

    def int_(self, key: str, default: int | None = None, *, lo: int | None = None,
             hi: int | None = None) -> int:
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(key, f"must be an integer, got {v!r}")
        if lo is not None and v < lo:
            raise self.err(key, f"must be >= {lo}, got {v}")
        if hi is not None and v > hi:
            raise self.err(key, f"must be <= {hi}, got {v}")
        return int(v)

    def bool_(self, key: str, default: bool | None = None) -> bool:
        v = self._get(key, default)
        if not isinstance(v, bool):
            raise self.err(key, f"must be true or false, got {v!r}")
        return v

    def str_(self, key: str, default: str | None = None, *, choices: tuple[str, ...] = (),
             pattern: re.Pattern[str] | None = None) -> str:
        v = self._get(key, default)
        if not isinstance(v, str):
            raise self.err(key, f"must be a string, got {v!r}")
        if choices and v not in choices:
            raise self.err(key, f"must be one of {', '.join(choices)}; got {v!r}")
        if pattern is not None and not pattern.match(v):
            raise self.err(key, f"{v!r} is not allowed (must match {pattern.pattern})")
        return v

    def list_(self, key: str, item: Callable[[Any, str], T], default: list[Any] | None = None) -> tuple[T, ...]:
        v = self._get(key, default)
        if not isinstance(v, list):
            raise self.err(key, f"must be a list, got {v!r}")
        return tuple(item(x, self._name(f"{key}[{i}]")) for i, x in enumerate(v))

    def unknown(self, allowed: set[str]) -> None:
        extra = sorted(set(self.table) - allowed)
        if extra:
            raise self.err(extra[0], f"unknown field (allowed: {', '.join(sorted(allowed))})")


_ROS_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


def _imu(top: "_Reader", file: str, boards: tuple[BoardConfig, ...]) -> ImuConfig:
    """``[imu]``: the source, the mounting, the chip's range and the noise figures."""
    im = top.sub("imu")
    im.unknown({"source", "board", "rotation_deg", "rate_hz", "gyro_range", "accel_range", "gyro_noise",
                "gyro_bias_walk", "accel_noise", "wheel_noise", "gate"})
    source = im.str_("source", choices=("board", "ros2"))
    board = ""
    if source == "board":
        names = [b.name for b in boards]
        board = im.str_("board")
        if board not in names:
            raise im.err("board", f"no board {board!r} in this file (its boards: {', '.join(names)})")
    rot = im.list_("rotation_deg", _finite_num(file), [0.0, 0.0, 0.0])
    if len(rot) != 3:
        raise im.err("rotation_deg", f"must be [roll, pitch, yaw] in degrees, got {len(rot)} numbers")
    return ImuConfig(
        source=source, board=board, rotation_deg=(rot[0], rot[1], rot[2]),
        rate_hz=im.num("rate_hz", 100.0, lo=10.0, hi=2000.0),
        gyro_range=im.num("gyro_range", 34.9, lo=1.0, hi=100.0),
        accel_range=im.num("accel_range", 156.9, lo=10.0, hi=2000.0),
        gyro_noise=im.num("gyro_noise", 0.005, lo=1e-6, hi=1.0),
        gyro_bias_walk=im.num("gyro_bias_walk", 2e-4, lo=0.0, hi=0.1),
        accel_noise=im.num("accel_noise", 0.05, lo=1e-6, hi=10.0),
        wheel_noise=im.num("wheel_noise", 0.3, lo=1e-3, hi=100.0),
        gate=im.num("gate", 3.0, lo=1.0, hi=100.0))


def _finite_num(file: str) -> Callable[[Any, str], float]:
    def check(v: Any, where: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(file, where, f"must be a number, got {v!r}")
        return float(v)
    return check


def _nonneg(file: str) -> Callable[[Any, str], float]:
    def check(v: Any, where: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ConfigError(file, where, f"must be a number >= 0, got {v!r}")
        return float(v)
    return check


def _endpoint(file: str, pattern: re.Pattern[str] = _ENDPOINT_RE,
              example: str = "tcp/127.0.0.1:7447") -> Callable[[Any, str], str]:
    def check(v: Any, where: str) -> str:
        if not isinstance(v, str) or not pattern.match(v):
            raise ConfigError(file, where, f"must be an endpoint like {example} (or "
                                           f"{example.replace('127.0.0.1', '0.0.0.0')}#iface=wlan0 for one "
                                           f"network interface), got {v!r}")
        port = int(split_endpoint(v)[1])
        if not 0 < port < 65536:
            raise ConfigError(file, where, f"port must be 1..65535, got {port}")
        return v
    return check


def _check_not_every_interface(r: "_Reader", key: str, ep: str, allowed: bool) -> None:
    """A robot listens on a named interface or address, not on every interface of the machine
    (the robot's network, the school's Wi-Fi and a USB modem alike), unless the file says so."""
    host, port, iface = split_endpoint(ep)
    if host in _WILDCARD_HOSTS and not iface and not allowed:
        raise r.err(key, f"{ep} listens on every network interface of the machine; name one "
                         f"({ep}#iface=wlan0, and {ep}#iface=lo for this machine's own parts) or an "
                         f"address ({ep.split('/')[0]}/192.168.1.10:{port}), or set "
                         f"{r._name('all_interfaces')} = true to mean every interface")


def check_endpoint(value: str, where: str = "--endpoint") -> str:
    """Validate an endpoint given on a command line (tcp/ or tls/); raises ConfigError naming ``where``."""
    return _endpoint("(command line)", _LISTEN_RE)(value, where)


def _tls_name(file: str) -> Callable[[Any, str], str]:
    def check(v: Any, where: str) -> str:
        if not isinstance(v, str) or not re.match(r"^[A-Za-z0-9.:*-]{1,253}$", v):
            raise ConfigError(file, where, f"must be a host name or address (robot.local, 192.168.4.1), got {v!r}")
        return v
    return check


def _wall(file: str) -> Callable[[Any, str], tuple[float, float, float, float]]:
    def check(v: Any, where: str) -> tuple[float, float, float, float]:
        if (not isinstance(v, list) or len(v) != 4
                or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v)):
            raise ConfigError(file, where, f"must be [x0, y0, x1, y1] in metres, got {v!r}")
        return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))
    return check


def _pair(r: _Reader, key: str, default: list[float], *, positive: bool = False) -> tuple[float, float]:
    v = r._get(key, default)
    if (not isinstance(v, list) or len(v) != 2
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v)):
        raise r.err(key, f"must be a pair of numbers, got {v!r}")
    if positive and min(v) <= 0:
        raise r.err(key, f"must be positive, got {v!r}")
    return (float(v[0]), float(v[1]))


_TOP = {"name", "prefix", "zenoh", "geometry", "wheels", "wheel_defaults", "boards", "pid", "limits",
        "rates", "timeouts", "chassis", "motor", "sim", "security", "ros2", "imu"}
_WHEEL_KEYS = {"name", "x", "y", "drive_deg", "radius", "roller_deg", "host", "max_speed",
               "counts_per_rev", "encoder_bits", "invert_motor", "invert_encoder", "board", "driver"}


def _wheels(file: str, top: _Reader) -> tuple[WheelSpec, ...]:
    defaults = top.sub("wheel_defaults")
    defaults.unknown(_WHEEL_KEYS - {"name", "x", "y", "drive_deg"})
    raw = top.table.get("wheels")
    if not isinstance(raw, list) or not raw:
        raise top.err("wheels", "must be a non-empty array of [[wheels]] tables")
    if len(raw) < 3:
        raise top.err("wheels", f"a holonomic base needs at least 3 wheels, got {len(raw)}")
    if len(raw) > 16:
        raise top.err("wheels", f"at most 16 wheels are supported, got {len(raw)}")
    out = []
    names: set[str] = set()
    for i, w in enumerate(raw):
        if not isinstance(w, dict):
            raise top.err(f"wheels[{i}]", "must be a table")
        merged = {**defaults.table, **w}
        r = _Reader(file, merged, f"wheels[{i}]")
        r.unknown(_WHEEL_KEYS)
        name = r.str_("name", f"wheel{i + 1}", pattern=_NAME_RE)
        if name in names:
            raise r.err("name", f"duplicate wheel name {name!r}")
        names.add(name)
        out.append(WheelSpec(
            number=i + 1,
            name=name,
            x=r.num("x", lo=-10.0, hi=10.0),
            y=r.num("y", lo=-10.0, hi=10.0),
            drive_deg=r.num("drive_deg", lo=-360.0, hi=360.0),
            radius=r.num("radius", lo=0.0, hi=2.0, lo_open=True),
            roller_deg=r.num("roller_deg", 0.0, lo=-60.0, hi=60.0),
            host=r.str_("host", "linux", choices=("linux", "mcu")),
            max_speed=r.wire_num("max_speed", required=True),
            counts_per_rev=r.wire_num("counts_per_rev", required=True),
            encoder_bits=r.wire_int("encoder_bits"),
            invert_motor=r.bool_("invert_motor", False),
            invert_encoder=r.bool_("invert_encoder", False),
            port=r.str_("board", "stm32f4", pattern=_NAME_RE),
            driver=r.str_("driver", "pwm_dir", choices=DRIVE_MODES),
        ))
    return tuple(out)


def check_link(value: Any, where: str, file: str) -> str:
    """A board's link: tcp/HOST:PORT or serial/DEVICE[#baudrate=N]; raises ConfigError."""
    if isinstance(value, str) and _ENDPOINT_RE.match(value):
        return _endpoint(file)(value, where)
    m = _SERIAL_RE.match(value) if isinstance(value, str) else None
    if not m:
        raise ConfigError(file, where, "must be a locator like serial//dev/ttyACM0#baudrate=921600 or "
                                       f"tcp/192.168.1.10:7447, got {value!r}")
    for part in filter(None, (m.group("params") or "").split(";")):
        k, _, v = part.partition("=")
        if k == "baudrate" and not (v.isdigit() and 1200 <= int(v) <= 4_000_000):
            raise ConfigError(file, where, f"baudrate must be a whole number 1200..4000000, got {v!r}")
    return str(value)


def _boards(file: str, top: _Reader, wheels: tuple[WheelSpec, ...], report_hz: int) -> tuple[BoardConfig, ...]:
    raw = top.table.get("boards")
    if raw is None:
        # One board per wheel, as before [[boards]] existed: a Linux process or one MCU each.
        return tuple(BoardConfig(name=f"wheel{w.number}", kind="linux" if w.host == "linux" else w.port,
                                 wheels=(w.number,), link="", device="", report_hz=report_hz, implied=True)
                     for w in wheels)
    if not isinstance(raw, list) or not raw:
        raise top.err("boards", "must be a non-empty array of [[boards]] tables")
    out: list[BoardConfig] = []
    owner: dict[int, str] = {}
    names: set[str] = set()
    for i, b in enumerate(raw):
        if not isinstance(b, dict):
            raise top.err(f"boards[{i}]", "must be a table")
        r = _Reader(file, b, f"boards[{i}]")
        r.unknown({"name", "kind", "wheels", "link", "device", "report_hz", "messages"})
        name = r.str_("name", pattern=_NAME_RE)
        if name in names:
            raise r.err("name", f"duplicate board name {name!r}")
        names.add(name)
        kind = r.str_("kind", choices=BOARD_KINDS)
        ws = r._get("wheels", None)
        if (not isinstance(ws, list) or not ws
                or not all(isinstance(n, int) and not isinstance(n, bool) for n in ws)):
            raise r.err("wheels", f"must be a list of wheel numbers like [1, 2], got {ws!r}")
        if len(ws) > MAX_WHEELS_PER_BOARD:
            raise r.err("wheels", f"a board carries at most {MAX_WHEELS_PER_BOARD} wheels, got {len(ws)}")
        for n in ws:
            if not 1 <= n <= len(wheels):
                raise r.err("wheels", f"wheel {n} does not exist (the robot has wheels 1..{len(wheels)})")
            if n in owner:
                raise r.err("wheels", f"wheel {n} is already on board {owner[n]!r}")
            owner[n] = name
        link = check_link(b["link"], r._name("link"), file) if "link" in b else ""
        device = r.str_("device", "")
        if device and not (kind == "linux" and link.startswith("serial/")):
            raise r.err("device", "only a linux board on a serial link has a device (its end of the line)")
        if kind != "linux" and not link:
            raise r.err("link", f"a {kind} board needs its link (serial//dev/ttyACM0#baudrate=921600, "
                                "or tcp/HOST:PORT of the router it joins)")
        messages = r.str_("messages", "board" if link.startswith("serial/") else "wheel",
                          choices=BOARD_MESSAGES)
        out.append(BoardConfig(name=name, kind=kind, wheels=tuple(ws), link=link, device=device,
                               report_hz=r.int_("report_hz", report_hz, lo=int(M.WheelConfig.LIMITS["report_hz"].lo or 1),
                                                hi=int(M.WheelConfig.LIMITS["report_hz"].hi or 1000)), messages=messages))
    missing = [w.number for w in wheels if w.number not in owner]
    if missing:
        raise top.err("boards", f"wheel {missing[0]} ({wheels[missing[0] - 1].name}) is on no board")
    return tuple(out)


def parse_robot(data: Mapping[str, Any], file: str = "<robot>") -> RobotConfig:
    """Validate an already-parsed TOML document. Raises ``ConfigError``."""
    top = _Reader(file, data, "")
    top.unknown(_TOP)
    name = top.str_("name", pattern=_NAME_RE)
    prefix = top.str_("prefix", "omni", pattern=_NAME_RE)

    z = top.sub("zenoh")
    z.unknown({"mode", "listen", "connect", "all_interfaces"})
    zen = ZenohConfig(
        mode=z.str_("mode", "router", choices=("router", "client")),
        listen=z.list_("listen", _endpoint(file, _LISTEN_RE), [DEFAULT_LISTEN]),
        connect=z.list_("connect", _endpoint(file, _LISTEN_RE), []),
        all_interfaces=z.bool_("all_interfaces", False),
    )
    if zen.mode == "router" and not zen.listen:
        raise z.err("listen", "router mode needs at least one listen endpoint")
    if zen.mode == "client" and not zen.connect:
        raise z.err("connect", "client mode needs at least one router to connect to")
    for i, ep in enumerate(zen.listen):
        _check_not_every_interface(z, f"listen[{i}]", ep, zen.all_interfaces)

    g = top.sub("geometry")
    g.unknown({"center_of_rotation"})
    wheels = _wheels(file, top)

    p = top.sub("pid")
    p.unknown({"kp", "ki", "kd", "kv", "ks", "d_filter_hz", "i_limit", "duty_limit", "accel_limit",
               "speed_filter_hz", "stall_duty", "stall_ms"})
    # Defaults and ranges: schemas/messages.toml (WheelSpec), the slave's own.
    pid = PidConfig(
        kp=p.wire_num("kp"), ki=p.wire_num("ki"), kd=p.wire_num("kd"), kv=p.wire_num("kv"),
        ks=p.wire_num("ks"), d_filter_hz=p.wire_num("d_filter_hz"), i_limit=p.wire_num("i_limit"),
        duty_limit=p.wire_num("duty_limit"), accel_limit=p.wire_num("accel_limit"),
        speed_filter_hz=p.wire_num("speed_filter_hz"), stall_duty=p.wire_num("stall_duty"),
        stall_ms=p.wire_int("stall_ms"),
    )

    lim = top.sub("limits")
    lim.unknown({"max_speed", "max_omega", "max_accel", "max_alpha", "max_jerk", "desaturation"})
    limits = LimitsConfig(
        max_speed=lim.num("max_speed", lo=0.0, hi=20.0, lo_open=True),
        max_omega=lim.num("max_omega", lo=0.0, hi=100.0, lo_open=True),
        max_accel=lim.num("max_accel", 2.0, lo=0.0, hi=100.0, lo_open=True),
        max_alpha=lim.num("max_alpha", 8.0, lo=0.0, hi=1000.0, lo_open=True),
        max_jerk=lim.num("max_jerk", 0.0, lo=0.0, hi=1e4),
        desaturation=lim.str_("desaturation", "keep_direction", choices=("keep_direction", "keep_rotation")),
    )

    ra = top.sub("rates")
    ra.unknown({"control_hz", "report_hz", "pid_hz", "sim_dt_ms", "status_hz"})
    rates = RatesConfig(
        control_hz=ra.int_("control_hz", 100, lo=1, hi=2000),
        report_hz=ra.wire_int("report_hz"),
        pid_hz=ra.wire_int("pid_hz"),
        sim_dt_ms=ra.int_("sim_dt_ms", 1, lo=1, hi=20),
        status_hz=ra.int_("status_hz", 10, lo=1, hi=100),
    )

    t = top.sub("timeouts")
    t.unknown({"setpoint_ramp_ms", "setpoint_disable_ms", "setpoint_ramp_pid", "cmd_watchdog_ms", "wheel_lost_periods",
               "lost_policy", "lockstep_timeout_ms"})
    timeouts = TimeoutsConfig(
        setpoint_ramp_ms=t.wire_int("setpoint_ramp_ms", "ramp_ms"),
        setpoint_disable_ms=t.wire_int("setpoint_disable_ms", "disable_ms"),
        setpoint_ramp_pid=t.bool_("setpoint_ramp_pid", False),
        cmd_watchdog_ms=t.int_("cmd_watchdog_ms", 300, lo=10, hi=60000),
        wheel_lost_periods=t.int_("wheel_lost_periods", 3, lo=1, hi=100),
        lost_policy=t.str_("lost_policy", "stop_all", choices=("stop_all", "continue")),
        lockstep_timeout_ms=t.int_("lockstep_timeout_ms", 5000, lo=100, hi=600000),
    )
    if timeouts.setpoint_disable_ms <= timeouts.setpoint_ramp_ms:
        raise t.err("setpoint_disable_ms", f"must be greater than setpoint_ramp_ms ({timeouts.setpoint_ramp_ms})")

    c = top.sub("chassis")
    c.unknown({"mass", "inertia", "footprint"})
    chassis = ChassisConfig(
        mass=c.num("mass", 6.0, lo=0.0, hi=1000.0, lo_open=True),
        inertia=c.num("inertia", 0.12, lo=0.0, hi=1000.0, lo_open=True),
        footprint=_pair(c, "footprint", [0.4, 0.4], positive=True),
    )

    m = top.sub("motor")
    m.unknown({"voltage", "resistance", "kt", "ke", "gear", "rotor_inertia", "wheel_inertia", "viscous",
               "coulomb", "torque_limit"})
    motor = MotorConfig(
        voltage=m.num("voltage", 12.0, lo=0.0, hi=1000.0, lo_open=True),
        resistance=m.num("resistance", 2.0, lo=0.0, hi=1000.0, lo_open=True),
        kt=m.num("kt", 0.02, lo=0.0, hi=100.0, lo_open=True),
        ke=m.num("ke", 0.02, lo=0.0, hi=100.0, lo_open=True),
        gear=m.num("gear", 15.0, lo=0.0, hi=10000.0, lo_open=True),
        rotor_inertia=m.num("rotor_inertia", 2e-6, lo=0.0, hi=10.0),
        wheel_inertia=m.num("wheel_inertia", 2e-4, lo=0.0, hi=10.0, lo_open=True),
        viscous=m.num("viscous", 1e-6, lo=0.0, hi=10.0),
        coulomb=m.num("coulomb", 0.002, lo=0.0, hi=10.0),
        torque_limit=m.num("torque_limit", 3.0, lo=0.0, hi=10000.0, lo_open=True),
    )

    s = top.sub("sim")
    s.unknown({"clock", "substeps", "friction", "seed", "encoder_noise", "walls"})
    sim = SimConfig(
        clock=s.str_("clock", "lockstep", choices=("lockstep", "realtime")),
        substeps=s.int_("substeps", 1, lo=1, hi=100),
        friction=s.num("friction", 0.8, lo=0.0, hi=5.0, lo_open=True),
        seed=s.int_("seed", 1, lo=0, hi=2**31 - 1),
        encoder_noise=s.num("encoder_noise", 0.0, lo=0.0, hi=1e4),
        walls=s.list_("walls", _wall(file), []),
    )

    boards = _boards(file, top, wheels, rates.report_hz)

    sec = top.sub("security")
    sec.unknown({"enabled", "tls_names"})
    security = SecurityConfig(enabled=sec.bool_("enabled", True),
                              tls_names=sec.list_("tls_names", _tls_name(file), []))
    for i, ep in enumerate((*zen.listen, *zen.connect)):
        if ep.startswith("tls/") and not security.enabled:
            key = f"listen[{i}]" if i < len(zen.listen) else f"connect[{i - len(zen.listen)}]"
            raise z.err(key, f"{ep}: a TLS link needs [security] enabled (its certificates come from "
                             f"{deploy_command()} keys)")

    ro = top.sub("ros2")
    ro.unknown({"enabled", "rmw", "distro", "cmd_vel_type", "discovery_range", "publish_clock", "clock_hz", "domain_id", "namespace", "node_name", "cmd_vel_topic", "odom_topic", "odom_frame",
                "base_frame", "publish_tf", "odom_hz", "joint_states_hz", "pose_covariance_diagonal",
                "twist_covariance_diagonal"})

    def ros_name(key: str, default: str, empty_ok: bool = False) -> str:
        v = ro.str_(key, default)
        if not (v == "" and empty_ok) and not _ROS_NAME_RE.match(v):
            raise ro.err(key, f"must be a ROS name (letters, digits, _ and / between them), got {v!r}")
        if key == "node_name" and "/" in v:
            raise ro.err(key, f"a node's name has no / (its namespace is [ros2] namespace), got {v!r}")
        return v

    def diag(key: str) -> tuple[float, ...]:
        d = ro.list_(key, _nonneg(file), [0.001, 0.001, 0.001, 0.001, 0.001, 0.01])
        if len(d) != 6:
            raise ro.err(key, f"must have 6 entries (x, y, z, roll, pitch, yaw), got {len(d)}")
        return d
    ros2 = Ros2Config(
        enabled=ro.bool_("enabled", False), rmw=ro.str_("rmw", "zenoh", choices=("zenoh", "dds")),
        distro=ro.str_("distro", "jazzy", choices=("jazzy", "humble", "kilted")),
        cmd_vel_type=ro.str_("cmd_vel_type", "TwistStamped", choices=("TwistStamped", "Twist")),
        discovery_range=ro.str_("discovery_range", "localhost", choices=("localhost", "subnet")),
        publish_clock=ro.bool_("publish_clock", True), clock_hz=ro.num("clock_hz", 100.0, lo=1.0, hi=1000.0),
        domain_id=ro.int_("domain_id", 0, lo=0, hi=232),
        namespace=ros_name("namespace", "", empty_ok=True), node_name=ros_name("node_name", "omnirt_base"),
        cmd_vel_topic=ros_name("cmd_vel_topic", "cmd_vel"), odom_topic=ros_name("odom_topic", "odom"),
        odom_frame=ros_name("odom_frame", "odom"), base_frame=ros_name("base_frame", "base_link"),
        publish_tf=ro.bool_("publish_tf", True),
        odom_hz=ro.num("odom_hz", 50.0, lo=1.0, hi=1000.0), joint_states_hz=ro.num("joint_states_hz", 50.0, lo=1.0, hi=1000.0),
        pose_covariance_diagonal=diag("pose_covariance_diagonal"),
        twist_covariance_diagonal=diag("twist_covariance_diagonal"))

    imu = _imu(top, file, boards) if "imu" in data else None

    return RobotConfig(
        path=file, name=name, prefix=prefix, zenoh=zen, wheels=wheels, boards=boards, imu=imu,
        center_of_rotation=_pair(g, "center_of_rotation", [0.0, 0.0]),
        pid=pid, limits=limits, rates=rates, timeouts=timeouts, chassis=chassis, motor=motor,
        sim=sim, security=security, ros2=ros2, raw=dict(data),
    )


def load_robot(path: str | Path) -> RobotConfig:
    """Read and validate a robot TOML file. Raises ``ConfigError`` naming file and field."""
    p = Path(path)
    file = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(file, "(file)", f"cannot be read: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ConfigError(file, "(file)", "is not UTF-8 text") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(file, "(syntax)", f"invalid TOML: {e}") from None
    return parse_robot(data, file)
