"""omnisim physics vs. forward kinematics: with ideal wheel speeds and grippy floor, the body twist is
the least-squares solution of ω_i = n_i·(v + ω×p_i) / (r_i cos γ_i) for every preset geometry."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from omnirt.config import RobotConfig, load_robot, parse_robot
from omnisim import World

SEED_TOML = "deploy/robots/seed-sim.toml"


def robot(name: str, wheels: list[dict[str, Any]], **sim: Any) -> RobotConfig:
    return parse_robot({
        "name": name,
        "wheels": wheels,
        "wheel_defaults": {"max_speed": 40.0, "counts_per_rev": 2048.0, "radius": 0.05},
        "pid": {"kp": 0.02},
        "limits": {"max_speed": 1.5, "max_omega": 5.0},
        # Grippy floor and 4 substeps: a stiff slip, so the turning base's centripetal slip is tiny.
        "sim": {"friction": 5.0, "substeps": 4, **sim},
    }, f"<{name}>")


def omni_ring(name: str, n: int, radius: float, first_deg: float) -> RobotConfig:
    wheels = []
    for i in range(n):
        a = math.radians(first_deg + 360.0 * i / n)
        wheels.append({"name": f"w{i + 1}", "x": radius * math.cos(a), "y": radius * math.sin(a),
                       "drive_deg": (math.degrees(a) + 90.0 + 180.0) % 360.0 - 180.0})
    return robot(name, wheels)


def mecanum(lx: float = 0.2, ly: float = 0.18) -> RobotConfig:
    corners = [("fl", lx, ly, -45.0), ("fr", lx, -ly, 45.0), ("rl", -lx, ly, 45.0), ("rr", -lx, -ly, -45.0)]
    return robot("mecanum", [{"name": n, "x": x, "y": y, "drive_deg": 0.0, "roller_deg": g}
                             for n, x, y, g in corners])


def seed() -> RobotConfig:
    cfg = load_robot(SEED_TOML)
    raw = dict(cfg.raw)
    raw["sim"] = {**raw["sim"], "friction": 5.0, "substeps": 4}
    return parse_robot(raw, SEED_TOML)


PRESETS = {
    "seed_x4": seed,
    "omni3": lambda: omni_ring("omni3", 3, 0.2, 90.0),
    "omni4_plus": lambda: omni_ring("omni4plus", 4, 0.22, 0.0),
    "mecanum": mecanum,
}


def inverse_matrix(cfg: RobotConfig) -> np.ndarray:
    """Rows: wheel speed (rad/s) per unit (vx, vy, omega) of the body."""
    rows = []
    for w in cfg.wheels:
        g = math.radians(w.roller_deg)
        a = math.radians(w.drive_deg) + g
        nx, ny = math.cos(a), math.sin(a)
        k = w.radius * math.cos(g)
        rows.append([nx / k, ny / k, (w.x * ny - w.y * nx) / k])
    return np.array(rows)


def forward(cfg: RobotConfig, speeds: np.ndarray) -> np.ndarray:
    twist, *_ = np.linalg.lstsq(inverse_matrix(cfg), speeds, rcond=None)
    return twist


def steady_twist(cfg: RobotConfig, speeds: np.ndarray, seconds: float = 1.5) -> np.ndarray:
    world = World.from_config(cfg)
    for i, s in enumerate(speeds):
        world.set_wheel_speed(i + 1, float(s))
    for _ in range(round(seconds / world.dt)):
        world.step()
    t = world.truth()
    return np.array([t.vx, t.vy, t.omega])


def assert_twist_close(cfg: RobotConfig, got: np.ndarray, want: np.ndarray, rel: float = 0.01) -> None:
    # Compare in speed units: omega scaled by the base's mean wheel distance.
    lever = float(np.mean([math.hypot(w.x, w.y) for w in cfg.wheels]))
    scale = np.array([1.0, 1.0, lever])
    err = float(np.linalg.norm((got - want) * scale))
    assert err <= rel * float(np.linalg.norm(want * scale)), (got, want)


TWISTS = [(0.8, 0.0, 0.0), (0.0, -0.6, 0.0), (0.0, 0.0, 2.5), (0.5, 0.4, -1.5), (-0.3, 0.7, 1.0)]


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("twist", TWISTS)
def test_world_consistentWheelSpeeds_bodyTwistMatchesForwardKinematics(preset: str, twist: tuple[float, float, float]) -> None:
    cfg = PRESETS[preset]()
    speeds = inverse_matrix(cfg) @ np.array(twist)
    want = forward(cfg, speeds)
    np.testing.assert_allclose(want, twist, atol=1e-9)
    assert_twist_close(cfg, steady_twist(cfg, speeds), want)


@pytest.mark.parametrize("preset", ["seed_x4", "omni4_plus", "mecanum"])
def test_world_inconsistentWheelSpeeds_bodyTwistIsLeastSquares(preset: str) -> None:
    # Four wheels over-determine the twist: wheels that disagree (a little, so no wheel slides)
    # settle on the least-squares twist.
    cfg = PRESETS[preset]()
    speeds = inverse_matrix(cfg) @ np.array([0.5, -0.3, 0.8]) + np.array([0.4, -0.3, 0.2, 0.1])
    assert_twist_close(cfg, steady_twist(cfg, speeds), forward(cfg, speeds))


def test_world_motorDrivenSeed_matchesForwardKinematicsOfMeasuredWheelSpeeds() -> None:
    # Real motors on the seed floor: the twist follows the wheels' actual speeds.
    cfg = load_robot(SEED_TOML)
    world = World.from_config(cfg)
    for n, d in zip((1, 2, 3, 4), (0.6, 0.2, 0.5, 0.3)):
        world.set_duty(n, d)
    for _ in range(1500):
        world.step()
    speeds = np.array([world.wheel_speed(n) for n in (1, 2, 3, 4)])
    t = world.truth()
    assert_twist_close(cfg, np.array([t.vx, t.vy, t.omega]), forward(cfg, speeds), rel=0.02)


def test_world_step_isDeterministic() -> None:
    cfg = load_robot(SEED_TOML)
    runs = []
    for _ in range(2):
        world = World.from_config(cfg)
        for n in (1, 2, 3, 4):
            world.set_duty(n, 0.1 * n)
        for _ in range(500):
            world.step()
        runs.append((world.truth(), [world.encoder_count(n) for n in (1, 2, 3, 4)]))
    assert runs[0] == runs[1]
    assert runs[0][0].distance > 0.1
