"""Paths with timing, and the holonomic tracker that follows them (pure math, field frame).

A path is sampled at time t (s) into a reference pose and its velocity. Built-ins start at the
origin, at rest, and end at rest: a smooth time-scaling ramps the path speed up over
``ramp_s`` and down at the end, so a robot standing still can follow it from the first period.
The tracker: feed-forward of the path velocity plus proportional feedback on x, y and heading.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Callable, Sequence

from .kinematics import ChassisSpeeds

__all__ = ["Reference", "Path", "builtin_path", "csv_path", "BUILTIN_PATHS", "Tracker", "PathError"]

BUILTIN_PATHS = ("square", "circle", "figure8")


class PathError(ValueError):
    """A path cannot be built (bad CSV file, bad parameter); the message says where."""


@dataclass(frozen=True, slots=True)
class Reference:
    """Where the robot should be at time t, and how fast it should move (field frame)."""

    x: float
    y: float
    theta: float
    vx: float
    vy: float
    omega: float


_Curve = Callable[[float], tuple[float, float, float, float, float, float]]


class Path:
    """A reference trajectory: ``sample(t)`` for 0 <= t <= duration (clamped outside)."""

    def __init__(self, name: str, curve: _Curve, length_s: float, ramp_s: float = 1.0,
                 points: Sequence[tuple[float, float]] | None = None) -> None:
        """curve(u) gives (x, y, theta, dx/du, dy/du, dtheta/du) for u in [0, length_s]; the
        path runs u through a smooth ramp so it starts and ends at rest."""
        if not (math.isfinite(length_s) and length_s > 0):
            raise PathError(f"path {name}: duration must be > 0 s, got {length_s!r}")
        self.name = name
        self._curve = curve
        self._len = length_s
        self._ramp = max(0.0, min(ramp_s, length_s / 2))
        # With a ramp of r on each end (speed factor rising as a smoothstep), u advances by r/2
        # during each ramp, so the whole path takes length + r seconds.
        self.duration = length_s + self._ramp
        self.points = list(points) if points is not None else [
            (p[0], p[1]) for p in (curve(length_s * i / 200) for i in range(201))]

    def _u(self, t: float) -> tuple[float, float]:
        """Path parameter u and du/dt at time t."""
        r, total = self._ramp, self.duration
        t = min(max(t, 0.0), total)
        if r <= 0:
            return t, 1.0
        if t < r:  # speed factor 3s²-2s³ with s=t/r; u = integral
            s = t / r
            return r * (s**3 - 0.5 * s**4), 3 * s * s - 2 * s**3
        if t > total - r:
            s = (total - t) / r
            return self._len - r * (s**3 - 0.5 * s**4), 3 * s * s - 2 * s**3
        return t - r / 2, 1.0

    def sample(self, t: float) -> Reference:
        u, du = self._u(t)
        x, y, th, dx, dy, dth = self._curve(u)
        return Reference(x, y, th, dx * du, dy * du, dth * du)


def _circle(radius: float, speed: float) -> tuple[_Curve, float]:
    w = speed / radius

    def c(u: float) -> tuple[float, float, float, float, float, float]:
        a = w * u
        return (radius * math.sin(a), radius * (1 - math.cos(a)), 0.0,
                speed * math.cos(a), speed * math.sin(a), 0.0)
    return c, 2 * math.pi / w


def _figure8(size: float, speed: float) -> tuple[_Curve, float]:
    # Lemniscate of Gerono: x = A sin(wu), y = A sin(wu) cos(wu); peak speed A w sqrt(2) at the
    # crossing, which is set to ``speed``.
    a = size / 2
    w = speed / (a * math.sqrt(2))

    def c(u: float) -> tuple[float, float, float, float, float, float]:
        p = w * u
        return (a * math.sin(p), 0.5 * a * math.sin(2 * p), 0.0,
                a * w * math.cos(p), a * w * math.cos(2 * p), 0.0)
    return c, 2 * math.pi / w


def _square(side: float, speed: float, accel: float = 1.0) -> tuple[_Curve, float]:
    # Four sides, each a trapezoidal speed profile from rest to rest (a holonomic base needs no
    # turning at the corners; the heading stays 0).
    t_acc = speed / accel
    d_acc = 0.5 * accel * t_acc**2
    if 2 * d_acc > side:
        t_acc = math.sqrt(side / accel)
        d_acc = side / 2
        vmax = accel * t_acc
    else:
        vmax = speed
    t_side = 2 * t_acc + (side - 2 * d_acc) / vmax
    dirs = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))
    corners = ((0.0, 0.0), (side, 0.0), (side, side), (0.0, side))

    def c(u: float) -> tuple[float, float, float, float, float, float]:
        k = min(int(u // t_side), 3)
        tau = min(u - k * t_side, t_side)
        if tau < t_acc:
            d, v = 0.5 * accel * tau * tau, accel * tau
        elif tau > t_side - t_acc:
            rem = t_side - tau
            d, v = side - 0.5 * accel * rem * rem, accel * rem
        else:
            d, v = d_acc + vmax * (tau - t_acc), vmax
        (x0, y0), (ux, uy) = corners[k], dirs[k]
        return (x0 + ux * d, y0 + uy * d, 0.0, ux * v, uy * v, 0.0)
    return c, 4 * t_side


def builtin_path(name: str, speed: float = 0.5, size: float = 1.0) -> Path:
    """``square`` (side ``size``), ``circle`` (diameter ``size``) or ``figure8`` (width ``size``)
    at peak speed ``speed`` (m/s), starting at the origin."""
    if not (math.isfinite(speed) and 0 < speed <= 5):
        raise PathError(f"path speed must be in (0, 5] m/s, got {speed!r}")
    if not (math.isfinite(size) and 0.05 <= size <= 50):
        raise PathError(f"path size must be in [0.05, 50] m, got {size!r}")
    if name == "circle":
        curve, length = _circle(size / 2, speed)
        return Path(name, curve, length)
    if name == "figure8":
        curve, length = _figure8(size, speed)
        return Path(name, curve, length)
    if name == "square":
        curve, length = _square(size, speed)
        return Path(name, curve, length, ramp_s=0.0)
    raise PathError(f"unknown path {name!r}; built-ins: {', '.join(BUILTIN_PATHS)}, or a CSV file")


def csv_path(file: str | FilePath) -> Path:
    """A path from a CSV file with a header ``t,x,y`` or ``t,x,y,theta`` (s, m, m, rad); rows
    strictly increasing in t. Positions are interpolated linearly; the velocity is that of each
    segment. Raises PathError naming the file and line."""
    f = str(file)
    try:
        with open(file, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as e:
        raise PathError(f"{f}: cannot be read: {e.strerror or e}") from None
    if not rows:
        raise PathError(f"{f}: empty file (expected a header t,x,y[,theta])")
    header = [h.strip() for h in rows[0]]
    if header[:3] != ["t", "x", "y"] or len(header) > 4 or (len(header) == 4 and header[3] != "theta"):
        raise PathError(f"{f}: line 1: header must be t,x,y or t,x,y,theta, got {','.join(header)}")
    pts: list[tuple[float, float, float, float]] = []
    for i, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise PathError(f"{f}: line {i}: expected {len(header)} values, got {len(row)}")
        try:
            vals = [float(c) for c in row]
        except ValueError:
            raise PathError(f"{f}: line {i}: not a number in {row!r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise PathError(f"{f}: line {i}: values must be finite, got {row!r}")
        t, x, y = vals[:3]
        th = vals[3] if len(vals) == 4 else 0.0
        if pts and t <= pts[-1][0]:
            raise PathError(f"{f}: line {i}: t must increase (got {t} after {pts[-1][0]})")
        pts.append((t, x, y, th))
    if len(pts) < 2:
        raise PathError(f"{f}: needs at least 2 points, got {len(pts)}")
    t0 = pts[0][0]
    pts = [(t - t0, x, y, th) for t, x, y, th in pts]

    def curve(u: float) -> tuple[float, float, float, float, float, float]:
        lo, hi = 0, len(pts) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if pts[mid][0] <= u:
                lo = mid
            else:
                hi = mid
        (ta, xa, ya, tha), (tb, xb, yb, thb) = pts[lo], pts[hi]
        dt = tb - ta
        s = min(max((u - ta) / dt, 0.0), 1.0)
        return (xa + s * (xb - xa), ya + s * (yb - ya), tha + s * (thb - tha),
                (xb - xa) / dt, (yb - ya) / dt, (thb - tha) / dt)

    return Path(FilePath(f).stem, curve, pts[-1][0], ramp_s=0.0, points=[(x, y) for _, x, y, _ in pts])


class Tracker:
    """Holonomic path tracker: field-frame twist = path velocity + gains × pose error.

    k_xy (1/s) and k_theta (1/s) are the feedback gains; the correction is capped at
    ``max_correction`` (m/s) so a large error does not demand a dash."""

    def __init__(self, k_xy: float = 2.0, k_theta: float = 2.0, max_correction: float = 0.3) -> None:
        self.k_xy = k_xy
        self.k_theta = k_theta
        self.max_correction = max_correction

    def command(self, ref: Reference, x: float, y: float, theta: float) -> ChassisSpeeds:
        ex, ey = ref.x - x, ref.y - y
        cx, cy = self.k_xy * ex, self.k_xy * ey
        n = math.hypot(cx, cy)
        if n > self.max_correction:
            cx, cy = cx * self.max_correction / n, cy * self.max_correction / n
        eth = math.remainder(ref.theta - theta, math.tau)
        return ChassisSpeeds(ref.vx + cx, ref.vy + cy, ref.omega + self.k_theta * eth)
