"""What a robot file says, as typed values: the robot, its wheels, boards, gains, limits, rates,
timeouts, endpoints (omnirt.config reads the file into these and re-exports them), and the
endpoint rules its methods use."""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

from .keys import Keys

_WILDCARD_HOSTS = {"0.0.0.0": "127.0.0.1", "[::]": "[::1]"}
_SERIAL_RE = re.compile(r"^serial/(?P<dev>[^#\s]+)(#(?P<params>[^\s]*))?$")


class ConfigError(ValueError):
    """A robot config is invalid. ``file`` and ``field`` say where; ``str()`` says all."""

    def __init__(self, file: str, field_name: str, message: str) -> None:
        self.file = file
        self.field = field_name
        self.message = message
        super().__init__(f"{file}: {field_name}: {message}")


@dataclass(frozen=True)
class WheelSpec:
    """One wheel: geometry, slave placement and encoder."""

    number: int  # 1-based, in file order
    name: str
    x: float  # m, body frame
    y: float  # m
    drive_deg: float  # direction of travel of the contact point for a positive rotation
    radius: float  # m
    roller_deg: float  # 0 omni, ±45 mecanum
    host: str  # "linux" or "mcu"
    max_speed: float  # rad/s at the wheel
    counts_per_rev: float  # counts per wheel revolution
    encoder_bits: int  # 16 or 32
    invert_motor: bool
    invert_encoder: bool
    port: str  # deprecated wheels[].board: the firmware port of a board-per-wheel robot
    driver: str = "pwm_dir"  # what a firmware board's PWM, DIR and EN pins carry (DRIVE_MODES)


@dataclass(frozen=True)
class BoardConfig:
    """One board: a Linux process or a microcontroller image that carries 1 to 4 wheels on one
    Zenoh session. Files without [[boards]] get one implied board per wheel (``implied``)."""

    name: str
    kind: str  # one of BOARD_KINDS
    wheels: tuple[int, ...]  # wheel numbers, 1-based
    link: str  # "" = TCP to the robot's router; "tcp/HOST:PORT"; "serial/DEVICE#baudrate=N"
    #            (for serial: the SBC's end of the line, where the serial router listens)
    device: str  # kind linux on a serial link: the board's own end of the line ("" otherwise)
    report_hz: int  # WheelState rate of this board's wheels (BoardState rate on board messages)
    implied: bool = False
    messages: str = "wheel"  # "wheel": a WheelSetpoint/WheelState per wheel; "board": one
    #                          BoardSetpoint/BoardState for all its wheels (default on serial)

    @property
    def serial(self) -> bool:
        return self.link.startswith("serial/")

    @property
    def baudrate(self) -> int:
        m = _SERIAL_RE.match(self.link)
        if not m:
            return 0
        for part in filter(None, (m.group("params") or "").split(";")):
            k, _, v = part.partition("=")
            if k == "baudrate":
                return int(v)
        return 115200


@dataclass(frozen=True)
class PidConfig:
    kp: float
    ki: float
    kd: float
    kv: float
    ks: float
    d_filter_hz: float
    i_limit: float
    duty_limit: float
    accel_limit: float  # rad/s²
    speed_filter_hz: float
    stall_duty: float
    stall_ms: int


@dataclass(frozen=True)
class LimitsConfig:
    max_speed: float  # m/s
    max_omega: float  # rad/s
    max_accel: float  # m/s²
    max_alpha: float  # rad/s²
    max_jerk: float  # m/s³, 0 = unlimited
    desaturation: str  # "keep_direction" | "keep_rotation"


@dataclass(frozen=True)
class RatesConfig:
    control_hz: int
    report_hz: int
    pid_hz: int
    sim_dt_ms: int
    status_hz: int


@dataclass(frozen=True)
class TimeoutsConfig:
    setpoint_ramp_ms: int
    setpoint_disable_ms: int
    setpoint_ramp_pid: bool  # watchdog stage 1: False brakes (duty 0, driver on), True ramps under the PID
    cmd_watchdog_ms: int
    wheel_lost_periods: int
    lost_policy: str  # "stop_all" | "continue"
    lockstep_timeout_ms: int


@dataclass(frozen=True)
class ChassisConfig:
    mass: float  # kg
    inertia: float  # kg·m²
    footprint: tuple[float, float]  # m, length × width


@dataclass(frozen=True)
class MotorConfig:
    voltage: float
    resistance: float
    kt: float
    ke: float
    gear: float
    rotor_inertia: float
    wheel_inertia: float
    viscous: float
    coulomb: float
    torque_limit: float


@dataclass(frozen=True)
class SimConfig:
    clock: str  # "lockstep" | "realtime"
    substeps: int
    friction: float
    seed: int
    encoder_noise: float
    walls: tuple[tuple[float, float, float, float], ...]


@dataclass(frozen=True)
class SecurityConfig:
    """``[security]``: usrpwd sign-in and default-deny access control on the robot's routers
    (omnirt.security). On unless the file says ``enabled = false``."""
    enabled: bool = True
    tls_names: tuple[str, ...] = ()  # extra names/addresses in the router's TLS certificate


@dataclass(frozen=True)
class Ros2Config:
    """``[ros2]``: the robot's ROS 2 face (omnirt.ros2, docs/ros2.md): on rmw_zenoh's keys in the
    master (``rmw = "zenoh"``) or through ``omnirt ros2-node`` on ROS 2's DDS (``rmw = "dds"``)."""
    enabled: bool = False
    rmw: str = "zenoh"  # "zenoh" | "dds"
    distro: str = "jazzy"  # "jazzy" | "humble" | "kilted": rmw_zenoh's format (the zenoh face)
    cmd_vel_type: str = "TwistStamped"  # the DDS node's cmd_vel type ("TwistStamped" | "Twist")
    discovery_range: str = "localhost"  # the DDS node's ROS_AUTOMATIC_DISCOVERY_RANGE ("localhost" | "subnet")
    publish_clock: bool = True  # /clock (rosgraph_msgs/Clock) from the simulator's clock, in lockstep
    clock_hz: float = 100.0
    domain_id: int = 0
    namespace: str = ""
    node_name: str = "omnirt_base"
    cmd_vel_topic: str = "cmd_vel"
    odom_topic: str = "odom"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    publish_tf: bool = True
    odom_hz: float = 50.0
    joint_states_hz: float = 50.0
    pose_covariance_diagonal: tuple[float, ...] = (0.001, 0.001, 0.001, 0.001, 0.001, 0.01)
    twist_covariance_diagonal: tuple[float, ...] = (0.001, 0.001, 0.001, 0.001, 0.001, 0.01)


@dataclass(frozen=True)
class ImuConfig:
    """``[imu]``: where the robot's IMU is read and how it is mounted (docs/fusion.md). ``source``
    "board": the board ``board`` reads it and publishes ``board/<board>/imu``; "ros2": a ROS 2
    IMU driver's sensor_msgs/Imu comes in through the ROS 2 face."""
    source: str  # "board" | "ros2"
    board: str = ""
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw of the chip's axes in the body frame
    rate_hz: float = 100.0
    gyro_range: float = 34.9  # rad/s (2000 °/s): a reading beyond it is dropped
    accel_range: float = 156.9  # m/s² (16 g)
    gyro_noise: float = 0.005  # rad/s: σ of one sample
    gyro_bias_walk: float = 2e-4  # rad/s/√s
    accel_noise: float = 0.05  # m/s²: σ of one sample
    wheel_noise: float = 0.3  # rad/s: the filter's σ of one wheel's mean speed over a control period
    gate: float = 3.0  # σ: a wheel whose speed disagrees more is left out of the fusion (slip)


@dataclass(frozen=True)
class ZenohConfig:
    mode: str  # "router" (embedded, listening) | "client" (connect to routers)
    listen: tuple[str, ...]
    connect: tuple[str, ...]
    all_interfaces: bool = False  # the file means a wildcard listen address (every interface)

    def slave_endpoint(self) -> str:
        """Endpoint a process on this machine connects to (``local_endpoint``): the first connect
        endpoint, else the robot's own listener, preferring one that loopback reaches. Raises
        ValueError for a listener on an interface that does not exist here."""
        if self.connect:
            return local_endpoint(self.connect[0])
        for ep in self.listen:
            if _reached_by_loopback(ep):
                return local_endpoint(ep)
        return local_endpoint(self.listen[0])


def split_endpoint(endpoint: str) -> tuple[str, str, str]:
    """``tcp/HOST:PORT[#iface=NAME]`` → (host, port, iface or "")."""
    locator, _, params = endpoint.partition("#")
    host, _, port = locator.split("/", 1)[1].rpartition(":")
    iface = params[len("iface="):] if params.startswith("iface=") else ""
    return host, port, iface


def _reached_by_loopback(endpoint: str) -> bool:
    host, _, iface = split_endpoint(endpoint)
    if iface:
        return iface == "lo"
    return host in _WILDCARD_HOSTS or host in ("localhost", "[::1]") or host.startswith("127.")


def interface_address(iface: str) -> str:
    """The IPv4 address of network interface ``iface`` (Linux); ValueError naming what exists."""
    import fcntl
    import socket
    import struct

    names = [n for _, n in socket.if_nameindex()]
    if iface not in names:
        raise ValueError(f"no network interface {iface!r} on this machine (it has: {', '.join(names)})")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            packed = fcntl.ioctl(s.fileno(), 0x8915, struct.pack("256s", iface.encode()))  # SIOCGIFADDR
        except OSError:
            raise ValueError(f"network interface {iface!r} has no IPv4 address (is it up?)") from None
    return socket.inet_ntoa(packed[20:24])


def local_endpoint(endpoint: str) -> str:
    """The endpoint a process on this machine connects to for a listener at ``endpoint``: a
    wildcard host becomes loopback (``0.0.0.0`` → ``127.0.0.1``), a wildcard bound to an
    interface (``#iface=wlan0``) that interface's address (``lo``: loopback); the ``#iface``
    part is dropped. Raises ValueError when the interface does not exist or has no address."""
    host, port, iface = split_endpoint(endpoint)
    proto = endpoint.split("/", 1)[0]
    if host in _WILDCARD_HOSTS:
        if iface == "lo" or not iface:
            host = _WILDCARD_HOSTS[host]
        else:
            host = interface_address(iface)
    return f"{proto}/{host}:{port}"


@dataclass(frozen=True)
class RobotConfig:
    path: str
    name: str
    prefix: str
    zenoh: ZenohConfig
    wheels: tuple[WheelSpec, ...]
    boards: tuple[BoardConfig, ...]
    center_of_rotation: tuple[float, float]
    pid: PidConfig
    limits: LimitsConfig
    rates: RatesConfig
    timeouts: TimeoutsConfig
    chassis: ChassisConfig
    motor: MotorConfig
    sim: SimConfig
    security: SecurityConfig = field(default_factory=SecurityConfig)
    ros2: Ros2Config = field(default_factory=Ros2Config)
    imu: ImuConfig | None = None  # no [imu]: the master runs on wheel odometry alone
    raw: Mapping[str, Any] = field(repr=False, compare=False, default_factory=dict)

    @property
    def keys(self) -> Keys:
        """The robot's keys (docs/design.md key space), built from the schema's templates."""
        return Keys(self.prefix, self.name)

    def board_of(self, wheel: int) -> BoardConfig:
        """The board that carries ``wheel`` (every wheel is on exactly one)."""
        return next(b for b in self.boards if wheel in b.wheels)

    def report_hz_of(self, wheel: int) -> int:
        return self.board_of(wheel).report_hz

    def layout(self) -> str:
        """What the robot file says the robot is, in lines a user checks at a glance: the wheel
        count and kind, then each wheel by number, name, place and drive direction, and the board
        that carries it. A deleted or moved [[wheels]] block renumbers the wheels silently; this
        is where it shows."""
        kinds = sorted({"omni" if w.roller_deg == 0 else "mecanum" for w in self.wheels})
        lines = [f"{self.name}: {len(self.wheels)} {'/'.join(kinds)} wheels on {len(self.boards)} "
                 f"board{'s' if len(self.boards) != 1 else ''} (from {self.path})"]
        for w in self.wheels:
            b = self.board_of(w.number)
            lines.append(f"  wheel {w.number} {w.name:<12} at x {w.x:+.3f} y {w.y:+.3f} m, drives {w.drive_deg:+.0f}°, "
                         f"board {b.name} ({b.kind})")
        return "\n".join(lines)

    def with_listen(self, endpoint: str) -> "RobotConfig":
        """A copy whose router (mode router) listens on ``endpoint``; ValueError in client mode."""
        if self.zenoh.mode != "router":
            raise ValueError(f"--listen: {self.path} runs the master as a client (zenoh.mode = \"client\"): "
                             "give --connect")
        return replace(self, zenoh=replace(self.zenoh, listen=(endpoint,)))

    def with_connect(self, endpoint: str) -> "RobotConfig":
        """A copy that joins the router at ``endpoint`` (client mode), or whose router links to it."""
        return replace(self, zenoh=replace(self.zenoh, connect=(endpoint,)))

    def with_endpoint(self, endpoint: str) -> "RobotConfig":
        """A copy whose router listens on (mode router) or connects to (client) ``endpoint``."""
        if self.zenoh.mode == "router":
            z = replace(self.zenoh, listen=(endpoint,))
        else:
            z = replace(self.zenoh, connect=(endpoint,))
        return replace(self, zenoh=z)
