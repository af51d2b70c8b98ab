"""ChassisLimiter (accel/jerk limits, direction kept) and field-oriented frame changes."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from omnirt.kinematics import ChassisLimiter, ChassisSpeeds, body_to_field, field_to_body

speeds = st.floats(-5.0, 5.0, allow_nan=False)
twists = st.builds(ChassisSpeeds, speeds, speeds, speeds)
dts = st.floats(1e-4, 0.05)


def _accels(
    prev: ChassisSpeeds, cur: ChassisSpeeds, dt: float
) -> tuple[float, float, float]:
    return ((cur.vx - prev.vx) / dt, (cur.vy - prev.vy) / dt, (cur.omega - prev.omega) / dt)


@given(
    st.lists(st.tuples(twists, dts), min_size=1, max_size=60),
    st.floats(0.1, 10.0),
    st.floats(0.1, 20.0),
)
def test_limiter_never_exceeds_accel(
    steps: list[tuple[ChassisSpeeds, float]], amax: float, alpha: float
) -> None:
    lim = ChassisLimiter(amax, alpha)
    prev = lim.current
    for target, dt in steps:
        cur = lim.step(target, dt)
        ax, ay, aw = _accels(prev, cur, dt)
        assert math.hypot(ax, ay) <= amax * (1 + 1e-9) + 1e-9
        assert abs(aw) <= alpha * (1 + 1e-9) + 1e-9
        prev = cur


@given(
    st.lists(st.tuples(twists, dts), min_size=1, max_size=60),
    st.floats(0.1, 10.0),
    st.floats(0.1, 20.0),
    st.floats(1.0, 100.0),
    st.floats(1.0, 200.0),
)
def test_limiter_never_exceeds_accel_and_jerk(
    steps: list[tuple[ChassisSpeeds, float]],
    amax: float,
    alpha: float,
    jerk: float,
    alpha_jerk: float,
) -> None:
    lim = ChassisLimiter(amax, alpha, max_jerk=jerk, max_alpha_jerk=alpha_jerk)
    prev = lim.current
    pa = (0.0, 0.0, 0.0)
    for target, dt in steps:
        cur = lim.step(target, dt)
        a = _accels(prev, cur, dt)
        assert math.hypot(a[0], a[1]) <= amax * (1 + 1e-9) + 1e-6
        assert abs(a[2]) <= alpha * (1 + 1e-9) + 1e-6
        assert math.hypot(a[0] - pa[0], a[1] - pa[1]) <= jerk * dt * (1 + 1e-9) + 1e-6
        assert abs(a[2] - pa[2]) <= alpha_jerk * dt * (1 + 1e-9) + 1e-6
        prev, pa = cur, a


@given(
    twists,
    st.floats(0.1, 10.0),
    st.floats(0.1, 10.0),
    st.one_of(st.none(), st.floats(1.0, 50.0)),
)
def test_limiter_from_rest_keeps_direction_and_arrives(
    target: ChassisSpeeds, amax: float, alpha: float, jerk: float | None
) -> None:
    lim = ChassisLimiter(amax, alpha, max_jerk=jerk, max_alpha_jerk=jerk)
    dt = 0.01
    for _ in range(20000):
        cur = lim.step(target, dt)
        # Every intermediate translation is parallel to (a fraction of) the target's.
        cross = cur.vx * target.vy - cur.vy * target.vx
        assert abs(cross) <= 1e-9 * max(1.0, target.speed**2)
        assert cur.vx * target.vx + cur.vy * target.vy >= -1e-12
        if cur == target:
            break
    assert lim.current == target


def test_limiter_ramp_values() -> None:
    lim = ChassisLimiter(max_accel=2.0, max_alpha=4.0)
    c = lim.step(ChassisSpeeds(3.0, 4.0, -1.0), 0.1)  # |dv| limited to 0.2 along (0.6, 0.8)
    assert (c.vx, c.vy, c.omega) == pytest.approx((0.12, 0.16, -0.4))
    assert lim.acceleration == pytest.approx((1.2, 1.6, -4.0))
    c = lim.step(ChassisSpeeds(0.12, 0.16, -0.4), 0.1)
    assert c == ChassisSpeeds(0.12, 0.16, -0.4)


def test_limiter_dt_zero_holds_and_bad_dt_refused() -> None:
    lim = ChassisLimiter(1.0, 1.0, initial=ChassisSpeeds(0.5, 0.0, 0.0))
    assert lim.step(ChassisSpeeds(5.0, 0.0, 0.0), 0.0) == ChassisSpeeds(0.5, 0.0, 0.0)
    for bad in (-0.01, math.nan, math.inf):
        with pytest.raises(ValueError, match="dt"):
            lim.step(ChassisSpeeds(), bad)
    lim.reset()
    assert lim.current == ChassisSpeeds()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_accel": 0.0, "max_alpha": 1.0}, "max_accel"),
        ({"max_accel": 1.0, "max_alpha": math.nan}, "max_alpha"),
        ({"max_accel": 1.0, "max_alpha": 1.0, "max_jerk": -1.0}, "max_jerk"),
        ({"max_accel": 1.0, "max_alpha": 1.0, "max_alpha_jerk": math.inf}, "max_alpha_jerk"),
    ],
)
def test_limiter_refuses_bad_limits(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ChassisLimiter(**kwargs)


@given(twists, st.floats(-10.0, 10.0))
def test_field_body_round_trip(t: ChassisSpeeds, heading: float) -> None:
    back = field_to_body(body_to_field(t, heading), heading)
    assert (back.vx, back.vy, back.omega) == pytest.approx((t.vx, t.vy, t.omega), abs=1e-12)


def test_field_to_body_values() -> None:
    # Facing field +y (heading 90°), a field +x command is a rightward (-y) body motion.
    b = field_to_body(ChassisSpeeds(1.0, 0.0, 0.3), math.pi / 2)
    assert (b.vx, b.vy, b.omega) == pytest.approx((0.0, -1.0, 0.3))
    f = body_to_field(ChassisSpeeds(1.0, 0.0, 0.0), math.pi / 2)
    assert (f.vx, f.vy) == pytest.approx((0.0, 1.0))
    with pytest.raises(ValueError, match="heading"):
        field_to_body(ChassisSpeeds(), math.nan)
