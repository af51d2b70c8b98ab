"""The master's ROS 2 face (``[ros2] enabled = true``): rmw_zenoh's keys, tokens, attachments and
CDR payloads on the master's own Zenoh session, so a ROS 2 graph on the same Zenoh sees a base
that takes ``cmd_vel`` and publishes ``odom``, ``tf`` and ``joint_states`` (docs/ros2.md).

Formats from ../shared/ros2-zenoh.md (rmw_zenoh's design and sources):
  data key   <domain>/<topic, no leading "/">/<pkg>::msg::dds_::<Type>_/RIHS01_<hash>
  token      @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/<ns>/<node>[/<topic>/<type>/<hash>/<qos>]
  attachment i64 sequence number, i64 source timestamp (ns), zbytes(16-byte GID); GID = XXH3-128
             of the entity's token key
  payload    XCDR1 little endian, header 00 01 00 00

CDR and the RIHS01 type hashes come from ``rosbags`` (PyPI; its ``hash_rihs01`` reproduces the
first-party hashes): its serializers are generated per type, fast enough for a 100 Hz loop
(bench/run measures the face's cost per control step).

These keys live outside the robot's ``<prefix>/<robot>/`` space and its fixed-width wire format,
on purpose: they are ROS 2's.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import xxhash
import zenoh
import zenoh.ext
from rosbags.typesys import Stores, get_typestore

from . import messages as M
from .config import RobotConfig

__all__ = ["RosFace", "data_key", "TYPES", "attachment", "decode_cmd_vel", "RosError"]

_TS = get_typestore(Stores.ROS2_JAZZY)

# ROS type name -> (DDS name as in the key, RIHS01 hash)
TYPES: dict[str, tuple[str, str]] = {
    t: (t.replace("/msg/", "::msg::dds_::") + "_", _TS.hash_rihs01(t))
    for t in ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped", "nav_msgs/msg/Odometry",
              "tf2_msgs/msg/TFMessage", "sensor_msgs/msg/JointState")
}
QOS = "::,7:,:,:,,"  # reliable, volatile, keep last 7: what rmw_zenoh writes for the default profile

_Msgs = _TS.types


class RosError(ValueError):
    """A ROS payload that is not the message its key names (bad CDR, non-finite numbers)."""


def topic_name(namespace: str, topic: str) -> str:
    """Fully qualified topic, without its leading "/": ``ns/cmd_vel`` or ``cmd_vel``."""
    parts = [p for p in (namespace.strip("/"), topic.strip("/")) if p]
    return "/".join(parts)


def data_key(domain: int, namespace: str, topic: str, ros_type: str) -> str:
    dds, h = TYPES[ros_type]
    return f"{domain}/{topic_name(namespace, topic)}/{dds}/{h}"


def _mangle(name: str) -> str:
    return name.replace("/", "%") if name else "%"


def attachment(seq: int, stamp_ns: int, gid: bytes) -> bytes:
    """rmw_zenoh's 33-byte attachment."""
    return zenoh.ext.z_serialize((zenoh.ext.Int64(seq), zenoh.ext.Int64(stamp_ns), gid)).to_bytes()


def _stamp(ns: int) -> Any:
    return _Msgs["builtin_interfaces/msg/Time"](sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _header(ns: int, frame: str) -> Any:
    return _Msgs["std_msgs/msg/Header"](stamp=_stamp(ns), frame_id=frame)


def decode_cmd_vel(payload: bytes, ros_type: str) -> tuple[float, float, float]:
    """(vx, vy, omega) of a CDR Twist or TwistStamped; RosError when it is not one."""
    try:
        msg: Any = _TS.deserialize_cdr(payload, ros_type)
    except Exception as e:  # noqa: BLE001 - any decoding failure of network input
        raise RosError(f"not a {ros_type} ({type(e).__name__}: {e})") from None
    tw = msg.twist if ros_type.endswith("TwistStamped") else msg
    v = (float(tw.linear.x), float(tw.linear.y), float(tw.angular.z))
    if not all(math.isfinite(x) for x in v):
        raise RosError(f"{ros_type} with a non-finite speed {v}")
    return v


@dataclass
class _Pub:
    key: str
    pub: Any
    gid: bytes
    seq: int = 0

    def put(self, payload: bytes, stamp_ns: int) -> None:
        self.seq += 1
        self.pub.put(payload, attachment=attachment(self.seq, stamp_ns, self.gid))


class RosFace:
    """cmd_vel in (Twist and TwistStamped), odom / tf / joint_states out, with the graph's
    liveliness tokens, on ``session``. ``on_twist(vx, vy, omega)`` feeds the master's command
    path (its watchdog included); ``on_bad(what, err)`` counts what was dropped."""

    def __init__(self, session: zenoh.Session, cfg: RobotConfig,
                 on_twist: Callable[[float, float, float], None],
                 on_bad: Callable[[str, Exception], None]) -> None:
        r = cfg.ros2
        self.cfg = cfg
        self._on_twist = on_twist
        self._on_bad = on_bad
        self.received = 0
        self.dropped = 0
        self._lock = threading.Lock()
        self._odom_every_ns = int(1e9 / r.odom_hz)
        self._joints_every_ns = int(1e9 / r.joint_states_hz)
        self._next_odom = 0
        self._next_joints = 0
        zid = str(session.info.zid())
        node_id = 0
        ns = _mangle(r.namespace.strip("/") and "/" + r.namespace.strip("/"))
        node_key = f"@ros2_lv/{r.domain_id}/{zid}/{node_id}/{node_id}/NN/%/{ns}/{r.node_name}"
        self.tokens = [session.liveliness().declare_token(node_key)]
        self.token_keys = [node_key]
        entity = 0

        def token(kind: str, topic: str, ros_type: str) -> str:
            nonlocal entity
            entity += 1
            dds, h = TYPES[ros_type]
            fq = "/" + topic_name(r.namespace, topic)
            key = (f"@ros2_lv/{r.domain_id}/{zid}/{node_id}/{entity}/{kind}/%/{ns}/{r.node_name}/"
                   f"{_mangle(fq)}/{dds}/{h}/{QOS}")
            self.tokens.append(session.liveliness().declare_token(key))
            self.token_keys.append(key)
            return key

        def pub(topic: str, ros_type: str) -> _Pub:
            key = data_key(r.domain_id, r.namespace, topic, ros_type)
            tok = token("MP", topic, ros_type)
            gid = xxhash.xxh3_128_digest(tok.encode())
            return _Pub(key, session.declare_publisher(key), gid)

        self._odom = pub(r.odom_topic, "nav_msgs/msg/Odometry")
        self._tf = pub("tf", "tf2_msgs/msg/TFMessage") if r.publish_tf else None
        self._joints = pub("joint_states", "sensor_msgs/msg/JointState")
        self.subs = []
        for ros_type in ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist"):
            key = data_key(r.domain_id, r.namespace, r.cmd_vel_topic, ros_type)
            token("MS", r.cmd_vel_topic, ros_type)
            self.subs.append(session.declare_subscriber(key, self._cmd_handler(ros_type)))
        self._pose_cov = _covariance(r.pose_covariance_diagonal)
        self._twist_cov = _covariance(r.twist_covariance_diagonal)
        self._names = [w.name for w in cfg.wheels]

    def _cmd_handler(self, ros_type: str) -> Callable[[zenoh.Sample], None]:
        def on(sample: zenoh.Sample) -> None:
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
        """Called every control step: odom (+ tf) and joint_states when due. ``stamp_ns``: the
        ROS header stamp (sim time in lockstep, else the wall clock); ``joints``: per wheel
        (position rad, velocity rad/s)."""
        r = self.cfg.ros2
        if now_ns >= self._next_odom:
            self._next_odom = now_ns + self._odom_every_ns
            q = _quat(odom.theta)
            pose = _Msgs["geometry_msgs/msg/Pose"](
                position=_Msgs["geometry_msgs/msg/Point"](x=odom.x, y=odom.y, z=0.0), orientation=q)
            twist = _Msgs["geometry_msgs/msg/Twist"](
                linear=_Msgs["geometry_msgs/msg/Vector3"](x=odom.vx, y=odom.vy, z=0.0),
                angular=_Msgs["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=odom.omega))
            msg = _Msgs["nav_msgs/msg/Odometry"](
                header=_header(stamp_ns, r.odom_frame), child_frame_id=r.base_frame,
                pose=_Msgs["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=self._pose_cov),
                twist=_Msgs["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=self._twist_cov))
            self._odom.put(_TS.serialize_cdr(msg, "nav_msgs/msg/Odometry").tobytes(), stamp_ns)
            if self._tf is not None:
                tf = _Msgs["geometry_msgs/msg/TransformStamped"](
                    header=_header(stamp_ns, r.odom_frame), child_frame_id=r.base_frame,
                    transform=_Msgs["geometry_msgs/msg/Transform"](
                        translation=_Msgs["geometry_msgs/msg/Vector3"](x=odom.x, y=odom.y, z=0.0), rotation=q))
                self._tf.put(_TS.serialize_cdr(_Msgs["tf2_msgs/msg/TFMessage"](transforms=[tf]),
                                               "tf2_msgs/msg/TFMessage").tobytes(), stamp_ns)
        if now_ns >= self._next_joints:
            self._next_joints = now_ns + self._joints_every_ns
            msg = _Msgs["sensor_msgs/msg/JointState"](
                header=_header(stamp_ns, ""), name=self._names,
                position=np.array([p for p, _ in joints], dtype=np.float64),
                velocity=np.array([v for _, v in joints], dtype=np.float64),
                effort=np.array([], dtype=np.float64))
            self._joints.put(_TS.serialize_cdr(msg, "sensor_msgs/msg/JointState").tobytes(), stamp_ns)

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()  # type: ignore[no-untyped-call]
        for t in self.tokens:
            t.undeclare()  # type: ignore[no-untyped-call]


def _quat(theta: float) -> Any:
    return _Msgs["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def _covariance(diag: tuple[float, ...]) -> Any:
    c = np.zeros(36, dtype=np.float64)
    for i, v in enumerate(diag):
        c[i * 7] = v
    return c

