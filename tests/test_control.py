"""The master's pure parts: control step, supervision, config messages, paths and tracker."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from omnirt import messages as M
from omnirt.config import load_robot
from omnirt.control import SOURCE_NONE, SOURCE_POLAR, SOURCE_TWIST, ControlCore
from omnirt.kinematics import ChassisSpeeds
from omnirt.master import wheel_config_message
from omnirt.supervisor import Supervisor
from omnirt.trajectory import PathError, Reference, Tracker, builtin_path, csv_path

ROOT = Path(__file__).resolve().parent.parent
CFG = load_robot(ROOT / "deploy" / "robots" / "seed-sim.toml")
MS = 1_000_000
PERIOD = 10 * MS


def run(core: ControlCore, t0: int, steps: int, heading: float = 0.0) -> tuple[int, tuple[float, ...]]:
    t = t0
    wheels: tuple[float, ...] = ()
    for _ in range(steps):
        t += PERIOD
        wheels = core.step(t, heading)
    return t, wheels


def test_step_noCommand_givesZeroWheels() -> None:
    core = ControlCore(CFG)
    _, w = run(core, 0, 5)
    assert w == (0.0, 0.0, 0.0, 0.0)
    assert core.source(50 * MS) == SOURCE_NONE
    assert core.cmd_age_ms(50 * MS) == -1.0


def test_step_forwardTwist_rampsAtAccelLimitThenMatchesInverseMap() -> None:
    core = ControlCore(CFG)
    core.step(0, 0.0)
    core.command_twist(M.Twist(vx=0.5), 0)
    t, w = run(core, 0, 1)
    # one period at max_accel: 2 m/s² × 10 ms = 0.02 m/s
    assert core.output.vx == pytest.approx(CFG.limits.max_accel * 0.01, rel=1e-6)
    for _ in range(30):  # keep the command fresh
        core.command_twist(M.Twist(vx=0.5), t)
        t, w = run(core, t, 1)
    expect = core.geometry.to_wheel_speeds(ChassisSpeeds(0.5, 0.0, 0.0))
    assert w == pytest.approx(expect)
    # Straight ahead on the seed robot: all four wheels turn forward at the same speed.
    assert min(w) == pytest.approx(max(w)) and w[0] > 0


def test_step_commandWatchdog_stopsAfterTimeout() -> None:
    core = ControlCore(CFG)
    core.command_twist(M.Twist(vx=0.5), 0)
    t, _ = run(core, 0, 29)  # 290 ms: still within the 300 ms watchdog
    assert core.source(t) == SOURCE_TWIST and core.output.vx > 0.3
    t, _ = run(core, t, 2)  # 310 ms
    assert core.source(t) == SOURCE_NONE
    assert core.target == ChassisSpeeds()
    t, w = run(core, t, 60)  # decelerates at the limit, then rests
    assert w == pytest.approx((0, 0, 0, 0), abs=1e-12)


def test_step_fieldFrame_rotatesByHeading() -> None:
    core = ControlCore(CFG)
    core.command_twist(M.Twist(frame=M.TWIST_FRAME_FIELD, vx=0.3), 0)
    run(core, 0, 25, heading=math.pi / 2)
    # field +x seen from a robot facing field +y is the body's right (−y)
    assert core.output.vx == pytest.approx(0.0, abs=1e-9)
    assert core.output.vy == pytest.approx(-0.3, rel=1e-6)


def test_step_hugeCommand_neverExceedsWheelLimits() -> None:
    core = ControlCore(CFG)
    t = 0
    for _ in range(200):
        core.command_twist(M.Twist(vx=100.0, vy=-50.0, omega=100.0), t)
        t, w = run(core, t, 1)
        assert max(abs(x) for x in w) <= CFG.wheels[0].max_speed + 1e-9
    # clamped at the door: translation at max_speed keeps its direction
    assert math.atan2(core.target.vy, core.target.vx) == pytest.approx(math.atan2(-50, 100))


def test_requireFreshCommand_ignoresOlderCommands() -> None:
    core = ControlCore(CFG)
    core.command_twist(M.Twist(vx=0.5), 0)
    core.require_fresh_command(5 * MS)
    run(core, 0, 5)
    assert core.output == ChassisSpeeds()
    core.command_twist(M.Twist(vx=0.5), 60 * MS)
    run(core, 60 * MS, 3)
    assert core.output.vx > 0


def test_hold_zeroesAtOnce() -> None:
    core = ControlCore(CFG)
    core.command_twist(M.Twist(vx=0.5), 0)
    t, _ = run(core, 0, 20)
    assert core.step(t + PERIOD, 0.0, hold=True) == (0.0, 0.0, 0.0, 0.0)


def test_polar_seedFullScale_isMaxSpeedForward_and_outOfRangeRefused() -> None:
    core = ControlCore(CFG)
    core.command_polar(M.Polar(theta_deg=90.0, v_d=10000.0, v_theta=0.0, full_scale=10000.0), 0)
    assert core.source(0) == SOURCE_POLAR
    run(core, 0, 10)  # within the command watchdog
    assert core.target.vy == pytest.approx(CFG.limits.max_speed)
    assert core.target.vx == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError):
        core.command_polar(M.Polar(v_d=20000.0, full_scale=10000.0), 0)


def test_wheelConfigMessage_idIsStableAndContentDependent() -> None:
    a = wheel_config_message(CFG, 1)
    assert a.config_id != 0 and a == wheel_config_message(CFG, 1)
    assert wheel_config_message(CFG, 2).config_id != a.config_id
    assert a.counts_per_rev == CFG.wheels[0].counts_per_rev
    assert a.ramp_ms == 200 and a.disable_ms == 500
    assert a.flags & M.CONFIG_WATCHDOG_PID_RAMP == 0  # stage 1 brakes unless the config says ramp
    M.WheelConfig.decode(a.encode())  # valid on the wire
    pid = replace(CFG, timeouts=replace(CFG.timeouts, setpoint_ramp_pid=True))
    b = wheel_config_message(pid, 1)
    assert b.flags & M.CONFIG_WATCHDOG_PID_RAMP and b.config_id != a.config_id


def test_supervisor_lostAfterThreeReportPeriods_thenBack() -> None:
    sup = Supervisor(CFG)
    assert sup.lost_mask() == 0b1111
    for n in range(1, 5):
        sup.on_state(M.WheelState(wheel=n), 0)
    assert sorted(sup.check(0)) == [(1, "up"), (2, "up"), (3, "up"), (4, "up")]
    assert sup.lost_mask() == 0
    for n in (1, 2, 4):
        sup.on_state(M.WheelState(wheel=n), 30 * MS)
    assert sup.check(30 * MS) == []  # 3 periods of 10 ms: not yet
    assert sup.check(31 * MS) == [(3, "lost")]
    assert sup.lost_mask() == 0b0100
    sup.on_state(M.WheelState(wheel=3), 40 * MS)
    assert sup.check(40 * MS) == [(3, "back")]
    assert not sup.on_state(M.WheelState(wheel=9), 0)


def test_supervisor_lockstep_periodSeesStatesStampedBeforeIt_laterOnesNext() -> None:
    """Lockstep: the step at T uses each wheel's newest state stamped before T, whether the
    state of tick T came before the step or not (the two race); that one counts at T+10 ms."""
    sup = Supervisor(CFG, lockstep=True)
    sup.on_state(M.WheelState(wheel=1, seq=1, stamp_ns=10 * MS), 10 * MS)
    sup.on_state(M.WheelState(wheel=1, seq=2, stamp_ns=20 * MS), 20 * MS)  # won the race to T = 20 ms
    sup.settle(20 * MS)
    assert sup.wheels[0].state is not None and sup.wheels[0].state.seq == 1
    sup.settle(30 * MS)
    assert sup.wheels[0].state.seq == 2
    assert sup.wheels[1].state is None  # nothing from wheel 2 yet
    sup.on_state(M.WheelState(wheel=2, seq=7, stamp_ns=40 * MS), 40 * MS)
    sup.settle(40 * MS)
    assert sup.wheels[1].state is None
    real = Supervisor(CFG)  # a real clock: every state counts on arrival
    real.on_state(M.WheelState(wheel=1, seq=2, stamp_ns=20 * MS), 20 * MS)
    real.settle(20 * MS)
    assert real.wheels[0].state is not None and real.wheels[0].state.seq == 2


def test_supervisor_lockstep_lostByStamps_lateArrivalDelaysNothing() -> None:
    """Lockstep: a wheel is lost three report periods after its last state's stamp, however late
    that state arrived (arrival times depend on the machine's load; stamps do not)."""
    sup = Supervisor(CFG, lockstep=True)
    for n in range(1, 5):
        sup.on_state(M.WheelState(wheel=n, stamp_ns=0), 0)
    sup.settle(10 * MS)
    assert sorted(sup.check(10 * MS)) == [(1, "up"), (2, "up"), (3, "up"), (4, "up")]
    for n in (1, 2, 4):
        sup.on_state(M.WheelState(wheel=n, stamp_ns=30 * MS), 30 * MS)
    sup.on_state(M.WheelState(wheel=3, stamp_ns=0), 30 * MS)  # an old state, late: no news
    sup.settle(31 * MS)
    assert sup.check(31 * MS) == [(3, "lost")]
    sup.on_state(M.WheelState(wheel=3, stamp_ns=40 * MS), 40 * MS)
    sup.settle(40 * MS)
    assert sup.check(40 * MS) == []  # stamped at the period: it counts at the next
    sup.settle(50 * MS)
    assert sup.check(50 * MS) == [(3, "back")]
    for n in range(1, 5):
        sup.on_state(M.WheelState(wheel=n, stamp_ns=60 * MS), 60 * MS)
    assert sup.mark_lost(3) is True  # gone: what it sent before counts no more
    sup.settle(70 * MS)
    assert sup.check(70 * MS) == [] and sup.lost_mask() == 0b0100


def test_supervisor_faultBits_markWheelFaulted() -> None:
    sup = Supervisor(CFG)
    sup.on_state(M.WheelState(wheel=2, faults=M.FAULT_WATCHDOG_RAMP), 0)
    assert sup.faulted_mask() == 0
    sup.on_state(M.WheelState(wheel=2, faults=M.FAULT_ENCODER_STALL), 0)
    assert sup.faulted_mask() == 0b10


def test_supervisor_tokenGone_marksLostAtOnce() -> None:
    sup = Supervisor(CFG)
    sup.on_state(M.WheelState(wheel=1), 0)
    sup.check(0)
    assert sup.mark_lost(1) is True
    assert sup.lost_mask() & 1
    assert sup.mark_lost(1) is False


@pytest.mark.parametrize("name", ["square", "circle", "figure8"])
def test_builtinPath_startsAndEndsAtRest_velocityIsDerivative(name: str) -> None:
    p = builtin_path(name, speed=0.5, size=1.0)
    r0, r1 = p.sample(0.0), p.sample(p.duration)
    assert (r0.x, r0.y) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert math.hypot(r0.vx, r0.vy) == pytest.approx(0.0, abs=1e-9)
    assert math.hypot(r1.vx, r1.vy) == pytest.approx(0.0, abs=1e-9)
    peak = 0.0
    h = 1e-5
    for i in range(1, 400):
        t = p.duration * i / 400
        r, ra, rb = p.sample(t), p.sample(t - h), p.sample(t + h)
        assert r.vx == pytest.approx((rb.x - ra.x) / (2 * h), abs=1e-4)
        assert r.vy == pytest.approx((rb.y - ra.y) / (2 * h), abs=1e-4)
        peak = max(peak, math.hypot(r.vx, r.vy))
    assert peak == pytest.approx(0.5, rel=0.02)


def test_csvPath_interpolates_and_badFilesNameTheLine(tmp_path: Path) -> None:
    f = tmp_path / "p.csv"
    f.write_text("t,x,y\n0,0,0\n2,1,0\n4,1,1\n")
    p = csv_path(f)
    assert p.sample(1.0).x == pytest.approx(0.5)
    assert p.sample(1.0).vx == pytest.approx(0.5)
    assert p.sample(3.0).y == pytest.approx(0.5)
    bad = tmp_path / "bad.csv"
    for text, needle in [("x,y\n", "line 1: header"), ("t,x,y\n0,0,0\n0,1,1\n", "line 3: t must increase"),
                         ("t,x,y\n0,0,0\n1,nan,0\n", "line 3: values must be finite"),
                         ("t,x,y\n0,0\n", "line 2: expected 3 values"), ("t,x,y\n0,0,0\n", "at least 2 points")]:
        bad.write_text(text)
        with pytest.raises(PathError, match=needle):
            csv_path(bad)
    with pytest.raises(PathError, match="unknown path"):
        builtin_path("zigzag")


def test_tracker_feedForwardPlusCappedFeedback() -> None:
    tr = Tracker(k_xy=2.0, k_theta=1.0, max_correction=0.3)
    ref = Reference(1.0, 0.0, 0.5, 0.2, 0.0, 0.1)
    on = tr.command(ref, 1.0, 0.0, 0.5)
    assert (on.vx, on.vy, on.omega) == pytest.approx((0.2, 0.0, 0.1))
    off = tr.command(ref, 0.0, 0.0, 0.5)  # 1 m behind: correction capped at 0.3 m/s
    assert off.vx == pytest.approx(0.5)
