"""bench/run: the whole benchmark suite in one run, printed as one Markdown table.

Every comparison is against a baseline measured in the same run, on the same machine:
  1. echo round trip over a Python router session: C zw-echo vs a zenoh-python echo (18-byte,
     WheelSetpoint-sized payloads), p50/p99/p99.9, and the real slave's setpoint -> state path
     (WheelSetpoint put -> first WheelState whose setpoint_seq echoes it; the slave reports at
     100 Hz, so this includes up to one report period);
  2. master loop period/jitter at 100 Hz and 1 kHz, realtime (monotonic), telemetry on, four real
     C slaves on the realtime sim (Status.loop_period_us / loop_jitter_us);
  3. lockstep real-time factor, sim + four C slaves, without and with the master participant, for
     each placement of the sim's traffic, and the CPU per tick of each process;
  4. firmware flash/RAM per board file (slave_c/firmware/build-firmware), the QEMU image's
     session open time after reset, setpoint → applied in QEMU (round trip), and instructions per
     control step (bench/slave_step, callgrind);
  5. CPU use of master, one slave and sim at the default rates (realtime, /proc utime+stime);
  6. the serial link (bench/_serial.py): echo over a pty vs TCP through the serial router, and
     the line's load for four wheels at 100 Hz and 50 Hz against 115200 and 921600 baud;
  7. the monitor on the robot standing still: CPU and memory of --serve against --save, the time
     to end after SIGINT, and a --save's peak size on disk against its final size.
Options: --quick (shorter runs; writes no results file), --skip-firmware, --skip-step, --only STEP,
--results FILE, --no-write. The table goes to stdout and into docs/benchmarks.md (bench/_results.py).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "bench"), str(ROOT / "tests")]

import zenoh  # noqa: E402

import _results  # noqa: E402
import _serial  # noqa: E402
from _ros2 import ros2_faces  # noqa: E402
from _firmware import firmware, qemu_session_open, qemu_setpoint_latency, slave_step  # noqa: E402
from _results import row  # noqa: E402
import _zenoh_rtt as rtt  # noqa: E402
from _cpus import cpu_s as _cpu_s, set_affinity  # noqa: E402
from omnirt import deploy  # noqa: E402
from omnirt import messages as M  # noqa: E402
from omnirt.config import load_robot  # noqa: E402
from omnirt.keys import Keys  # noqa: E402
from omnirt.zconf import client_config, part_config, router_config  # noqa: E402
from rig import throwaway_keys  # noqa: E402

BUILD = Path(os.environ.get("OMNIRT_BUILD", ROOT / "build"))
SEED = ROOT / "deploy" / "robots" / "seed-sim.toml"
def pcts(xs: list[float]) -> tuple[float, float, float]:
    return rtt.pct(xs, 0.5), rtt.pct(xs, 0.99), rtt.pct(xs, 0.999)


def fmt3(p: tuple[float, float, float]) -> str:
    return f"{p[0]:.0f} / {p[1]:.0f} / {p[2]:.0f} µs"


def robot(tmp: Path, port: int, clock: str = "lockstep", control_hz: int = 100) -> Path:
    text = (SEED.read_text().replace("tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{port}")
            .replace('clock = "lockstep"', f'clock = "{clock}"', 1)
            .replace("control_hz = 100", f"control_hz = {control_hz}", 1))
    p = tmp / f"seed-{clock}-{control_hz}.toml"
    p.write_text(text)
    return p


# -- 1. latency ------------------------------------------------------------------------------------

def echo_latency(n: int) -> None:
    port = rtt.free_port()
    ep = f"tcp/127.0.0.1:{port}"
    s = rtt.router(port)
    procs = []
    try:
        c = rtt.spawn([str(BUILD / "zw-echo"), "-e", ep, "--in", "bench/c/ping", "--out", "bench/c/pong"])
        p = rtt.spawn([sys.executable, "-c", rtt.PY_ECHO, ep, "bench/py/ping", "bench/py/pong"])
        procs += [c, p]
        rc = rtt.ping_pong(s, "bench/c/ping", "bench/c/pong", n, M.WheelSetpoint.SIZE)
        rp = rtt.ping_pong(s, "bench/py/ping", "bench/py/pong", n, M.WheelSetpoint.SIZE)
    finally:
        for pr in procs:
            rtt.stop(pr)
        s.close()
    pc, pp = pcts(rc), pcts(rp)
    row("echo RTT, Python router session ↔ C zw-echo (p50 / p99 / p99.9)", fmt3(pc),
        f"× {pc[0] / pp[0]:.2f} / {pc[1] / pp[1]:.2f} / {pc[2] / pp[2]:.2f} of zenoh-python")
    row("echo RTT, Python router session ↔ zenoh-python client echo (baseline)", fmt3(pp), "1")


def session_open(tmp: Path, n: int) -> None:
    """Session open time (connect → session up) against a Python router without and with usrpwd
    sign-in, for the C client (zw-pub --opens) and zenoh-python, and zenoh-python over the
    robot's mutual-TLS listener (with sign-in too); interleaved, so all see the same machine.
    The signed-in routers also run default-deny access control (the robot's)."""
    from omnirt.config import load_robot
    from omnirt.deploy._tls import client_identity, make_tls
    from omnirt.keystore import tls_files
    from omnirt.security import Credentials, TlsIdentity
    pw = "b" * 32
    users = tmp / "bench-users.txt"
    users.write_text(f"bench:{pw}\n")
    users.chmod(0o600)
    (tmp / "bench.pw").write_text(pw + "\n")
    (tmp / "bench.pw").chmod(0o600)
    acl = {"enabled": True, "default_permission": "deny", "rules": [], "subjects": [], "policies": []}
    cfg = load_robot(SEED)
    make_tls(cfg, tmp)
    f = tls_files(tmp)
    tls = {"root_ca_certificate": str(f.ca), "listen_certificate": str(f.router),
           "listen_private_key": str(f.router_key), "enable_mtls": True}
    tls_creds = Credentials("bench", pw, TlsIdentity(*client_identity(cfg, tmp, "teleop")))
    plain_ep, auth_ep = f"tcp/127.0.0.1:{rtt.free_port()}", f"tcp/127.0.0.1:{rtt.free_port()}"
    tls_ep = f"tls/127.0.0.1:{rtt.free_port()}"
    times: dict[tuple[str, bool], list[float]] = {(c, a): [] for c in ("zw", "py") for a in (False, True)}
    times[("tls", True)] = []
    with zenoh.open(router_config([plain_ep])), \
            zenoh.open(router_config([auth_ep], users_file=str(users), acl=acl)), \
            zenoh.open(router_config([tls_ep], users_file=str(users), acl=acl, tls=tls)):
        for _ in range(5):
            for auth in (False, True):
                ep = auth_ep if auth else plain_ep
                argv = [str(BUILD / "zw-pub"), "-e", ep, "--opens", str(max(1, n // 5))]
                if auth:
                    argv += ["--user", "bench", "--password-file", str(tmp / "bench.pw")]
                out = subprocess.run(argv, capture_output=True, text=True, check=True).stdout
                times[("zw", auth)] += [int(x) / 1000 for x in out.split()]
                creds = Credentials("bench", pw) if auth else None
                for _ in range(max(1, n // 25)):
                    t0 = time.perf_counter()
                    zenoh.open(client_config(ep, 5.0, creds)).close()  # type: ignore[no-untyped-call]
                    times[("py", auth)].append((time.perf_counter() - t0) * 1e3)
            for _ in range(max(1, n // 25)):
                t0 = time.perf_counter()
                zenoh.open(client_config(tls_ep, 5.0, tls_creds)).close()  # type: ignore[no-untyped-call]
                times[("tls", True)].append((time.perf_counter() - t0) * 1e3)
    for client, label in (("zw", "C zw"), ("py", "zenoh-python")):
        plain, auth = statistics.median(times[(client, False)]), statistics.median(times[(client, True)])
        row(f"session open, {label}: without / with usrpwd sign-in (median ms)",
            f"{plain:.2f} / {auth:.2f}", f"{auth / plain:.2f}")
    plain, over_tls = statistics.median(times[("py", False)]), statistics.median(times[("tls", True)])
    row("session open, zenoh-python over the mutual-TLS listener with sign-in (median ms; ratio to plain TCP)",
        f"{over_tls:.2f}", f"{over_tls / plain:.2f}")


def ros_face_cost(n: int) -> None:
    """The master's ROS 2 face per control step (CPython): odom + tf + joint_states serialised
    with rosbags and put with rmw_zenoh's attachment, every step (odom_hz = joint_states_hz =
    control_hz, the most it does), against the step's own omnirt odom put (baseline)."""
    import dataclasses
    from omnirt.config import load_robot
    from omnirt.ros2 import RosFace
    cfg = load_robot(SEED)
    cfg = dataclasses.replace(cfg, ros2=dataclasses.replace(cfg.ros2, enabled=True, odom_hz=100.0,
                                                            joint_states_hz=100.0))
    ep = f"tcp/127.0.0.1:{rtt.free_port()}"
    with zenoh.open(router_config([ep])) as s:
        face = RosFace(s, cfg, lambda *_: None, lambda *_: None)
        pub = s.declare_publisher(cfg.keys.odom())
        odom = M.Odometry(seq=1, stamp_ns=0, x=1.0, y=2.0, theta=0.5, vx=0.3, vy=0.0, omega=0.1)
        joints = [(1.0, 2.0)] * len(cfg.wheels)
        ros: list[float] = []
        base: list[float] = []
        for k in range(n):
            now = (k + 1) * 10_000_000
            t0 = time.perf_counter_ns()
            pub.put(odom.encode())
            t1 = time.perf_counter_ns()
            face.publish(now, now, odom, joints)
            t2 = time.perf_counter_ns()
            base.append((t1 - t0) / 1e3)
            ros.append((t2 - t1) / 1e3)
        face.close()
    p_ros, p_base = statistics.median(ros), statistics.median(base)
    row("master's ROS 2 face per control step: odom + tf + joint_states (rosbags CDR, attachment), median",
        f"{p_ros:.0f} µs; {p_ros * 100 / 1e4:.1f} % of a core at 100 Hz",
        f"× {p_ros / p_base:.1f} of the step's omnirt odom put ({p_base:.0f} µs)")


def slave_setpoint_to_state(seconds: float) -> None:
    """The real C slave (realtime): WheelSetpoint put -> WheelState echoing its seq."""
    port = rtt.free_port()
    ep = f"tcp/127.0.0.1:{port}"
    s = zenoh.open(router_config([ep]))
    slave = rtt.spawn([str(BUILD / "omnirt-slave"), "--robot", "bench", "--wheel", "1", "--connect", ep,
                       "--hal", "sim", "--clock", "realtime"])
    sent: dict[int, float] = {}
    lat: list[float] = []
    got = threading.Event()
    lock = threading.Lock()

    def on_state(smp: Any) -> None:
        st = M.WheelState.decode(smp.payload.to_bytes())
        t = time.perf_counter()
        with lock:
            t0 = sent.pop(st.setpoint_seq, None)
            for k in [k for k in sent if k < st.setpoint_seq]:
                sent.pop(k)
        if t0 is not None:
            lat.append((t - t0) * 1e6)
        got.set()

    try:
        keys = Keys("omni", "bench")
        s.declare_subscriber(keys.wheel_state(1), on_state)
        enc = s.declare_publisher(keys.sim_encoder(1))
        sp = s.declare_publisher(keys.wheel_setpoint(1), express=True)
        deadline = time.monotonic() + 15
        while not got.wait(0.05):  # the slave steps (and reports) once it has an encoder count
            enc.put(M.SimEncoder(1, 0, 0, 0, 0).encode())
            if time.monotonic() > deadline:
                raise SystemExit("bench/run: no WheelState from the slave")
        seq = 0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            seq += 1
            with lock:
                sent[seq] = time.perf_counter()
            sp.put(M.WheelSetpoint(seq=seq, stamp_ns=time.monotonic_ns(), omega=0.0, flags=0).encode())
            time.sleep(0.0037)  # not locked to the 10 ms report phase (pacing only)
    finally:
        rtt.stop(slave)
        s.close()
    p = pcts(lat)
    row("real slave: WheelSetpoint put → WheelState echoing its seq (100 Hz reports)", fmt3(p),
        f"(report period 10 000 µs; {len(lat)} samples)")


# -- 2/5. realtime deployment: master jitter and CPU ----------------------------------------------

def _children() -> dict[int, str]:
    """This process's children that make up a rig, by role: sim, master, slaves (all four)."""
    me = os.getpid()
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            raw = Path(f"/proc/{d}/stat").read_text()
            argv = Path(f"/proc/{d}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if int(raw[raw.rindex(")") + 2:].split()[1]) != me:
            continue
        words = [a.decode(errors="replace") for a in argv]
        if any(w.endswith("omnirt-slave") for w in words):
            out[int(d)] = "slaves"
        elif "omnisim" in words or "sim" in words:
            out[int(d)] = "sim"
        elif "master" in words:
            out[int(d)] = "master"
    return out


def _tree_cpu(pid: int) -> float:
    """utime+stime of a process and its threads (the /proc stat of the process covers threads)."""
    try:
        return _cpu_s(pid)
    except (FileNotFoundError, ProcessLookupError):
        return 0.0


def realtime_run(tmp: Path, control_hz: int, seconds: float, cpu: bool) -> None:
    port = rtt.free_port()
    cfg = robot(tmp, port, clock="realtime", control_hz=control_hz)
    run_dir = tmp / f"rt-{control_hz}"
    with deploy.up(cfg, sim=True, run_dir=run_dir, wait_healthy_s=60) as dep:
        st = dep.state
        pids = {p.name: p.pid for p in st.processes}
        statuses: list[M.Status] = []
        with zenoh.open(part_config(load_robot(cfg), "drive", f"tcp/127.0.0.1:{port}")) as s:
            keys = load_robot(cfg).keys
            s.declare_subscriber(keys.status(), lambda smp: statuses.append(M.Status.decode(smp.payload.to_bytes())))
            pub = s.declare_publisher(keys.cmd_twist())
            c0 = {n: _tree_cpu(p) for n, p in pids.items()}
            t0 = time.monotonic()
            n0 = len(statuses)
            while time.monotonic() - t0 < seconds:  # telemetry on, the robot driving
                pub.put(M.Twist(stamp_ns=time.monotonic_ns(), vx=0.3, omega=0.5).encode())
                time.sleep(0.05)
            wall = time.monotonic() - t0
            c1 = {n: _tree_cpu(p) for n, p in pids.items()}
        xs = statuses[n0 + 1:]
    per = [x.loop_period_us for x in xs]
    jit = [x.loop_jitter_us for x in xs]
    nominal = 1e6 / control_hz
    row(f"master loop at {control_hz} Hz, realtime, 4 C slaves + sim, telemetry on: mean period; "
        "worst jitter per 100 ms (median / max)",
        f"{statistics.fmean(per):.1f} µs; {statistics.median(jit):.0f} / {max(jit):.0f} µs",
        f"nominal {nominal:.0f} µs; overruns {xs[-1].loop_overruns if xs else '?'}")
    if cpu:
        for name in ("master", "slave-1", "sim"):
            row(f"CPU use of {name}, realtime defaults (100 Hz control, 1 kHz PID/sim, robot driving)",
                f"{(c1[name] - c0[name]) / wall * 100:.1f} % of one core",
                f"over {wall:.0f} s wall")


# -- 3. lockstep real-time factor ---------------------------------------------------------------

def lockstep_rtf(tmp: Path, seconds: float) -> None:
    """Lockstep flat out: sim + four C slaves with no master (the test's Python router), then with
    the master participating, for each placement of the sim's encoder and drive traffic: through
    the master's router (as before the sim hosted its own), the sim's own router, and the slaves
    joined to the sim's lane itself (what up --sim does), spread and on one CPU; and where each
    configuration's CPU goes, per tick and per process."""
    from rig import Rig, free_port, robot_copy
    results: dict[tuple[bool, str, bool], float] = {}
    costs: dict[tuple[bool, str, bool], tuple[dict[str, float], float]] = {}
    cpus = os.sched_getaffinity(0)
    configs = [(False, "robot", False), (False, "lane", False)] + \
        [(True, where, one) for where in ("robot", "router", "lane-tcp", "lane") for one in (False, True)]
    for with_master, where, one_cpu in configs:
        work = tmp / f"ls-{with_master}-{where}-{one_cpu}"
        work.mkdir()
        if one_cpu:
            set_affinity({max(cpus)})
        try:
            lane: bool | str = (f"tcp/127.0.0.1:{free_port()}" if where == "lane-tcp" else
                                "unixsock-stream/" + str(work / "lane.sock") if where == "lane" and not with_master else
                                where == "lane")
            with Rig(robot_copy(work), work, with_master=with_master, sim_router=where != "robot",
                     sim_lane=lane) as rig:
                clock = rig.clock
                clock.wait_until(100_000_000, timeout=60)
                dep = rig._deployment
                kids = ({p.pid: "slaves" if p.kind == "slave" else p.kind for p in dep.state.processes}  # type: ignore[attr-defined]
                        if dep is not None else _children())
                c0 = {pid: _tree_cpu(pid) for pid in kids}
                me0 = _tree_cpu(os.getpid())
                t0, s0 = time.monotonic(), clock.now
                while time.monotonic() - t0 < seconds:
                    time.sleep(0.1)
                wall, sim_ns = time.monotonic() - t0, clock.now - s0
                results[with_master, where, one_cpu] = sim_ns / 1e9 / wall
                ticks = sim_ns / (rig.cfg.rates.sim_dt_ms * 1e6)
                per: dict[str, float] = {"observer": (_tree_cpu(os.getpid()) - me0) / ticks * 1e6}
                for pid, role in kids.items():
                    per[role] = per.get(role, 0.0) + (_tree_cpu(pid) - c0[pid]) / ticks * 1e6
                costs[with_master, where, one_cpu] = (per, wall / ticks * 1e6)
        finally:
            set_affinity(cpus)
    base = results[False, "robot", False]
    labels = {"robot": "sim traffic through the master's router", "router": "the sim's own router",
              "lane-tcp": "slaves on the sim's lane over TCP",
              "lane": "slaves on the sim's lane over a Unix socket (up --sim)"}
    row("lockstep real-time factor, sim + 4 C slaves (Python test router, no master)",
        f"{base:.2f}× real time", "baseline")
    r = results[False, "lane", False]
    row("lockstep real-time factor, sim + 4 C slaves on the sim's lane, Unix socket (no master)", f"{r:.2f}× real time",
        f"× {r / base:.2f}")
    for where, label in labels.items():
        for one_cpu in (False, True):
            r = results[True, where, one_cpu]
            place = "every process on one CPU" if one_cpu else "spread"
            row(f"lockstep real-time factor, + master participant, {label}, {place}",
                f"{r:.2f}× real time", f"× {r / base:.2f} of no master")
    # Where a tick's time goes: CPU per tick of each process (all its threads), against the wall
    # time per tick. Less CPU than wall time on one CPU means the chain waits (wake-ups, timers).
    for (with_master, where, one_cpu), (per, wall_us) in costs.items():
        what = labels[where] if with_master else ("Python test router" if where == "robot" else "slaves on the sim's lane, Unix socket")
        label = f"{'master' if with_master else 'no master'}, {what}, {'one CPU' if one_cpu else 'spread'}"
        parts = ", ".join(f"{role} {us:.0f}" for role, us in sorted(per.items(), key=lambda x: -x[1]))
        row(f"lockstep CPU per tick (µs), {label}", f"{parts}; total {sum(per.values()):.0f} in {wall_us:.0f} of wall",
            "")


def characterize_fit(tmp: Path) -> None:
    """``omnirt-deploy characterize --sim --lifted --dry-run`` on the seed robot: each fitted
    constant against the simulator's analytical one (tests/test_characterize.py derives them),
    and the command's wall time per wheel (up, the run, down)."""
    from omnirt.deploy._keys import make_keys
    from test_characterize import analytical
    port = rtt.free_port()
    cfg_path = robot(tmp, port)
    cfg = load_robot(cfg_path)
    make_keys(cfg)
    env = {**os.environ, "OMNIRT_RUN_DIR": str(tmp / "run-characterize")}
    t0 = time.monotonic()
    r = subprocess.run([str(ROOT / "deploy" / "omnirt-deploy"), "characterize", "--robot", str(cfg_path), "--sim",
                        "--lifted", "--dry-run"], capture_output=True, text=True, env=env, check=False)
    wall = time.monotonic() - t0
    truth = analytical(cfg)
    fits = [ln.split() for ln in r.stdout.splitlines() if ln[:1].isdigit() and "refused" not in ln]
    if r.returncode != 0 or len(fits) != len(cfg.wheels):
        row("characterize, seed robot lifted (sim)", f"failed (exit {r.returncode}): {(r.stdout + r.stderr)[-200:]}")
        return
    errs = [[abs(float(f[i]) / want - 1) for f in fits] for i, want in ((2, truth[0]), (3, truth[1]), (4, truth[2]))]
    row("characterize, seed robot lifted (sim): fitted vs analytical kS / kV / kA, worst wheel",
        " / ".join(f"{max(e) * 100:.1f} %" for e in errs), "(bounds 10 / 3 / 10 %)")
    row("characterize: wall time per wheel (all wheels at once: up, the ramps and steps, down)",
        f"{wall / len(cfg.wheels):.1f} s", f"{wall:.0f} s for {len(cfg.wheels)} wheels, flat out")


def characterize_qemu(tmp: Path, runs: int) -> None:
    """``omnirt-deploy characterize --sim --qemu --lifted --wheel 1``: the seed robot's own firmware
    in QEMU (50 Hz reports over the emulated UART, its 200 Hz wheel loop), ``runs`` times: each
    fitted constant against the simulator's analytical one, or the refusal."""
    from test_characterize import analytical
    seed = ROOT / "deploy" / "robots" / "seed.toml"
    truth = analytical(load_robot(seed))
    got: list[str] = []
    fitted = 0
    t0 = time.monotonic()
    for k in range(runs):
        r = subprocess.run([str(ROOT / "deploy" / "omnirt-deploy"), "characterize", "--robot", str(seed), "--sim", "--qemu",
                            "--lifted", "--wheel", "1", "--run-dir", str(tmp / f"run-qemu-{k}")],
                           capture_output=True, text=True, check=False, timeout=600)
        line = next((ln.split() for ln in r.stdout.splitlines() if ln.startswith("1 ")), None)
        if line is None:
            got.append(f"failed (exit {r.returncode})")
        elif line[2] == "refused:":
            got.append("refused (" + " ".join(line[3:])[:60] + "…)")
        else:
            fitted += 1
            got.append(" / ".join(f"{(float(line[i]) / want - 1) * 100:+.1f} %" for i, want in ((2, truth[0]), (3, truth[1]), (4, truth[2]))))
    row(f"characterize on the firmware in QEMU, wheel 1 lifted: kS / kV / kA against analytical, {runs} runs",
        "; ".join(got), f"{fitted} of {runs} fitted; {(time.monotonic() - t0) / runs:.0f} s a run")


def idle_cost(tmp: Path, seconds: float) -> None:
    """The simulated robot standing still at real time (up --sim, --speed 1): CPU of the master
    and of the sim, with the sim's traffic through the master's router, on the sim's own router,
    and with the slaves on the sim's lane (what up --sim does now)."""
    from omnirt import deploy
    from rig import robot_copy
    got = {}
    for where in ("robot", "router", "lane"):
        work = tmp / f"idle-{where}"
        work.mkdir()
        dep = deploy.up(robot_copy(work), sim=True, run_dir=work / "run", sim_speed=1.0,
                        sim_router=where != "robot", sim_lane=where == "lane")
        try:
            pids = {p.name: p.pid for p in dep.state.processes}
            time.sleep(1.0)  # past start-up: config pushes, first sessions
            a = {n: _cpu_s(p) for n, p in pids.items()}
            t0 = time.monotonic()
            time.sleep(seconds)  # sampling window of a CPU meter, not a wait for an event
            dt = time.monotonic() - t0
            b = {n: _cpu_s(p) for n, p in pids.items()}
            got[where] = {n: 100 * (b[n] - a[n]) / dt for n in pids}
        finally:
            dep.down()
    for where, label in (("robot", "sim traffic through the master's router (before)"),
                         ("router", "the sim's own router"), ("lane", "slaves on the sim's lane (up --sim)")):
        c = got[where]
        slaves = sum(v for n, v in c.items() if n.startswith(("slave", "board")))
        base = got["robot"]
        ratio = ("baseline" if where == "robot" else
                 f"master × {c['master'] / base['master']:.2f}, all × "
                 f"{sum(c.values()) / sum(base.values()):.2f}")
        row(f"standing still at 1× (up --sim): CPU of master / sim / all slaves, {label}",
            f"{c['master']:.0f} % / {c['sim']:.0f} % / {slaves:.0f} %", ratio)


def _rss_peak_mb(pid: int) -> float:
    """The process's peak resident set (VmHWM) so far, MB."""
    for ln in Path(f"/proc/{pid}/status").read_text().splitlines():
        if ln.startswith("VmHWM:"):
            return int(ln.split()[1]) / 1024
    return float("nan")


def monitor_at_rest(tmp: Path, seconds: float, save_seconds: float) -> None:
    """omnirt monitor on the simulated robot standing still at 1x (up --sim): CPU and peak RSS of
    --serve (the gRPC server and web viewer, no browser attached) against --save alone in the
    same run; how long each takes to end after SIGINT; and a --save's peak size on disk during
    the run against its final size and against what `rerun rrd compact` makes of it."""
    from rig import robot_copy
    work = tmp / "monitor-rest"
    work.mkdir()
    cfg = robot_copy(work)
    dep = deploy.up(cfg, sim=True, run_dir=work / "run", sim_speed=1.0)
    env = dict(os.environ, NO_COLOR="1")
    omnirt = [sys.executable, "-m", "omnirt.cli", "monitor", str(cfg)]
    got: dict[str, dict[str, float]] = {}
    try:
        for mode, extra, length in (
                ("save", ["--save", str(work / "save.rrd")], seconds),
                ("serve", ["--serve", "--grpc-port", str(_free_port()), "--web-port", str(_free_port())], seconds),
                ("disk", ["--save", str(work / "disk.rrd")], save_seconds)):
            p = subprocess.Popen([*omnirt, *extra], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                 env=env, cwd=ROOT)
            try:
                time.sleep(3.0)  # past start-up: session, viewer, first blueprint
                a, t0 = _cpu_s(p.pid), time.monotonic()
                peak_disk = 0
                f = work / "disk.rrd"
                while time.monotonic() - t0 < length:  # a sampling window, not a wait for an event
                    time.sleep(0.25)
                    if mode == "disk" and f.exists():
                        peak_disk = max(peak_disk, f.stat().st_size)
                dt = time.monotonic() - t0
                cpu = 100 * (_cpu_s(p.pid) - a) / dt
                rss = _rss_peak_mb(p.pid)
                t_int = time.monotonic()
                p.send_signal(signal.SIGINT)
                p.wait(30)
                got[mode] = {"cpu": cpu, "rss": rss, "stop": time.monotonic() - t_int,
                             "peak": float(peak_disk), "final": float(f.stat().st_size) if f.exists() else 0.0}
            finally:
                if p.poll() is None:
                    p.kill()
                    p.wait()
    finally:
        dep.down()
    compact, readable = "", {}
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent))
    if rerun:
        for mode, f in (("save", work / "save.rrd"), ("disk", work / "disk.rrd")):
            v = subprocess.run([rerun, "rrd", "verify", str(f)], capture_output=True, text=True, env=env, check=False)
            readable[mode] = "readable" if v.returncode == 0 else "NOT readable"
        out = work / "disk-optimized.rrd"
        r = subprocess.run([rerun, "rrd", "optimize", str(work / "disk.rrd"), "-o", str(out)], capture_output=True,
                           text=True, env=env, check=False)
        if r.returncode == 0 and out.exists():
            compact = f"; `rerun rrd optimize` makes it {out.stat().st_size / 1e3:.0f} KB"
    sv, se, dk = got["save"], got["serve"], got["disk"]
    row(f"monitor, robot standing still at 1x (up --sim), {seconds:.0f} s: CPU / peak RSS of --serve "
        "(no browser attached) vs --save alone", f"{se['cpu']:.1f} % / {se['rss']:.0f} MB",
        f"--save: {sv['cpu']:.1f} % / {sv['rss']:.0f} MB")
    row("monitor: end after SIGINT, --serve / --save", f"{se['stop']:.2f} s / {sv['stop']:.2f} s",
        f"the saved files: {readable.get('save', '?')}, {readable.get('disk', '?')} (`rerun rrd verify`)")
    row(f"monitor --save for {save_seconds:.0f} s at rest: peak size on disk during the run vs final file",
        f"{dk['peak'] / 1e3:.0f} KB peak, {dk['final'] / 1e3:.0f} KB final",
        f"peak / final × {dk['peak'] / dk['final']:.2f}{compact}" if dk["final"] else "")


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# -- the table ------------------------------------------------------------------------------------

def main() -> int:
    throwaway_keys()
    ap = argparse.ArgumentParser(prog="bench/run", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="shorter runs (a smoke test of the suite)")
    ap.add_argument("--skip-firmware", action="store_true")
    ap.add_argument("--skip-step", action="store_true")
    ap.add_argument("--only", metavar="NAME", help="run only the step NAME (as printed: 'lockstep RTF', ...); "
                    "the results file keeps the other steps' rows")
    ap.add_argument("--results", type=Path, default=_results.RESULTS, metavar="FILE",
                    help="the results file this run's rows go into (default docs/benchmarks.md; --quick writes none)")
    ap.add_argument("--no-write", action="store_true", help="print the table, write no file")
    argv = sys.argv[1:]
    args = ap.parse_args(argv)
    q = args.quick
    t0 = time.monotonic()
    steps: list[tuple[str, Callable[[], None]]] = []
    with tempfile.TemporaryDirectory(prefix="omnirt-bench-") as d:
        tmp = Path(d)
        steps = [
            ("echo latency", lambda: echo_latency(500 if q else 5000)),
            ("slave setpoint->state", lambda: slave_setpoint_to_state(2 if q else 10)),
            ("session open", lambda: session_open(tmp, 50 if q else 250)),
            ("ROS 2 face", lambda: ros_face_cost(300 if q else 3000)),
            ("ROS 2 faces", lambda: ros2_faces(row, tmp, 12 if q else 80)),
            ("master 100 Hz + CPU", lambda: realtime_run(tmp, 100, 3 if q else 15, cpu=True)),
            ("master 1 kHz", lambda: realtime_run(tmp, 1000, 3 if q else 10, cpu=False)),
            ("lockstep RTF", lambda: lockstep_rtf(tmp, 2 if q else 8)),
            ("idle cost at 1x", lambda: idle_cost(tmp, 3 if q else 10)),
            ("characterize", lambda: characterize_fit(tmp)),
            ("characterize qemu", lambda: characterize_qemu(tmp, 1 if q else 5)),
            ("monitor at rest", lambda: monitor_at_rest(tmp, 15 if q else 120, 15 if q else 60)),
            ("firmware", firmware),
            ("qemu session open", lambda: qemu_session_open(tmp, 2 if q else 5)),
            ("qemu setpoint latency", lambda: qemu_setpoint_latency(tmp, 10 if q else 40)),
            ("serial echo", lambda: _serial.echo_serial_vs_tcp(row, 500 if q else 2500)),
            ("serial line load", lambda: _serial.line_load(row, tmp, 2 if q else 5)),
            ("slave step", slave_step),
        ]
        order = [name for name, _ in steps]  # the file's row order, whatever this run skips
        skip = ({"firmware", "qemu session open", "qemu setpoint latency", "characterize qemu"} if args.skip_firmware else set()) | \
            ({"slave step"} if args.skip_step else set())
        steps = [(name, fn) for name, fn in steps if name not in skip]
        if args.only is not None:
            if args.only not in order:
                print(f"bench/run: --only: no step {args.only!r}; the steps: {', '.join(order)}", file=sys.stderr)
                return 2
            steps = [(name, fn) for name, fn in steps if name == args.only]
        for name, fn in steps:
            print(f"bench/run: {name}...", file=sys.stderr, flush=True)
            _results.begin_step(name)
            fn()
    print(f"Measured {time.strftime('%Y-%m-%d')} on: {_results.machine()}; {time.monotonic() - t0:.0f} s.")
    print()
    print("| step | what | measured | vs baseline (same run) |")
    print("|---|---|---|---|")
    for r in _results.ROWS:
        print(f"| {r.step} | {r.what} | {r.figure} | {r.ratio} |")
    if not args.no_write and (not q or "--results" in " ".join(argv)):
        _results.write(args.results, argv, time.monotonic() - t0, order)
        print(f"\nbench/run: wrote {args.results}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    sys.exit(main())
