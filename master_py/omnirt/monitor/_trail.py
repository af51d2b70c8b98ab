"""A trajectory trail as line-strip segments: decimated by distance, closed every ``seg_points``.

A closed segment is logged once to its own entity (``seg<k>``), so with latest-at queries every
segment logged before the time cursor stays visible and the recording grows linearly; only the
open ``head`` segment (at most ``seg_points`` points) is re-logged as the robot moves.
"""

from __future__ import annotations

import math

__all__ = ["Trail"]


class Trail:
    def __init__(self, min_step: float = 0.01, seg_points: int = 100) -> None:
        self.min_step = min_step  # m between kept points
        self.seg_points = seg_points
        self.head: list[tuple[float, float]] = []
        self.closed = 0  # segments closed so far
        self.dirty = False  # head changed since the last ``take_head``

    def add(self, x: float, y: float) -> list[tuple[float, float]] | None:
        """Add a pose; returns a just-closed segment to log (once), else None."""
        if self.head:
            lx, ly = self.head[-1]
            if math.hypot(x - lx, y - ly) < self.min_step:
                return None
        self.head.append((x, y))
        self.dirty = True
        if len(self.head) >= self.seg_points:
            seg = self.head
            self.head = [seg[-1]]  # the next segment starts where this one ends: no gap
            self.closed += 1
            return seg
        return None

    def take_head(self) -> list[tuple[float, float]] | None:
        """The open segment if it changed since the last call."""
        if not self.dirty:
            return None
        self.dirty = False
        return list(self.head)
