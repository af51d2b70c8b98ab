"""Fused odometry: an extended Kalman filter over the planar pose and body twist with the gyro's
bias in its state (docs/fusion.md).

State ``[x, y, θ, vx, vy, ω, b]``: the field pose of the body origin, the body twist, and the
gyro's yaw-rate bias. The twist is a random walk (``accel``, ``alpha``: how fast it may change),
the bias too (``bias_walk``). Each control period:

- ``predict(dt)``: the pose moves by the twist (the Jacobian of the pose step is the only
  non-linear part);
- ``wheels(speeds)``: each wheel's mean speed over the period is its own measurement of the
  twist, ``z_i = M_i · (vx, vy, ω)`` (M the geometry's inverse map). Every wheel is gated against
  the same prediction before any of them is used, so a slipping wheel, whose speed disagrees with
  what the others and the gyro say, is left out by its innovation (``gate`` standard deviations)
  and counted;
- ``gyro(rate)``: ``z = ω + b`` per sample;
- ``still()``: at standstill (no command, every wheel still) the twist is zero, which makes the
  bias observable: the gyro's reading then is its bias.

Linear measurements in a linear part of the state: each update is the Kalman filter's, in the
Joseph form (the covariance stays symmetric and positive). Without gyro samples the filter is
wheel odometry with a covariance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .kinematics import Geometry

__all__ = ["FusionNoise", "Fusion"]

F64 = npt.NDArray[np.float64]
X, Y, TH, VX, VY, W, B = range(7)


@dataclass(frozen=True)
class FusionNoise:
    """The filter's noise figures (``[imu]`` in the robot file): standard deviations."""

    wheel: float = 0.3  # rad/s: one wheel's mean speed over a control period (encoder quantisation, roller ripple)
    gyro: float = 0.005  # rad/s: one gyro sample's white noise
    accel: float = 3.0  # m/s²: how fast the twist's translation changes (about [limits] max_accel): σ of its step, per second
    alpha: float = 10.0  # rad/s²: how fast its rotation changes
    bias_walk: float = 2e-4  # rad/s/√s: the gyro bias's random walk
    bias0: float = 0.05  # rad/s: the bias's uncertainty at start
    gate: float = 3.0  # innovation beyond this many standard deviations: the wheel is left out
    still: float = 1e-3  # m/s and rad/s: the zero twist at standstill


class Fusion:
    """The filter; wheel order as the geometry's."""

    def __init__(self, geometry: Geometry, noise: FusionNoise = FusionNoise()) -> None:
        if geometry.center_of_rotation != (0.0, 0.0):
            geometry = geometry.with_center_of_rotation(0.0, 0.0)
        self.noise = noise
        self.M: F64 = geometry.inverse_matrix  # N x 3: wheel rad/s per (vx, vy, ω)
        self.n = self.M.shape[0]
        self.x: F64 = np.zeros(7)
        self.P: F64 = np.diag([0.0, 0.0, 0.0, 1e-4, 1e-4, 1e-4, noise.bias0 ** 2])
        self.left_out = [0] * self.n  # wheel measurements gated out, per wheel
        self.gyro_samples = 0

    # -- the state ----------------------------------------------------------------------------------

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, θ): θ unwrapped."""
        return float(self.x[X]), float(self.x[Y]), float(self.x[TH])

    @property
    def twist(self) -> tuple[float, float, float]:
        return float(self.x[VX]), float(self.x[VY]), float(self.x[W])

    @property
    def bias(self) -> float:
        return float(self.x[B])

    def pose_covariance(self) -> F64:
        """3 x 3, (x, y, θ)."""
        out: F64 = self.P[:3, :3].copy()
        return out

    def twist_covariance(self) -> F64:
        """3 x 3, (vx, vy, ω)."""
        out: F64 = self.P[3:6, 3:6].copy()
        return out

    # -- the steps ----------------------------------------------------------------------------------

    def predict(self, dt: float) -> None:
        if dt <= 0:
            return
        x = self.x
        c, s = math.cos(x[TH]), math.sin(x[TH])
        vx, vy, w = x[VX], x[VY], x[W]
        # The pose moves by the twist over dt (its value at the start; the update follows each period).
        x[X] += (vx * c - vy * s) * dt
        x[Y] += (vx * s + vy * c) * dt
        x[TH] += w * dt
        F = np.eye(7)
        F[X, TH] = (-vx * s - vy * c) * dt
        F[X, VX], F[X, VY] = c * dt, -s * dt
        F[Y, TH] = (vx * c - vy * s) * dt
        F[Y, VX], F[Y, VY] = s * dt, c * dt
        F[TH, W] = dt
        nz = self.noise
        Q = np.zeros((7, 7))
        Q[VX, VX] = Q[VY, VY] = (nz.accel * dt) ** 2  # the twist moves by up to accel·dt a period
        Q[W, W] = (nz.alpha * dt) ** 2
        Q[B, B] = nz.bias_walk ** 2 * dt
        self.P = F @ self.P @ F.T + Q

    def _update(self, H: F64, z: float, r: float) -> None:
        """One scalar measurement ``z = H · x + v``, var(v) = ``r``."""
        P = self.P
        PH = P @ H
        S = float(H @ PH) + r
        K = PH / S
        self.x += K * (z - float(H @ self.x))
        IKH = np.eye(7) - np.outer(K, H)
        self.P = IKH @ P @ IKH.T + r * np.outer(K, K)

    def wheels(self, speeds: Sequence[float | None]) -> list[bool]:
        """Each wheel's mean speed over the period (rad/s; None: no reading). Every wheel is gated
        against the one prediction, then the ones kept are used. Returns which were used."""
        r = self.noise.wheel ** 2
        readings = []  # (wheel, H, z, within the gate)
        for i, z in enumerate(speeds):
            if z is None:
                continue
            H = np.zeros(7)
            H[VX:W + 1] = self.M[i]
            nu = z - float(H @ self.x)
            readings.append((i, H, z, nu * nu <= self.noise.gate ** 2 * (float(H @ self.P @ H) + r)))
        kept = [rd for rd in readings if rd[3]]
        if len(kept) < max(2, self.n - 2):
            # More than one wheel disagrees at once: the twist changed faster than the model lets
            # it (a push, a collision), not a wheel slipping alone. Use them all.
            kept = readings
        used = [False] * len(speeds)
        for i, H, z, _ in kept:
            used[i] = True
            self._update(H, z, r)
        for i, _, _, _ in readings:
            if not used[i]:
                self.left_out[i] += 1
        return used

    def gyro(self, rate: float) -> None:
        """One gyro sample: body yaw rate (rad/s), bias included."""
        H = np.zeros(7)
        H[W] = H[B] = 1.0
        self._update(H, rate, self.noise.gyro ** 2)
        self.gyro_samples += 1

    def still(self) -> None:
        """The robot stands still (no command, the wheels at rest): its twist is zero."""
        r = self.noise.still ** 2
        for k in (VX, VY, W):
            H = np.zeros(7)
            H[k] = 1.0
            self._update(H, 0.0, r)
