"""The ROS 2 faces held to ROS 2's own code (issue 32): rclpy's serialization (the rosidl fastcdr
typesupport rmw_zenoh uses too) and the first-party type hashes of the ROS 2 Jazzy wheels.

The oracle (tests/ros2_oracle.py) runs in the ROS 2 environment (.venv-ros2, made by ./setup.sh)
and imports nothing of omnirt. Values are compared, never bytes: fastcdr leaves padding unset.
tf2_msgs has no wheel: its TFMessage is generated at setup by the PyPI rosidl generators from the
same definition (deploy/ros2/tf2_msgs), and its hash is also checked against the value ROS 2 users
publish (rmw_zenoh key expressions of /tf in public code).
"""

from __future__ import annotations

import json
import logging
import math
import struct
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import xxhash
import zenoh

from omnirt import messages as M
from omnirt.config import load_robot
from omnirt.ros2 import (F32_MAX, NO_HASH, QOS, QOS_CLOCK, QOS_TF, TYPES, RosError, RosFace, attachment, data_key,
                         decode_cmd_vel)
from rig import ROOT, free_port, robot_copy

ROS2_PYTHON = ROOT / ".venv-ros2" / "bin" / "python"
TF_HASH_PUBLISHED = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def ros2_python() -> Path:
    if not ROS2_PYTHON.exists():
        pytest.fail(f"{ROS2_PYTHON} is missing: ./setup.sh makes the ROS 2 environment (deploy/ros2/venv .venv-ros2)")
    return ROS2_PYTHON


class Oracle:
    def __init__(self) -> None:
        self.p = subprocess.Popen([str(ros2_python()), str(ROOT / "tests" / "ros2_oracle.py")], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True)

    def ask(self, **req: Any) -> dict[str, Any]:
        assert self.p.stdin is not None and self.p.stdout is not None
        self.p.stdin.write(json.dumps(req) + "\n")
        self.p.stdin.flush()
        line = self.p.stdout.readline()
        assert line, "the rclpy oracle died"
        return json.loads(line)  # type: ignore[no-any-return]

    def decode(self, ros_type: str, payload: bytes) -> dict[str, Any]:
        out = self.ask(op="decode", type=ros_type, hex=payload.hex())
        assert "value" in out, out
        return out["value"]  # type: ignore[no-any-return]

    def encode(self, ros_type: str, value: dict[str, Any]) -> bytes:
        out = self.ask(op="encode", type=ros_type, value=value)
        assert "hex" in out, out
        return bytes.fromhex(out["hex"])

    def close(self) -> None:
        assert self.p.stdin is not None
        self.p.stdin.close()
        self.p.wait(timeout=30)


@pytest.fixture(scope="module")
def oracle() -> Iterator[Oracle]:
    o = Oracle()
    try:
        yield o
    finally:
        o.close()


def _session(listen: str | None = None, connect: str | None = None) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([listen] if listen else []))
    conf.insert_json5("connect/endpoints", json.dumps([connect] if connect else []))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


class Heard:
    def __init__(self, s: zenoh.Session, key: str) -> None:
        self.lock = threading.Condition()
        self.got: dict[str, list[tuple[bytes, bytes | None]]] = {}
        self.sub = s.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.got.setdefault(str(sample.key_expr), []).append(
                (sample.payload.to_bytes(), sample.attachment.to_bytes() if sample.attachment else None))
            self.lock.notify_all()

    def wait_keys(self, n: int, timeout_s: float = 30.0) -> dict[str, tuple[bytes, bytes | None]]:
        """The newest sample of each key once ``n`` keys were heard (delivery runs on Zenoh's threads)."""
        with self.lock:
            assert self.lock.wait_for(lambda: len(self.got) >= n, timeout_s), list(self.got)
            return {k: v[-1] for k, v in self.got.items()}


class Calls:
    """What a callback was given, with a wait for the n-th call."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.calls: list[tuple[Any, ...]] = []

    def __call__(self, *args: Any) -> None:
        with self.cond:
            self.calls.append(args)
            self.cond.notify_all()

    def wait(self, n: int, timeout_s: float = 30.0) -> None:
        with self.cond:
            assert self.cond.wait_for(lambda: len(self.calls) >= n, timeout_s), (n, self.calls)


def face(tmp: Path, extra: str = "", lockstep: bool = True,
         listen: str | None = None) -> tuple[Any, zenoh.Session, RosFace, Calls]:
    tmp.mkdir(parents=True, exist_ok=True)
    cfg = load_robot(robot_copy(tmp, edit=lambda t: t + f"\n[ros2]\nenabled = true\n{extra}\n"))
    s = _session(listen)
    bad = Calls()
    f = RosFace(s, cfg, lambda *v: None, bad, lockstep=lockstep)
    return cfg, s, f, bad


ODOM = M.Odometry(seq=7, stamp_ns=12_345_678_901, x=1.25, y=-0.5, theta=2.5, vx=0.3, vy=-0.1, omega=0.7,
                  distance=3.0)
JOINTS = [(1.5, 2.0), (-3.25, -0.5), (0.0, 0.0), (1e-3, 40.0)]


def test_facePayloads_deserializeWithRclpy_toWhatOmnirtMeant(tmp_path: Path, oracle: Oracle) -> None:
    cfg, s, f, bad = face(tmp_path)
    try:
        heard = Heard(s, "0/**")
        f.publish(ODOM.stamp_ns, ODOM.stamp_ns, ODOM, JOINTS)
        got = heard.wait_keys(4)
    finally:
        f.close()
        s.close()  # type: ignore[no-untyped-call]
    assert not bad.calls
    by_type = {k.split("/")[-2]: (k, p, a) for k, (p, a) in got.items()}
    assert set(by_type) == {"nav_msgs::msg::dds_::Odometry_", "tf2_msgs::msg::dds_::TFMessage_",
                            "sensor_msgs::msg::dds_::JointState_", "rosgraph_msgs::msg::dds_::Clock_"}, got.keys()
    sec, nsec = divmod(ODOM.stamp_ns, 1_000_000_000)
    stamp = {"sec": sec, "nanosec": nsec}
    quat = {"x": 0.0, "y": 0.0, "z": math.sin(ODOM.theta / 2), "w": math.cos(ODOM.theta / 2)}
    o = oracle.decode("nav_msgs/msg/Odometry", by_type["nav_msgs::msg::dds_::Odometry_"][1])
    assert o["header"] == {"stamp": stamp, "frame_id": "odom"} and o["child_frame_id"] == "base_link"
    assert o["pose"]["pose"] == {"position": {"x": ODOM.x, "y": ODOM.y, "z": 0.0}, "orientation": quat}
    assert o["twist"]["twist"] == {"linear": {"x": pytest.approx(ODOM.vx), "y": pytest.approx(ODOM.vy), "z": 0.0},
                                   "angular": {"x": 0.0, "y": 0.0, "z": pytest.approx(ODOM.omega)}}
    diag = cfg.ros2.pose_covariance_diagonal
    assert o["pose"]["covariance"] == [diag[i // 7] if i % 7 == 0 else 0.0 for i in range(36)]
    tdiag = cfg.ros2.twist_covariance_diagonal
    assert o["twist"]["covariance"] == [tdiag[i // 7] if i % 7 == 0 else 0.0 for i in range(36)]
    tf = oracle.decode("tf2_msgs/msg/TFMessage", by_type["tf2_msgs::msg::dds_::TFMessage_"][1])
    assert tf == {"transforms": [{"header": {"stamp": stamp, "frame_id": "odom"}, "child_frame_id": "base_link",
                                  "transform": {"translation": {"x": ODOM.x, "y": ODOM.y, "z": 0.0},
                                                "rotation": quat}}]}
    js = oracle.decode("sensor_msgs/msg/JointState", by_type["sensor_msgs::msg::dds_::JointState_"][1])
    assert js == {"header": {"stamp": stamp, "frame_id": ""}, "name": [w.name for w in cfg.wheels],
                  "position": [p for p, _ in JOINTS], "velocity": [v for _, v in JOINTS], "effort": []}
    ck = oracle.decode("rosgraph_msgs/msg/Clock", by_type["rosgraph_msgs::msg::dds_::Clock_"][1])
    assert ck == {"clock": stamp}
    # rmw_zenoh's attachment on each: sequence 1, the system clock's time (not the header's sim
    # time), and the GID of the topic's publisher token: XXH3-128 of its key, low 64 bits first.
    tokens = {t.split("/")[10]: t for t in f.token_keys if "/MP/" in t}
    for key, payload, att in by_type.values():
        assert att is not None and len(att) == 33
        seq, ts, n = struct.unpack_from("<qqB", att)
        assert seq == 1 and n == 16 and abs(ts - time.time_ns()) < 60 * 1_000_000_000
        h = xxhash.xxh3_128_intdigest(tokens[key.split("/")[-2]].encode())
        assert att[17:] == (h & (2**64 - 1)).to_bytes(8, "little") + (h >> 64).to_bytes(8, "little")


def _twist(vx: float, vy: float, wz: float, lin_z: float = 0.0) -> dict[str, Any]:
    return {"linear": {"x": vx, "y": vy, "z": lin_z}, "angular": {"x": 0.0, "y": 0.0, "z": wz}}


SUBNORMAL = 5e-324
GOOD = [(0.3, 0.0, 0.0), (-0.0, 0.0, -0.0), (SUBNORMAL, -SUBNORMAL, 2.2250738585072014e-308),
        (F32_MAX, -F32_MAX, 1.0), (1e-45, 1.401298464324817e-45, -1e-40), (1.2, -1.2, 123.456)]
CANNOT = [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf), (1e39, 0.0, 0.0),
          (0.0, -3.4028236e38, 0.0), (0.0, 0.0, 1.7976931348623157e308)]


def _same(a: float, b: float) -> bool:
    return struct.pack("<d", a) == struct.pack("<d", b)  # -0.0 is not 0.0 here


@pytest.mark.parametrize("ros_type", ["geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"])
def test_cmdVelSerializedByRclpy_decodedToItsValues_orRefused(oracle: Oracle, ros_type: str) -> None:
    stamped = ros_type.endswith("Stamped")
    frames = ["", "b", "base_link", "a_longer_frame_name_x"]  # every alignment of the twist after the frame id
    for i, v in enumerate(GOOD + CANNOT):
        tw = _twist(*v, lin_z=float(i))
        value = {"header": {"stamp": {"sec": i, "nanosec": 7}, "frame_id": frames[i % 4]}, "twist": tw} if stamped else tw
        payload = oracle.encode(ros_type, value)
        if v in GOOD:
            got = decode_cmd_vel(payload, ros_type)
            assert all(_same(a, b) for a, b in zip(got, v)), (v, got)
        else:
            with pytest.raises(RosError):
                decode_cmd_vel(payload, ros_type)
        # Truncated anywhere (a lost tail, a short datagram): refused, never a partial command.
        for n in range(len(payload)):
            with pytest.raises(RosError):
                decode_cmd_vel(payload[:n], ros_type)


def test_typeHashes_equalTheRos2WheelsFirstPartyOnes(oracle: Oracle) -> None:
    for ros_type, (dds, h) in TYPES.items():
        first = oracle.ask(op="hash", type=ros_type)
        assert first.get("hash") == h, (ros_type, first)
        assert dds == ros_type.replace("/msg/", "::msg::dds_::") + "_"
    # tf2_msgs is generated at setup from the same definition: the hash ROS 2's /tf carries.
    assert TYPES["tf2_msgs/msg/TFMessage"][1] == TF_HASH_PUBLISHED


def test_tokens_qosAndKeys_asRmwZenohWritesThem(tmp_path: Path) -> None:
    """rmw_zenoh's liveliness_utils.cpp (qos_to_keyexpr) per distro; docs/ros2.md cites the refs."""
    cfg, s, f, _ = face(tmp_path)
    try:
        zid = str(s.info.zid())
        toks = list(f.token_keys)
    finally:
        f.close()
        s.close()  # type: ignore[no-untyped-call]
    assert toks[0] == f"@ros2_lv/0/{zid}/0/0/NN/%/%/omnirt_base"
    ids = [int(t.split("/")[4]) for t in toks[1:]]
    assert ids == list(range(1, len(toks)))  # one counter per node, after the node's own id 0
    by_topic = {t.split("/")[9] + "/" + t.split("/")[5] + "/" + t.split("/")[10]: t for t in toks[1:]}
    assert by_topic["%odom/MP/nav_msgs::msg::dds_::Odometry_"].endswith(f"/{TYPES['nav_msgs/msg/Odometry'][1]}/{QOS}")
    assert QOS == "::,10:,:,:,,"  # depth 10 (ROS's default profile) written; rmw_zenoh's own default is 42
    assert by_topic["%tf/MP/tf2_msgs::msg::dds_::TFMessage_"].endswith(f"/{QOS_TF}")
    assert by_topic["%clock/MP/rosgraph_msgs::msg::dds_::Clock_"].endswith(f"/{QOS_CLOCK}")
    assert by_topic["%cmd_vel/MS/geometry_msgs::msg::dds_::TwistStamped_"].endswith(f"/{QOS}")
    assert data_key(0, "", "cmd_vel", "geometry_msgs/msg/Twist", "humble") == \
        f"0/cmd_vel/geometry_msgs::msg::dds_::Twist_/{NO_HASH}"
    # A namespaced robot: the node's namespace %robot1, its topics under it, /clock absolute.
    cfg, s, f, _ = face(tmp_path / "ns", 'namespace = "robot1"')
    try:
        assert f.token_keys[0].endswith("/NN/%/%robot1/omnirt_base")
        assert any("/MP/%/%robot1/omnirt_base/%robot1%odom/" in t for t in f.token_keys)
        assert any("/MP/%/%robot1/omnirt_base/%clock/" in t for t in f.token_keys)
        assert f._odom.key.startswith("0/robot1/odom/") and f._clock is not None and f._clock.key.startswith("0/clock/")
    finally:
        f.close()
        s.close()  # type: ignore[no-untyped-call]
    # Humble: the same layout with TypeHashNotSupported for the hash, the same 16-byte GID.
    cfg, s, f, _ = face(tmp_path / "h", 'distro = "humble"')
    try:
        assert all(t.split("/")[11] == NO_HASH for t in f.token_keys[1:])
        assert f._odom.key.endswith(f"/nav_msgs::msg::dds_::Odometry_/{NO_HASH}") and len(f._odom.gid) == 16
    finally:
        f.close()
        s.close()  # type: ignore[no-untyped-call]


def test_anotherDistrosFormat_countedAndLoggedOnce_withWhatToSet(tmp_path: Path,
                                                                   caplog: pytest.LogCaptureFixture) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    cfg, s, f, bad = face(tmp_path, listen=ep)  # jazzy
    twists = Calls()
    f._on_twist = twists
    ros = _session(connect=ep)  # a ROS 2 Humble machine
    try:
        with caplog.at_level(logging.WARNING, logger="omnirt.ros2"):
            humble_key = data_key(0, "", "cmd_vel", "geometry_msgs/msg/Twist", "humble")
            payload = b"\x00\x01\x00\x00" + struct.pack("<6d", 0.5, 0, 0, 0, 0, 0)
            good_key = data_key(0, "", "cmd_vel", "geometry_msgs/msg/Twist")
            tok = ros.liveliness().declare_token(
                f"@ros2_lv/0/{'ab' * 16}/0/3/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/{NO_HASH}/{QOS}")
            bad.wait(1)  # the token
            for _ in range(3):
                ros.put(humble_key, payload, attachment=attachment(1, 0, bytes(16)))
            ros.put(good_key, payload, attachment=attachment(1, 0, bytes(16)))
            twists.wait(1)  # samples of one publisher arrive in order: the Humble ones were handled first
            tok.undeclare()  # type: ignore[no-untyped-call]
    finally:
        ros.close()  # type: ignore[no-untyped-call]
        f.close()
        s.close()  # type: ignore[no-untyped-call]
    assert twists.calls == [(0.5, 0.0, 0.0)]  # the good one acted on, the Humble ones not
    assert f.foreign == 4 and len(bad.calls) == 4
    told = [r for r in caplog.records if "distro" in r.getMessage()]
    assert len(told) == 1 and 'distro = "humble"' in told[0].getMessage()


def test_ros2Node_refusesARobotWithoutTheDdsFace_andSaysWhereRclpyIs(tmp_path: Path) -> None:
    seed = ROOT / "deploy" / "robots" / "seed-sim.toml"
    r = subprocess.run([str(ROOT / ".venv-ros2" / "bin" / "omnirt"), "ros2-node", "--robot", str(seed)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and 'rmw = "dds"' in r.stderr and str(seed) in r.stderr, r.stderr
    dds = robot_copy(tmp_path, edit=lambda t: t + '\n[ros2]\nenabled = true\nrmw = "dds"\n')
    r = subprocess.run([str(ROOT / ".venv" / "bin" / "omnirt"), "ros2-node", "--robot", str(dds)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "deploy/ros2/venv" in r.stderr, r.stderr


def test_due_meanRateHolds_underJitter_andAClockThatWentBack() -> None:
    from omnirt.ros2 import Due
    d = Due(50.0)  # every 20 ms, called by a 100 Hz loop whose wake-ups jitter by up to 4 ms
    import random
    rng = random.Random(3)
    calls = [k * 10_000_000 + rng.randrange(0, 4_000_000) for k in range(1000)]  # 10 s
    assert sum(d.due(t) for t in calls) == pytest.approx(500, abs=2)
    assert d.due(0) and not d.due(5_000_000)  # the simulator restarted: the grid starts again
