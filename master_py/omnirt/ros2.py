"""omnirt's ROS 2 faces: what both say, and the rmw_zenoh face on the master's own session.

Two faces, one content (docs/ros2.md says when to pick which):

- ``[ros2] rmw = "zenoh"``: the master speaks rmw_zenoh's keys, liveliness tokens, attachments and
  CDR payloads on its own Zenoh session (``RosFace``, below): a ROS 2 graph on rmw_zenoh that
  reaches the robot's router sees a base, with no bridge process and no ROS install on the robot.
- ``[ros2] rmw = "dds"``: ``omnirt ros2-node`` (omnirt.ros2_node), a real rclpy node on ROS 2's
  default middleware, joins the robot's Zenoh as a part of its own and carries the same topics.

What a base publishes is built once, here (``odometry``, ``transforms``, ``joint_state``,
``clock``), against either message library: rosbags' classes for the zenoh face (its serializers
are generated per type, fast enough for a 100 Hz loop), rclpy's for the DDS node; their field
names are ROS's. What a base accepts is checked once, here (``check_twist``).

The rmw_zenoh formats, per distro (docs/ros2.md cites rmw_zenoh's sources, file and branch):
  data key   <domain>/<topic, no leading "/">/<pkg>::msg::dds_::<Type>_/<type hash>
  token      @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/<ns>/<node>[/<topic>/<type>/<hash>/<qos>]
  attachment i64 sequence number, i64 source timestamp (ns), zbytes(16-byte GID); GID = XXH3-128
             of the entity's token key
  payload    XCDR1 little endian, header 00 01 00 00
  hash       RIHS01_<64 hex> (Jazzy, Kilted); Humble has none and writes TypeHashNotSupported

These keys live outside the robot's ``<prefix>/<robot>/`` space and its fixed-width wire format,
on purpose: they are ROS 2's.
"""

from __future__ import annotations

import array
import importlib
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
import xxhash
import zenoh
import zenoh.ext
from rosbags.typesys import Stores, get_typestore

from . import messages as M
from .robot import RobotConfig, Ros2Config

__all__ = ["RosFace", "data_key", "TYPES", "attachment", "decode_cmd_vel", "check_twist", "RosError", "DISTROS",
           "type_hash", "QOS", "Kit", "ROSBAGS", "rclpy_kit", "odometry", "transforms", "joint_state", "clock",
           "topic_name", "F32_MAX", "other_distro", "ros_graph", "GraphTopic", "gid_of", "Due"]

log = logging.getLogger("omnirt.ros2")

_TS = get_typestore(Stores.ROS2_JAZZY)

DISTROS = ("jazzy", "humble", "kilted")
NO_HASH = "TypeHashNotSupported"  # what rmw_zenoh on Humble writes where later distros write the hash

# ROS type name -> (DDS name as in the key, RIHS01 hash). The hashes are rosbags'; tests hold them
# to the first-party ones in the ROS 2 wheels' share/<pkg>/msg/<Type>.json.
TYPES: dict[str, tuple[str, str]] = {
    t: (t.replace("/msg/", "::msg::dds_::") + "_", _TS.hash_rihs01(t))
    for t in ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped", "nav_msgs/msg/Odometry",
              "tf2_msgs/msg/TFMessage", "sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock")
}
# The QoS field of a token (rmw_zenoh's qos_to_keyexpr: reliability:durability:history,depth:
# deadline:lifespan:liveliness, each written only where it differs from rmw_zenoh's own defaults,
# whose depth is 42) for ROS's default profile, rclpy's create_publisher(T, topic, 10): reliable,
# volatile, keep last 10.
QOS = "::,10:,:,:,,"
QOS_TF = "::,100:,:,:,,"  # tf2_ros's dynamic broadcaster: keep last 100
# Clock: what rclcpp's ClockQoS and the simulators' /clock publishers use, best effort, keep last 1.
QOS_CLOCK = "2::,1:,:,:,,"

F32_MAX = float(np.finfo(np.float32).max)


class RosError(ValueError):
    """A ROS payload that is not the message its key names (bad CDR, non-finite numbers)."""


def type_hash(ros_type: str, distro: str = "jazzy") -> str:
    return NO_HASH if distro == "humble" else TYPES[ros_type][1]


def other_distro(hash_field: str, distro: str) -> str | None:
    """The distro whose format ``hash_field`` (a key's or token's hash part) is, when it is not
    ``distro``'s: ``"humble"`` for TypeHashNotSupported seen by a Jazzy face, ``"jazzy"`` (or
    kilted) for an RIHS01 hash seen by a Humble one; None when it is ``distro``'s own."""
    if distro == "humble":
        return "jazzy" if hash_field.startswith("RIHS01_") else None
    return "humble" if hash_field == NO_HASH else None


def topic_name(namespace: str, topic: str) -> str:
    """Fully qualified topic, without its leading "/": ``ns/cmd_vel`` or ``cmd_vel``."""
    parts = [p for p in (namespace.strip("/"), topic.strip("/")) if p]
    return "/".join(parts)


def data_key(domain: int, namespace: str, topic: str, ros_type: str, distro: str = "jazzy") -> str:
    return f"{domain}/{topic_name(namespace, topic)}/{TYPES[ros_type][0]}/{type_hash(ros_type, distro)}"


def _mangle(name: str) -> str:
    return name.replace("/", "%") if name else "%"


def gid_of(token_key: str) -> bytes:
    """An entity's 16-byte GID as rmw_zenoh makes it: XXH3-128 (seed 0) of its token key, the low
    64 bits first, each half little-endian: the 128-bit value little-endian."""
    return xxhash.xxh3_128_intdigest(token_key.encode()).to_bytes(16, "little")


def attachment(seq: int, stamp_ns: int, gid: bytes) -> bytes:
    """rmw_zenoh's 33-byte attachment; ``stamp_ns`` the source timestamp (the system clock, ns)."""
    return zenoh.ext.z_serialize((zenoh.ext.Int64(seq), zenoh.ext.Int64(stamp_ns), gid)).to_bytes()


def check_twist(v: tuple[float, float, float], what: str) -> tuple[float, float, float]:
    """A cmd_vel's (vx, vy, omega), as both faces take it: finite and within f32 (the wheel
    setpoints' width), else RosError. The values are kept as sent (negative zero and subnormals
    included); the master's limits bound them as any command's."""
    if not all(math.isfinite(x) for x in v):
        raise RosError(f"{what} with a non-finite speed {v}")
    if any(abs(x) > F32_MAX for x in v):
        raise RosError(f"{what} with a speed beyond f32 {v}")
    return v


def decode_cmd_vel(payload: bytes, ros_type: str) -> tuple[float, float, float]:
    """(vx, vy, omega) of a CDR Twist or TwistStamped; RosError when it is not one, or its speeds
    are not ones a base carries."""
    try:
        msg: Any = _TS.deserialize_cdr(payload, ros_type)
    except Exception as e:  # noqa: BLE001 - any decoding failure of network input
        raise RosError(f"not a {ros_type} ({type(e).__name__}: {e})") from None
    tw = msg.twist if ros_type.endswith("TwistStamped") else msg
    return check_twist((float(tw.linear.x), float(tw.linear.y), float(tw.angular.z)), ros_type)


@dataclass
class GraphTopic:
    """A topic of the ROS 2 graph as its liveliness tokens tell it."""

    topic: str
    ros_type: str
    publishers: int = 0
    subscribers: int = 0
    nodes: set[str] = field(default_factory=set)


def ros_graph(token_keys: Sequence[str]) -> list[GraphTopic]:
    """The topics of rmw_zenoh's graph tokens (``@ros2_lv/...`` keys), sorted by name."""
    out: dict[tuple[str, str], GraphTopic] = {}
    for key in token_keys:
        p = key.split("/")
        if len(p) < 13 or p[0] != "@ros2_lv" or p[5] not in ("MP", "MS"):
            continue
        topic = p[9].replace("%", "/")
        dds = p[10]
        ros_type = dds[:-1].replace("::msg::dds_::", "/msg/") if dds.endswith("_") else dds
        node = (p[7].replace("%", "/") if p[7] != "%" else "") + "/" + p[8]
        g = out.setdefault((topic, ros_type), GraphTopic(topic, ros_type))
        if p[5] == "MP":
            g.publishers += 1
        else:
            g.subscribers += 1
        g.nodes.add(node)
    return [out[k] for k in sorted(out)]


# -- the content, once for both faces ----------------------------------------------------------


@dataclass(frozen=True)
class Kit:
    """A message library: ``T("nav_msgs/msg/Odometry")`` is its class, ``floats(xs)`` what it
    takes for a float64 sequence, ``cov(xs)`` for a float64[36]."""

    T: Callable[[str], Any]
    floats: Callable[[Sequence[float]], Any]
    cov: Callable[[Sequence[float]], Any]


ROSBAGS = Kit(T=lambda name: _TS.types[name], floats=lambda xs: np.array(xs, dtype=np.float64),
              cov=lambda xs: np.array(xs, dtype=np.float64))


def rclpy_kit() -> Kit:
    """rclpy's generated classes (``import``ed on first use: only omnirt ros2-node has them)."""
    def T(name: str) -> Any:
        pkg, _, typ = name.split("/")
        return getattr(importlib.import_module(f"{pkg}.msg"), typ)
    return Kit(T=T, floats=lambda xs: array.array("d", xs), cov=lambda xs: np.array(xs, dtype=np.float64))


def _covariance(diag: Sequence[float]) -> list[float]:
    c = [0.0] * 36
    for i, v in enumerate(diag):
        c[i * 7] = float(v)
    return c


def _stamp(k: Kit, ns: int) -> Any:
    return k.T("builtin_interfaces/msg/Time")(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _header(k: Kit, ns: int, frame: str) -> Any:
    return k.T("std_msgs/msg/Header")(stamp=_stamp(k, ns), frame_id=frame)


def _quat(k: Kit, theta: float) -> Any:
    return k.T("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def odometry(k: Kit, r: Ros2Config, odom: M.Odometry, stamp_ns: int) -> Any:
    """nav_msgs/Odometry of omnirt's ``odom``: pose in ``odom_frame``, twist in ``base_frame``
    (REP 105, as omnirt's own odometry has them), covariances from the file's diagonals."""
    V = k.T("geometry_msgs/msg/Vector3")
    pose = k.T("geometry_msgs/msg/Pose")(
        position=k.T("geometry_msgs/msg/Point")(x=float(odom.x), y=float(odom.y), z=0.0), orientation=_quat(k, odom.theta))
    twist = k.T("geometry_msgs/msg/Twist")(linear=V(x=float(odom.vx), y=float(odom.vy), z=0.0),
                                           angular=V(x=0.0, y=0.0, z=float(odom.omega)))
    return k.T("nav_msgs/msg/Odometry")(
        header=_header(k, stamp_ns, r.odom_frame), child_frame_id=r.base_frame,
        pose=k.T("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=k.cov(_covariance(r.pose_covariance_diagonal))),
        twist=k.T("geometry_msgs/msg/TwistWithCovariance")(twist=twist, covariance=k.cov(_covariance(r.twist_covariance_diagonal))))


def transforms(k: Kit, r: Ros2Config, odom: M.Odometry, stamp_ns: int) -> Any:
    """tf2_msgs/TFMessage: ``odom_frame`` → ``base_frame`` at the odometry's pose."""
    tf = k.T("geometry_msgs/msg/TransformStamped")(
        header=_header(k, stamp_ns, r.odom_frame), child_frame_id=r.base_frame,
        transform=k.T("geometry_msgs/msg/Transform")(
            translation=k.T("geometry_msgs/msg/Vector3")(x=float(odom.x), y=float(odom.y), z=0.0),
            rotation=_quat(k, odom.theta)))
    return k.T("tf2_msgs/msg/TFMessage")(transforms=[tf])


def joint_state(k: Kit, names: Sequence[str], joints: Sequence[tuple[float, float]], stamp_ns: int) -> Any:
    """sensor_msgs/JointState: one joint per wheel (its name), position rad, velocity rad/s."""
    return k.T("sensor_msgs/msg/JointState")(
        header=_header(k, stamp_ns, ""), name=list(names), position=k.floats([float(p) for p, _ in joints]),
        velocity=k.floats([float(v) for _, v in joints]), effort=k.floats([]))


def clock(k: Kit, stamp_ns: int) -> Any:
    """rosgraph_msgs/Clock: the simulator's time, for a ROS graph with ``use_sim_time``."""
    return k.T("rosgraph_msgs/msg/Clock")(clock=_stamp(k, stamp_ns))


class Due:
    """Publishing at a rate on a clock: ``due(now)`` is True at the first call at or after each
    point of a grid of period 1/hz, so the mean rate is the rate whatever the callers' jitter; a
    caller more than a period late resumes from now, and a clock that went back (a restarted
    simulator) starts the grid again."""

    def __init__(self, hz: float) -> None:
        self.every_ns = int(1e9 / hz)
        self.next_ns: int | None = None

    def due(self, now_ns: int) -> bool:
        nxt = self.next_ns
        if nxt is not None and nxt - 2 * self.every_ns <= now_ns < nxt:
            return False
        if nxt is None or now_ns < nxt - 2 * self.every_ns or now_ns >= nxt + self.every_ns:
            self.next_ns = now_ns + self.every_ns  # the first, back in time, or late by more than a period
        else:
            self.next_ns = nxt + self.every_ns
        return True


# -- the rmw_zenoh face ----------------------------------------------------------------------------


@dataclass
class _Pub:
    key: str
    pub: Any
    gid: bytes
    seq: int = 0

    def put(self, payload: bytes) -> None:
        self.seq += 1  # the source timestamp is the system clock's, as rmw_zenoh's (not the header's)
        self.pub.put(payload, attachment=attachment(self.seq, time.time_ns(), self.gid))


class RosFace:
    """cmd_vel in (Twist and TwistStamped), odom / tf / joint_states (and /clock in lockstep) out,
    with the graph's liveliness tokens, on ``session``, in the format of ``[ros2] distro``.
    ``on_twist(vx, vy, omega)`` feeds the master's command path (its watchdog included);
    ``on_bad(what, err)`` counts (and logs) what was dropped."""

    def __init__(self, session: zenoh.Session, cfg: RobotConfig,
                 on_twist: Callable[[float, float, float], None],
                 on_bad: Callable[[str, Exception], None], lockstep: bool = False) -> None:
        r: Ros2Config = cfg.ros2
        self.cfg = cfg
        self.distro = r.distro
        self._on_twist = on_twist
        self._on_bad = on_bad
        self.received = 0
        self.dropped = 0
        self.foreign = 0  # samples and tokens in another distro's format
        self._told: set[str] = set()
        self._lock = threading.Lock()
        self._odom_due = Due(r.odom_hz)
        self._joints_due = Due(r.joint_states_hz)
        self._clock_due = Due(r.clock_hz) if lockstep and r.publish_clock else None
        zid = str(session.info.zid())
        node_id = 0
        ns = _mangle(r.namespace.strip("/") and "/" + r.namespace.strip("/"))
        node_key = f"@ros2_lv/{r.domain_id}/{zid}/{node_id}/{node_id}/NN/%/{ns}/{r.node_name}"
        self.tokens = [session.liveliness().declare_token(node_key)]
        self.token_keys = [node_key]
        entity = 0

        def token(kind: str, fq: str, ros_type: str, qos: str = QOS) -> str:
            """An entity's token; ``fq`` its fully qualified topic without the leading "/"."""
            nonlocal entity
            entity += 1
            key = (f"@ros2_lv/{r.domain_id}/{zid}/{node_id}/{entity}/{kind}/%/{ns}/{r.node_name}/"
                   f"{_mangle('/' + fq)}/{TYPES[ros_type][0]}/{type_hash(ros_type, self.distro)}/{qos}")
            self.tokens.append(session.liveliness().declare_token(key))
            self.token_keys.append(key)
            return key

        def pub(fq: str, ros_type: str, qos: str = QOS, **opts: Any) -> _Pub:
            key = f"{r.domain_id}/{fq}/{TYPES[ros_type][0]}/{type_hash(ros_type, self.distro)}"
            gid = gid_of(token("MP", fq, ros_type, qos))
            return _Pub(key, session.declare_publisher(key, **opts), gid)

        self._odom = pub(topic_name(r.namespace, r.odom_topic), "nav_msgs/msg/Odometry")
        self._tf = pub(topic_name(r.namespace, "tf"), "tf2_msgs/msg/TFMessage", QOS_TF) if r.publish_tf else None
        self._joints = pub(topic_name(r.namespace, "joint_states"), "sensor_msgs/msg/JointState")
        # /clock is absolute: under a namespace it would be a topic no ROS node reads for its time.
        self._clock = (pub("clock", "rosgraph_msgs/msg/Clock", QOS_CLOCK, congestion_control=zenoh.CongestionControl.DROP)
                       if self._clock_due is not None else None)
        self.subs = []
        for ros_type in ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist"):
            token("MS", topic_name(r.namespace, r.cmd_vel_topic), ros_type)
            # Any hash: a sample in another distro's format is told apart and counted, not missed.
            key = f"{r.domain_id}/{topic_name(r.namespace, r.cmd_vel_topic)}/{TYPES[ros_type][0]}/*"
            self.subs.append(session.declare_subscriber(key, self._cmd_handler(ros_type)))
        self.subs.append(session.liveliness().declare_subscriber(f"@ros2_lv/{r.domain_id}/**", self._on_token,
                                                                 history=True))
        self._names = [w.name for w in cfg.wheels]

    def _foreign(self, what: str, theirs: str) -> None:
        """Something in ``theirs`` distro's format: counted; said once, with what to set."""
        with self._lock:
            self.foreign += 1
            first = theirs not in self._told
            self._told.add(theirs)
        self._on_bad(f"ROS 2 {what}", RosError(f"in {theirs}'s format (this face speaks {self.distro}'s)"))
        if first:
            log.warning("a ROS 2 %s in %s's rmw_zenoh format arrived: if the ROS graph runs %s, set "
                        "[ros2] distro = \"%s\" in %s (further ones are counted, not logged)",
                        what, theirs, theirs.capitalize(), theirs, self.cfg.path)

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        parts = str(sample.key_expr).split("/")
        if len(parts) >= 13 and parts[5] in ("MP", "MS", "SS", "SC"):  # an entity's: its hash is field 11
            theirs = other_distro(parts[11], self.distro)
            if theirs is not None:
                self._foreign("graph token", theirs)

    def _cmd_handler(self, ros_type: str) -> Callable[[zenoh.Sample], None]:
        def on(sample: zenoh.Sample) -> None:
            theirs = other_distro(str(sample.key_expr).rsplit("/", 1)[-1], self.distro)
            if theirs is not None:
                self._foreign("cmd_vel", theirs)
                return
            if str(sample.key_expr).rsplit("/", 1)[-1] != type_hash(ros_type, self.distro):
                self._bad("cmd_vel", RosError(f"type hash {str(sample.key_expr).rsplit('/', 1)[-1]} is not {ros_type}'s"))
                return
            if sample.attachment is None:  # rmw_zenoh's subscribers drop these too
                self._bad("cmd_vel", RosError("no attachment (rmw_zenoh drops such samples)"))
                return
            try:
                v = decode_cmd_vel(sample.payload.to_bytes(), ros_type)
            except RosError as e:
                self._bad("cmd_vel", e)
                return
            with self._lock:
                self.received += 1
            self._on_twist(*v)
        return on

    def _bad(self, what: str, err: Exception) -> None:
        with self._lock:
            self.dropped += 1
        self._on_bad(f"ROS 2 {what}", err)

    def publish(self, now_ns: int, stamp_ns: int, odom: M.Odometry,
                joints: list[tuple[float, float]]) -> None:
        """Called every control step: odom (+ tf), joint_states and /clock when due.
        ``stamp_ns``: the ROS header stamp (sim time in lockstep, else the wall clock);
        ``joints``: per wheel (position rad, velocity rad/s)."""
        r = self.cfg.ros2
        if self._clock is not None and self._clock_due is not None and self._clock_due.due(now_ns):
            self._clock.put(_TS.serialize_cdr(clock(ROSBAGS, stamp_ns), "rosgraph_msgs/msg/Clock").tobytes())
        if self._odom_due.due(now_ns):
            self._odom.put(_TS.serialize_cdr(odometry(ROSBAGS, r, odom, stamp_ns), "nav_msgs/msg/Odometry").tobytes())
            if self._tf is not None:
                self._tf.put(_TS.serialize_cdr(transforms(ROSBAGS, r, odom, stamp_ns), "tf2_msgs/msg/TFMessage").tobytes())
        if self._joints_due.due(now_ns):
            self._joints.put(_TS.serialize_cdr(joint_state(ROSBAGS, self._names, joints, stamp_ns),
                                               "sensor_msgs/msg/JointState").tobytes())

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()  # type: ignore[no-untyped-call]
        for p in (self._odom, self._tf, self._joints, self._clock):
            if p is not None:
                p.pub.undeclare()
        for t in self.tokens:
            t.undeclare()  # type: ignore[no-untyped-call]
