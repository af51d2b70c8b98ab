"""World.step in C (sim/lane/om_simstep.c) gives the Python step's doubles, bit for bit.

Two worlds, one per implementation, take the same inputs tick by tick; every state variable the
simulator publishes or integrates (wheel speeds and angles, the chassis pose and twist, the path
length, the encoder registers) must be the same float after every tick: the C step is a speed-up
that must not move the golden trajectory by one ulp.
"""

from __future__ import annotations

import random
import struct
from pathlib import Path
from typing import Any

import pytest

from omnirt.config import RobotConfig, load_robot, parse_robot
from omnisim import World, parse_faults
from omnisim import _cstep

ROBOTS = Path(__file__).resolve().parents[1] / "deploy" / "robots"


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _snapshot(w: World) -> list[bytes]:
    b = w.body
    t = w.truth()
    out = [_bits(x) for x in (*b.position, *b.velocity, b.angle, b.angular_velocity, w.distance,
                              t.vx, t.vy, t.omega)]
    for n in range(1, w.wheel_count + 1):
        out += [_bits(w.wheel_speed(n)), _bits(w.wheel_angle(n)), w.encoder_raw(n).to_bytes(4, "little")]
    return out


def _walled() -> RobotConfig:
    """seed-sim.toml's robot in a small box of walls (pymunk collisions in the step), 4 substeps."""
    import tomllib
    data = tomllib.loads((ROBOTS / "seed-sim.toml").read_text())
    data["sim"].update({"walls": [[-0.6, -0.6, 0.6, -0.6], [0.6, -0.6, 0.6, 0.6], [0.6, 0.6, -0.6, 0.6],
                                  [-0.6, 0.6, -0.6, -0.6]], "substeps": 4})
    return parse_robot(data, "<walled seed>")


def _drive(cfg: RobotConfig, ticks: int, seed: int, **kw: Any) -> None:
    py = World.from_config(cfg, c_step=False, **kw)
    c = World.from_config(cfg, c_step=True, **kw)
    assert c.c_step and not py.c_step
    rng = random.Random(seed)
    n = len(cfg.wheels)
    for k in range(ticks):
        if k % 50 == 0:  # new duties, some wheels off, now and then one held as a speed source
            for i in range(1, n + 1):
                duty = rng.uniform(-1.2, 1.2)  # beyond ±1: clamped
                on = rng.random() > 0.15
                for w in (py, c):
                    w.set_duty(i, duty, on)
            held = rng.randrange(n + 3) + 1
            speed = rng.uniform(-30.0, 30.0) if held <= n else None
            for w in (py, c):
                for i in range(1, n + 1):
                    w.set_wheel_speed(i, speed if i == held else None)
        py.step()
        c.step()
        assert _snapshot(c) == _snapshot(py), f"tick {k + 1}: the C step's state differs from Python's"


@pytest.fixture(autouse=True)
def _built() -> None:
    assert _cstep.load() is not None, "build/libomsimlane.so with om_simstep: run ./setup.sh"


@pytest.mark.parametrize("robot", ["seed-sim.toml", "mecanum-sim.toml", "omni3-sim.toml"])
def test_cStep_sameDoublesAsPython_everyTick(robot: str) -> None:
    _drive(load_robot(ROBOTS / robot), 3000, seed=7)


def test_cStep_wallsAndSubsteps_collisionsSameDoubles() -> None:
    # Full power into the walls: pymunk's collision solver runs inside the step.
    _drive(_walled(), 4000, seed=11)


def test_cStep_liftedAndFaults_sameDoubles() -> None:
    cfg = load_robot(ROBOTS / "seed-sim.toml")
    faults = parse_faults(["slip:1:0.05", "dead_motor:2", "radius:3:0.03", "swap:1:4", "motor_inverted:3"], 4)
    _drive(cfg, 1500, seed=3, faults=faults)
    _drive(cfg, 1500, seed=5, lifted=True)


def test_cStep_offByEnvironment_pythonStep(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = load_robot(ROBOTS / "seed-sim.toml")
    monkeypatch.setattr(_cstep, "_tried", False)
    monkeypatch.setattr(_cstep, "_lib", None)
    monkeypatch.setenv("OMNISIM_STEP", "python")
    assert not World.from_config(cfg).c_step
    with pytest.raises(RuntimeError, match="OMNISIM_STEP"):
        World.from_config(cfg, c_step=True)


def test_cStep_boundDrives_sameAsSetDuty_wiringFaultsAndGoneChannels() -> None:
    """What the lockstep lane hands the C step (float32 duties, enabled bytes, a mask of gone
    channels) sets the motors as World.set_duty would, through swapped, inverted and dead wiring."""
    import ctypes
    cfg = load_robot(ROBOTS / "seed-sim.toml")
    faults = parse_faults(["swap:1:3", "motor_inverted:2", "dead_motor:4"], 4)
    ref = World.from_config(cfg, faults=faults, c_step=True)
    c = World.from_config(cfg, faults=faults, c_step=True)
    duty = (ctypes.c_float * 4)()
    enabled = (ctypes.c_uint8 * 4)()
    assert c.bind_drives(ctypes.addressof(duty), ctypes.addressof(enabled))
    assert not World.from_config(cfg, c_step=False).bind_drives(ctypes.addressof(duty), ctypes.addressof(enabled))
    rng = random.Random(2)
    for k in range(2000):
        if k % 25 == 0:
            off = rng.randrange(16)
            for ch in range(4):
                duty[ch] = rng.uniform(-1.0, 1.0)
                enabled[ch] = rng.random() > 0.2
            for ch in range(4):
                if off >> ch & 1:
                    ref.set_duty(ch + 1, 0.0, False)
                else:
                    ref.set_duty(ch + 1, duty[ch], enabled[ch] == 1)
            c.set_bound_drives(off)
        ref.step()
        c.step()
        assert _snapshot(c) == _snapshot(ref), f"tick {k + 1}"
    duty[1] = float("nan")
    with pytest.raises(ValueError, match="not finite"):
        c.set_bound_drives(0)


def test_cSampler_sameCountsAsEncoderSample_wiringDropoutAndFarAngles() -> None:
    """om_simstep_sample, the encoder sampling of the ticks the lane runs in C, gives every
    channel's register and every wheel's count as Encoder.sample and World.encoder_raws do:
    through swapped and inverted wiring, a dropout window (its edges included) and angles far
    from zero both ways (negative counts, registers that wrap)."""
    import ctypes
    cfg = load_robot(ROBOTS / "seed-sim.toml")
    faults = parse_faults(["swap:2:4", "encoder_inverted:1", "dropout:3:0.05:0.1"], 4)
    w = World.from_config(cfg, faults=faults, c_step=True)
    lib = _cstep.load()
    assert lib is not None and w.c_ticks
    lib.om_simstep_sample.restype = ctypes.c_int
    lib.om_simstep_sample.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_void_p]
    step, _ = w.begin_c_ticks(1)
    raws = (ctypes.c_uint32 * 4)()
    rng = random.Random(9)
    for k in range(400):
        if k % 40 == 0:
            for i in range(1, 5):
                w.set_duty(i, rng.uniform(-1.0, 1.0))
        if k == 200:  # far angles: millions of counts, both signs
            for i in range(4):
                w._angle[i] = rng.choice((-1.0, 1.0)) * rng.uniform(1e4, 1e6)
        w.step()  # samples in Python at w.time
        assert lib.om_simstep_sample(step, w.time, raws) == 0
        assert list(raws) == w.encoder_raws(), f"tick {k + 1}"
        assert list(w._c.params.enc_count)[:4] == [e.count for e in w._enc], f"tick {k + 1}"  # type: ignore[union-attr]
    w._angle[0] = float("inf")
    assert lib.om_simstep_sample(step, w.time, raws) == -1  # refused, as math.floor(inf) raises
