"""Injected faults show up as they would on hardware."""

from __future__ import annotations

import math

import pytest

from omnirt.config import load_robot
from omnisim import Fault, FaultError, World, parse_faults

SEED_TOML = "deploy/robots/seed-sim.toml"
CFG = load_robot(SEED_TOML)


def world(*specs: str, lifted: bool = True) -> World:
    return World.from_config(CFG, faults=parse_faults(list(specs), len(CFG.wheels)), lifted=lifted)


def run(w: World, ticks: int) -> None:
    for _ in range(ticks):
        w.step()


def test_fault_encoderInverted_reportsOppositeSign() -> None:
    w = world("encoder_inverted:3")
    for n in (1, 2, 3, 4):
        w.set_duty(n, 0.5)
    run(w, 200)
    assert w.wheel_speed(3) > 0
    assert w.encoder_count(3) < -100
    assert w.encoder_count(3) == pytest.approx(-w.encoder_count(1), abs=1)


def test_fault_motorInverted_turnsBackwards() -> None:
    w = world("motor_inverted:2")
    w.set_duty(2, 0.5)
    w.set_duty(1, 0.5)
    run(w, 200)
    assert w.wheel_speed(2) == pytest.approx(-w.wheel_speed(1), rel=1e-12) and w.wheel_speed(2) < 0
    assert w.encoder_count(2) < -100  # the encoder is honest: it sees the wheel going backwards


def test_fault_configInvertFlags_areTheHardwareWiring() -> None:
    # invert_motor / invert_encoder in the config describe the hardware: a slave that applies them
    # (duty sign flipped, count sign flipped) sees a normal wheel. A fault on top undoes it.
    raw = dict(CFG.raw)
    raw["wheels"] = [dict(wh) for wh in raw["wheels"]]
    raw["wheels"][0].update(invert_motor=True, invert_encoder=True)
    from omnirt.config import parse_robot
    cfg = parse_robot(raw, SEED_TOML)
    w = World.from_config(cfg, lifted=True)
    w.set_duty(1, -0.5)  # the slave inverts +0.5
    run(w, 200)
    assert w.wheel_speed(1) > 0 and w.encoder_count(1) < 0
    w2 = World.from_config(cfg, faults=(Fault("motor_inverted", 1),), lifted=True)
    w2.set_duty(1, -0.5)
    run(w2, 200)
    assert w2.wheel_speed(1) < 0


def test_fault_deadMotor_doesNotTurn() -> None:
    w = world("dead_motor:1")
    w.set_duty(1, 1.0)
    w.set_duty(2, 1.0)
    run(w, 300)
    assert w.wheel_speed(1) == 0.0 and w.encoder_count(1) == 0
    assert w.wheel_speed(2) > 30


def test_fault_deadMotor_onGround_wheelRollsAlong() -> None:
    # The other three drive the base; the dead wheel is dragged and turns (its encoder moves).
    w = world("dead_motor:1", lifted=False)
    for n in (1, 2, 3, 4):
        w.set_duty(n, 0.6)
    run(w, 1000)
    assert w.truth().x > 0.2
    assert w.encoder_count(1) > 100


def test_fault_swap_wheelsDriveAndReadEachOther() -> None:
    w = world("swap:1:2")
    w.set_duty(1, 0.5)  # slave 1's output goes to motor 2
    run(w, 200)
    assert w.wheel_speed(1) == 0.0 and w.wheel_speed(2) > 10
    assert w.encoder_count(1) > 100  # slave 1 reads wheel 2's encoder
    assert w.encoder_count(2) == 0


def test_fault_swapTwice_isIdentity() -> None:
    w = world("swap:1:2", "swap:2:1")
    w.set_duty(1, 0.5)
    run(w, 100)
    assert w.wheel_speed(1) > 0 and w.wheel_speed(2) == 0.0


def test_fault_radius_changesBodySpeed() -> None:
    # Same wheel speeds, all wheels 0.045 m instead of 0.05: the base goes 10 % slower.
    def vx(*specs: str) -> float:
        w = world(*specs, lifted=False)
        for n in (1, 2, 3, 4):
            w.set_wheel_speed(n, 15.0)
        run(w, 1000)
        return w.truth().vx

    nominal = vx()
    assert nominal == pytest.approx(15.0 * 0.05 / math.cos(math.radians(45.0)), rel=0.01)
    assert vx(*(f"radius:{n}:0.045" for n in (1, 2, 3, 4))) == pytest.approx(0.9 * nominal, rel=0.01)


def test_fault_radiusOneWheel_baseTurns() -> None:
    w = world("radius:1:0.045", lifted=False)
    for n in (1, 2, 3, 4):
        w.set_wheel_speed(n, 15.0)
    run(w, 1000)
    assert abs(w.truth().omega) > 0.05


def test_fault_slip_thatWheelSpinsOut() -> None:
    w = world("slip:4:0.02", lifted=False)
    for n in (1, 2, 3, 4):
        w.set_duty(n, 1.0)
    run(w, 150)
    # Wheel 4 has almost no traction: it runs near free speed while the others are loaded.
    assert w.wheel_speed(4) > w.wheel_speed(1) + 2.0


def test_fault_dropout_counterFreezesThenResumes() -> None:
    w = world("dropout:2:0.1:0.2")
    w.set_wheel_speed(2, 2 * math.pi)
    run(w, 100)
    frozen = w.encoder_count(2)
    assert frozen == math.floor(0.099 * CFG.wheels[1].counts_per_rev)  # last sample before t = 0.1 s
    run(w, 150)
    assert w.encoder_count(2) == frozen  # t = 0.25 s: inside [0.1, 0.3)
    run(w, 100)
    assert w.encoder_count(2) == pytest.approx(0.35 * CFG.wheels[1].counts_per_rev, abs=1)  # t = 0.35 s: back to the true angle


@pytest.mark.parametrize("spec", ["nope:1", "dead_motor", "dead_motor:5", "swap:1:1", "swap:1", "radius:1",
                                  "radius:1:-0.1", "slip:1:x", "dead_motor:1:2", "dropout:1:0:0"])
def test_fault_parse_badSpec_raisesNamingIt(spec: str) -> None:
    with pytest.raises(FaultError, match="fault"):
        Fault.parse(spec, 4)


def test_fault_parse_goodSpecs() -> None:
    assert parse_faults(["motor_inverted:2,encoder_inverted:3", "slip:4"], 4) == (
        Fault("motor_inverted", 2), Fault("encoder_inverted", 3), Fault("slip", 4, value=0.05))
    assert Fault.parse("radius:1:0.045", 4) == Fault("radius", 1, value=0.045)
    assert Fault.parse("swap:1:2", 4) == Fault("swap", 1, other=2)
    assert Fault.parse("dropout:3", 4) == Fault("dropout", 3, value=0.0, duration=math.inf)
