"""Kinematics of holonomic bases (omni and mecanum): pure math, no I/O, SI units.

Body frame per REP-103 (x forward, y left, counter-clockwise positive); wheel speeds in rad/s at
the wheel; wheel order is the order of the geometry's wheel list. See docs/kinematics.md.
"""

from ._chassis import ChassisSpeeds
from ._desaturate import DESATURATE_POLICIES, DesaturatePolicy, desaturate, desaturate_chassis
from ._field import body_to_field, field_to_body
from ._geometry import Geometry, WheelGeometry
from ._limits import ChassisLimiter
from ._presets import mecanum4, omni3, omni4_plus, omni_n, seed_x4
from ._seed import SEED_FULL_SCALE, polar_to_chassis, seed_formula, seed_mix

__all__ = [
    "ChassisSpeeds",
    "WheelGeometry",
    "Geometry",
    "seed_x4",
    "omni3",
    "omni4_plus",
    "mecanum4",
    "omni_n",
    "seed_formula",
    "seed_mix",
    "polar_to_chassis",
    "SEED_FULL_SCALE",
    "desaturate",
    "desaturate_chassis",
    "DesaturatePolicy",
    "DESATURATE_POLICIES",
    "field_to_body",
    "body_to_field",
    "ChassisLimiter",
]
