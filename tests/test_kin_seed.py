"""The club document's mixer: its four checks, the seed preset's equivalence, the two fixed bugs."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from omnirt.kinematics import ChassisSpeeds, polar_to_chassis, seed_formula, seed_mix, seed_x4

H = math.sqrt(2.0) / 2.0

# The club document's section VI.3 (TH1..TH4): (theta_deg, V_d, V_theta) -> (V1, V2, V3, V4).
SEED_CHECKS = [
    ((0.0, 1.0, 0.0), (H, H, H, H)),
    ((45.0, 1.0, 0.0), (1.0, 0.0, 0.0, 1.0)),
    ((90.0, 1.0, 0.0), (H, -H, -H, H)),
    ((0.0, 0.0, 1.0), (1.0, -1.0, 1.0, -1.0)),
]

finite_angle = st.floats(-720.0, 720.0, allow_nan=False)
unit = st.floats(-1.0, 1.0, allow_nan=False)
scaled = st.floats(-10000.0, 10000.0, allow_nan=False)


@pytest.mark.parametrize(("command", "expected"), SEED_CHECKS)
def test_seed_formula_club_checks_exact(
    command: tuple[float, float, float], expected: tuple[float, ...]
) -> None:
    assert seed_formula(*command) == expected


@pytest.mark.parametrize(("command", "expected"), SEED_CHECKS)
def test_seed_mix_club_checks_at_full_scale(
    command: tuple[float, float, float], expected: tuple[float, ...]
) -> None:
    theta, v_d, v_theta = command
    v_max = 1000.0
    got = seed_mix(theta, v_d * 10000.0, v_theta * 10000.0, v_max)
    # The club's rescaling: the largest wheel is brought to max(|V_d|, |V_theta|) = 10000, so
    # the sqrt(2)/2 cases come out at full speed, in the same proportions.
    peak = max(abs(e) for e in expected)
    assert got == pytest.approx(tuple(e / peak * v_max for e in expected), abs=1e-9)
    assert max(abs(g) for g in got) == v_max


@given(finite_angle, unit, st.floats(-10.0, 10.0), st.floats(0.05, 1.0), st.floats(0.01, 0.2))
def test_seed_preset_inverse_map_equals_seed_formulas(
    theta_deg: float, v_d: float, omega: float, lever: float, radius: float
) -> None:
    geometry = seed_x4(half_diagonal=lever, radius=radius)
    th = math.radians(theta_deg)
    chassis = ChassisSpeeds(v_d * math.cos(th), v_d * math.sin(th), omega)
    rim = [radius * w for w in geometry.to_wheel_speeds(chassis)]
    # V_theta is the rim speed a pure spin gives: omega times the lever arm.
    expected = seed_formula(theta_deg, v_d, omega * lever)
    assert rim == pytest.approx(expected, abs=1e-9)


def test_seed_mix_v4_largest_uses_true_maximum() -> None:
    """Regression (club bug): `if (V4_abs>Vmax) Vmax=V3_abs;` picked |V3| when |V4| was largest."""
    # theta 45°, V_d 6000, V_theta -6000: V = (0, 6000, -6000, 12000); the club's Vmax was 6000,
    # so nothing was rescaled and V4 went out at 120 % of full scale.
    raw = seed_formula(45.0, 6000.0, -6000.0)
    assert raw == pytest.approx((0.0, 6000.0, -6000.0, 12000.0))
    got = seed_mix(45.0, 6000.0, -6000.0, 1000.0)
    assert got == pytest.approx((0.0, 500.0, -500.0, 1000.0))
    assert max(abs(g) for g in got) <= 1000.0


def test_seed_mix_zero_command_gives_zeros_not_nan() -> None:
    """Regression (club bug): a zero command computed Temp = 0 / Vmax with Vmax = 0."""
    assert seed_mix(0.0, 0.0, 0.0, 1000.0) == (0.0, 0.0, 0.0, 0.0)
    assert seed_mix(123.0, 0.0, 0.0, 1000.0) == (0.0, 0.0, 0.0, 0.0)


@given(finite_angle, scaled, scaled, st.floats(0.0, 5000.0))
def test_seed_mix_within_motor_range_and_proportional(
    theta: float, v_d: float, v_theta: float, v_max: float
) -> None:
    got = seed_mix(theta, v_d, v_theta, v_max)
    assert all(math.isfinite(g) and abs(g) <= v_max * (1 + 1e-12) for g in got)
    raw = seed_formula(theta, v_d, v_theta)
    peak = max(abs(r) for r in raw)
    if peak > 0.0 and v_max > 0.0:
        ratio = max(abs(g) for g in got) / v_max
        assert got == pytest.approx(tuple(r / peak * ratio * v_max for r in raw), abs=1e-6)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_seed_functions_refuse_non_finite(bad: float) -> None:
    with pytest.raises(ValueError, match="finite"):
        seed_formula(bad, 1.0, 0.0)
    with pytest.raises(ValueError, match="v_d"):
        seed_mix(0.0, bad, 0.0, 1000.0)
    with pytest.raises(ValueError, match="v_theta"):
        seed_mix(0.0, 0.0, bad, 1000.0)
    with pytest.raises(ValueError, match="v_max"):
        seed_mix(0.0, 0.0, 0.0, bad)


def test_seed_mix_refuses_out_of_range() -> None:
    with pytest.raises(ValueError, match=r"v_d must be in \[-10000, 10000\]"):
        seed_mix(0.0, 10000.5, 0.0, 1000.0)
    with pytest.raises(ValueError, match="v_theta"):
        seed_mix(0.0, 0.0, -20000.0, 1000.0)


def test_polar_to_chassis_si() -> None:
    c = polar_to_chassis(90.0, 5000.0, -10000.0, 10000.0, 2.0, 3.0)
    assert c == ChassisSpeeds(0.0, 1.0, -3.0)
    c = polar_to_chassis(0.0, 1.0, 0.0, 1.0, 1.5, 3.0)
    assert c == ChassisSpeeds(1.5, 0.0, 0.0)
    c = polar_to_chassis(-135.0, 1.0, 0.0, 1.0, 1.0, 1.0)
    assert (c.vx, c.vy) == pytest.approx((-H, -H))


def test_polar_to_chassis_with_seed_scaling_matches_seed_formula() -> None:
    # max_omega = max_speed / L makes V_theta mean rim speed, as in the club's formulas.
    lever, radius, max_speed = 0.3, 0.05, 2.0
    g = seed_x4(lever, radius)
    c = polar_to_chassis(30.0, 4000.0, 2500.0, 10000.0, max_speed, max_speed / lever)
    rim = [radius * w for w in g.to_wheel_speeds(c)]
    expected = [v / 10000.0 * max_speed for v in seed_formula(30.0, 4000.0, 2500.0)]
    assert rim == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((0.0, 1.5, 0.0, 1.0, 1.0, 1.0), "v_d"),
        ((0.0, 0.0, -1.5, 1.0, 1.0, 1.0), "v_theta"),
        ((0.0, 0.0, 0.0, 0.0, 1.0, 1.0), "full_scale"),
        ((0.0, 0.0, 0.0, 1.0, -1.0, 1.0), "max_speed"),
        ((0.0, 0.0, 0.0, 1.0, 1.0, math.nan), "max_omega"),
        ((math.inf, 0.0, 0.0, 1.0, 1.0, 1.0), "theta_deg"),
        ((0.0, math.nan, 0.0, 1.0, 1.0, 1.0), "v_d"),
    ],
)
def test_polar_to_chassis_refuses_bad_input(args: tuple[float, ...], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        polar_to_chassis(*args)
