"""Domain randomization of the plant and sensor noise (both off by default).

:class:`DomainRandomization` draws, at every ``reset``, the plant actually simulated
in the episode from ranges around the nominal parameters: motor resistance,
inductance and torque constant (``Km = Kb`` scaled together, as one magnet), link
masses (mass and rotational inertia scaled together), wall stiffness (relative) and
wall position (absolute offset).  Every factor is drawn independently and uniformly
from the env's ``np_random``.  The defaults are the ranges of the project's
robustness study (motor +-30 %, links +-20 %, wall 2,000-20,000 N/m at the nominal
5,000 N/m, position +-2 cm).

:class:`SensorNoise` adds zero-mean Gaussian noise to the measured armature currents
and to the six components of the measured force (the observation only; the physics
and the env's own target impedance use the true force).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from ._util import coerce_dataclass
from .plant import PlantParameters

__all__ = ["DomainRandomization", "SensorNoise"]


def _check_range(value: Any, name: str, positive: bool) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"randomization {name} must be a (low, high) pair or None, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f"randomization {name} must satisfy low <= high (finite), got {value!r}")
    if positive and lo <= 0:
        raise ValueError(f"randomization {name} is a relative factor range and must be > 0, got {value!r}")
    return (lo, hi)


@dataclass(frozen=True)
class DomainRandomization:
    """Ranges sampled at reset; ``None`` leaves a parameter at its nominal value."""

    resistance: tuple[float, float] | None = (0.7, 1.3)
    """Factor on each motor's ``R`` (dimensionless)."""
    inductance: tuple[float, float] | None = (0.7, 1.3)
    """Factor on each motor's ``L``."""
    motor_constant: tuple[float, float] | None = (0.7, 1.3)
    """Factor on each motor's ``Km`` and ``Kb`` (the same factor on both)."""
    link_mass: tuple[float, float] | None = (0.8, 1.2)
    """Factor on each link's mass and rotational inertia."""
    wall_stiffness: tuple[float, float] | None = (0.4, 4.0)
    """Factor on the wall stiffness (0.4-4 gives 2,000-20,000 N/m at the nominal 5,000 N/m)."""
    wall_position: tuple[float, float] | None = (-0.02, 0.02)
    """Offset added to the wall position (m)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(
                self, f.name, _check_range(getattr(self, f.name), f.name, positive=f.name != "wall_position")
            )

    def sample(self, rng: np.random.Generator, nominal: PlantParameters) -> PlantParameters:
        """One plant drawn around ``nominal``; the draws come from ``rng`` in a fixed order."""

        def factor(rng_range: tuple[float, float] | None, n: int) -> np.ndarray:
            if rng_range is None:
                return np.ones(n)
            return rng.uniform(rng_range[0], rng_range[1], size=n)

        motor = nominal.motor
        k = factor(self.motor_constant, 6)
        motor = motor.replace(
            R=motor.R * factor(self.resistance, 6),
            L=motor.L * factor(self.inductance, 6),
            Km=motor.Km * k,
            Kb=motor.Kb * k,
        )
        link_scale = nominal.link_mass_scale * factor(self.link_mass, 6)
        wall = nominal.wall
        stiffness = wall.stiffness * float(factor(self.wall_stiffness, 1)[0])
        offset = 0.0 if self.wall_position is None else float(rng.uniform(*self.wall_position))
        wall = wall.replace(stiffness=stiffness, position=wall.position + offset)
        return PlantParameters(motor=motor, wall=wall, link_mass_scale=link_scale)

    def replace(self, **changes: Any) -> "DomainRandomization":
        return replace(self, **changes)

    @classmethod
    def coerce(cls, value: "DomainRandomization | dict[str, Any] | bool | None") -> "DomainRandomization | None":
        """``None``/``False``: off; ``True``: the default ranges; a dict: overrides of them."""
        return coerce_dataclass(cls, value, "randomization", allow_bool=True)


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the additive Gaussian measurement noise (assumed values)."""

    current_std: float = 0.02
    """On each measured armature current (A)."""
    force_std: float = 1.0
    """On each component of the measured force ``F_ext`` (N, N m)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = float(getattr(self, f.name))
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"sensor noise {f.name} must be finite and >= 0, got {getattr(self, f.name)!r}")
            object.__setattr__(self, f.name, value)

    @classmethod
    def coerce(cls, value: "SensorNoise | dict[str, Any] | bool | None") -> "SensorNoise | None":
        """``None``/``False``: off; ``True``: the default levels; a dict: overrides of them."""
        return coerce_dataclass(cls, value, "sensor_noise", allow_bool=True)
