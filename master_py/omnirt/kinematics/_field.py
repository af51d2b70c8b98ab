"""Field-oriented driving: rotate a twist between the field (odometry) frame and the body frame."""

from __future__ import annotations

import math

from ._chassis import ChassisSpeeds
from ._checks import finite

__all__ = ["field_to_body", "body_to_field"]


def field_to_body(chassis: ChassisSpeeds, heading: float) -> ChassisSpeeds:
    """A twist given in the field frame, expressed in the body frame of a robot whose heading is
    ``heading`` (rad, field frame, CCW from field +x). omega is the same in both frames."""
    h = finite("heading", heading)
    c, s = math.cos(h), math.sin(h)
    vx, vy = chassis.vx, chassis.vy
    return ChassisSpeeds(c * vx + s * vy, -s * vx + c * vy, chassis.omega)


def body_to_field(chassis: ChassisSpeeds, heading: float) -> ChassisSpeeds:
    """Inverse of ``field_to_body``: a body-frame twist expressed in the field frame."""
    h = finite("heading", heading)
    c, s = math.cos(h), math.sin(h)
    vx, vy = chassis.vx, chassis.vy
    return ChassisSpeeds(c * vx - s * vy, s * vx + c * vy, chassis.omega)
