"""The fusion filter on its own (omnirt.fusion), against a robot whose truth is known exactly: the
seed's geometry, a twist profile integrated on SE(2), wheel speeds from the inverse map with
encoder quantisation, one wheel slipping (spinning faster than the floor lets it move), a gyro
with bias, white noise and a scale error. Seeded noise: every run is the same run.

The simulator's lockstep campaign (slip faults, a square of 5 m, the figure-eight) is issue 33's
other half; these hold the filter's own behaviour: the slipping wheel gated out, the bias found at
standstill, the heading held through a spin and a long stand.
"""

from __future__ import annotations

import math
import random
from pathlib import Path
from collections.abc import Callable

import pytest

from omnirt.config import load_robot
from omnirt.control import geometry_from_config
from omnirt.kinematics import Geometry
from omnirt.fusion import Fusion, FusionNoise
from omnirt.odometry import Odometry
from rig import SEED_SIM

DT = 0.01
CPR = 2048


def geometry() -> Geometry:
    return geometry_from_config(load_robot(SEED_SIM))


class Robot:
    """Truth on SE(2) at 1 kHz; wheel rotations with quantisation (and a slip); a gyro."""

    def __init__(self, bias: float = 0.0, scale: float = 0.0, gyro_noise: float = 0.003, seed: int = 1) -> None:
        self.g = geometry()
        self.x = self.y = self.th = 0.0
        self.wheel_rad = [0.0] * 4
        self.rng = random.Random(seed)
        self.bias, self.scale, self.gyro_noise = bias, scale, gyro_noise
        self.slip: dict[int, float] = {}  # wheel index -> extra rad/s it spins
        self.v: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def run(self, twist: tuple[float, float, float], seconds: float) -> list[tuple[list[int], float]]:
        """Per control period: (the wheels' counts, one gyro sample). The twist moves towards
        ``twist`` at the seed's limits (2 m/s², 8 rad/s²), as the master's limiter moves it."""
        out = []
        for _ in range(round(seconds / DT)):
            for _ in range(10):
                h = DT / 10
                self.v = tuple(c + max(-lim * h, min(lim * h, t - c))  # type: ignore[assignment]
                               for c, t, lim in zip(self.v, twist, (2.0, 2.0, 8.0)))
                vx, vy, w = self.v
                c, s = math.cos(self.th), math.sin(self.th)
                self.x += (vx * c - vy * s) * h
                self.y += (vx * s + vy * c) * h
                self.th += w * h
                for i, row in enumerate(self.g.inverse_rows):
                    self.wheel_rad[i] += (row[0] * vx + row[1] * vy + row[2] * w + self.slip.get(i, 0.0)) * h
            counts = [math.floor(r / (2 * math.pi) * CPR) for r in self.wheel_rad]
            out.append((counts, w * (1 + self.scale) + self.bias + self.rng.gauss(0.0, self.gyro_noise)))
        return out


def drive(robot: Robot, f: Fusion, odo: Odometry, legs: list[tuple[tuple[float, float, float], float]],
          gyro: bool = True, on_step: Callable[[Fusion], None] | None = None) -> None:
    last: list[int] | None = None
    for twist, seconds in legs:
        for counts, rate in robot.run(twist, seconds):
            if last is not None:
                d = [(a - b) * 2 * math.pi / CPR for a, b in zip(counts, last)]
                odo.update(d)
                f.predict(DT)
                if gyro:
                    f.gyro(rate)
                f.wheels([x / DT for x in d])
                if twist == (0.0, 0.0, 0.0) and all(abs(x) < 1e-9 for x in d):
                    f.still()
                if on_step is not None:
                    on_step(f)
            last = counts


def heading_err(a: float, b: float) -> float:
    return abs(math.remainder(a - b, math.tau))


def test_slippingWheel_gatedOut_headingHeld_wheelsOnlyDrift() -> None:
    robot = Robot(bias=0.01)
    f, odo = Fusion(robot.g), Odometry(robot.g)
    drive(robot, f, odo, [((0.0, 0.0, 0.0), 5.0)])  # the bias first, at standstill
    robot.slip = {1: 4.0}  # wheel 2 spins 4 rad/s faster than the floor lets it move
    square = [((0.5, 0.0, 0.0), 4.0), ((0.0, 0.0, math.pi / 2), 1.0)] * 4
    drive(robot, f, odo, square)
    fused, wheels_only = heading_err(f.pose[2], robot.th), heading_err(odo.pose.theta, robot.th)
    assert fused <= math.radians(2) and fused <= wheels_only / 5, (math.degrees(fused), math.degrees(wheels_only))
    periods = round(sum(s for _, s in square) / DT)
    assert f.left_out[1] > 0.9 * periods and sum(f.left_out) - f.left_out[1] < 0.02 * periods, f.left_out
    assert math.hypot(f.pose[0] - robot.x, f.pose[1] - robot.y) < 0.5 * math.hypot(odo.pose.x - robot.x, odo.pose.y - robot.y)


def test_bias_foundAtStandstill_thenASpin_headingWithinOneDegree() -> None:
    robot = Robot(bias=0.01, scale=0.001)
    f, odo = Fusion(robot.g), Odometry(robot.g)
    drive(robot, f, odo, [((0.0, 0.0, 0.0), 60.0)])
    assert f.bias == pytest.approx(0.01, rel=0.2)
    drive(robot, f, odo, [((0.0, 0.0, 1.0), 2 * math.pi)])  # one full turn
    assert heading_err(f.pose[2], robot.th) <= math.radians(1)


def test_standingFiveMinutes_headingDriftUnderHalfADegree() -> None:
    robot = Robot(bias=0.02)
    f, odo = Fusion(robot.g), Odometry(robot.g)
    drive(robot, f, odo, [((0.0, 0.0, 0.0), 300.0)])
    assert heading_err(f.pose[2], robot.th) <= math.radians(0.5)


def test_withoutGyro_theWheelsAlone_asWheelOdometry() -> None:
    robot = Robot()
    f, odo = Fusion(robot.g), Odometry(robot.g)
    drive(robot, f, odo, [((0.4, 0.1, 0.3), 3.0)], gyro=False)
    assert f.gyro_samples == 0
    assert heading_err(f.pose[2], odo.pose.theta) < math.radians(0.5)
    assert math.hypot(f.pose[0] - odo.pose.x, f.pose[1] - odo.pose.y) < 0.01


def test_covariance_symmetricPositive_growsWithoutMeasurements() -> None:
    robot = Robot()
    f = Fusion(robot.g, FusionNoise())
    drive(robot, f, Odometry(robot.g), [((0.3, 0.0, 0.2), 1.0)])
    P = f.P
    assert (abs(P - P.T) < 1e-12).all()
    import numpy as np
    assert (np.linalg.eigvalsh(P) > -1e-12).all()
    before = f.pose_covariance()[0, 0]
    for _ in range(100):
        f.predict(DT)
    assert f.pose_covariance()[0, 0] > before


def test_imuConfig_absentByDefault_badValuesNameTheField(tmp_path: Path) -> None:
    from omnirt.config import ConfigError
    assert load_robot(SEED_SIM).imu is None  # the golden trajectory's robot stays without one
    p = tmp_path / "r.toml"
    p.write_text(SEED_SIM.read_text() + '\n[imu]\nsource = "board"\nboard = "wheel1"\nrotation_deg = [0, 0, 90]\n')
    imu = load_robot(p).imu
    assert imu is not None and imu.board == "wheel1" and imu.rotation_deg == (0.0, 0.0, 90.0)
    for edit, field in [('source = "spi"', "imu.source"), ('source = "board"\nboard = "nope"', "imu.board"),
                        ('source = "ros2"\nrotation_deg = [0, 0]', "imu.rotation_deg"),
                        ('source = "ros2"\ngyro_noise = 0', "imu.gyro_noise"), ('source = "ros2"\ncolour = 1', "imu.colour")]:
        p.write_text(SEED_SIM.read_text() + f"\n[imu]\n{edit}\n")
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            load_robot(p)
