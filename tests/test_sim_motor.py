"""omnisim motor and encoder models."""

from __future__ import annotations

import math

import pytest

from omnirt.config import RobotConfig, load_robot, parse_robot
from omnisim import MotorModel, World
from omnisim._world import ROLL_CRR

SEED_TOML = "deploy/robots/seed-sim.toml"


def seed(**sim: object) -> RobotConfig:
    cfg = load_robot(SEED_TOML)
    raw = dict(cfg.raw)
    raw["sim"] = {**raw["sim"], **sim}
    return parse_robot(raw, SEED_TOML)


def predicted(cfg: RobotConfig, duty: float) -> tuple[float, float]:
    """(steady wheel speed rad/s, time constant s) of a lifted wheel, from the motor parameters:
    J·dω/dt = kt·g·(duty·V − ke·g·ω)/R − b·g²·ω − c·g."""
    m = cfg.motor
    g = m.gear
    j = m.wheel_inertia + m.rotor_inertia * g * g
    damping = m.kt * m.ke * g * g / m.resistance + m.viscous * g * g
    drive = m.kt * g * duty * m.voltage / m.resistance - m.coulomb * g
    return drive / damping, j / damping


@pytest.mark.parametrize("duty", [0.3, 0.6, 1.0])
def test_motor_liftedDutyStep_firstOrderResponse(duty: float) -> None:
    cfg = seed()
    w_ss, tau = predicted(cfg, duty)
    world = World.from_config(cfg, lifted=True)
    world.set_duty(1, duty)
    times, speeds = [0.0], [0.0]
    for _ in range(round(10 * tau / world.dt)):
        world.step()
        times.append(world.time)
        speeds.append(world.wheel_speed(1))
    assert speeds[-1] == pytest.approx(w_ss, rel=0.05)
    # Time to 63.2 % of the final value, interpolated between ticks.
    target = (1 - math.exp(-1)) * speeds[-1]
    k = next(i for i, s in enumerate(speeds) if s >= target)
    t63 = times[k - 1] + (target - speeds[k - 1]) / (speeds[k] - speeds[k - 1]) * (times[k] - times[k - 1])
    assert t63 == pytest.approx(tau, rel=0.05)
    # Lifted: the chassis does not move and the other wheels stay still.
    assert world.truth().x == 0.0 and world.wheel_speed(2) == 0.0


def test_motor_modelHelpers_matchParameters() -> None:
    cfg = seed()
    m = MotorModel.from_config(cfg.motor)
    w_ss, tau = predicted(cfg, 0.5)
    assert m.free_speed(0.5) == pytest.approx(w_ss, rel=1e-12)
    assert m.time_constant() == pytest.approx(tau, rel=1e-12)
    assert m.free_speed(0.0) == 0.0  # Coulomb friction holds a wheel at zero duty


def test_motor_disabledDriver_coastsDown_noBackEmfBraking() -> None:
    cfg = seed()
    world = World.from_config(cfg, lifted=True)
    world.set_duty(1, 1.0)
    world.set_duty(2, 1.0)
    for _ in range(200):
        world.step()
    world.set_duty(1, 0.0, enabled=False)  # coast: only friction
    world.set_duty(2, 0.0)  # driver on at zero duty: back-EMF brakes
    for _ in range(20):
        world.step()
    assert world.wheel_speed(1) > 2 * world.wheel_speed(2) > 0


def test_motor_negativeDuty_turnsBackwards_symmetrically() -> None:
    world = World.from_config(seed(), lifted=True)
    world.set_duty(1, 0.7)
    world.set_duty(2, -0.7)
    for _ in range(100):
        world.step()
    assert world.wheel_speed(1) == pytest.approx(-world.wheel_speed(2), rel=1e-12)
    assert world.encoder_count(1) == pytest.approx(-world.encoder_count(2), abs=1)


def test_motor_dutyOutOfRange_clampedAndNonFiniteRefused() -> None:
    a = World.from_config(seed(), lifted=True)
    b = World.from_config(seed(), lifted=True)
    a.set_duty(1, 5.0)
    b.set_duty(1, 1.0)
    for _ in range(50):
        a.step()
        b.step()
    assert a.wheel_speed(1) == b.wheel_speed(1)
    with pytest.raises(ValueError):
        a.set_duty(1, math.nan)
    with pytest.raises(ValueError):
        a.set_duty(5, 0.1)


def test_motor_onGround_hardDrive_slipsAtFrictionLimit() -> None:
    # Full duty from rest on a slippery floor: the wheels spin faster than the ground moves under
    # them, and the base accelerates at about mu*g (all wheels' traction saturated).
    cfg = seed(friction=0.05)
    world = World.from_config(cfg)
    for n in (1, 2, 3, 4):
        world.set_duty(n, 1.0)
    for _ in range(100):
        world.step()
    t = world.truth()
    rim = world.wheel_speed(1) * cfg.wheels[0].radius  # m/s along the drive direction
    ground = t.vx * math.cos(math.radians(45.0))
    assert rim > 3 * ground
    # Traction μN per wheel along its drive direction (45° off x), less the free rollers'
    # rolling resistance Crr·N along the other diagonal: a = (μ − Crr)·g·cos 45°.
    accel = t.vx / world.time
    assert accel == pytest.approx((0.05 - ROLL_CRR) * 9.81 * math.cos(math.radians(45.0)), rel=0.1)


# ---- encoders --------------------------------------------------------------------------------


def test_encoder_countsPerRev_quantizedFloor() -> None:
    cfg = seed()
    world = World.from_config(cfg, lifted=True)
    world.set_wheel_speed(1, 2 * math.pi)  # one revolution per second
    for _ in range(250):
        world.step()
    cpr = cfg.wheels[0].counts_per_rev
    assert world.encoder_count(1) == math.floor(world.wheel_angle(1) * cpr / (2 * math.pi))
    assert world.encoder_count(1) == pytest.approx(cpr / 4, abs=1)
    world.set_wheel_speed(1, -2 * math.pi)
    for _ in range(500):
        world.step()
    assert world.encoder_count(1) == pytest.approx(-cpr / 4, abs=1)
    assert world.encoder_raw(1) == world.encoder_count(1) & 0xFFFFFFFF
    assert world.encoder_raw(1) > 2**32 - cpr  # the u32 register wrapped below zero


def test_encoder_noise_seededAndDeterministic() -> None:
    cfg = seed(encoder_noise=3.0)

    def run(seed_: int) -> list[int]:
        world = World.from_config(cfg, seed=seed_, lifted=True)
        world.set_wheel_speed(1, 1.0)
        out = []
        for _ in range(200):
            world.step()
            out.append(world.encoder_count(1))
        return out

    a, b, c = run(7), run(7), run(8)
    assert a == b and a != c
    cpr = cfg.wheels[0].counts_per_rev
    ideal = [math.floor(0.001 * (i + 1) * cpr / (2 * math.pi)) for i in range(200)]
    errors = [x - y for x, y in zip(a, ideal)]
    assert 1.5 < math.sqrt(sum(e * e for e in errors) / len(errors)) < 4.5
