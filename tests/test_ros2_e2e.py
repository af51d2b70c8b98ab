"""A ROS 2 program drives the simulated base at real time, on each face (issue 32).

Over DDS (``[ros2] rmw = "dds"``): ``deploy up`` starts ``omnirt ros2-node``; the other side is a
plain rclpy node on rmw_fastrtps_cpp (tests/ros2_peer.py, no omnirt code). Over rmw_zenoh (the
master's own face): the other side cannot be rmw_zenoh itself (no wheel), so it is zenoh-python
with rclpy's serialization, opening the session config ``omnirt-deploy keys --for ros2 --export``
writes, as rmw_zenoh would. Either way it sends first the cmd_vel values a base cannot carry, then
TwistStamped at 20 Hz for 3 s, and reports what it heard on odom, tf, joint_states and /clock.

The bounds are the robot's: the distance the truth made against speed × the sim time the master
acted on cmd_vel; the stop at the command watchdog (300 ms after the last cmd_vel reached the
master, plus one control period, then max_accel to rest), read off the master's own Status and
setpoints in sim time. Paced at real time (sim speed 1), so run apart with the wall-clock tests.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path

import pytest

from omnirt import messages as M
from omnirt.deploy._keys import export_part
from omnirt.ros2 import data_key
from rig import MS, ROOT, Series, free_port
from test_faults_kit import UP_TIMEOUT_S, FaultRig, wait_wall
from test_ros2_rclpy import ros2_python
from test_security import _with_tls_listener

VX = 0.3
SECONDS = 3.0
N_BAD = 4  # tests/ros2_peer.py's BAD


@pytest.mark.realtime
@pytest.mark.parametrize("rmw", ["dds", "zenoh"])
def test_ros2Program_drivesTheBaseAtRealTime_stopsAtTheWatchdog(tmp_path: Path, rmw: str) -> None:
    domain = 40 + free_port() % 150  # a domain of its own: DDS finds every participant on the machine
    edit = f'\n[ros2]\nenabled = true\nrmw = "{rmw}"\ndomain_id = {domain}\n'
    # The zenoh face's ROS machine joins as seed.toml's Wi-Fi is served: mutual TLS only.
    tls = _with_tls_listener(free_port()) if rmw == "zenoh" else (lambda t: t)
    with FaultRig(tmp_path, client=False, edit=lambda t: tls(t) + edit, sim_speed=1.0) as rig:
        cfg = rig.cfg
        assert rig.session is not None
        odom = Series(rig.session, cfg.keys.odom(), M.Odometry.decode)
        st0 = rig.status.wait(lambda xs: bool(xs), UP_TIMEOUT_S, "a Status")[-1]  # type: ignore[attr-defined]
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        argv = [str(ros2_python()), str(ROOT / "tests" / "ros2_peer.py"), "--rmw", rmw, "--vx", str(VX),
                "--seconds", str(SECONDS), "--bad"]
        if rmw == "zenoh":
            files = export_part(cfg, "ros2", tmp_path / "ros2.toml")
            assert '"tls/127.0.0.1:' in files[1].read_text()  # the TLS listener, not the loopback TCP one
            env["ZENOH_SESSION_CONFIG_URI"] = str(files[1])
            keys = {"cmd_key": data_key(domain, "", "cmd_vel", "geometry_msgs/msg/TwistStamped"),
                    **{f"{t}_key": data_key(domain, "", t, ty) for t, ty in (
                        ("odom", "nav_msgs/msg/Odometry"), ("tf", "tf2_msgs/msg/TFMessage"),
                        ("joint_states", "sensor_msgs/msg/JointState"), ("clock", "rosgraph_msgs/msg/Clock"))}}
            (tmp_path / "keys.json").write_text(json.dumps(keys))
            argv += ["--keys", str(tmp_path / "keys.json")]
        peer = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=240)
        assert peer.returncode == 0, peer.stderr[-3000:]
        heard = json.loads(peer.stdout.strip().splitlines()[-1])
        assert heard["matched"] >= 1 and heard["sent"] >= 40
        # The master's view, in sim time: when the last cmd_vel reached it (a Status after the
        # watchdog has lapsed: its cmd_age counts from that arrival), and its setpoints.
        wd_ms = cfg.timeouts.cmd_watchdog_ms
        st = rig.status.wait(lambda xs: xs[-1].cmd_age_ms > wd_ms + 1000, 60,  # type: ignore[attr-defined]
                             "a Status well after the watchdog")[-1]
        t_last = st.stamp_ns - round(st.cmd_age_ms * 1e6)
        period = 1_000_000_000 // cfg.rates.control_hz
        sps: list[M.WheelSetpoint] = rig.setpoints[0].snapshot()  # type: ignore[assignment]
        moving = [sp for sp in sps if sp.omega != 0.0]
        assert moving, "the base never moved"
        t_first = moving[0].stamp_ns - period  # the first cmd_vel arrived within the period before
        steady = abs(moving[len(moving) // 2].omega)
        # Bad cmd_vel (NaN, inf, beyond f32) sent first: dropped and counted, never acted on
        # (the base was at rest until the good ones).
        if rmw == "dds":
            assert f"({N_BAD} dropped so far)" in rig.log("ros2-node")
        else:
            assert st.rx_rejected >= st0.rx_rejected + N_BAD  # type: ignore[union-attr]
        # Distance: the truth over the time the master acted on cmd_vel, against VX × that time
        # (less the start's ramp at max_accel, 2.5 % of it here).
        truth: list[M.Odometry] = rig.truth.snapshot()  # type: ignore[assignment]
        a = min(truth, key=lambda o: abs(o.stamp_ns - t_first))
        b = min(truth, key=lambda o: abs(o.stamp_ns - t_last))
        dist = math.hypot(b.x - a.x, b.y - a.y)
        want = VX * (t_last - t_first) / 1e9
        assert want > 0.8 * VX * SECONDS and dist == pytest.approx(want, rel=0.05), (dist, want)
        # The stop: full speed until the watchdog, deceleration from the first step after it.
        within = [sp for sp in sps if t_last < sp.stamp_ns <= t_last + wd_ms * MS]
        assert within and all(abs(abs(sp.omega) - steady) < 1e-3 * steady for sp in within), "slowed before the watchdog"
        first_slow = next(sp for sp in sps if sp.stamp_ns > t_last and abs(sp.omega) < steady - 1e-3 * steady)
        assert t_last + wd_ms * MS < first_slow.stamp_ns <= t_last + wd_ms * MS + period
        rest_by = first_slow.stamp_ns + int(VX / cfg.limits.max_accel * 1e9) + 2 * period
        assert all(sp.omega == 0.0 for sp in sps if sp.stamp_ns >= rest_by) and sps[-1].stamp_ns >= rest_by
        # What the program heard, decoded by rclpy: omnirt's odometry at the same stamps (sim time),
        # tf odom -> base_link, the wheels' joints, and /clock at 100 Hz of sim time.
        ours = {o.stamp_ns: o for o in odom.snapshot()}  # type: ignore[attr-defined]
        both = [h for h in heard["odom"] if h["stamp"] in ours]
        assert len(both) > 0.5 * len(heard["odom"]) > 50, (len(both), len(heard["odom"]))
        for h in both:
            o = ours[h["stamp"]]
            assert (h["x"], h["y"]) == (o.x, o.y) and h["frame"] == "odom" and h["child"] == "base_link"
            assert 2 * math.atan2(h["qz"], h["qw"]) == pytest.approx(math.remainder(o.theta, math.tau), abs=1e-9)
            assert h["vx"] == pytest.approx(o.vx, abs=1e-6)
        assert max(h["x"] for h in heard["odom"]) > 0.8 * want
        assert heard["tf"] and all(t[0]["parent"] == "odom" and t[0]["child"] == "base_link" for t in heard["tf"])
        names = [w.name for w in cfg.wheels]
        assert heard["joint_states"] and all(j["name"] == names for j in heard["joint_states"])
        assert any(all(abs(v) > 0.5 * steady for v in j["velocity"]) for j in heard["joint_states"])
        ck = heard["clock"]
        assert len(ck) > 100 and all(b > a for a, b in zip(ck, ck[1:]))
        assert all((b - a) % (10 * MS) == 0 for a, b in zip(ck, ck[1:]))  # on the 100 Hz grid of sim time
        assert truth[0].stamp_ns <= ck[0] and ck[-1] <= truth[-1].stamp_ns + 1000 * MS


@pytest.mark.realtime
def test_ros2Node_cannotPutASetpointOrAConfig_andComesBackAfterAMasterRestart(tmp_path: Path) -> None:
    """The DDS node's credentials reach cmd/twist and nothing else the robot obeys; and the node
    (a service of the robot) picks the robot up again when its master restarts."""
    import zenoh
    from omnirt.zconf import part_config
    domain = 40 + free_port() % 150
    edit = f'\n[ros2]\nenabled = true\nrmw = "dds"\ndomain_id = {domain}\n'
    with FaultRig(tmp_path, client=False, edit=lambda t: t + edit) as rig:
        cfg = rig.cfg
        assert rig.session is not None
        node = zenoh.open(part_config(cfg, "ros2-node", rig.endpoint))
        try:
            heard = Series(rig.session, cfg.keys.wheel_setpoint("1"), lambda b: b)
            conf = Series(rig.session, cfg.keys.wheel_config("1"), lambda b: b)
            test = Series(rig.session, cfg.keys.wheel_test("1"), lambda b: b)
            twists = Series(rig.session, cfg.keys.cmd_twist(), lambda b: b)
            # What it may put, the control that its puts arrive: put until this session hears it
            # (a put before the router knows of the new subscriber goes nowhere).
            for _ in range(150):  # 30 s at most
                node.put(cfg.keys.cmd_twist(), b"from ros2-node")
                try:
                    twists.wait(lambda xs: b"from ros2-node" in xs, 0.2, "the node's cmd/twist")  # type: ignore[attr-defined]
                    break
                except AssertionError:
                    continue
            else:
                raise AssertionError("the node's cmd/twist never arrived in 30 s")
            node.put(cfg.keys.wheel_setpoint("1"), b"from ros2-node")
            node.put(cfg.keys.wheel_config("1"), b"from ros2-node")
            node.put(cfg.keys.wheel_test("1"), b"from ros2-node")
            wait_wall(lambda: len(heard.snapshot()) >= 20, 30, "20 more setpoints")  # type: ignore[attr-defined]
            assert b"from ros2-node" not in heard.snapshot() + conf.snapshot() + test.snapshot()  # type: ignore[attr-defined]
        finally:
            node.close()  # type: ignore[no-untyped-call]
        # The node's own session: after a master restart it sees the odometry again (its log says
        # nothing of it: the Zenoh session reconnects by itself), and a rclpy program hears it.
        rig.dep.restart("master", wait_healthy_s=UP_TIMEOUT_S)  # type: ignore[union-attr]
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        peer = subprocess.run([str(ros2_python()), str(ROOT / "tests" / "ros2_peer.py"), "--rmw", "dds",
                               "--seconds", "1"], env=env, capture_output=True, text=True, timeout=240)
        assert peer.returncode == 0, peer.stderr[-3000:]
        heard_after = json.loads(peer.stdout.strip().splitlines()[-1])
        assert heard_after["matched"] >= 1 and len(heard_after["odom"]) > 10
