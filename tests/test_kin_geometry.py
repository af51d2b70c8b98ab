"""Geometry: inverse/forward maps, presets, a published mecanum reference, refused geometries."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from omnirt.kinematics import (
    ChassisSpeeds,
    Geometry,
    WheelGeometry,
    mecanum4,
    omni3,
    omni4_plus,
    omni_n,
    seed_x4,
)

PRESETS = {
    "seed_x4": seed_x4(),
    "omni3": omni3(0.2, 0.04),
    "omni4_plus": omni4_plus(0.25, 0.05),
    "mecanum4": mecanum4(0.3, 0.25, 0.076),
    "omni_n5": omni_n(5, 0.3, 0.05, first_angle=0.1),
    "omni_n8": omni_n(8, 0.4, 0.05),
}

speeds = st.floats(-5.0, 5.0, allow_nan=False)
twists = st.builds(ChassisSpeeds, speeds, speeds, speeds)


def _close(a: ChassisSpeeds, b: ChassisSpeeds, tol: float = 1e-9) -> bool:
    return (
        abs(a.vx - b.vx) <= tol and abs(a.vy - b.vy) <= tol and abs(a.omega - b.omega) <= tol
    )


@pytest.mark.parametrize("name", sorted(PRESETS))
@given(t=twists)
def test_forward_of_inverse_is_identity_on_presets(name: str, t: ChassisSpeeds) -> None:
    g = PRESETS[name]
    assert _close(g.to_chassis_speeds(g.to_wheel_speeds(t)), t)


@st.composite
def random_geometries(draw: st.DrawFn) -> Geometry:
    n = draw(st.integers(3, 8))
    coord = st.floats(-1.0, 1.0, allow_nan=False)
    wheels = [
        WheelGeometry(
            draw(coord),
            draw(coord),
            draw(st.floats(-math.pi, math.pi)),
            draw(st.floats(0.01, 0.2)),
            draw(st.sampled_from([0.0, math.pi / 4, -math.pi / 4, draw(st.floats(-1.2, 1.2))])),
        )
        for _ in range(n)
    ]
    cor = (draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5)))
    try:
        g = Geometry(wheels, cor)
    except ValueError:
        assume(False)
        raise
    assume(np.linalg.cond(g.inverse_matrix) < 1e5)
    return g


@given(g=random_geometries(), t=twists)
def test_forward_of_inverse_is_identity_on_random_geometries(g: Geometry, t: ChassisSpeeds) -> None:
    assert _close(g.to_chassis_speeds(g.to_wheel_speeds(t)), t, 1e-7)


def test_matrices_are_pseudo_inverses() -> None:
    for g in PRESETS.values():
        m, f = g.inverse_matrix, g.forward_matrix
        assert m.shape == (g.wheel_count, 3) and f.shape == (3, g.wheel_count)
        assert np.allclose(f @ m, np.eye(3), atol=1e-12)


def test_general_transmission_formula() -> None:
    # wheel speed = (n . (v + omega x p)) / (r cos(beta)), n = drive direction rotated by beta.
    w = WheelGeometry(0.2, -0.1, 0.3, 0.05, 0.5)
    vx, vy, om = 0.7, -0.4, 1.3
    vpx, vpy = vx - om * w.y, vy + om * w.x
    n = (math.cos(0.3 + 0.5), math.sin(0.3 + 0.5))
    a, b, c = w.inverse_row()
    assert a * vx + b * vy + c * om == pytest.approx(
        (n[0] * vpx + n[1] * vpy) / (0.05 * math.cos(0.5))
    )


def test_seed_preset_layout() -> None:
    g = seed_x4(half_diagonal=math.sqrt(2.0) * 0.2, radius=0.05)
    a = 0.2
    expected = [(a, -a, 45.0), (a, a, -45.0), (-a, -a, -45.0), (-a, a, 45.0)]
    for w, (x, y, deg) in zip(g.wheels, expected):
        assert (w.x, w.y) == pytest.approx((x, y))
        assert math.degrees(w.drive_angle) == pytest.approx(deg)
        assert w.radius == 0.05 and w.roller_angle == 0.0
    # Forward motion turns every wheel positively (the club's calibration check).
    assert all(s > 0 for s in g.to_wheel_speeds(ChassisSpeeds(1.0, 0.0, 0.0)))


@given(twists, st.floats(0.05, 1.0), st.floats(0.05, 1.0), st.floats(0.02, 0.2))
def test_mecanum_matches_wpilib_reference(
    t: ChassisSpeeds, lx: float, ly: float, r: float
) -> None:
    """Reference: WPILib MecanumDriveKinematics, inverse kinematics as documented in
    docs.wpilib.org "Mecanum Drive Kinematics" and the class API docs (wpimath): wheel order
    front-left, front-right, rear-left, rear-right, wheel i at (x_i, y_i) from the robot centre,
        v_fl = vx - vy - (x_fl + y_fl) * omega
        v_fr = vx + vy + (x_fr - y_fr) * omega
        v_rl = vx + vy + (x_rl - y_rl) * omega
        v_rr = vx - vy - (x_rr + y_rr) * omega
    in wheel surface speed (m/s). Written from the equations, not from WPILib code."""
    pos = {"fl": (lx, ly), "fr": (lx, -ly), "rl": (-lx, ly), "rr": (-lx, -ly)}
    ref = [
        t.vx - t.vy - (pos["fl"][0] + pos["fl"][1]) * t.omega,
        t.vx + t.vy + (pos["fr"][0] - pos["fr"][1]) * t.omega,
        t.vx + t.vy + (pos["rl"][0] - pos["rl"][1]) * t.omega,
        t.vx - t.vy - (pos["rr"][0] + pos["rr"][1]) * t.omega,
    ]
    got = [r * w for w in mecanum4(lx, ly, r).to_wheel_speeds(t)]
    assert got == pytest.approx(ref, abs=1e-9)


def test_mecanum_strafe_left_pattern() -> None:
    g = mecanum4(0.3, 0.3, 0.05)
    fl, fr, rl, rr = g.to_wheel_speeds(ChassisSpeeds(0.0, 1.0, 0.0))
    assert fl < 0 and fr > 0 and rl > 0 and rr < 0


def test_omni_n_spin_turns_every_wheel_equally() -> None:
    for n in (3, 4, 6, 8):
        g = omni_n(n, 0.3, 0.05)
        ws = g.to_wheel_speeds(ChassisSpeeds(0.0, 0.0, 1.0))
        assert ws == pytest.approx([0.3 / 0.05] * n)


@given(twists, st.floats(-0.5, 0.5), st.floats(-0.5, 0.5))
def test_center_of_rotation_is_a_change_of_reference_point(
    t: ChassisSpeeds, cx: float, cy: float
) -> None:
    g = seed_x4()
    gc = g.with_center_of_rotation(cx, cy)
    # The same rigid motion referred to the origin: v_o = v_c + omega x (0 - c).
    at_origin = ChassisSpeeds(t.vx + t.omega * cy, t.vy - t.omega * cx, t.omega)
    assert gc.to_wheel_speeds(t) == pytest.approx(g.to_wheel_speeds(at_origin), abs=1e-9)
    assert _close(gc.to_chassis_speeds(gc.to_wheel_speeds(t)), t)


def test_spin_about_a_wheel_leaves_that_wheel_still() -> None:
    g = seed_x4()
    w1 = g.wheels[0]
    ws = g.with_center_of_rotation(w1.x, w1.y).to_wheel_speeds(ChassisSpeeds(0.0, 0.0, 2.0))
    assert ws[0] == pytest.approx(0.0, abs=1e-12)
    assert all(abs(s) > 1.0 for s in ws[1:])


# -- refused geometries --------------------------------------------------------------------


def test_fewer_than_three_wheels_refused() -> None:
    with pytest.raises(ValueError, match=r"2 wheel\(s\).*at least 3"):
        Geometry(seed_x4().wheels[:2])
    with pytest.raises(ValueError, match="at least 3"):
        Geometry([])


def test_parallel_wheels_refused() -> None:
    wheels = [WheelGeometry(x, y, 0.3, 0.05) for x, y in ((0, 0), (1, 0), (0, 1), (-1, -1))]
    with pytest.raises(ValueError, match="rank 2 < 3.*parallel"):
        Geometry(wheels)


def test_concurrent_force_lines_refused() -> None:
    # Three wheels on a circle about (0.1, 0.2), each driving radially: no wheel resists a spin.
    cx, cy = 0.1, 0.2
    wheels = [
        WheelGeometry(cx + 0.3 * math.cos(p), cy + 0.3 * math.sin(p), p, 0.05)
        for p in (0.0, 2.0, 4.0)
    ]
    with pytest.raises(ValueError, match=r"rank 2 < 3.*\(0\.1, 0\.2\)"):
        Geometry(wheels)


def test_zero_radius_refused() -> None:
    with pytest.raises(ValueError, match="radius"):
        WheelGeometry(0.1, 0.1, 0.0, 0.0)
    with pytest.raises(ValueError, match="radius"):
        seed_x4(radius=-0.05)


@pytest.mark.parametrize("beta", [math.pi / 2, -math.pi / 2, 3 * math.pi / 2])
def test_roller_angle_90_degrees_refused(beta: float) -> None:
    with pytest.raises(ValueError, match="roller_angle.*no force"):
        WheelGeometry(0.1, 0.1, 0.0, 0.05, beta)


@pytest.mark.parametrize("field", ["x", "y", "drive_angle", "radius", "roller_angle"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_wheel_field_refused(field: str, bad: float) -> None:
    kw = {"x": 0.1, "y": 0.1, "drive_angle": 0.0, "radius": 0.05, "roller_angle": 0.0}
    kw[field] = bad
    with pytest.raises(ValueError, match=field.replace("_", ".")):
        WheelGeometry(**kw)


def test_bad_center_of_rotation_refused() -> None:
    with pytest.raises(ValueError, match="center_of_rotation"):
        Geometry(seed_x4().wheels, (math.nan, 0.0))


def test_omni_n_needs_three() -> None:
    with pytest.raises(ValueError, match="n >= 3"):
        omni_n(2, 0.3, 0.05)


def test_forward_map_refuses_bad_wheel_speeds() -> None:
    g = seed_x4()
    with pytest.raises(ValueError, match="4 entries"):
        g.to_chassis_speeds([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"entries \[2\]"):
        g.to_chassis_speeds([1.0, 2.0, math.nan, 3.0])


def test_chassis_speeds_refuse_nan() -> None:
    with pytest.raises(ValueError, match="finite"):
        ChassisSpeeds(math.nan, 0.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        ChassisSpeeds(0.0, 0.0, math.inf)


def test_geometry_is_immutable_and_comparable() -> None:
    g = seed_x4()
    with pytest.raises(AttributeError):
        g.wheels = ()  # type: ignore[misc]
    assert g == seed_x4() and hash(g) == hash(seed_x4())
    assert g != seed_x4(radius=0.06)
