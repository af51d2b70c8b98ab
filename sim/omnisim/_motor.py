"""DC gearmotor model, reduced to the wheel shaft (no inductance).

All constants are at the wheel: torque in N·m, speed in rad/s, inertia in kg·m².
"""

from __future__ import annotations

from dataclasses import dataclass

from omnirt.config import MotorConfig

__all__ = ["MotorModel"]


@dataclass(frozen=True, slots=True)
class MotorModel:
    """Per-wheel motor and drivetrain constants, as seen from the wheel.

    voltage: supply (V) at duty 1.       resistance: armature (Ω).
    kt: torque per amp at the wheel (N·m/A) = kt_motor · gear.
    ke: back-EMF per wheel rad/s (V·s/rad) = ke_motor · gear.
    viscous: N·m·s/rad at the wheel = viscous_motor · gear².
    coulomb: N·m at the wheel = coulomb_motor · gear.
    torque_limit: clamp on the electromagnetic torque at the wheel (N·m).
    inertia: wheel + reflected rotor inertia (kg·m²) = wheel_inertia + rotor_inertia · gear².
    """

    voltage: float
    resistance: float
    kt: float
    ke: float
    viscous: float
    coulomb: float
    torque_limit: float
    inertia: float

    @classmethod
    def from_config(cls, m: MotorConfig) -> MotorModel:
        g = m.gear
        return cls(
            voltage=m.voltage,
            resistance=m.resistance,
            kt=m.kt * g,
            ke=m.ke * g,
            viscous=m.viscous * g * g,
            coulomb=m.coulomb * g,
            torque_limit=m.torque_limit,
            inertia=m.wheel_inertia + m.rotor_inertia * g * g,
        )

    @property
    def damping(self) -> float:
        """Total linear damping at the wheel with the driver on (N·m·s/rad): back-EMF + viscous."""
        return self.kt * self.ke / self.resistance + self.viscous

    def torque(self, duty: float, omega: float) -> float:
        """Electromagnetic torque at the wheel (N·m) for ``duty`` in [-1, 1] at wheel speed ``omega``."""
        t = self.kt * (duty * self.voltage - self.ke * omega) / self.resistance
        lim = self.torque_limit
        return lim if t > lim else -lim if t < -lim else t

    def free_speed(self, duty: float) -> float:
        """Steady wheel speed (rad/s) with no load (wheel lifted), Coulomb friction included."""
        drive = self.kt * duty * self.voltage / self.resistance
        if abs(drive) <= self.coulomb:
            return 0.0
        drive -= self.coulomb if drive > 0 else -self.coulomb
        return drive / self.damping

    def time_constant(self) -> float:
        """Mechanical time constant (s) of the lifted wheel with the driver on: J / damping."""
        return self.inertia / self.damping
