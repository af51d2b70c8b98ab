"""The club document's mixer (normalised units), with its two bugs fixed, and the cmd/polar door."""

from __future__ import annotations

import math

from ._chassis import ChassisSpeeds
from ._checks import finite, non_negative, positive

__all__ = ["seed_formula", "seed_mix", "polar_to_chassis", "SEED_FULL_SCALE"]

SEED_FULL_SCALE = 10000.0
"""The club's normalised range: V_d, V_theta and every V_i live in [-10000, 10000]."""

_HALF_SQRT2 = math.sqrt(0.5)


def _sincos_deg(deg: float) -> tuple[float, float]:
    """(sin, cos) of an angle in degrees, exact at every multiple of 45° (so the club's checks
    give exact 0, ±1 and ±sqrt(2)/2 rather than 6e-17 residues)."""
    q = round(deg / 90.0)
    r = deg - 90.0 * q  # in [-45, 45]
    if r == 0.0:
        s, c = 0.0, 1.0
    elif r == 45.0:
        s, c = _HALF_SQRT2, _HALF_SQRT2
    elif r == -45.0:
        s, c = -_HALF_SQRT2, _HALF_SQRT2
    else:
        rr = math.radians(r)
        s, c = math.sin(rr), math.cos(rr)
    quadrant = int(q) % 4
    if quadrant == 0:
        return s, c
    # 0.0 - x rather than -x: an exact zero stays +0.0.
    if quadrant == 1:
        return c, 0.0 - s
    if quadrant == 2:
        return 0.0 - s, 0.0 - c
    return 0.0 - c, s


def seed_formula(theta_deg: float, v_d: float, v_theta: float) -> tuple[float, float, float, float]:
    """The club's four wheel formulas, nothing else (any consistent units):

    V1 = V_d sin(th + 45°) + V_th    V2 = V_d cos(th + 45°) - V_th
    V3 = V_d cos(th + 45°) + V_th    V4 = V_d sin(th + 45°) - V_th

    theta_deg: direction of travel (deg, 0 forward, 90 left); v_d: translation speed;
    v_theta: rotation speed, positive counter-clockwise. Raises ValueError on NaN/inf.
    """
    th = finite("theta_deg", theta_deg)
    vd = finite("v_d", v_d)
    vt = finite("v_theta", v_theta)
    s, c = _sincos_deg(math.fmod(th, 360.0) + 45.0)
    a, b = vd * s, vd * c
    return (a + vt, b - vt, b + vt, a - vt)


def seed_mix(
    theta_deg: float, v_d: float, v_theta: float, v_max: float
) -> tuple[float, float, float, float]:
    """The club's Robot_Move_PID mixing, bugs fixed: formulas, rescaling, motor units.

    v_d, v_theta in [-10000, 10000] (ValueError outside, or on NaN/inf); v_max >= 0 is the
    motor-unit value of full speed. After the formulas, if the largest |V_i| exceeds 10000 all
    four are scaled by 10000/max; otherwise all four are scaled so the largest equals
    max(|v_d|, |v_theta|); the result is multiplied by v_max/10000.

    Fixed, not copied: the club's maximum search assigned |V3| when |V4| was larger (we use the
    true maximum), and a zero command divided 0 by 0 (we return zeros).
    """
    for name, v in (("v_d", v_d), ("v_theta", v_theta)):
        if not abs(finite(name, v)) <= SEED_FULL_SCALE:
            raise ValueError(f"{name} must be in [-10000, 10000], got {v!r}")
    vmax_out = non_negative("v_max", v_max)
    wheels = seed_formula(theta_deg, v_d, v_theta)
    peak = max(abs(v) for v in wheels)
    if peak == 0.0:
        return (0.0, 0.0, 0.0, 0.0)
    # The peak wheel's normalised value after the club's rescaling, then in motor units; each
    # wheel is V_i / peak * that, so the peak wheel lands exactly on it.
    top = SEED_FULL_SCALE if peak > SEED_FULL_SCALE else max(abs(v_d), abs(v_theta))
    out = top * vmax_out / SEED_FULL_SCALE
    v1, v2, v3, v4 = wheels
    return (v1 / peak * out, v2 / peak * out, v3 / peak * out, v4 / peak * out)


def polar_to_chassis(
    theta_deg: float,
    v_d: float,
    v_theta: float,
    full_scale: float,
    max_speed: float,
    max_omega: float,
) -> ChassisSpeeds:
    """Seed-style polar command (normalised) -> SI body twist, for the cmd/polar door.

    theta_deg: direction of travel in the body frame (deg, 0 forward, 90 left);
    v_d, v_theta: in [-full_scale, full_scale], positive v_theta counter-clockwise;
    full_scale > 0 (1 or 10000 in the club document); max_speed (m/s) and max_omega (rad/s)
    >= 0 are what full scale means. For the seed's proportions (V_theta in rim-speed units)
    use max_omega = max_speed / lever_arm.
    Refusal policy: NaN/inf or |v_d|, |v_theta| > full_scale raise ValueError (no clamping).
    """
    fs = positive("full_scale", full_scale)
    for name, v in (("v_d", v_d), ("v_theta", v_theta)):
        if not abs(finite(name, v)) <= fs:
            raise ValueError(f"{name} must be in [-{fs:g}, {fs:g}], got {v!r}")
    ms = non_negative("max_speed", max_speed)
    mo = non_negative("max_omega", max_omega)
    s, c = _sincos_deg(math.fmod(finite("theta_deg", theta_deg), 360.0))
    speed = v_d / fs * ms
    return ChassisSpeeds(speed * c, speed * s, v_theta / fs * mo)
