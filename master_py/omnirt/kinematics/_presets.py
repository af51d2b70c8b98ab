"""Ready-made geometries: the club's seed robot and common omni/mecanum layouts."""

from __future__ import annotations

import math

from ._checks import positive
from ._geometry import Geometry, WheelGeometry

__all__ = ["seed_x4", "omni3", "omni4_plus", "mecanum4", "omni_n"]

# The club document gives no dimensions; these are a typical Robocon X base (0.25 m centre to
# wheel, 100 mm omni wheels). Robot configs should state their own.
SEED_HALF_DIAGONAL_M = 0.25
SEED_WHEEL_RADIUS_M = 0.05


def seed_x4(
    half_diagonal: float = SEED_HALF_DIAGONAL_M, radius: float = SEED_WHEEL_RADIUS_M
) -> Geometry:
    """The club's 4-wheel X omni robot, wheels numbered as in the club document.

    half_diagonal: lever arm L (m), body centre to each wheel; the wheels sit at (±a, ±a) with
    a = L / sqrt(2). radius: omni wheel radius (m).

    1 front-right (+a, -a) drive +45°;  2 front-left (+a, +a) drive -45°;
    3 rear-right  (-a, -a) drive -45°;  4 rear-left  (-a, +a) drive +45°.
    With these, rim speeds r*w_i equal the club's V_i for V_theta = omega * L
    (docs/kinematics.md derives it). Forward motion turns every wheel positively.
    """
    lever = positive("half_diagonal", half_diagonal)
    r = positive("radius", radius)
    a = lever / math.sqrt(2.0)
    q = math.pi / 4.0
    return Geometry(
        [
            WheelGeometry(+a, -a, +q, r),
            WheelGeometry(+a, +a, -q, r),
            WheelGeometry(-a, -a, -q, r),
            WheelGeometry(-a, +a, +q, r),
        ]
    )


def omni_n(n: int, radius_m: float, wheel_radius: float, first_angle: float = 0.0) -> Geometry:
    """N >= 3 omni wheels evenly spaced on a circle, each driving along the CCW tangent.

    radius_m: centre-to-wheel distance (m); wheel_radius (m); first_angle: bearing (rad, from
    body +x, CCW) of wheel 1; wheel k+1 is 2*pi/n further CCW. A positive speed on every wheel
    spins the base counter-clockwise.
    """
    if not isinstance(n, int) or n < 3:
        raise ValueError(f"omni_n needs an integer n >= 3 wheels, got {n!r}")
    rad = positive("radius_m", radius_m)
    r = positive("wheel_radius", wheel_radius)
    wheels = []
    for k in range(n):
        phi = first_angle + 2.0 * math.pi * k / n
        wheels.append(
            WheelGeometry(rad * math.cos(phi), rad * math.sin(phi), phi + math.pi / 2.0, r)
        )
    return Geometry(wheels)


def omni3(radius_m: float, wheel_radius: float, first_angle: float = 0.0) -> Geometry:
    """Three omni wheels 120° apart (kiwi drive); wheel 1 at bearing ``first_angle`` (rad)."""
    return omni_n(3, radius_m, wheel_radius, first_angle)


def omni4_plus(radius_m: float, wheel_radius: float) -> Geometry:
    """Four omni wheels in a '+': front, left, rear, right (in that order), CCW tangent drive."""
    return omni_n(4, radius_m, wheel_radius, 0.0)


def mecanum4(lx: float, ly: float, wheel_radius: float) -> Geometry:
    """Four mecanum wheels at (±lx, ±ly) (m), WPILib order: front-left, front-right,
    rear-left, rear-right; all drive forward (+x); rollers in the usual 'O' pattern seen from
    above (roller_angle -45°, +45°, +45°, -45°), so a left strafe spins fl/rr backwards."""
    x = positive("lx", lx)
    y = positive("ly", ly)
    r = positive("wheel_radius", wheel_radius)
    q = math.pi / 4.0
    return Geometry(
        [
            WheelGeometry(+x, +y, 0.0, r, -q),
            WheelGeometry(+x, -y, 0.0, r, +q),
            WheelGeometry(-x, +y, 0.0, r, +q),
            WheelGeometry(-x, -y, 0.0, r, -q),
        ]
    )
