"""Every parameter of ``PumaImpedance-v0`` in one validated, immutable object.

:class:`EnvConfig` is what ``gym.make("PumaImpedance-v0", **kwargs)`` is made of: the
single env, the batched vector env and the SB3 adaptors build one from their keyword
arguments (:meth:`EnvConfig.from_kwargs`, the only place they are checked), and the
controllers and agents read their nominal parameters from it.  It pickles, compares by
value (:attr:`EnvConfig.fingerprint`), and gives back the keyword arguments that rebuild
it (:meth:`EnvConfig.kwargs`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from .arm import PAPER_INITIAL_JOINT_POSITIONS, PUMA560_LINKS, DHLink, dh_links
from .contact import WallParameters
from .core import RewardWeights
from .motors import MotorParameters
from .plant import PlantParameters
from .randomization import DomainRandomization, SensorNoise
from .task import CircleTrajectory, TargetImpedance
from .validation import flag, integer, real_array, real_number

__all__ = [
    "EnvConfig",
    "canonical",
    "DEFAULTS",
    "ConfigParameters",
    "SCALAR_LIMITS",
    "INITIAL_JOINT_RANGE",
    "MAX_SUBSTEPS",
    "MIN_SAMPLES_PER_LAP",
]

#: the keyword arguments of the env and their defaults (``None``: the parameter class's defaults).
DEFAULTS: dict[str, Any] = {
    "motor": None,
    "wall_position": 0.55,
    "wall_stiffness": 5000.0,
    "wall_damping": 0.0,
    "trajectory": None,
    "target_impedance": None,
    "control_period": 1e-3,
    "substeps": 1,
    "initial_joint_positions": PAPER_INITIAL_JOINT_POSITIONS,
    "links": PUMA560_LINKS,
    "reward_weights": None,
    "randomization": None,
    "sensor_noise": None,
    "max_penetration": 0.1,
    "max_joint_velocity": 50.0,
    "track_energy": False,
}


#: allowed range of the scalar parameters: (minimum, maximum, unit); minimum None: > 0
SCALAR_LIMITS: dict[str, tuple[float | None, float, str]] = {
    "control_period": (1e-5, 0.1, "s"),
    "max_penetration": (None, 1.0, "m"),
    "max_joint_velocity": (None, 1e3, "rad/s"),
}
#: allowed range of every initial joint angle (rad)
INITIAL_JOINT_RANGE = (-2.0 * math.pi, 2.0 * math.pi)
#: upper bound of ``substeps`` (a period is never split into more integrator steps)
MAX_SUBSTEPS = 4096
#: the desired circle is sampled at least this many times per lap
MIN_SAMPLES_PER_LAP = 100


def canonical(value: Any) -> Any:
    """A plain, comparable form of a parameter value (for :attr:`EnvConfig.fingerprint`, and a controller's arguments
    in its state): arrays, sequences, mappings and dataclasses element by element, floats exactly."""
    if isinstance(value, Mapping):
        return ("mapping", tuple(sorted(((repr(k), canonical(v)) for k, v in value.items()), key=lambda kv: kv[0])))
    if isinstance(value, np.ndarray):
        return ("array", value.shape, tuple(float(v) for v in value.ravel()))
    if isinstance(value, (list, tuple)):
        return tuple(canonical(v) for v in value)
    if hasattr(value, "__dataclass_fields__"):
        return (type(value).__name__,) + tuple((f.name, canonical(getattr(value, f.name))) for f in fields(value))
    if isinstance(value, float):
        return float.hex(value)
    return value


@dataclass(frozen=True, eq=False)
class EnvConfig:
    """The parameters of one ``PumaImpedance-v0`` env (see the env's Arguments table for their meaning)."""

    motor: MotorParameters = field(default_factory=MotorParameters)
    """The six motors (eqs. (2)-(4)), nominal."""
    wall: WallParameters = field(default_factory=WallParameters)
    """The wall (section 4), nominal."""
    trajectory: CircleTrajectory = field(default_factory=CircleTrajectory)
    """The desired trajectory ``x_d(t)``."""
    target_impedance: TargetImpedance = field(default_factory=TargetImpedance)
    """The target impedance (17) the env integrates ``x_t`` with."""
    control_period: float = 1e-3
    """Period over which a voltage is held (s), in [1e-5, 0.1]."""
    substeps: int = 1
    """Integrator sub-steps per period, an integer in [1, 4096]."""
    initial_joint_positions: tuple[float, ...] = PAPER_INITIAL_JOINT_POSITIONS
    """``q(0)`` (rad), 6 real numbers in [-2 pi, 2 pi]."""
    links: tuple[DHLink, ...] = PUMA560_LINKS
    """The DH links with their inertial data."""
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    """Weights of the reward terms."""
    randomization: DomainRandomization | None = None
    """Domain randomization drawn at every reset, or ``None`` (off)."""
    sensor_noise: SensorNoise | None = None
    """Measurement noise, or ``None`` (off)."""
    max_penetration: float = 0.1
    """Termination bound on the wall penetration (m), in (0, 1]."""
    max_joint_velocity: float = 50.0
    """Termination bound on ``||q'||`` (rad/s), in (0, 1000]."""
    track_energy: bool = False
    """Keep an energy account (``info["energy"]``)."""

    def __post_init__(self) -> None:
        for name, cls in (
            ("motor", MotorParameters), ("wall", WallParameters), ("trajectory", CircleTrajectory),
            ("target_impedance", TargetImpedance), ("reward_weights", RewardWeights),
        ):  # fmt: skip
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")
        if self.randomization is not None and not isinstance(self.randomization, DomainRandomization):
            raise ValueError(f"randomization must be a DomainRandomization or None, got {type(self.randomization).__name__}")
        if self.sensor_noise is not None and not isinstance(self.sensor_noise, SensorNoise):
            raise ValueError(f"sensor_noise must be a SensorNoise or None, got {type(self.sensor_noise).__name__}")
        set_ = object.__setattr__
        for name, (minimum, maximum, unit) in SCALAR_LIMITS.items():
            set_(self, name, real_number(getattr(self, name), name, minimum=minimum, positive=minimum is None,
                                         maximum=maximum, unit=unit))  # fmt: skip
        set_(self, "substeps", integer(self.substeps, "substeps", minimum=1, maximum=MAX_SUBSTEPS))
        set_(self, "track_energy", flag(self.track_energy, "track_energy"))
        low, high = INITIAL_JOINT_RANGE
        q0 = real_array(self.initial_joint_positions, "initial_joint_positions", 6, minimum=low, maximum=high,
                        unit="rad", scalar=False, what="joint angles")  # fmt: skip
        set_(self, "initial_joint_positions", tuple(q0.tolist()))
        set_(self, "links", dh_links(self.links))
        # parameters that only make sense together
        if self.trajectory.period < MIN_SAMPLES_PER_LAP * self.control_period:
            raise ValueError(
                f"trajectory.period must be at least {MIN_SAMPLES_PER_LAP} control periods "
                f"(>= {MIN_SAMPLES_PER_LAP * self.control_period:g} s at control_period = {self.control_period:g} s); "
                f"got {self.trajectory.period:g} s"
            )
        self.target_impedance.discretize(self.control_period)  # (refuses a discretization that is not finite)
        if self.randomization is not None:
            self.randomization.check(PlantParameters(motor=self.motor, wall=self.wall), self.links)
        set_(self, "_fingerprint", None)
        set_(self, "_state_fingerprint", None)

    # --- construction from the env's keyword arguments -----------------------------------------
    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> "EnvConfig":
        """The config of ``gym.make("PumaImpedance-v0", **kwargs)``; every keyword is checked here.

        :raises ValueError: for an unknown keyword or a bad value (naming the parameter and its range).
        """
        unknown = sorted(set(kwargs) - set(DEFAULTS))
        if unknown:
            raise ValueError(f"unknown env argument(s) {unknown}; allowed: {sorted(DEFAULTS)}")
        a = {**DEFAULTS, **kwargs}
        wall = WallParameters(position=a["wall_position"], stiffness=a["wall_stiffness"], damping=a["wall_damping"])
        return cls(
            motor=MotorParameters.coerce(a["motor"]),
            wall=wall,
            trajectory=CircleTrajectory.coerce(a["trajectory"]),
            target_impedance=TargetImpedance.coerce(a["target_impedance"]),
            control_period=a["control_period"],
            substeps=a["substeps"],
            initial_joint_positions=a["initial_joint_positions"],
            links=a["links"],
            reward_weights=RewardWeights.coerce(a["reward_weights"]),
            randomization=DomainRandomization.coerce(a["randomization"]),
            sensor_noise=SensorNoise.coerce(a["sensor_noise"]),
            max_penetration=a["max_penetration"],
            max_joint_velocity=a["max_joint_velocity"],
            track_energy=a["track_energy"],
        )

    def kwargs(self) -> dict[str, Any]:
        """The env keyword arguments that build this config again (``from_kwargs(**c.kwargs()) == c``)."""
        return {
            "motor": self.motor,
            "wall_position": self.wall.position,
            "wall_stiffness": self.wall.stiffness,
            "wall_damping": self.wall.damping,
            "trajectory": self.trajectory,
            "target_impedance": self.target_impedance,
            "control_period": self.control_period,
            "substeps": self.substeps,
            "initial_joint_positions": self.initial_joint_positions,
            "links": self.links,
            "reward_weights": self.reward_weights,
            "randomization": self.randomization,
            "sensor_noise": self.sensor_noise,
            "max_penetration": self.max_penetration,
            "max_joint_velocity": self.max_joint_velocity,
            "track_energy": self.track_energy,
        }

    def replace(self, **changes: Any) -> "EnvConfig":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    # --- derived quantities -----------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """The control period (s)."""
        return self.control_period

    @property
    def nominal_plant(self) -> PlantParameters:
        """The nominal plant: motors and wall (link masses unscaled)."""
        return PlantParameters(motor=self.motor, wall=self.wall)

    @property
    def fingerprint(self) -> str:
        """A digest of every parameter value: equal configs have equal fingerprints."""
        fp = self._fingerprint  # type: ignore[attr-defined]
        if fp is None:
            fp = self._digest(())
            object.__setattr__(self, "_fingerprint", fp)
        return fp

    @property
    def state_fingerprint(self) -> str:
        """A digest of the parameters a snapshot's continuation depends on: all but ``reward_weights``, which weigh the
        reward and not the dynamics (a snapshot continues on an env whose weights were changed, under its weights)."""
        fp = self._state_fingerprint  # type: ignore[attr-defined]
        if fp is None:
            fp = self._digest(("reward_weights",))
            object.__setattr__(self, "_state_fingerprint", fp)
        return fp

    def _digest(self, leave_out: tuple[str, ...]) -> str:
        text = repr(tuple((f.name, canonical(getattr(self, f.name))) for f in fields(self) if f.name not in leave_out))
        return hashlib.sha256(text.encode()).hexdigest()[:20]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, EnvConfig):
            return NotImplemented
        return self.fingerprint == other.fingerprint

    def __hash__(self) -> int:
        return hash(self.fingerprint)

    def __getstate__(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_fingerprint", None)
        object.__setattr__(self, "_state_fingerprint", None)

    def describe_difference(self, other: "EnvConfig") -> str:
        """The parameters in which two configs differ, for error messages."""
        names = [f.name for f in fields(self) if canonical(getattr(self, f.name)) != canonical(getattr(other, f.name))]
        return ", ".join(names) or "none"


class ConfigParameters:
    """The env faces' read access to their parameters, all of them held by ``self.config`` (an :class:`EnvConfig`).

    ``reward_weights`` may be changed (a :class:`~.core.RewardWeights` or a dict of
    overrides); it replaces the config, and the kernel's with it.
    """

    config: EnvConfig
    simulator: Any

    motor: MotorParameters = property(lambda self: self.config.motor)  # type: ignore[assignment]
    wall: WallParameters = property(lambda self: self.config.wall)  # type: ignore[assignment]
    trajectory: CircleTrajectory = property(lambda self: self.config.trajectory)  # type: ignore[assignment]
    target_impedance: TargetImpedance = property(lambda self: self.config.target_impedance)  # type: ignore[assignment]
    randomization = property(lambda self: self.config.randomization)
    sensor_noise = property(lambda self: self.config.sensor_noise)
    max_penetration: float = property(lambda self: self.config.max_penetration)  # type: ignore[assignment]
    max_joint_velocity: float = property(lambda self: self.config.max_joint_velocity)  # type: ignore[assignment]
    dt: float = property(lambda self: self.config.dt)  # type: ignore[assignment]
    nominal_parameters: PlantParameters = property(lambda self: self.config.nominal_plant)  # type: ignore[assignment]

    @property
    def initial_joint_positions(self) -> np.ndarray:
        """``q(0)`` (rad) (a read-only array)."""
        q0 = np.array(self.config.initial_joint_positions)
        q0.setflags(write=False)
        return q0

    @property
    def reward_weights(self) -> RewardWeights:
        """Weights of the reward terms; settable (a :class:`~.core.RewardWeights` or a dict of overrides)."""
        return self.config.reward_weights

    @reward_weights.setter
    def reward_weights(self, value: RewardWeights | dict[str, float]) -> None:
        if isinstance(value, Mapping):  # overrides of the current weights (unknown keys refused by coerce)
            current = self.config.reward_weights
            value = RewardWeights.coerce({**{f.name: getattr(current, f.name) for f in fields(current)}, **value})
        self.config = self.config.replace(reward_weights=RewardWeights.coerce(value))
        self.simulator.config = self.config
