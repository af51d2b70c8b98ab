"""Quadrature encoder as the hardware counter sees it: quantized, optionally noisy, wrapping u32."""

from __future__ import annotations

import math
import random

__all__ = ["Encoder"]

_TWO_PI = 2.0 * math.pi


class Encoder:
    """Counter for one wheel.

    counts_per_rev: counts per wheel revolution (gearing included).
    inverted: wired backwards (counts down for a positive wheel rotation).
    noise: standard deviation (counts) of gaussian jitter added before quantization.
    dropout: (start_s, end_s) sim-time window in which the counter freezes; ``None`` for none.
    """

    __slots__ = ("_scale", "_sign", "_noise", "_rng", "_drop", "_count")

    def __init__(self, counts_per_rev: float, inverted: bool, noise: float, rng: random.Random,
                 dropout: tuple[float, float] | None = None) -> None:
        self._scale = counts_per_rev / _TWO_PI
        self._sign = -1 if inverted else 1
        self._noise = noise
        self._rng = rng
        self._drop = dropout
        self._count = 0

    def sample(self, angle: float, time_s: float) -> int:
        """Update from the wheel's true accumulated angle (rad) at sim time ``time_s``;
        return the signed count (floor of angle in counts, times the wiring sign)."""
        d = self._drop
        if d is not None and d[0] <= time_s < d[1]:
            return self._count
        c = angle * self._scale
        if self._noise > 0.0:
            c += self._rng.gauss(0.0, self._noise)
        self._count = self._sign * math.floor(c)
        return self._count

    @property
    def noisy(self) -> bool:
        """Whether samples add gaussian jitter (drawn from the world's random generator)."""
        return self._noise > 0.0

    def constants(self) -> tuple[float, int, tuple[float, float] | None]:
        """(counts per radian, wiring sign, dropout window): what ``sample`` computes from, for
        the C step's sampler (which takes noise-free encoders only)."""
        return self._scale, self._sign, self._drop

    def restore(self, count: int) -> None:
        """Take ``count`` as the last sample (one the C sampler computed by ``sample``'s rule)."""
        self._count = count

    @property
    def count(self) -> int:
        """Last sampled signed count (no wrap)."""
        return self._count

    @property
    def raw(self) -> int:
        """Last sampled count as the u32 hardware register (wraps at 2³²)."""
        return self._count & 0xFFFFFFFF
