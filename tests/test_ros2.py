"""The master's ROS 2 face (issue 20): rmw_zenoh's keys, tokens, attachments and CDR payloads.

The bytes omnirt publishes are decoded here by hand, at the byte offsets of
../shared/ros2-zenoh.md (not by rosbags, which encoded them); the cmd_vel payloads the test sends
are built by hand the same way. The integration test drives the simulated robot from a plain
zenoh-python session signed in as the robot's ros2 part, publishing TwistStamped with rmw_zenoh's
attachment, and reads the Odometry back.
"""

from __future__ import annotations

import math
import struct
import threading
from pathlib import Path

import pytest
import zenoh

from omnirt import messages as M
from omnirt.config import ConfigError, load_robot
from omnirt.ros2 import TYPES, attachment, data_key, decode_cmd_vel, RosError
from omnirt.zconf import part_config
from rig import MS, SEED_SIM, Pacer, Series
from test_faults_kit import FaultRig, wait_wall

TWIST_HASH = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
ODOM_HASH = "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
CDR = b"\x00\x01\x00\x00"


def cdr_twist(vx: float, vy: float, wz: float) -> bytes:
    return CDR + struct.pack("<6d", vx, vy, 0.0, 0.0, 0.0, wz)


def cdr_twist_stamped(vx: float, vy: float, wz: float, frame: str = "base_link") -> bytes:
    body = struct.pack("<iI", 1, 2) + struct.pack("<I", len(frame) + 1) + frame.encode() + b"\0"
    body += b"\0" * (-len(body) % 8)  # the twist's doubles align to 8 (after the header)
    return CDR + body + struct.pack("<6d", vx, vy, 0.0, 0.0, 0.0, wz)


def decode_odometry(b: bytes) -> dict[str, object]:
    """nav_msgs/Odometry by hand: header, frame ids, then pose at 40 and twist at 384 (after the
    4-byte header) for frames "odom" / "base_link"."""
    assert b[:4] == CDR
    p = b[4:]
    sec, nsec = struct.unpack_from("<iI", p, 0)
    n = struct.unpack_from("<I", p, 8)[0]
    frame = p[12:12 + n - 1].decode()
    o = 12 + n
    o += -o % 4
    m = struct.unpack_from("<I", p, o)[0]
    child = p[o + 4:o + 4 + m - 1].decode()
    pose = struct.unpack_from("<7d", p, 40)
    pose_cov = struct.unpack_from("<36d", p, 40 + 56)
    twist = struct.unpack_from("<6d", p, 384)
    return {"stamp": sec * 1_000_000_000 + nsec, "frame": frame, "child": child, "pose": pose,
            "pose_cov": pose_cov, "twist": twist, "size": len(b)}


def ros_robot(tmp: Path) -> Path:
    return robot_copy(tmp, edit=lambda t: t + "\n[ros2]\nenabled = true\n")


# -- formats ---------------------------------------------------------------------------------------


def test_keys_hashesAndTypes_asRmwZenohWritesThem() -> None:
    assert TYPES["geometry_msgs/msg/Twist"][1] == TWIST_HASH
    assert TYPES["nav_msgs/msg/Odometry"][1] == ODOM_HASH
    assert data_key(0, "", "cmd_vel", "geometry_msgs/msg/Twist") == \
        f"0/cmd_vel/geometry_msgs::msg::dds_::Twist_/{TWIST_HASH}"
    assert data_key(7, "/robot1/", "odom", "nav_msgs/msg/Odometry") == \
        f"7/robot1/odom/nav_msgs::msg::dds_::Odometry_/{ODOM_HASH}"


def test_attachment_33Bytes_seqStampGid() -> None:
    gid = bytes(range(16))
    a = attachment(5, 1_700_000_000_123, gid)
    assert len(a) == 33
    assert struct.unpack("<qqB16s", a) == (5, 1_700_000_000_123, 16, gid)


def test_cmdVel_decodes_handBuiltTwistAndTwistStamped_badOnesRefused() -> None:
    assert decode_cmd_vel(cdr_twist(0.3, -0.1, 0.5), "geometry_msgs/msg/Twist") == (0.3, -0.1, 0.5)
    assert decode_cmd_vel(cdr_twist_stamped(0.25, 0.0, -1.0), "geometry_msgs/msg/TwistStamped") == (0.25, 0.0, -1.0)
    for bad in (b"", b"\x00\x01\x00\x00\x01", cdr_twist(0.1, 0.0, 0.0)[:30]):
        with pytest.raises(RosError):
            decode_cmd_vel(bad, "geometry_msgs/msg/Twist")
    with pytest.raises(RosError, match="non-finite"):
        decode_cmd_vel(cdr_twist(math.nan, 0.0, 0.0), "geometry_msgs/msg/Twist")


def test_config_ros2_offByDefault_badValuesNameTheField(tmp_path: Path) -> None:
    r = load_robot(SEED_SIM).ros2
    assert not r.enabled and (r.rmw, r.distro, r.cmd_vel_type, r.discovery_range) == ("zenoh", "jazzy", "TwistStamped", "localhost")
    for edit, field in [("domain_id = 300", "ros2.domain_id"), ('namespace = "a b"', "ros2.namespace"),
                        ("pose_covariance_diagonal = [1, 2]", "ros2.pose_covariance_diagonal"),
                        ("odom_hz = 0", "ros2.odom_hz"), ("colour = 1", "ros2.colour"),
                        ('rmw = "cyclonedds"', "ros2.rmw"), ('distro = "iron"', "ros2.distro"),
                        ('cmd_vel_type = "Twist3"', "ros2.cmd_vel_type"), ('discovery_range = "all"', "ros2.discovery_range"),
                        ("clock_hz = 0", "ros2.clock_hz"), ("publish_clock = 1", "ros2.publish_clock"),
                        ('node_name = "a/b"', "ros2.node_name")]:
        p = tmp_path / "r.toml"
        p.write_text(SEED_SIM.read_text() + f"\n[ros2]\nenabled = true\n{edit}\n")
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            load_robot(p)


# -- the face on the simulated robot ---------------------------------------------------------------


@pytest.fixture
def rig(tmp_path: Path) -> FaultRig:  # type: ignore[misc]
    with FaultRig(tmp_path, client=False, edit=lambda t: t + "\n[ros2]\nenabled = true\n") as r:
        assert r.cfg.ros2.enabled
        yield r


class Raw:
    def __init__(self, s: zenoh.Session, key: str) -> None:
        self.lock = threading.Lock()
        self.got: list[tuple[bytes, bytes | None]] = []
        self.sub = s.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.got.append((sample.payload.to_bytes(), sample.attachment.to_bytes() if sample.attachment else None))

    def items(self) -> list[tuple[bytes, bytes | None]]:
        with self.lock:
            return list(self.got)


def test_ros2_twistStampedDrivesTheRobot_odometryAgreesWithOmnirts(rig: FaultRig) -> None:
    cfg = rig.cfg
    ros = zenoh.open(part_config(cfg, "ros2", rig.endpoint))
    try:
        odom_key = data_key(0, "", "odom", "nav_msgs/msg/Odometry")
        odom = Raw(ros, odom_key)
        joints = Raw(ros, data_key(0, "", "joint_states", "sensor_msgs/msg/JointState"))
        omni_odom = Series(rig.session, cfg.keys.odom(), M.Odometry.decode)
        # The graph sees the node and its endpoints.
        toks = [str(r.result.key_expr) for r in ros.liveliness().get("@ros2_lv/0/**", timeout=2.0) if r.ok]
        assert any(t.endswith("/NN/%/%/omnirt_base") for t in toks), toks
        assert any(f"/MS/%/%/omnirt_base/%cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/" in t for t in toks), toks
        assert any(f"/MP/%/%/omnirt_base/%odom/nav_msgs::msg::dds_::Odometry_/{ODOM_HASH}/" in t for t in toks), toks
        cmd = ros.declare_publisher(data_key(0, "", "cmd_vel", "geometry_msgs/msg/TwistStamped"))
        gid = bytes(16)
        seq = 0
        # Drive 0.3 m/s forward for 1 s of robot time, a command every 50 ms of it. The test is a
        # lockstep participant meanwhile, so sim time waits for each command (a flat-out
        # simulator would otherwise outrun a busy test and the command watchdog stop the robot).
        assert rig.session is not None
        pacer = Pacer(rig.session, cfg, "drive")
        try:
            t = pacer.start(rig.clock)
            t_end = t + 1000 * MS
            while t < t_end:
                seq += 1
                cmd.put(cdr_twist_stamped(0.3, 0.0, 0.0), attachment=attachment(seq, t, gid))
                t = pacer.advance(t + 50 * MS)
        finally:
            pacer.close()
        wait_wall(lambda: any(decode_odometry(p)["pose"][0] > 0.2 for p, _ in odom.items()), 30,
                  "ROS odometry past 20 cm")
        items = odom.items()  # one snapshot: samples keep arriving while the test reads
        got = [decode_odometry(p) for p, _ in items]
        last = got[-1]
        assert last["frame"] == "odom" and last["child"] == "base_link" and last["size"] == 724
        assert last["pose_cov"][0] == 0.001 and last["pose_cov"][35] == 0.01
        # The ROS odometry is omnirt's own: the same pose at the same stamp (sim time).
        by_stamp = {o.stamp_ns: o for o in omni_odom.snapshot()}  # type: ignore[attr-defined]
        both = [g for g in got if g["stamp"] in by_stamp]
        assert both, "no ROS odometry with an omnirt odom of the same stamp"
        for g in both:
            o = by_stamp[g["stamp"]]  # type: ignore[index]
            assert g["pose"][0] == pytest.approx(o.x) and g["pose"][1] == pytest.approx(o.y)
            assert 2 * math.atan2(g["pose"][5], g["pose"][6]) == pytest.approx(math.remainder(o.theta, math.tau), abs=1e-9)
            assert g["twist"][0] == pytest.approx(o.vx)
        # Attachments on what omnirt publishes: sequence numbers from 1, one 16-byte GID.
        atts = [struct.unpack("<qqB16s", a) for _, a in items if a is not None]
        assert len(atts) == len(items) and [a[0] for a in atts] == list(range(atts[0][0], atts[0][0] + len(atts)))
        assert len({a[3] for a in atts}) == 1 and all(a[2] == 16 for a in atts)
        assert joints.items(), "no joint_states"
        # Bad cmd_vel: malformed CDR, and a good one without the attachment, dropped and counted.
        rig.status.wait(lambda xs: bool(xs), 30, "a Status from the master")  # type: ignore[attr-defined]
        st0 = rig.status.last.rx_rejected  # type: ignore[union-attr]
        cmd.put(b"\x00\x01\x00\x00garbage", attachment=attachment(seq + 1, 0, gid))
        cmd.put(cdr_twist_stamped(1.0, 0.0, 0.0))
        rig.status.wait(lambda xs: xs[-1].rx_rejected >= st0 + 2, 30, "two ROS payloads counted")  # type: ignore[attr-defined]
        # ROS 2's part reaches none of the robot's own keys: while 20 more of the master's
        # setpoints go by, none of what it put there arrives.
        heard = Raw(rig.session, cfg.keys.wheel_setpoint("1"))
        ros.put(cfg.keys.wheel_setpoint("1"), b"from ros2")
        ros.put(cfg.keys.cmd_twist(), b"from ros2")
        wait_wall(lambda: len(heard.items()) >= 20, 30, "20 more setpoints")
        assert not [p for p, _ in heard.items() if p == b"from ros2"]
    finally:
        ros.close()  # type: ignore[no-untyped-call]


def test_topics_listsTheRos2GraphOnTheRobotsRouter(rig: FaultRig) -> None:
    """omnirt topics shows the ROS 2 topics it sees (rmw_zenoh's graph tokens): the master's face
    and a ROS node of another machine signed in as the ros2 part."""
    import subprocess
    from conftest import OMNIRT
    ros = zenoh.open(part_config(rig.cfg, "ros2", rig.endpoint))
    try:
        tok = ros.liveliness().declare_token(
            f"@ros2_lv/0/{'cd' * 16}/0/4/MS/%/%/planner/%odom/nav_msgs::msg::dds_::Odometry_/{ODOM_HASH}/::,10:,:,:,,")
        out = subprocess.run([*OMNIRT, "topics", "--robot", str(rig.cfg_path), "--seconds", "0.5"],
                             capture_output=True, text=True, timeout=60)
        tok.undeclare()  # type: ignore[no-untyped-call]
    finally:
        ros.close()  # type: ignore[no-untyped-call]
    assert out.returncode == 0, out.stderr
    rows = {tuple(line.split()[:2]): line.split()[2:] for line in out.stdout.splitlines() if line.startswith("  /")}
    assert rows[("/odom", "nav_msgs/msg/Odometry")] == ["1", "1", "/omnirt_base,", "/planner"], out.stdout
    assert rows[("/cmd_vel", "geometry_msgs/msg/TwistStamped")][:2] == ["0", "1"], out.stdout
    assert rows[("/cmd_vel", "geometry_msgs/msg/Twist")][:2] == ["0", "1"], out.stdout
    assert rows[("/joint_states", "sensor_msgs/msg/JointState")][:2] == ["1", "0"], out.stdout
