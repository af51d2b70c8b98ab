"""ChassisSpeeds: the body twist every kinematics function speaks."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ChassisSpeeds"]


@dataclass(frozen=True, slots=True)
class ChassisSpeeds:
    """Planar body twist, REP-103 body frame (x forward, y left, counter-clockwise positive).

    vx: forward speed (m/s); vy: leftward speed (m/s); omega: yaw rate (rad/s).
    Every field must be finite: a NaN can never enter the kinematics through this type.
    """

    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.vx) and math.isfinite(self.vy) and math.isfinite(self.omega)):
            raise ValueError(
                f"ChassisSpeeds fields must be finite, got vx={self.vx!r}, vy={self.vy!r}, "
                f"omega={self.omega!r}"
            )

    @property
    def speed(self) -> float:
        """Magnitude of the translation velocity (m/s)."""
        return math.hypot(self.vx, self.vy)

    def scaled(self, k: float) -> ChassisSpeeds:
        """This twist multiplied by ``k`` (all three components)."""
        return ChassisSpeeds(self.vx * k, self.vy * k, self.omega * k)
