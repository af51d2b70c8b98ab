"""A plain ROS 2 program, not omnirt code: what a team's own node does with a base.

Run with the ROS 2 environment's Python (.venv-ros2). Over DDS (``--rmw dds``) it is an rclpy node:
it publishes geometry_msgs/TwistStamped (or Twist) on cmd_vel at 20 Hz for --seconds and
subscribes odom, tf, joint_states and /clock. Over Zenoh (``--rmw zenoh``) it cannot be rmw_zenoh
itself (there is no rmw_zenoh wheel): it is zenoh-python with rclpy's own serialization, on
rmw_zenoh's keys and attachment as given by --keys (a JSON file the test writes from the distro's
formats), opening the session config rmw_zenoh would read (ZENOH_SESSION_CONFIG_URI). Either way it prints one JSON object to stdout: what it sent and what it heard, decoded
by rclpy.

--bad: first send the cmd_vel values a base cannot carry (NaN, inf, beyond f32), one each, then
the good ones.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from typing import Any

BAD = [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf), (1e39, 0.0, 0.0)]


def twist(cls: Any, stamped: bool, v: tuple[float, float, float]) -> Any:
    m = cls()
    tw = m.twist if stamped else m
    tw.linear.x, tw.linear.y, tw.angular.z = v
    if stamped:
        m.header.frame_id = "base_link"
    return m


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rmw", choices=("dds", "zenoh"), required=True)
    ap.add_argument("--vx", type=float, default=0.3)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--listen-after", type=float, default=1.5, help="keep listening this long after the last send")
    ap.add_argument("--twist", action="store_true", help="send Twist, not TwistStamped")
    ap.add_argument("--bad", action="store_true")
    ap.add_argument("--bench-switches", type=int, default=0, metavar="N",
                    help="instead of a steady --vx: N switches between 0.2 and 0.25 m/s, each held 250 ms at 20 Hz; "
                         "prints when each first went out (time.monotonic_ns, the machine's CLOCK_MONOTONIC)")
    ap.add_argument("--keys", default="", help="zenoh: JSON with cmd_key, odom_key, tf_key, joint_states_key, clock_key")
    a = ap.parse_args()
    from geometry_msgs.msg import Twist, TwistStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from tf2_msgs.msg import TFMessage
    from rclpy.serialization import deserialize_message, serialize_message

    cls = Twist if a.twist else TwistStamped
    heard: dict[str, list[Any]] = {"odom": [], "tf": [], "joint_states": [], "clock": []}
    lock = threading.Lock()
    sent: list[float] = []

    def on_odom(m: Any) -> None:
        p, t = m.pose.pose, m.twist.twist
        with lock:
            heard["odom"].append({"stamp": m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                                  "frame": m.header.frame_id, "child": m.child_frame_id, "x": p.position.x,
                                  "y": p.position.y, "qz": p.orientation.z, "qw": p.orientation.w,
                                  "vx": t.linear.x, "vy": t.linear.y, "wz": t.angular.z,
                                  "cov0": m.pose.covariance[0], "cov35": m.pose.covariance[35]})

    def on_tf(m: Any) -> None:
        with lock:
            heard["tf"].append([{"parent": x.header.frame_id, "child": x.child_frame_id,
                                 "x": x.transform.translation.x, "qz": x.transform.rotation.z} for x in m.transforms])

    def on_joints(m: Any) -> None:
        with lock:
            heard["joint_states"].append({"name": list(m.name), "position": list(m.position),
                                          "velocity": list(m.velocity)})

    def on_clock(m: Any) -> None:
        with lock:
            heard["clock"].append(m.clock.sec * 1_000_000_000 + m.clock.nanosec)

    def running(t0: float) -> bool:
        return time.monotonic() - t0 < a.seconds

    if a.rmw == "dds":
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        rclpy.init()
        node = rclpy.create_node("team_teleop")
        pub = node.create_publisher(cls, "cmd_vel", 10)
        node.create_subscription(Odometry, "odom", on_odom, 10)
        node.create_subscription(TFMessage, "tf", on_tf, 100)
        node.create_subscription(JointState, "joint_states", on_joints, 10)
        node.create_subscription(Clock, "/clock", on_clock, QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        spin = threading.Thread(target=rclpy.spin, args=(node,), daemon=True)
        spin.start()
        # Wait until the base's node is matched (its subscription to cmd_vel), as a ROS node
        # would before driving: DDS discovery takes a moment.
        t_wait = time.monotonic()
        while pub.get_subscription_count() == 0 and time.monotonic() - t_wait < 60:
            time.sleep(0.05)
        matched = pub.get_subscription_count()

        def send(v: tuple[float, float, float]) -> None:
            pub.publish(twist(cls, not a.twist, v))
    else:
        import zenoh
        import zenoh.ext
        keys = json.load(open(a.keys))
        # The session config a ROS 2 machine's rmw_zenoh would read (ZENOH_SESSION_CONFIG_URI).
        s = zenoh.open(zenoh.Config.from_file(os.environ["ZENOH_SESSION_CONFIG_URI"]))
        zpub = s.declare_publisher(keys["cmd_key"])
        types = {"odom": (Odometry, on_odom), "tf": (TFMessage, on_tf), "joint_states": (JointState, on_joints),
                 "clock": (Clock, on_clock)}
        subs = []
        for name, (typ, fn) in types.items():
            if keys.get(name + "_key"):
                subs.append(s.declare_subscriber(keys[name + "_key"],
                                                 lambda smp, typ=typ, fn=fn: fn(deserialize_message(smp.payload.to_bytes(), typ))))
        matched = 1
        seq = [0]
        gid = bytes(range(16))

        def send(v: tuple[float, float, float]) -> None:
            seq[0] += 1
            att = zenoh.ext.z_serialize((zenoh.ext.Int64(seq[0]), zenoh.ext.Int64(time.time_ns()), gid))
            zpub.put(serialize_message(twist(cls, not a.twist, v)), attachment=att)

    if a.bad:
        for v in BAD:
            send(v)
    switches: list[tuple[int, float]] = []
    for i in range(a.bench_switches):
        vx = 0.2 if i % 2 == 0 else 0.25
        switches.append((time.monotonic_ns(), vx))
        for _ in range(5):
            send((vx, 0.0, 0.0))
            time.sleep(0.05)
    t0 = time.monotonic()
    while not a.bench_switches and running(t0):
        send((a.vx, 0.0, 0.0))
        sent.append(time.monotonic())
        time.sleep(0.05)  # 20 Hz, as a teleop node's timer
    t_last = time.monotonic()
    while time.monotonic() - t_last < a.listen_after:
        time.sleep(0.05)
    with lock:
        out = {"matched": matched, "sent": len(sent), "switches": switches, **{k: list(v) for k, v in heard.items()}}
    print(json.dumps(out))
    sys.stdout.flush()
    os._exit(0)  # rclpy's spin thread and the zenoh session end with the process


if __name__ == "__main__":
    sys.exit(main())
