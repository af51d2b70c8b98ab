"""Fault injection: hardware that differs from what the robot config says.

A fault is written ``kind:wheel[:args]`` (CLI ``--fault``, or ``Fault.parse``):

=====================  ===========================================================
``motor_inverted:N``    motor N wired backwards relative to the config
``encoder_inverted:N``  encoder N wired backwards relative to the config
``dead_motor:N``        motor N produces no torque (the wheel still rolls freely)
``slip:N[:MU]``         wheel N on a slippery patch: friction MU (default 0.05)
``radius:N:R``          wheel N's true radius is R metres (config says otherwise)
``swap:A:B``            wheels A and B are wired to each other's slave (motor and encoder)
``dropout:N[:T0[:DT]]`` encoder N freezes from sim time T0 s (default 0) for DT s (default forever)
``imu_dropout:T0[:DT]`` the IMU sends nothing from sim time T0 s for DT s (default forever)
``imu_bias:B[:T0]``     the gyro's bias steps by B rad/s (about every axis) at sim time T0 s (default 0)
=====================  ===========================================================

The IMU's faults name no wheel (``wheel`` is 0): omnisim._imu applies them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Fault", "FaultError", "FAULT_KINDS", "parse_faults"]

FAULT_KINDS = ("motor_inverted", "encoder_inverted", "dead_motor", "slip", "radius", "swap", "dropout",
               "imu_dropout", "imu_bias")

_DEFAULT_SLIP_MU = 0.05


class FaultError(ValueError):
    """A fault spec is malformed or names a wheel the robot does not have."""


@dataclass(frozen=True, slots=True)
class Fault:
    """One injected fault. ``wheel`` is 1-based; ``other`` is the second wheel of a swap;
    ``value`` is the friction (slip), the true radius (radius), the start time (dropout,
    imu_dropout) or the bias step (imu_bias, at sim time ``at``);
    ``duration`` is the dropout length in seconds (inf = forever)."""

    kind: str
    wheel: int
    other: int = 0
    value: float = 0.0
    duration: float = math.inf
    at: float = 0.0

    @classmethod
    def parse(cls, spec: str, wheel_count: int) -> Fault:
        """Parse ``kind:wheel[:args]``; raises ``FaultError`` naming the spec."""
        parts = spec.strip().split(":")
        kind = parts[0]
        if kind not in FAULT_KINDS:
            raise FaultError(f"fault {spec!r}: unknown kind {kind!r} (one of {', '.join(FAULT_KINDS)})")
        args = parts[1:]

        def wheel(i: int) -> int:
            try:
                n = int(args[i])
            except (IndexError, ValueError):
                raise FaultError(f"fault {spec!r}: needs a wheel number") from None
            if not 1 <= n <= wheel_count:
                raise FaultError(f"fault {spec!r}: wheel {n} is not in 1..{wheel_count}")
            return n

        def num(i: int, default: float | None, lo: float, lo_open: bool) -> float:
            if i >= len(args):
                if default is None:
                    raise FaultError(f"fault {spec!r}: missing argument {i + 1}")
                return default
            try:
                v = float(args[i])
            except ValueError:
                raise FaultError(f"fault {spec!r}: {args[i]!r} is not a number") from None
            if math.isnan(v) or v < lo or (lo_open and v == lo):
                raise FaultError(f"fault {spec!r}: {args[i]!r} must be {'>' if lo_open else '>='} {lo:g}")
            return v

        def arity(most: int) -> None:
            if len(args) > most:
                raise FaultError(f"fault {spec!r}: too many arguments")

        if kind == "imu_dropout":
            arity(2)
            return cls(kind, 0, value=num(0, None, 0.0, False), duration=num(1, math.inf, 0.0, True))
        if kind == "imu_bias":
            arity(2)
            if not args:
                raise FaultError(f"fault {spec!r}: needs the bias step B (rad/s)")
            try:
                b = float(args[0])
            except ValueError:
                raise FaultError(f"fault {spec!r}: {args[0]!r} is not a number") from None
            if not math.isfinite(b) or abs(b) > 1.0:
                raise FaultError(f"fault {spec!r}: the bias step must be within ±1 rad/s")
            return cls(kind, 0, value=b, at=num(1, 0.0, 0.0, False))
        n = wheel(0)
        if kind == "swap":
            arity(2)
            m = wheel(1)
            if m == n:
                raise FaultError(f"fault {spec!r}: a wheel cannot swap with itself")
            return cls(kind, n, other=m)
        if kind == "slip":
            arity(2)
            return cls(kind, n, value=num(1, _DEFAULT_SLIP_MU, 0.0, True))
        if kind == "radius":
            arity(2)
            r = num(1, None, 0.0, True)
            if not math.isfinite(r) or r > 2.0:
                raise FaultError(f"fault {spec!r}: radius must be in (0, 2] m")
            return cls(kind, n, value=r)
        if kind == "dropout":
            arity(3)
            return cls(kind, n, value=num(1, 0.0, 0.0, False), duration=num(2, math.inf, 0.0, True))
        arity(1)
        return cls(kind, n)


def parse_faults(specs: list[str] | tuple[str, ...], wheel_count: int) -> tuple[Fault, ...]:
    """Parse several specs (each may also hold several separated by commas)."""
    out: list[Fault] = []
    for s in specs:
        for part in s.split(","):
            if part.strip():
                out.append(Fault.parse(part, wheel_count))
    return tuple(out)
