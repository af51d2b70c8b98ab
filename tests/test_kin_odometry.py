"""Odometry: exact SE(2) integration of wheel deltas, gyro heading, distance, twist, bad input."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from omnirt.kinematics import ChassisSpeeds, Geometry, mecanum4, omni_n, seed_x4
from omnirt.odometry import Odometry, Pose2d

GEOMETRIES = [seed_x4(), mecanum4(0.3, 0.2, 0.05), omni_n(8, 0.4, 0.05), omni_n(3, 0.2, 0.04)]

speeds = st.floats(-3.0, 3.0, allow_nan=False)
twists = st.builds(ChassisSpeeds, speeds, speeds, st.floats(-6.0, 6.0))
poses = st.builds(Pose2d, st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi))


def _arc(p0: Pose2d, t: ChassisSpeeds, time: float) -> Pose2d:
    """Closed-form pose after holding body twist t for ``time`` seconds from p0 (the circle)."""
    w = t.omega
    if abs(w) < 1e-12:
        bx, by = t.vx * time, t.vy * time
    else:
        # 1 - cos(x) = 2 sin^2(x/2): the direct form cancels to 0 for tiny x.
        s, c = math.sin(w * time) / w, 2.0 * math.sin(0.5 * w * time) ** 2 / w
        bx, by = s * t.vx - c * t.vy, c * t.vx + s * t.vy
    ct, st_ = math.cos(p0.theta), math.sin(p0.theta)
    return Pose2d(p0.x + ct * bx - st_ * by, p0.y + st_ * bx + ct * by, p0.theta + w * time)


def _angle_close(a: float, b: float, tol: float) -> bool:
    return abs(math.remainder(a - b, math.tau)) <= tol


@given(
    g=st.sampled_from(GEOMETRIES),
    t=twists,
    p0=poses,
    dt=st.floats(0.001, 0.2),
    n=st.integers(1, 200),
)
def test_constant_twist_traces_the_exact_arc(
    g: Geometry, t: ChassisSpeeds, p0: Pose2d, dt: float, n: int
) -> None:
    odo = Odometry(g, p0)
    deltas = [w * dt for w in g.to_wheel_speeds(t)]
    for _ in range(n):
        pose = odo.update(deltas, dt=dt)
    ref = _arc(p0, t, n * dt)
    assert pose.x == pytest.approx(ref.x, abs=1e-8)
    assert pose.y == pytest.approx(ref.y, abs=1e-8)
    assert _angle_close(pose.theta, ref.theta, 1e-9)
    assert -math.pi <= pose.theta <= math.pi
    assert odo.distance == pytest.approx(t.speed * n * dt, rel=1e-9, abs=1e-12)
    tw = odo.twist
    assert tw is not None
    assert (tw.vx, tw.vy, tw.omega) == pytest.approx((t.vx, t.vy, t.omega), abs=1e-9)


def test_one_big_step_is_exact_not_euler() -> None:
    # Half a turn at 1 rad/s and 1 m/s forward in a single update: a semicircle of radius 1.
    g = seed_x4()
    odo = Odometry(g)
    pose = odo.update([w * math.pi for w in g.to_wheel_speeds(ChassisSpeeds(1.0, 0.0, 1.0))])
    assert (pose.x, pose.y) == pytest.approx((0.0, 2.0), abs=1e-12)
    assert abs(pose.theta) == pytest.approx(math.pi)
    assert odo.distance == pytest.approx(math.pi)
    assert odo.twist is None


def test_gyro_replaces_wheel_heading() -> None:
    g = seed_x4()
    odo = Odometry(g)
    dt = 0.01
    # Wheels claim a spin of 1 rad/s, the gyro (offset by 2 rad) says the base did not turn.
    deltas = [w * dt for w in g.to_wheel_speeds(ChassisSpeeds(1.0, 0.0, 1.0))]
    odo.reset(Pose2d(0.0, 0.0, 0.5), gyro_yaw=2.0)
    for _ in range(100):
        pose = odo.update(deltas, gyro_yaw=2.0, dt=dt)
    assert pose.theta == pytest.approx(0.5)
    assert (pose.x, pose.y) == pytest.approx((math.cos(0.5), math.sin(0.5)), abs=1e-12)
    tw = odo.twist
    assert tw is not None and tw.omega == 0.0


def test_gyro_first_reading_aligns_to_current_heading() -> None:
    g = seed_x4()
    odo = Odometry(g, Pose2d(0.0, 0.0, 1.0))
    zero = [0.0] * 4
    assert odo.update(zero, gyro_yaw=-3.0).theta == pytest.approx(1.0)
    assert odo.update(zero, gyro_yaw=-2.5).theta == pytest.approx(1.5)
    # A gyro that wraps from +pi to -pi is a small turn, not a full one.
    odo.reset(Pose2d(), gyro_yaw=math.pi - 0.01)
    assert odo.update(zero, gyro_yaw=-math.pi + 0.01).theta == pytest.approx(0.02)


def test_center_of_rotation_does_not_move_the_odometry_origin() -> None:
    g = seed_x4()
    gc = g.with_center_of_rotation(0.3, -0.1)
    deltas = [w * 0.05 for w in g.to_wheel_speeds(ChassisSpeeds(0.4, 0.2, 1.5))]
    a, b = Odometry(g), Odometry(gc)
    for _ in range(10):
        pa, pb = a.update(deltas), b.update(deltas)
    assert (pb.x, pb.y, pb.theta) == pytest.approx((pa.x, pa.y, pa.theta), abs=1e-12)


def test_reset() -> None:
    odo = Odometry(seed_x4())
    odo.update([1.0, 2.0, 3.0, 4.0], dt=0.1)
    odo.reset(Pose2d(1.0, 2.0, 7.0))
    assert odo.pose.x == 1.0 and odo.pose.y == 2.0
    assert odo.pose.theta == pytest.approx(7.0 - 2 * math.pi)
    assert odo.distance == 0.0 and odo.twist is None


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_bad_input_refused_state_unchanged(bad: float) -> None:
    odo = Odometry(seed_x4(), Pose2d(1.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="finite"):
        odo.update([0.1, bad, 0.1, 0.1])
    with pytest.raises(ValueError, match="gyro_yaw"):
        odo.update([0.1, 0.1, 0.1, 0.1], gyro_yaw=bad)
    with pytest.raises(ValueError, match="dt"):
        odo.update([0.1, 0.1, 0.1, 0.1], dt=bad)
    with pytest.raises(ValueError, match="dt"):
        odo.update([0.1, 0.1, 0.1, 0.1], dt=0.0)
    with pytest.raises(ValueError, match="4 entries"):
        odo.update([0.1, 0.1, 0.1])
    assert odo.pose == Pose2d(1.0, 1.0, 0.0) and odo.distance == 0.0


def test_pose_refuses_nan() -> None:
    with pytest.raises(ValueError, match="finite"):
        Pose2d(math.nan, 0.0, 0.0)
