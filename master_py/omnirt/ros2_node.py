"""``omnirt ros2-node``: the robot on ROS 2's default middleware (``[ros2] rmw = "dds"``).

A real rclpy node (rmw_fastrtps_cpp unless ``RMW_IMPLEMENTATION`` names another) that joins the
robot's Zenoh as a part of its own, ``ros2-node`` (a command source's and a monitor's rights:
it may put ``cmd/twist`` and read the robot, nothing else), and carries, as a ROS 2 base driver
does:

- ``cmd_vel`` in (TwistStamped, or Twist with ``cmd_vel_type = "Twist"``: DDS allows one type per
  topic) → the master's ``cmd/twist`` in the body frame, so the master's command watchdog
  stops the robot when ROS stops sending. A cmd_vel a base cannot carry (non-finite, beyond f32)
  is dropped and counted, as the rmw_zenoh face does (omnirt.ros2.check_twist);
- ``odom`` (nav_msgs/Odometry) and ``tf`` (odom → base_link) from the master's ``odom``;
- ``joint_states`` from the wheels' states;
- ``/clock`` from the simulator's clock in lockstep (and header stamps in sim time then: an odom
  stamp near the newest clock sample; the wall clock otherwise).

The content is built by the same functions as the rmw_zenoh face's (omnirt.ros2). It runs in the
ROS 2 environment (deploy/ros2/venv, ``.venv-ros2``); ``deploy up`` starts it with the robot.
It waits for the robot's router, and comes back by itself when the master restarts (its Zenoh
session reconnects). DDS has no authentication: by default it is seen only on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; ``[ros2] discovery_range = "subnet"`` opens it,
docs/ros2.md says what that means).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import threading
import time
from typing import Any

import zenoh

from . import messages as M
from . import ros2 as R
from ._args import add_robot, parse_with_robot
from ._signals import stop_on_signals
from .config import ConfigError, RobotConfig, load_robot
from .door import SessionError, open_part_waiting

__all__ = ["main", "Bridge", "PART"]

log = logging.getLogger("omnirt.ros2-node")
PART = "ros2-node"
SIM_NEAR_NS = 1_000_000_000  # an odom stamp this close to the newest sim clock is in sim time (lockstep)


def _parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="omnirt ros2-node", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_robot(ap, "robot file (TOML) with [ros2] enabled and rmw = \"dds\"")
    ap.add_argument("--connect", metavar="ENDPOINT", help="the robot's router (default: the robot file's)")
    return parse_with_robot(ap, argv)


class Bridge:
    """The node's two halves: rclpy's entities on ``node``, the robot's keys on ``session``.
    Zenoh callbacks only store and publish (rclpy publishers may be used from any thread)."""

    def __init__(self, node: Any, session: zenoh.Session, cfg: RobotConfig) -> None:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        r = cfg.ros2
        self.cfg = cfg
        self.kit = R.rclpy_kit()
        self.session = session
        self.lock = threading.Lock()
        self.received = 0
        self.dropped = 0  # cmd_vel a base cannot carry
        self.bad_payloads = 0  # robot keys' payloads that did not decode
        self._cmd_seq = 0
        self._sim_ns: int | None = None  # newest sim time (the clock key is published in lockstep only)
        self._states: dict[int, M.WheelState] = {}
        self._rad = {w.number: 2 * math.pi / w.counts_per_rev for w in cfg.wheels}
        self._names = [w.name for w in cfg.wheels]
        self._odom_due = R.Due(r.odom_hz)
        self._joints_due = R.Due(r.joint_states_hz)
        self._clock_due = R.Due(r.clock_hz)
        # QoS as ROS 2 base drivers have them: the system default (reliable, volatile, keep last
        # 10) for cmd_vel, odom and joint_states; tf2's dynamic broadcaster's keep last 100; the
        # clock's keep last 1 best effort (rclcpp's ClockQoS).
        default = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                             history=HistoryPolicy.KEEP_LAST)
        T = self.kit.T
        ns = r.namespace.strip("/")

        def rel(topic: str) -> str:  # node-relative: under the node's namespace
            return topic.strip("/")
        self.pub_odom = node.create_publisher(T("nav_msgs/msg/Odometry"), rel(r.odom_topic), default)
        self.pub_tf = (node.create_publisher(T("tf2_msgs/msg/TFMessage"), "tf", QoSProfile(depth=100))
                       if r.publish_tf else None)
        self.pub_joints = node.create_publisher(T("sensor_msgs/msg/JointState"), "joint_states", default)
        self.pub_clock = (node.create_publisher(T("rosgraph_msgs/msg/Clock"), "/clock",
                                                QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
                          if r.publish_clock else None)
        cmd_type = "geometry_msgs/msg/" + r.cmd_vel_type
        self.sub_cmd = node.create_subscription(T(cmd_type), rel(r.cmd_vel_topic), self._on_cmd_vel, default)
        self.cmd_type = cmd_type
        k = cfg.keys
        self._twist = session.declare_publisher(k.cmd_twist(), express=True)
        self._subs = [session.declare_subscriber(k.odom(), self._on_odom),
                      session.declare_subscriber(k.wheel_state("*"), self._on_state),
                      session.declare_subscriber(k.clock(), self._on_clock)]
        log.info("ros2-node: %s on %s, namespace %r, cmd_vel as %s", node.get_fully_qualified_name(),
                 os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"), ns, r.cmd_vel_type)

    # -- ROS → robot

    def _on_cmd_vel(self, msg: Any) -> None:
        tw = msg.twist if self.cmd_type.endswith("Stamped") else msg
        try:
            vx, vy, wz = R.check_twist((tw.linear.x, tw.linear.y, tw.angular.z), self.cmd_type)
        except R.RosError as e:
            with self.lock:
                self.dropped += 1
                n = self.dropped
            if n <= 10 or n % 1000 == 0:
                log.warning("dropped ROS 2 cmd_vel: %s (%d dropped so far)", e, n)
            return
        with self.lock:
            self.received += 1
            self._cmd_seq = (self._cmd_seq + 1) & 0xFFFFFFFF
            seq = self._cmd_seq
            stamp = self._sim_ns if self._sim_ns is not None else time.monotonic_ns()
        self._twist.put(M.Twist(seq=seq, stamp_ns=stamp, frame=M.TWIST_FRAME_BODY,
                                vx=vx, vy=vy, omega=wz).encode())

    # -- robot → ROS

    def _in_sim_time(self, stamp_ns: int) -> bool:
        """Whether the master's ``stamp_ns`` is sim time (lockstep: its clock is the simulator's,
        near the newest clock sample) rather than its monotonic clock (real time: no clock key)."""
        return self._sim_ns is not None and abs(stamp_ns - self._sim_ns) < SIM_NEAR_NS

    def _decode(self, sample: zenoh.Sample, T: Any) -> Any:
        """``T.decode`` of the payload; a bad one (None) is counted and, the first ten, logged."""
        try:
            return T.decode(sample.payload.to_bytes())
        except M.DecodeError as e:
            with self.lock:
                self.bad_payloads += 1
                n = self.bad_payloads
            if n <= 10:
                log.warning("dropped %s: %s (%d so far)", sample.key_expr, e, n)
            return None

    def _on_clock(self, sample: zenoh.Sample) -> None:
        c = self._decode(sample, M.Clock)
        if c is None:
            return
        with self.lock:
            self._sim_ns = c.stamp_ns
            due = self.pub_clock is not None and self._clock_due.due(c.stamp_ns)
        if due:
            assert self.pub_clock is not None
            self.pub_clock.publish(R.clock(self.kit, c.stamp_ns))

    def _on_odom(self, sample: zenoh.Sample) -> None:
        o = self._decode(sample, M.Odometry)
        if o is None:
            return
        with self.lock:
            due = self._odom_due.due(o.stamp_ns)
            joints_due = self._joints_due.due(o.stamp_ns)
            states = dict(self._states)
            sim = self._in_sim_time(o.stamp_ns)
        if not (due or joints_due):
            return
        stamp = o.stamp_ns if sim else time.time_ns()  # ROS header stamps: sim time, else the wall clock
        r = self.cfg.ros2
        if due:
            self.pub_odom.publish(R.odometry(self.kit, r, o, stamp))
            if self.pub_tf is not None:
                self.pub_tf.publish(R.transforms(self.kit, r, o, stamp))
        if joints_due:
            joints = []
            for w in self.cfg.wheels:
                s = states.get(w.number)
                joints.append((0.0, 0.0) if s is None else (s.position * self._rad[w.number], s.omega_measured))
            self.pub_joints.publish(R.joint_state(self.kit, self._names, joints, stamp))

    def _on_state(self, sample: zenoh.Sample) -> None:
        s = self._decode(sample, M.WheelState)
        if s is None:
            return
        with self.lock:
            self._states[s.wheel] = s

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()  # type: ignore[no-untyped-call]
        self._twist.undeclare()  # type: ignore[no-untyped-call]


def main(argv: list[str] | None = None) -> int:
    args = _parse(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        cfg = load_robot(args.robot)
    except ConfigError as e:
        print(f"omnirt ros2-node: {e}", file=sys.stderr)
        return 2
    r = cfg.ros2
    if not (r.enabled and r.rmw == "dds"):
        print(f"omnirt ros2-node: {cfg.path}: [ros2] needs enabled = true and rmw = \"dds\" for the DDS node "
              f"(now enabled = {str(r.enabled).lower()}, rmw = \"{r.rmw}\")", file=sys.stderr)
        return 2
    # Before rclpy loads the middleware, which reads them once.
    os.environ["ROS_DOMAIN_ID"] = str(r.domain_id)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = r.discovery_range.upper()
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    try:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
    except ImportError as e:
        print(f"omnirt ros2-node: rclpy is not installed here ({e}): run it from the ROS 2 environment "
              "that deploy/ros2/venv makes (./setup.sh makes .venv-ros2)", file=sys.stderr)
        return 2
    endpoint = args.connect or cfg.zenoh.slave_endpoint()
    with stop_on_signals() as stop:
        try:
            session = open_part_waiting(cfg, PART, endpoint, "omnirt ros2-node", stop,
                                        on_wait=lambda m: log.info("%s", m))
        except SessionError as e:
            print(e, file=sys.stderr)
            return e.code
        if session is None:
            return 0
        node = bridge = ex = None
        try:
            rclpy.init(domain_id=r.domain_id, signal_handler_options=SignalHandlerOptions.NO)
            node = rclpy.create_node(r.node_name, namespace="/" + r.namespace.strip("/") if r.namespace else None)
            bridge = Bridge(node, session, cfg)
            ex = SingleThreadedExecutor()
            ex.add_node(node)
            while not stop.is_set():
                ex.spin_once(timeout_sec=0.1)
        finally:
            if bridge is not None:
                bridge.close()
                log.info("ros2-node stopped: %d cmd_vel taken, %d dropped", bridge.received, bridge.dropped)
            if ex is not None:
                ex.shutdown()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
            session.close()  # type: ignore[no-untyped-call]
    return 0
