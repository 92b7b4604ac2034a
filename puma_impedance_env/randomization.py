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
and the env's own target impedance use the true force).  :class:`NoiseStreams` is the
one way the noise is drawn, for one env or for N (each from its own generator).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from .arm import DHLink
from .plant import PlantParameters
from .validation import coerce_dataclass, real_number, real_pair

__all__ = ["DomainRandomization", "SensorNoise", "NoiseStreams", "NoiseState", "RANDOMIZATION_LIMITS", "NOISE_LIMITS"]


def _check_scaled_links(links: Sequence[DHLink], scale: np.ndarray) -> None:
    """Refuse factors that take a link's mass or principal moments (scaled together, as the plant scales them)
    out of :data:`~puma_impedance_env.arm.LINK_LIMITS`."""
    for i, (link, s) in enumerate(zip(links, scale), start=1):
        try:
            replace(link, mass=float(s) * link.mass, inertia=tuple(float(s) * v for v in link.inertia))
        except ValueError as exc:
            raise ValueError(f"link {i} ({link.mass:g} kg scaled by {float(s):g}): {exc}") from None


#: allowed range of each randomization field: (minimum, maximum, unit); minimum None: > 0 (a relative factor)
RANDOMIZATION_LIMITS: dict[str, tuple[float | None, float, str]] = {
    "resistance": (None, 10.0, ""),
    "inductance": (None, 10.0, ""),
    "motor_constant": (None, 10.0, ""),
    "link_mass": (None, 10.0, ""),
    "wall_stiffness": (0.0, 1e3, ""),
    "wall_position": (-0.5, 0.5, "m"),
}


def _neutral_draws() -> dict[str, np.ndarray]:
    """The draws of :meth:`DomainRandomization.plant` that leave the nominal plant unchanged."""
    ones = {name: np.ones(6) for name in ("resistance", "inductance", "motor_constant", "link_mass")}
    return {**ones, "wall_stiffness": np.ones(1), "wall_position": np.zeros(1)}


@dataclass(frozen=True)
class DomainRandomization:
    """Ranges sampled at reset; ``None`` leaves a parameter at its nominal value.

    Each range is a ``(low, high)`` pair of real numbers, ``low <= high``, within
    :data:`RANDOMIZATION_LIMITS`; the env also refuses ranges that take a drawn plant
    out of the parameters' own ranges (e.g. a wall stiffness beyond 1e8 N/m), naming
    ``randomization.<field>``.
    """

    resistance: tuple[float, float] | None = (0.7, 1.3)
    """Factor on each motor's ``R`` (dimensionless), in (0, 10]."""
    inductance: tuple[float, float] | None = (0.7, 1.3)
    """Factor on each motor's ``L``, in (0, 10]."""
    motor_constant: tuple[float, float] | None = (0.7, 1.3)
    """Factor on each motor's ``Km`` and ``Kb`` (the same factor on both), in (0, 10]."""
    link_mass: tuple[float, float] | None = (0.8, 1.2)
    """Factor on each link's mass and rotational inertia, in (0, 10]."""
    wall_stiffness: tuple[float, float] | None = (0.4, 4.0)
    """Factor on the wall stiffness, in [0, 1000] (0.4-4 gives 2,000-20,000 N/m at the nominal 5,000 N/m)."""
    wall_position: tuple[float, float] | None = (-0.02, 0.02)
    """Offset added to the wall position (m), in [-0.5, 0.5]."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is not None:
                minimum, maximum, unit = RANDOMIZATION_LIMITS[f.name]
                value = real_pair(value, f"randomization.{f.name}", minimum=minimum, positive=minimum is None,
                                  maximum=maximum, unit=unit)  # fmt: skip
            object.__setattr__(self, f.name, value)

    def sample(self, rng: np.random.Generator, nominal: PlantParameters) -> PlantParameters:
        """One plant drawn around ``nominal``; the draws come from ``rng`` in a fixed order."""

        def factor(rng_range: tuple[float, float] | None, n: int) -> np.ndarray:
            if rng_range is None:
                return np.ones(n)
            return rng.uniform(rng_range[0], rng_range[1], size=n)

        # the order of the draws is part of the seeding contract: Km = Kb, R, L, link masses, wall stiffness, offset
        draws = {"motor_constant": factor(self.motor_constant, 6)}
        draws["resistance"] = factor(self.resistance, 6)
        draws["inductance"] = factor(self.inductance, 6)
        draws["link_mass"] = factor(self.link_mass, 6)
        draws["wall_stiffness"] = factor(self.wall_stiffness, 1)
        draws["wall_position"] = np.zeros(1) if self.wall_position is None else np.array([rng.uniform(*self.wall_position)])
        return self.plant(nominal, draws)

    @staticmethod
    def plant(nominal: PlantParameters, draws: dict[str, np.ndarray]) -> PlantParameters:
        """The plant of one draw: the factors (and the wall offset) of ``draws`` applied to ``nominal``.

        :param draws: field -> factors (6,) for the motors and links, (1,) for the wall stiffness,
            the wall offset (1,) (m).
        """
        motor = nominal.motor
        k = draws["motor_constant"]
        motor = motor.replace(R=motor.R * draws["resistance"], L=motor.L * draws["inductance"], Km=motor.Km * k,
                              Kb=motor.Kb * k)  # fmt: skip
        link_scale = nominal.link_mass_scale * draws["link_mass"]
        wall = nominal.wall
        wall = wall.replace(
            stiffness=wall.stiffness * float(draws["wall_stiffness"][0]),
            position=wall.position + float(draws["wall_position"][0]),
        )
        return PlantParameters(motor=motor, wall=wall, link_mass_scale=link_scale)

    def check(self, nominal: PlantParameters, links: Sequence[DHLink] = ()) -> None:
        """Refuse ranges that can draw a plant outside the parameters' own ranges.

        The fields act on different parameters, each monotonic in its factor, so the
        extreme draws are the ends of each range: the plant of each end (the other
        fields neutral) is built and checked.

        :param links: the arm's links, whose masses and inertias the ``link_mass`` factors scale (each within
            :data:`~puma_impedance_env.arm.LINK_LIMITS` after scaling).
        :raises ValueError: naming ``randomization.<field>``, the range and the parameter it takes out of range.
        """
        for f in fields(self):
            rng_range = getattr(self, f.name)
            if rng_range is None:
                continue
            for end in rng_range:
                draws = _neutral_draws()
                draws[f.name] = np.full_like(draws[f.name], end)
                try:
                    self.plant(nominal, draws)
                    if f.name == "link_mass":
                        _check_scaled_links(links, nominal.link_mass_scale * end)
                except ValueError as exc:
                    raise ValueError(
                        f"randomization.{f.name} = {rng_range} can draw a plant out of range at {end:g}: {exc}"
                    ) from None

    def replace(self, **changes: Any) -> "DomainRandomization":
        return replace(self, **changes)

    @classmethod
    def coerce(cls, value: "DomainRandomization | dict[str, Any] | bool | None") -> "DomainRandomization | None":
        """``None``/``False``: off; ``True``: the default ranges; a mapping: overrides of them."""
        return coerce_dataclass(cls, value, "randomization", allow_bool=True)


#: allowed range of each sensor-noise standard deviation: (maximum, unit); every one >= 0
NOISE_LIMITS: dict[str, tuple[float, str]] = {"current_std": (100.0, "A"), "force_std": (1e5, "N")}


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the additive Gaussian measurement noise (assumed values)."""

    current_std: float = 0.02
    """On each measured armature current (A), in [0, 100]."""
    force_std: float = 1.0
    """On each component of the measured force ``F_ext`` (N, N m), in [0, 1e5]."""

    def __post_init__(self) -> None:
        for f in fields(self):
            maximum, unit = NOISE_LIMITS[f.name]
            value = real_number(getattr(self, f.name), f"sensor_noise.{f.name}", minimum=0.0, maximum=maximum, unit=unit)
            object.__setattr__(self, f.name, value)

    @classmethod
    def coerce(cls, value: "SensorNoise | dict[str, Any] | bool | None") -> "SensorNoise | None":
        """``None``/``False``: off; ``True``: the default levels; a mapping: overrides of them."""
        return coerce_dataclass(cls, value, "sensor_noise", allow_bool=True)


@dataclass(frozen=True)
class NoiseState:
    """Where one env's noise stream stands: enough to draw the rest of it again exactly.

    :param block_start: the generator's state before the current block was drawn.
    :param cursor: steps of the current block already used.
    """

    block_start: dict[str, Any]
    cursor: int


class NoiseStreams:
    """The measurement noise of N envs, each drawn from its env's own generator (the single env: N = 1).

    Per step an env takes ``width`` standard normals: 6 for the currents if
    ``current_std > 0``, then 6 for the force components if ``force_std > 0``, scaled by
    the standard deviations and added to the measured signals.  The normals are drawn
    ahead in blocks of ``block`` steps (one generator call per block: NumPy's normals
    form the same sequence however they are chunked), and :meth:`rewind` puts the
    generator back to the draws actually used before a reset draws from it, so every
    draw is the one a step-by-step draw would give.

    :param noise: the standard deviations.
    :param num: number of envs ``N``.
    :param block: steps drawn ahead per generator call.
    """

    def __init__(self, noise: SensorNoise, num: int, block: int = 256) -> None:
        self.noise = noise
        self.num = int(num)
        self.block = int(block)
        self.stds = tuple(std for std in (noise.current_std, noise.force_std) if std > 0)
        self.targets = tuple(name for name, std in (("current", noise.current_std), ("f_ext", noise.force_std)) if std > 0)
        self.width = 6 * len(self.stds)
        self._z = np.zeros((self.num, self.block, self.width))
        self._cursor = np.zeros(self.num, dtype=np.int64)
        self._start: list[dict[str, Any] | None] = [None] * self.num
        self._source: list[np.random.Generator | None] = [None] * self.num

    def rewind(self, i: int, rng: np.random.Generator) -> None:
        """Before a reset of env ``i`` draws from ``rng``: take back the normals drawn ahead and not used.

        Nothing to take back if the block came from another generator (the env was reseeded).
        """
        start = self._start[i]
        if start is not None and self._source[i] is rng and self.width:
            rng.bit_generator.state = start
            rng.standard_normal(int(self._cursor[i]) * self.width)
        self._start[i] = None
        self._source[i] = None

    def begin(self, i: int, rng: np.random.Generator) -> None:
        """After a reset's own draws: env ``i``'s stream continues from ``rng``."""
        if self.width:
            self._draw(i, rng)

    def _draw(self, i: int, rng: np.random.Generator) -> None:
        self._start[i] = rng.bit_generator.state
        self._source[i] = rng
        self._z[i] = rng.standard_normal((self.block, self.width))
        self._cursor[i] = 0

    def add_one(self, current: np.ndarray, force: np.ndarray) -> None:
        """N = 1: add the next step's noise to ``current`` (6,) and ``force`` (6,) in place."""
        if not self.width:
            return
        k = int(self._cursor[0])
        if k >= self.block:
            rng = self._source[0]
            assert rng is not None, "NoiseStreams.begin() was not called"
            self._draw(0, rng)
            k = 0
        self._cursor[0] = k + 1
        z = self._z[0, k]
        col = 0
        for std, target in zip(self.stds, self.targets):
            (current if target == "current" else force)[:] += std * z[col : col + 6]
            col += 6

    def add(self, current: np.ndarray, force: np.ndarray, rows: np.ndarray) -> None:
        """Add the next step's noise of envs ``rows`` to ``current`` (N, 6) and ``force`` (N, 6) in place."""
        if not self.width:
            return
        cursor = self._cursor
        for i in rows[cursor[rows] >= self.block].tolist():
            rng = self._source[i]
            assert rng is not None, "NoiseStreams.begin() was not called"
            self._draw(i, rng)
        z = self._z[rows, cursor[rows]]
        cursor[rows] += 1
        col = 0
        for std, target in zip(self.stds, self.targets):
            view = current if target == "current" else force
            view[rows] += std * z[:, col : col + 6]
            col += 6

    def state(self, i: int) -> NoiseState | None:
        """Env ``i``'s position in its stream (``None`` before its first reset)."""
        start = self._start[i]
        return None if start is None else NoiseState(dict(start), int(self._cursor[i]))

    def restore(self, i: int, rng: np.random.Generator, state: NoiseState | None) -> None:
        """Continue env ``i``'s stream from ``state`` with the generator ``rng`` (whose own state is set afterwards)."""
        if state is None or not self.width:
            self._start[i] = None
            self._source[i] = None
            return
        rng.bit_generator.state = state.block_start
        self._draw(i, rng)
        self._cursor[i] = int(state.cursor)
