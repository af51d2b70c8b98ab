"""Desaturation: uniform scaling within (per-wheel) limits, direction kept, policies, bad input."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from omnirt.kinematics import (
    ChassisSpeeds,
    Geometry,
    desaturate,
    desaturate_chassis,
    mecanum4,
    omni3,
    omni_n,
    seed_x4,
)

GEOMETRIES = [seed_x4(), omni3(0.2, 0.04), mecanum4(0.3, 0.2, 0.05), omni_n(8, 0.4, 0.05)]

speeds = st.floats(-20.0, 20.0, allow_nan=False)
twists = st.builds(ChassisSpeeds, speeds, speeds, speeds)
geometries = st.sampled_from(GEOMETRIES)


@st.composite
def limits_for(draw: st.DrawFn, g: Geometry) -> float | list[float]:
    if draw(st.booleans()):
        return draw(st.floats(1.0, 200.0))
    return [draw(st.floats(1.0, 200.0)) for _ in range(g.wheel_count)]


def _lims(limits: float | list[float], n: int) -> list[float]:
    return [limits] * n if isinstance(limits, float) else limits


def _within(ws: tuple[float, ...], lims: list[float]) -> bool:
    return all(math.isfinite(w) and abs(w) <= lim for w, lim in zip(ws, lims))


def _parallel(a: tuple[float, float], b: tuple[float, float], tol: float) -> bool:
    """Same direction (or one of them zero)."""
    cross = a[0] * b[1] - a[1] * b[0]
    dot = a[0] * b[0] + a[1] * b[1]
    na, nb = math.hypot(*a), math.hypot(*b)
    slack = tol * na * nb + 1e-12 * (na + nb)  # relative, plus the forward map's rounding
    return abs(cross) <= slack and dot >= -slack


@given(data=st.data(), g=geometries, t=twists)
def test_keep_direction_within_limits_and_parallel(
    data: st.DataObject, g: Geometry, t: ChassisSpeeds
) -> None:
    limits = data.draw(limits_for(g))
    lims = _lims(limits, g.wheel_count)
    raw = g.to_wheel_speeds(t)
    out = desaturate(raw, limits)
    assert _within(out, lims)
    assert desaturate_chassis(g, t, limits) == pytest.approx(out, rel=1e-12, abs=1e-12)
    if all(abs(w) <= lim for w, lim in zip(raw, lims)):
        assert out == raw
        return
    # Uniform scaling: every wheel by the same factor k in (0, 1), so the twist is k * t.
    k = max(abs(o) for o in out) / max(abs(r) for r in raw)
    assert 0.0 < k < 1.0
    assert out == pytest.approx([k * r for r in raw], rel=1e-9, abs=1e-12)
    got = g.to_chassis_speeds(out)
    v = (t.vx, t.vy, t.omega)
    u = (got.vx, got.vy, got.omega)
    assert u == pytest.approx([k * c for c in v], rel=1e-7, abs=1e-9)
    # And the largest ratio wheel sits on its limit.
    assert max(abs(o) / lim for o, lim in zip(out, lims)) == pytest.approx(1.0, abs=1e-9)


@given(data=st.data(), g=geometries, t=twists)
def test_keep_rotation_within_limits_rotation_first(
    data: st.DataObject, g: Geometry, t: ChassisSpeeds
) -> None:
    limits = data.draw(limits_for(g))
    lims = _lims(limits, g.wheel_count)
    out = desaturate_chassis(g, t, limits, "keep_rotation")
    assert _within(out, lims)
    got = g.to_chassis_speeds(out)
    spin = g.to_wheel_speeds(ChassisSpeeds(0.0, 0.0, t.omega))
    spin_fits = all(abs(w) <= lim for w, lim in zip(spin, lims))
    if spin_fits:
        assert got.omega == pytest.approx(t.omega, rel=1e-9, abs=1e-9)
    else:
        # The spin alone is scaled uniformly onto the limits; translation gets what is left.
        worst = max(abs(w) / lim for w, lim in zip(spin, lims))
        assert got.omega == pytest.approx(t.omega / worst, rel=1e-9, abs=1e-9)
    assert _parallel((got.vx, got.vy), (t.vx, t.vy), 1e-7)
    assert got.speed <= t.speed + 1e-9


@given(data=st.data(), g=geometries, t=twists)
def test_keep_translation_within_limits_translation_first(
    data: st.DataObject, g: Geometry, t: ChassisSpeeds
) -> None:
    limits = data.draw(limits_for(g))
    lims = _lims(limits, g.wheel_count)
    out = desaturate_chassis(g, t, limits, "keep_translation")
    assert _within(out, lims)
    got = g.to_chassis_speeds(out)
    move = g.to_wheel_speeds(ChassisSpeeds(t.vx, t.vy, 0.0))
    if all(abs(w) <= lim for w, lim in zip(move, lims)):
        assert (got.vx, got.vy) == pytest.approx((t.vx, t.vy), rel=1e-9, abs=1e-9)
    assert _parallel((got.vx, got.vy), (t.vx, t.vy), 1e-7)
    assert got.omega * t.omega >= 0.0 or abs(got.omega) < 1e-9
    assert abs(got.omega) <= abs(t.omega) + 1e-9


def test_keep_rotation_trades_translation_for_spin() -> None:
    g = seed_x4(half_diagonal=0.25, radius=0.05)
    t = ChassisSpeeds(2.0, 0.0, 4.0)  # spin alone needs 20 rad/s per wheel
    lim = 40.0
    kept = g.to_chassis_speeds(desaturate_chassis(g, t, lim, "keep_rotation"))
    uniform = g.to_chassis_speeds(desaturate_chassis(g, t, lim, "keep_direction"))
    assert kept.omega == pytest.approx(4.0)
    assert uniform.omega < 4.0
    assert 0.0 < kept.vx < 2.0 and kept.vy == pytest.approx(0.0, abs=1e-12)


def test_desaturate_never_clamps_per_wheel() -> None:
    out = desaturate([30.0, -15.0, 5.0, 0.0], 10.0)
    assert out == pytest.approx([10.0, -5.0, 5.0 / 3.0, 0.0])
    assert abs(out[0]) <= 10.0


def test_per_wheel_limits() -> None:
    out = desaturate([10.0, 10.0, 10.0], [20.0, 5.0, 20.0])
    assert out == pytest.approx([5.0, 5.0, 5.0])
    assert out[1] <= 5.0


def test_zero_and_within_limit_pass_unchanged() -> None:
    assert desaturate([0.0, 0.0, 0.0, 0.0], 1.0) == (0.0, 0.0, 0.0, 0.0)
    assert desaturate([0.5, -1.0, 0.25], 1.0) == (0.5, -1.0, 0.25)
    g = seed_x4()
    for policy in ("keep_direction", "keep_rotation", "keep_translation"):
        out = desaturate_chassis(g, ChassisSpeeds(), 1.0, policy)  # type: ignore[arg-type]
        assert out == (0.0,) * 4


def test_desaturate_keep_rotation_via_geometry() -> None:
    g = seed_x4()
    t = ChassisSpeeds(3.0, 1.0, 5.0)
    ws = g.to_wheel_speeds(t)
    a = desaturate(ws, 50.0, "keep_rotation", geometry=g)
    b = desaturate_chassis(g, t, 50.0, "keep_rotation")
    assert a == pytest.approx(b, abs=1e-9)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_bad_wheel_speeds_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="finite"):
        desaturate([1.0, bad, 0.0], 10.0)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_bad_limits_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="limit"):
        desaturate([1.0, 2.0, 3.0], bad)
    with pytest.raises(ValueError, match=r"limit \[1\]"):
        desaturate([1.0, 2.0, 3.0], [1.0, bad, 1.0])
    with pytest.raises(ValueError, match="limit"):
        desaturate_chassis(seed_x4(), ChassisSpeeds(1.0), bad)


def test_limit_count_and_policy_checked() -> None:
    with pytest.raises(ValueError, match="3 entries"):
        desaturate([1.0, 2.0, 3.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="unknown desaturate policy"):
        desaturate([1.0, 2.0, 3.0], 1.0, "clamp")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown desaturate policy"):
        desaturate_chassis(seed_x4(), ChassisSpeeds(), 1.0, "clamp")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="needs the geometry"):
        desaturate([1.0, 2.0, 3.0, 4.0], 1.0, "keep_rotation")
    with pytest.raises(ValueError, match="geometry has 4 wheels"):
        desaturate([1.0, 2.0, 3.0], 1.0, "keep_rotation", geometry=seed_x4())


def test_huge_but_finite_speeds_stay_finite() -> None:
    out = desaturate([1e300, -1e300, 1e299], 10.0)
    assert all(math.isfinite(o) for o in out) and max(abs(o) for o in out) <= 10.0
