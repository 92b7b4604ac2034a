"""Permanent-magnet DC motors with gearboxes: the paper's eqs. (2)-(4).

Each joint is driven by one motor through a gear of ratio ``r`` (motor angle =
``q / r``, so ``r < 1``):

* mechanics (2): ``Jm r^-1 q'' + Bm r^-1 q' + r tau_l = Km Ia``; on the joint side the
  motor adds the reflected rotor inertia ``Jm / r^2``, the viscous friction ``Bm / r^2``
  and the torque ``Km Ia / r``;
* armature circuit (3): ``L Ia' + R Ia + Kb r^-1 q' = u``;
* amplifier (4): ``u = sat(v)``, clipped at ``+-v_max``.

Sources of the defaults: gear ratios, rotor inertias ``Jm`` and viscous friction ``Bm``
are those of the PUMA 560 model in Corke's Robotics Toolbox; ``Km = Kb``, ``R`` and
``L`` are *assumed* (the paper's own values are in a reference not available to this
project), chosen physically plausible for the PUMA's motors.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from .validation import coerce_dataclass, real_array, real_number

__all__ = ["MotorParameters", "GEAR_RATIOS_PUMA560", "MOTOR_LIMITS"]

#: ``1 / r`` of the six PUMA 560 joints (Corke's Robotics Toolbox).
GEAR_RATIOS_PUMA560 = (62.6111, 107.815, 53.7063, 76.0364, 71.923, 76.686)


#: allowed range of each field: (minimum, maximum, unit), per motor where the field is an array
MOTOR_LIMITS: dict[str, tuple[float, float, str]] = {
    "R": (1e-4, 1e3, "ohm"),
    "L": (1e-7, 10.0, "H"),
    "Kb": (1e-5, 100.0, "V s/rad"),
    "Km": (1e-5, 100.0, "N m/A"),
    "Jm": (1e-10, 10.0, "kg m^2"),
    "Bm": (0.0, 10.0, "N m s/rad"),
    "r": (1e-4, 1.0, ""),
    "v_max": (0.01, 1e3, "V"),
}


@dataclass(frozen=True, eq=False)
class MotorParameters:
    """Parameters of the six joint motors; arrays of shape (6,), joint order.

    Field names are the paper's symbols (the interface other modules rely on); the
    descriptive names are properties (``armature_resistance`` is ``R``, ...).  Each
    array field takes one real number (for all six motors) or six; every value must
    be within its range in :data:`MOTOR_LIMITS` (a ``ValueError`` naming
    ``motor.<field>`` otherwise).
    """

    R: Any = (2.1, 2.1, 2.1, 6.7, 6.7, 6.7)
    """Armature resistance ``R`` (ohm), eq. (3), in [1e-4, 1e3]. Assumed."""
    L: Any = 2e-3
    """Armature inductance ``L`` (H), eq. (3), in [1e-7, 10]. Assumed."""
    Kb: Any = (0.189, 0.219, 0.202, 0.075, 0.066, 0.066)
    """Back-EMF constant ``Kb`` (V s/rad, motor side), eq. (3), in [1e-5, 100]. Assumed, equal to ``Km``."""
    Km: Any = (0.189, 0.219, 0.202, 0.075, 0.066, 0.066)
    """Torque constant ``Km`` (N m/A, motor side), eq. (2), in [1e-5, 100]. Assumed."""
    Jm: Any = (200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6)
    """Rotor inertia ``Jm`` (kg m^2, motor side), eq. (2), in [1e-10, 10]. Corke's toolbox."""
    Bm: Any = (1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6)
    """Rotor viscous friction ``Bm`` (N m s/rad, motor side), eq. (2), in [0, 10]. Corke's toolbox."""
    r: Any = tuple(1.0 / g for g in GEAR_RATIOS_PUMA560)
    """Gear ratio ``r`` = joint speed / motor speed (dimensionless), eqs. (2)-(3), in [1e-4, 1] (1: direct drive). Corke's toolbox."""
    v_max: float = 60.0
    """Amplifier voltage limit ``v_max`` (V), eq. (4): ``u = sat(v)`` clips at +-v_max; in [0.01, 1000]. Paper, section 4."""

    def __post_init__(self) -> None:
        for f in fields(self):
            minimum, maximum, unit = MOTOR_LIMITS[f.name]
            value = getattr(self, f.name)
            if f.name == "v_max":
                value = real_number(value, "motor.v_max", minimum=minimum, maximum=maximum, unit=unit)
            else:
                value = real_array(value, f"motor.{f.name}", 6, minimum=minimum, maximum=maximum, unit=unit,
                                   what="one per motor")  # fmt: skip
            object.__setattr__(self, f.name, value)

    # --- descriptive aliases ---------------------------------------------------------
    @property
    def armature_resistance(self) -> np.ndarray:
        """``R`` (ohm)."""
        return self.R

    @property
    def armature_inductance(self) -> np.ndarray:
        """``L`` (H)."""
        return self.L

    @property
    def back_emf_constant(self) -> np.ndarray:
        """``Kb`` (V s/rad)."""
        return self.Kb

    @property
    def torque_constant(self) -> np.ndarray:
        """``Km`` (N m/A)."""
        return self.Km

    @property
    def rotor_inertia(self) -> np.ndarray:
        """``Jm`` (kg m^2)."""
        return self.Jm

    @property
    def rotor_friction(self) -> np.ndarray:
        """``Bm`` (N m s/rad)."""
        return self.Bm

    @property
    def gear_ratio(self) -> np.ndarray:
        """``r`` (joint speed / motor speed)."""
        return self.r

    # --- joint-side quantities ---------------------------------------------------------
    @property
    def joint_torque_gain(self) -> np.ndarray:
        """``Km / r`` (N m/A): joint torque per ampere."""
        return self.Km / self.r

    @property
    def joint_emf_gain(self) -> np.ndarray:
        """``Kb / r`` (V s/rad): back-EMF per joint speed."""
        return self.Kb / self.r

    @property
    def reflected_inertia(self) -> np.ndarray:
        """``Jm / r^2`` (kg m^2): rotor inertia seen at the joint (the armature of the Pinocchio model)."""
        return self.Jm / self.r**2

    @property
    def reflected_friction(self) -> np.ndarray:
        """``Bm / r^2`` (N m s/rad): rotor viscous friction seen at the joint."""
        return self.Bm / self.r**2

    @property
    def electrical_time_constant(self) -> np.ndarray:
        """``L / R`` (s)."""
        return self.L / self.R

    def saturate(self, v: np.ndarray) -> np.ndarray:
        """``sat(v)`` of eq. (4) (V)."""
        return np.clip(v, -self.v_max, self.v_max)

    def replace(self, **changes: Any) -> "MotorParameters":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """Plain ``dict`` (lists of floats) of the fields, for logs and JSON."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.tolist() if isinstance(value, np.ndarray) else value
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MotorParameters):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))

    def __hash__(self) -> int:
        return hash(tuple(np.asarray(getattr(self, f.name)).tobytes() for f in fields(self)))

    @classmethod
    def coerce(cls, value: "MotorParameters | dict[str, Any] | None") -> "MotorParameters":
        """``MotorParameters`` from an instance, a dict of overrides, or ``None`` (defaults)."""
        return coerce_dataclass(cls, value, "motor")
