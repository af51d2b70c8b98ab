"""cmd_vel → wheel setpoint through each ROS 2 face, and the DDS node's CPU (bench/run "ROS 2 faces").

The simulated robot paced at real time (up --sim --sim-speed 1), once with the master's rmw_zenoh
face and once with omnirt ros2-node on Fast DDS. The ROS side is tests/ros2_peer.py in the ROS 2
environment (rclpy on rmw_fastrtps_cpp; zenoh-python with rclpy's CDR for the zenoh face): it
switches cmd_vel between 0.2 and 0.25 m/s every 250 ms and says when each switch went out
(CLOCK_MONOTONIC, shared by the processes of one machine). The latency is from there to the
first setpoint of wheel 1 this process receives that moves towards the new speed: it includes
the wait for the master's next control step (up to 10 ms at 100 Hz).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import threading
import time
from pathlib import Path
from typing import Callable

import zenoh
from _cpus import cpu_s as _cpu_s

from omnirt import deploy
from omnirt import messages as M
from omnirt.config import load_robot
from omnirt.deploy._keys import export_part
from omnirt.ros2 import data_key
from omnirt.zconf import part_config

ROOT = Path(__file__).resolve().parent.parent
PY = ROOT / ".venv-ros2" / "bin" / "python"


def _pcts(xs: list[float]) -> str:
    q = statistics.quantiles(xs, n=100, method="inclusive")
    return f"{statistics.median(xs):.1f} / {q[98]:.1f} ms"


def _face(tmp: Path, rmw: str, switches: int) -> tuple[list[float], dict[str, float]]:
    from rig import robot_copy
    work = tmp / f"ros2-{rmw}"
    work.mkdir()
    domain = 200 + (os.getpid() % 30)
    edit = f'\n[ros2]\nenabled = true\nrmw = "{rmw}"\ndomain_id = {domain}\nodom_hz = 100.0\njoint_states_hz = 100.0\n'
    cfg_path = robot_copy(work, edit=lambda t: t + edit)
    cfg = load_robot(cfg_path)
    dep = deploy.up(cfg_path, sim=True, run_dir=work / "run", sim_speed=1.0)
    got: list[tuple[int, float]] = []
    lock = threading.Lock()

    def on_sp(sample: zenoh.Sample) -> None:
        t = time.monotonic_ns()
        try:
            sp = M.WheelSetpoint.decode(sample.payload.to_bytes())
        except M.DecodeError:
            return
        with lock:
            got.append((t, abs(sp.omega)))
    try:
        s = zenoh.open(part_config(cfg, "monitor", cfg.zenoh.slave_endpoint()))
        sub = s.declare_subscriber(cfg.keys.wheel_setpoint(1), on_sp)
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        argv = [str(PY), str(ROOT / "tests" / "ros2_peer.py"), "--rmw", rmw, "--bench-switches", str(switches),
                "--listen-after", "0.5"]
        if rmw == "zenoh":
            env["ZENOH_SESSION_CONFIG_URI"] = str(export_part(cfg, "ros2", work / "ros2.toml")[1])
            (work / "keys.json").write_text(json.dumps(
                {"cmd_key": data_key(domain, "", "cmd_vel", "geometry_msgs/msg/TwistStamped")}))
            argv += ["--keys", str(work / "keys.json")]
        pids = {p.name: p.pid for p in dep.state.processes}
        a = {n: _cpu_s(p) for n, p in pids.items() if n in ("master", "ros2-node")}
        t0 = time.monotonic()
        out = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120 + switches)
        dt = time.monotonic() - t0
        cpu = {n: 100 * (_cpu_s(pids[n]) - v) / dt for n, v in a.items()}
        sub.undeclare()  # type: ignore[no-untyped-call]
        s.close()  # type: ignore[no-untyped-call]
    finally:
        dep.down()
    if out.returncode != 0:
        raise RuntimeError(f"ros2_peer.py ({rmw}) failed: {out.stderr[-500:]}")
    sw = json.loads(out.stdout.strip().splitlines()[-1])["switches"]
    lat: list[float] = []
    with lock:
        sps = list(got)
    for (t_sw, v), nxt in zip(sw[1:], [*sw[2:], [None, None]]):  # the first switch starts from rest
        before = [w for t, w in sps if t < t_sw]
        if not before:
            continue
        w0 = before[-1]
        up = v > 0.22
        t_end = nxt[0] if nxt[0] is not None else float("inf")
        moved = next((t for t, w in sps if t_sw <= t < t_end and ((w > w0 + 1e-6) if up else (w < w0 - 1e-6))), None)
        if moved is not None:
            lat.append((moved - t_sw) / 1e6)
    return lat, cpu


def ros2_faces(row: Callable[..., None], tmp: Path, switches: int) -> None:
    if not PY.exists():
        row("ROS 2 faces", f"not run: {PY} is missing (./setup.sh makes .venv-ros2)")
        return
    zl, _ = _face(tmp, "zenoh", switches)
    dl, cpu = _face(tmp, "dds", switches)
    row(f"cmd_vel → wheel-1 setpoint, rmw_zenoh face in the master, 1× sim (p50 / p99, {len(zl)} switches)",
        _pcts(zl), "baseline")
    row(f"cmd_vel → wheel-1 setpoint, omnirt ros2-node on Fast DDS, 1× sim (p50 / p99, {len(dl)} switches)",
        _pcts(dl), f"p50 × {statistics.median(dl) / statistics.median(zl):.2f} of the zenoh face's")
    row("omnirt ros2-node CPU, odom + tf + joint_states at 100 Hz, 1× sim, cmd_vel at 20 Hz",
        f"{cpu['ros2-node']:.1f} % of a core", f"× {cpu['ros2-node'] / cpu['master']:.2f} of the master's ({cpu['master']:.0f} %)")
