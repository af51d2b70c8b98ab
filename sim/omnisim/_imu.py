"""The simulator's IMU: what a chip on the chassis reads, from the chassis's true motion.

Planar truth (the chassis moves on the floor): angular velocity (0, 0, ω) and acceleration
(ax, ay, 0) in the body frame, gravity along -z. The chip measures, in its own axes (``[imu]
rotation_deg``: roll, pitch, yaw of its axes in the body frame, applied z-y-x):

    gyro  = (1 + scale) · Rᵀ ω_body + bias + white noise;   bias += random walk
    accel = Rᵀ (a_body + g ẑ) + white noise               (specific force: +9.81 up at rest)

Faults (``--fault``, omnisim._faults): ``imu_dropout:T0[:DT]`` (no samples from sim time T0 for
DT s, default forever), ``imu_bias:B[:T0]`` (the gyro's bias steps by B rad/s about every axis at
T0, default 0). Seeded: a run is repeatable.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["ImuModel", "ImuSample", "mount_matrix", "GRAVITY"]

GRAVITY = 9.80665


def mount_matrix(rotation_deg: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
    """R (3 x 3, rows): body vector = R · chip vector, for roll, pitch, yaw (degrees), z-y-x."""
    r, p, y = (math.radians(a) for a in rotation_deg)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return ((cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
            (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
            (-sp, cp * sr, cp * cr))


def _to_chip(R: tuple[tuple[float, float, float], ...], v: Sequence[float]) -> tuple[float, float, float]:
    """Rᵀ · v: a body vector in the chip's axes."""
    return (R[0][0] * v[0] + R[1][0] * v[1] + R[2][0] * v[2],
            R[0][1] * v[0] + R[1][1] * v[1] + R[2][1] * v[2],
            R[0][2] * v[0] + R[1][2] * v[1] + R[2][2] * v[2])


@dataclass(frozen=True)
class ImuSample:
    t: float  # sim time, s
    gyro: tuple[float, float, float]  # rad/s, chip axes
    accel: tuple[float, float, float]  # m/s², chip axes


class ImuModel:
    """One chip. ``sample(t, omega, accel_body)`` at each of its sample times: None during a dropout."""

    def __init__(self, rotation_deg: Sequence[float] = (0.0, 0.0, 0.0), gyro_noise: float = 0.005,
                 gyro_bias: float = 0.0, gyro_bias_walk: float = 2e-4, gyro_scale: float = 0.0,
                 accel_noise: float = 0.05, rate_hz: float = 100.0, seed: int = 7,
                 dropout: tuple[float, float] | None = None, bias_step: tuple[float, float] | None = None) -> None:
        self.R = mount_matrix(rotation_deg)
        self.gyro_noise, self.walk, self.scale, self.accel_noise = gyro_noise, gyro_bias_walk, gyro_scale, accel_noise
        self.dt = 1.0 / rate_hz
        self.bias = [gyro_bias] * 3
        self.rng = random.Random(seed)
        self.dropout = dropout  # (t0, duration)
        self.bias_step = bias_step  # (b, t0)
        self._stepped = False

    def sample(self, t: float, omega: float, accel_body: Sequence[float]) -> ImuSample | None:
        g = self.rng.gauss
        step = self.walk * math.sqrt(self.dt)
        self.bias = [b + g(0.0, step) for b in self.bias]
        if self.bias_step is not None and not self._stepped and t >= self.bias_step[1]:
            self.bias = [b + self.bias_step[0] for b in self.bias]
            self._stepped = True
        if self.dropout is not None and self.dropout[0] <= t < self.dropout[0] + self.dropout[1]:
            return None
        w = _to_chip(self.R, (0.0, 0.0, omega))
        f = _to_chip(self.R, (accel_body[0], accel_body[1], GRAVITY))
        gyro = tuple((1 + self.scale) * x + b + g(0.0, self.gyro_noise) for x, b in zip(w, self.bias))
        accel = tuple(x + g(0.0, self.accel_noise) for x in f)
        return ImuSample(t, gyro, accel)  # type: ignore[arg-type]
