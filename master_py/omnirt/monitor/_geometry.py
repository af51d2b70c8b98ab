"""What the robot looks like from above: footprint outline and wheel arrows placed at a field pose."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..config import RobotConfig

__all__ = ["WheelShape", "RobotShape", "shape_from_config", "default_shape", "outline", "wheel_arrows", "to_field"]

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class WheelShape:
    number: int  # 1-based
    name: str
    x: float  # m, body frame
    y: float  # m
    drive_deg: float  # direction of the contact point's travel for a positive rotation


@dataclass(frozen=True)
class RobotShape:
    footprint: tuple[float, float]  # m, length (x) × width (y)
    wheels: tuple[WheelShape, ...]

    @property
    def wheel_count(self) -> int:
        return len(self.wheels)


def shape_from_config(cfg: RobotConfig) -> RobotShape:
    wheels = tuple(WheelShape(w.number, w.name, w.x, w.y, w.drive_deg) for w in cfg.wheels)
    return RobotShape(footprint=cfg.chassis.footprint, wheels=wheels)


def default_shape(wheel_count: int, footprint: tuple[float, float] = (0.44, 0.44)) -> RobotShape:
    """A robot known only by name: wheels evenly on a circle (geometry unknown; drawn as a hint)."""
    r = 0.4 * min(footprint)
    wheels = []
    for i in range(wheel_count):
        a = -math.pi / 4 + i * math.tau / max(wheel_count, 1)
        wheels.append(WheelShape(i + 1, f"wheel{i + 1}", r * math.cos(a), r * math.sin(a), math.degrees(a) + 90.0))
    return RobotShape(footprint=footprint, wheels=tuple(wheels))


def to_field(points: F64, x: float, y: float, theta: float) -> F64:
    """Body-frame points (N, 2) to the field frame at pose (x, y, theta)."""
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    out: F64 = points @ rot.T + np.array([x, y])
    return out


def outline(shape: RobotShape, x: float, y: float, theta: float) -> list[F64]:
    """Two strips in the field frame: the closed footprint rectangle (5, 2) and a heading tick
    from the centre to the front edge (2, 2)."""
    hl, hw = shape.footprint[0] / 2.0, shape.footprint[1] / 2.0
    box = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw], [hl, hw]])
    tick = np.array([[0.0, 0.0], [hl, 0.0]])
    return [to_field(box, x, y, theta), to_field(tick, x, y, theta)]


def wheel_arrows(shape: RobotShape, x: float, y: float, theta: float, length: float = 0.08) -> tuple[F64, F64]:
    """Origins (N, 2) at each wheel's contact point and vectors (N, 2) along its positive drive direction."""
    if not shape.wheels:
        empty: F64 = np.zeros((0, 2))
        return empty, empty
    pos = np.array([[w.x, w.y] for w in shape.wheels])
    ang = np.radians([w.drive_deg for w in shape.wheels]) + theta
    vec: F64 = np.stack([np.cos(ang), np.sin(ang)], axis=1) * length
    return to_field(pos, x, y, theta), vec
