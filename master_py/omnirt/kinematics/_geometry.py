"""Wheel and base geometry, and the inverse/forward maps between body twist and wheel speeds."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from ._chassis import ChassisSpeeds
from ._checks import finite, finite_vector, positive

__all__ = ["WheelGeometry", "Geometry"]

# Singular-value ratio below which the inverse map counts as rank deficient. Far above rounding
# noise (1e-16) and far below any buildable base (a 1 mm lever arm on a 1 m base is 1e-3).
_RANK_RTOL = 1e-9
# |cos(roller_angle)| below this means the wheel transmits (almost) no force.
_MIN_ROLLER_COS = 1e-6

_Row = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class WheelGeometry:
    """One driven wheel.

    x, y: contact point in the body frame (m).
    drive_angle: direction (rad, from body +x, CCW) in which the contact point moves for a
        positive wheel rotation.
    radius: wheel radius (m), > 0.
    roller_angle: 0 for an omni wheel (rollers slide freely along the axle); for mecanum the
        angle (rad) between the rollers' free-sliding direction and the axle, typically ±pi/4.
        The wheel constrains the contact-point velocity only along n = drive direction rotated
        by roller_angle, and wheel speed = (n . v_p) / (radius * cos(roller_angle)).
    """

    x: float
    y: float
    drive_angle: float
    radius: float
    roller_angle: float = 0.0

    def __post_init__(self) -> None:
        finite("wheel x", self.x)
        finite("wheel y", self.y)
        finite("wheel drive_angle", self.drive_angle)
        positive("wheel radius (m)", self.radius)
        finite("wheel roller_angle", self.roller_angle)
        if abs(math.cos(self.roller_angle)) < _MIN_ROLLER_COS:
            raise ValueError(
                f"wheel roller_angle {self.roller_angle!r} rad is ±90°: the rollers slide along "
                "the drive direction and the wheel transmits no force (cos(roller_angle) = 0)"
            )

    def inverse_row(self, cx: float = 0.0, cy: float = 0.0) -> _Row:
        """Coefficients (a, b, c): wheel speed (rad/s) = a*vx + b*vy + c*omega, the twist being
        that of the point (cx, cy) of the body."""
        na = self.drive_angle + self.roller_angle
        nx, ny = math.cos(na), math.sin(na)
        k = 1.0 / (self.radius * math.cos(self.roller_angle))
        px, py = self.x - cx, self.y - cy
        # v_p = v + omega x p = (vx - omega*py, vy + omega*px)
        return (nx * k, ny * k, (px * ny - py * nx) * k)


@dataclass(frozen=True, slots=True, init=False)
class Geometry:
    """A holonomic base: its wheels, in wheel-number order, and the point the twist refers to.

    ``to_wheel_speeds`` (inverse map) is exact; ``to_chassis_speeds`` (forward map) is the least
    squares fit through the pseudo-inverse, so forward(inverse(t)) == t for every twist t.
    A geometry whose inverse map has rank < 3 is refused with a ValueError naming the problem.

    center_of_rotation: the body point (m) whose velocity ChassisSpeeds.vx/vy give, i.e. the
    point a pure omega spins about. The default (0, 0) is the body origin.
    """

    wheels: tuple[WheelGeometry, ...]
    center_of_rotation: tuple[float, float]
    _inverse: tuple[_Row, ...] = field(repr=False, compare=False)
    _forward_cols: tuple[_Row, ...] = field(repr=False, compare=False)

    def __init__(
        self,
        wheels: Sequence[WheelGeometry],
        center_of_rotation: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        ws = tuple(wheels)
        for i, w in enumerate(ws):
            if not isinstance(w, WheelGeometry):
                raise TypeError(f"wheel {i + 1} must be a WheelGeometry, got {type(w).__name__}")
        if len(ws) < 3:
            raise ValueError(
                f"geometry has {len(ws)} wheel(s): a holonomic base needs at least 3 "
                "(rank of the inverse map < 3)"
            )
        if len(center_of_rotation) != 2:
            raise ValueError("center_of_rotation must be (x, y) in metres")
        cx = finite("center_of_rotation x", center_of_rotation[0])
        cy = finite("center_of_rotation y", center_of_rotation[1])
        inverse = tuple(w.inverse_row(cx, cy) for w in ws)
        m = np.array(inverse, dtype=np.float64)
        _check_rank(m, cx, cy)
        pinv = np.linalg.pinv(m)  # 3 x N
        cols = tuple((float(a), float(b), float(c)) for a, b, c in pinv.T)
        object.__setattr__(self, "wheels", ws)
        object.__setattr__(self, "center_of_rotation", (cx, cy))
        object.__setattr__(self, "_inverse", inverse)
        object.__setattr__(self, "_forward_cols", cols)

    # -- maps ---------------------------------------------------------------------------------

    def to_wheel_speeds(self, chassis: ChassisSpeeds) -> tuple[float, ...]:
        """Inverse map: body twist -> each wheel's angular speed (rad/s), in wheel order."""
        vx, vy, w = chassis.vx, chassis.vy, chassis.omega
        return tuple([a * vx + b * vy + c * w for a, b, c in self._inverse])

    def to_chassis_speeds(self, wheel_speeds: Sequence[float]) -> ChassisSpeeds:
        """Forward map: wheel angular speeds (rad/s) -> least-squares body twist.

        Raises ValueError if the count is wrong or any speed is NaN/inf.
        """
        finite_vector("wheel speeds", wheel_speeds, len(self._inverse))
        vx, vy, w = self.forward_raw(wheel_speeds)
        return ChassisSpeeds(vx, vy, w)

    def forward_raw(self, wheel_values: Sequence[float]) -> tuple[float, float, float]:
        """Forward map without checks (wheel_values already validated): per-wheel values
        (speeds, or rotations for odometry) to (x, y, theta) of the body."""
        vx = vy = w = 0.0
        for (a, b, c), s in zip(self._forward_cols, wheel_values):
            vx += a * s
            vy += b * s
            w += c * s
        return vx, vy, w

    # -- derived geometries and views ---------------------------------------------------------

    def with_center_of_rotation(self, x: float, y: float) -> Geometry:
        """The same wheels with the twist referred to body point (x, y) (m)."""
        return Geometry(self.wheels, (x, y))

    @property
    def wheel_count(self) -> int:
        """Number of wheels."""
        return len(self.wheels)

    @property
    def inverse_matrix(self) -> npt.NDArray[np.float64]:
        """N x 3 matrix (copy): wheel rad/s = M @ (vx, vy, omega)."""
        return np.array(self._inverse, dtype=np.float64)

    @property
    def forward_matrix(self) -> npt.NDArray[np.float64]:
        """3 x N matrix (copy), pseudo-inverse of ``inverse_matrix``."""
        return np.array(self._forward_cols, dtype=np.float64).T.copy()

    @property
    def inverse_rows(self) -> tuple[tuple[float, float, float], ...]:
        """Rows of the inverse map as plain floats (the fast path's precomputed coefficients)."""
        return self._inverse

    @property
    def forward_columns(self) -> tuple[tuple[float, float, float], ...]:
        """Columns of the forward map as plain floats: twist = sum_i col_i * wheel_i."""
        return self._forward_cols


def _check_rank(m: npt.NDArray[np.float64], cx: float, cy: float) -> None:
    """Raise ValueError naming why the N x 3 inverse map ``m`` is not of rank 3."""
    s = np.linalg.svd(m, compute_uv=False)
    if s[-1] > _RANK_RTOL * s[0]:
        return
    rank = int(np.sum(s > _RANK_RTOL * s[0]))
    trans = np.linalg.svd(m[:, :2], compute_uv=False)
    if trans[-1] <= _RANK_RTOL * trans[0]:
        raise ValueError(
            f"rank-deficient geometry (inverse map rank {rank} < 3): all wheels push along "
            "parallel directions, so the base cannot translate across them"
        )
    # Translation is fine, so the null twist has omega != 0: a spin about a point that no wheel
    # resists (every wheel's force line passes through it).
    _, _, vt = np.linalg.svd(m)
    vx, vy, w = (float(v) for v in vt[-1])
    px, py = cx - vy / w, cy + vx / w
    raise ValueError(
        f"rank-deficient geometry (inverse map rank {rank} < 3): every wheel's force line "
        f"passes through the body point ({px:.6g}, {py:.6g}) m, so a spin about it moves no wheel"
    )
