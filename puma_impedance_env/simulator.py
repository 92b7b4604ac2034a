"""The simulation kernels of ``PumaImpedance-v0``: one arm (:class:`Simulator`) and N arms (:class:`BatchedSimulator`).

A kernel holds everything that evolves in an episode (the plant state ``[q, q', Ia]``,
the target impedance's state, the step counter, the episode's plant parameters, the
random generator and its noise stream) and advances it by one control period:

1. the amplifier (4) saturates the commanded voltage: ``u = sat(v)``;
2. the contact force at the period's start is kept: the target impedance holds it (ZOH);
3. the plant (eqs. (1)-(3)) advances over the period (:mod:`.integration`);
4. the target impedance (17) advances with the held force (:class:`.task.ImpedanceIntegrator`);
5. the signals (the observation layout of :mod:`.core`) are computed and the
   measurement noise (:class:`.randomization.NoiseStreams`) is added;
6. the reward terms (:func:`.core.reward_terms` of the signals and ``u``, in :attr:`Simulator.terms`);
7. one check covers everything computed (:func:`.core.signals_finite`: the plant state is
   part of the signals): if anything is not finite (or beyond the float32 range of the
   observation), the plant, the target impedance and the signals go back to the last
   finite ones (the observation is the previous one);
8. the termination code (:func:`.core.termination_code`): a non-finite plant state, else a
   non-finite signal or reward (its reason names what), a penetration, a joint speed.

The envs (:mod:`.env`, :mod:`.vector_env`) are faces over these kernels: they check
actions, count time limits, build ``info`` and render.

The two kernels stand side by side with the same parts and the same order of
operations: the single one works on Python floats and Pinocchio's calls (fast for one
arm), the batched one on NumPy arrays over the batch and Pinocchio's ``abaInParallel``;
``tests/test_vector_env.py`` holds them equal (1e-12).

:class:`EnvState` is a kernel's explicit state: :meth:`Simulator.get_state` returns one,
:meth:`Simulator.set_state` continues from one, bit for bit; a sub-env of the batched
kernel gives and takes the same snapshots.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from gymnasium.utils import seeding

from .arm import PumaArm
from .batched import BatchedPlant
from .config import EnvConfig
from .core import (
    OBS_INDEX,
    OBS_SIZE,
    REWARD_TERMS,
    SIGNAL_LIMIT,
    TERMINATION_NONFINITE_SIGNAL,
    nonfinite_signal_reason,
    reward_terms,
    reward_terms_batch,
    signal_halves,
    signals_finite,
    signals_finite_batch,
    termination_code,
    termination_codes,
    termination_reasons,
)
from .kinematics import pose_and_rate
from .plant import ElectromechanicalPlant, EnergyMeter, PlantParameters
from .randomization import NoiseState, NoiseStreams
from .rendering import check_picture_state
from .task import DesiredTable, ImpedanceIntegrator
from .validation import flag, integer, real_array, real_number

__all__ = ["EnvState", "Simulator", "BatchedSimulator", "generator_from_state", "generator_state", "space_generator_states",
           "restore_space_generators"]

# the clip ufunc itself (np.clip adds about 1.4 us of Python wrapping per call)
_clip = getattr(getattr(np, "_core", getattr(np, "core", None)), "umath", None)
_clip = getattr(_clip, "clip", None) or np.clip
_STATE = slice(OBS_INDEX["q"].start, OBS_INDEX["current"].stop)
_POSE = slice(OBS_INDEX["x"].start, OBS_INDEX["dx"].stop)
_DESIRED = slice(OBS_INDEX["x_d"].start, OBS_INDEX["ddx_d"].stop)
_TARGET = slice(OBS_INDEX["x_t"].start, OBS_INDEX["dx_t"].stop)
#: randomization fields that change the Pinocchio models (the others change the wall only)
_DYNAMIC = ("resistance", "inductance", "motor_constant", "link_mass")


def generator_from_state(state: dict[str, Any]) -> np.random.Generator:
    """A new NumPy generator whose bit generator (of the recorded kind) is at ``state``.

    :raises ValueError: if ``state`` is not the state of one of NumPy's bit generators.
    """
    if not isinstance(state, dict) or "bit_generator" not in state:
        raise ValueError(f"snapshot: not the state of a NumPy bit generator (no 'bit_generator' in {state!r:.80})")
    kind = getattr(np.random, str(state["bit_generator"]), None)
    if not (isinstance(kind, type) and issubclass(kind, np.random.BitGenerator)):
        raise ValueError(f"snapshot: unknown bit generator {state['bit_generator']!r}")
    bit_generator = kind()
    try:
        bit_generator.state = state
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"snapshot: malformed {kind.__name__} state ({error})") from None
    return np.random.Generator(bit_generator)


def generator_state(rng: np.random.Generator | None) -> dict[str, Any] | None:
    """The state of ``rng``'s bit generator (a plain dict), or ``None`` for no generator."""
    return None if rng is None else rng.bit_generator.state


def space_generator_states(spaces: Sequence[Any]) -> tuple[dict[str, Any] | None, ...]:
    """The states of the spaces' own generators (``space.sample()``), ``None`` where a space has not made one."""
    return tuple(generator_state(getattr(space, "_np_random", None)) for space in spaces)


def restore_space_generators(spaces: Sequence[Any], states: Sequence[dict[str, Any] | None]) -> None:
    """Give each space a generator at the recorded state (:func:`space_generator_states`); ``None`` leaves it."""
    for space, state in zip(spaces, states):
        if state is not None:
            space._np_random = generator_from_state(state)


def _frozen(array: np.ndarray) -> np.ndarray:
    out = np.array(array, dtype=float, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class EnvState:
    """A snapshot of one env: everything its continuation depends on (plain, picklable values).

    Taken by ``env.unwrapped.get_state()`` (or ``PumaImpedanceVectorEnv.get_state(i)``
    for sub-env ``i``); ``set_state`` continues from it on the same env, on a fresh env
    made with the same arguments, or on one sub-env of a vector env made with them.

    :param config_fingerprint: :attr:`~.config.EnvConfig.state_fingerprint` of the env it came from.
    :param steps: steps since the episode's reset.
    :param time: ``steps * dt`` (s).
    :param plant: ``[q (rad), q' (rad/s), Ia (A)]`` (18,).
    :param impedance: the target impedance's state ``[x_t - x_d, x_t' - x_d']`` (12,) (m, rad, m/s, rad/s).
    :param plant_parameters: the episode's plant (randomized or nominal).
    :param rng: the state of the env's random generator (``None``: never seeded).
    :param rng_seed: the seed it was made from (``np_random_seed``).
    :param noise: where the measurement-noise stream stands (``None`` without noise).
    :param signals: the last observation's values in float64 (67,), noise included.
    :param voltage: the voltages applied at the last step (6,) (V; zeros after a reset).
    :param energy: the energy account (``track_energy``), else ``None``.
    :param ended: the episode ended at the step that led here (terminated; for a vector
        sub-env also truncated): a vector sub-env set from it is reset at its next step
        (``NEXT_STEP``) or refuses to step until reset (``DISABLED``), as the original would.
    :param picture: the picture's state when the env renders (the end effector's trail, the
        drawing schedule: :meth:`~.rendering.PumaRenderer.picture_state`), else ``None``: an
        env set from it renders the frames the original would.
    """

    config_fingerprint: str
    steps: int
    time: float
    plant: np.ndarray
    impedance: np.ndarray
    plant_parameters: PlantParameters
    rng: dict[str, Any] | None
    rng_seed: int | None
    noise: NoiseState | None
    signals: np.ndarray
    voltage: np.ndarray
    energy: dict[str, float] | None = None
    ended: bool = False
    picture: dict[str, Any] | None = None

    @property
    def observation(self) -> np.ndarray:
        """The last observation (67,) float32, as the env returned it."""
        return self.signals.astype(np.float32)

    def check(self, config: EnvConfig, where: str = "set_state", *, generator: bool = False) -> None:
        """Refuse a snapshot of an env with other parameters (its continuation would differ), or one that cannot be
        restored whole: a field of the wrong type, an array of the wrong shape or not finite (the signals also beyond
        float32), a malformed generator state, energy account or picture, no energy account where ``config`` tracks
        energy, no generator where one is needed (``generator``: a vector env's sub-env); each ``ValueError`` names
        the field.  A kernel checks a snapshot with this before it writes any of it, so a refused snapshot leaves the
        env as it was."""
        if not isinstance(self, EnvState):  # pragma: no cover - guarded by the callers
            raise ValueError(f"{where}: expected an EnvState")
        if self.config_fingerprint != config.state_fingerprint:
            raise ValueError(
                f"{where}: the snapshot comes from an env made with other arguments (fingerprint "
                f"{self.config_fingerprint} != {config.state_fingerprint}); make the env with the same arguments "
                "(reward_weights may differ)"
            )
        what = f"{where}: snapshot"
        integer(self.steps, f"{what} steps", minimum=0)
        real_number(self.time, f"{what} time", minimum=0.0)
        for name, size, values in (("plant", 18, "q, q', Ia"), ("impedance", 12, "x_t - x_d, x_t' - x_d'"),
                                   ("voltage", 6, "V")):  # fmt: skip
            real_array(getattr(self, name), f"{what} {name}", size, scalar=False, what=values)
        # (the last observation: what the env returns until its next step, finite and within float32 like every one)
        real_array(self.signals, f"{what} signals", OBS_SIZE, minimum=-SIGNAL_LIMIT, maximum=SIGNAL_LIMIT,
                   scalar=False, what="the observation's values")  # fmt: skip
        flag(self.ended, f"{what} ended")
        if not isinstance(self.plant_parameters, PlantParameters):
            raise ValueError(f"{what} plant_parameters must be a PlantParameters; got {type(self.plant_parameters).__name__}")
        if self.noise is not None:
            if not isinstance(self.noise, NoiseState):
                raise ValueError(f"{what} noise must be a NoiseState or None; got {type(self.noise).__name__}")
            integer(self.noise.cursor, f"{what} noise cursor", minimum=0)
        if self.rng_seed is not None:  # (Gymnasium's np_random_seed: -1 for a generator given without its seed)
            integer(self.rng_seed, f"{what} rng_seed", minimum=-1)
        if config.track_energy:
            if self.energy is None:
                raise ValueError(f"{where}: the snapshot has no energy account (track_energy)")
            EnergyMeter.check_state(self.energy, f"{what} energy")
        if generator and self.rng is None:
            raise ValueError(f"{where}: a vector env's sub-env needs a snapshot with a generator (taken after a reset)")
        for recorded in (self.rng, None if self.noise is None else self.noise.block_start):
            if recorded is not None:
                generator_from_state(recorded)  # (raises for an unknown kind or a malformed state)
        check_picture_state(self.picture, f"{what} picture")


# --------------------------------------------------------------------------------------------
class Simulator:
    """The kernel of one env (see the module doc).

    :param config: the env's parameters.
    """

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.arm = PumaArm(links=config.links)
        self.nominal = config.nominal_plant
        self.plant = ElectromechanicalPlant(self.arm, self.nominal, config.dt, config.substeps)
        self.impedance = ImpedanceIntegrator(config.target_impedance, config.dt)
        self.desired = DesiredTable(config.trajectory, config.dt)
        self.noise = NoiseStreams(config.sensor_noise, 1) if config.sensor_noise is not None else None
        self.energy_meter = EnergyMeter(self.plant) if config.track_energy else None
        self.plant.integrator.meter = self.energy_meter
        self.parameters: PlantParameters = self.nominal
        """The plant simulated in the current episode (differs from the nominal one under randomization)."""
        self.rng: np.random.Generator | None = None
        """The generator of the episode's draws (the env's ``np_random``)."""
        self.rng_seed: int | None = None
        self.steps = 0
        self.needs_reset = True
        self.ended = False
        """The episode ended (terminated) at the last step."""
        self.signals = np.zeros(OBS_SIZE)
        """The signals in the observation layout (float64), noise included."""
        s = self.signals
        self._v_state = s[_STATE]
        self._v_pose_and_rate = s[_POSE]
        self._v_pose = s[OBS_INDEX["x"]]
        self._v_current = s[OBS_INDEX["current"]]
        self._v_force = s[OBS_INDEX["f_ext"]]
        self._v_desired = s[_DESIRED]
        self._v_desired12 = s[OBS_INDEX["x_d"].start : OBS_INDEX["dx_d"].stop]
        self._v_target = s[_TARGET]
        self._v_target6 = s[OBS_INDEX["x_t"]]
        self._err = np.zeros(6)
        self._twist = np.zeros(6)
        self._force6 = np.zeros(6)
        self._u = np.zeros(6)
        """The voltages applied at the last step (V; zeros after a reset)."""
        self._previous_u = np.zeros(6)
        self._saved = np.zeros(18)
        self._last_signals = np.zeros(OBS_SIZE)
        self._last_target = np.zeros(12)
        self._halves = signal_halves(self.signals)
        self._dt = config.dt
        self._max_penetration = config.max_penetration
        self._v_max = config.motor.v_max
        self._max_dq2 = config.max_joint_velocity**2
        self.terms: tuple[float, ...] = (0.0,) * 6
        """The last step's :func:`~.core.reward_terms` (the reward terms, then the position and orientation errors)."""
        self.reasons = list(termination_reasons(config.max_penetration, config.max_joint_velocity))
        """Termination reason text of each code (that of a non-finite signal names what went non-finite)."""

    @property
    def time(self) -> float:
        """Time since the reset (s)."""
        return self.steps * self.config.dt

    # --- episode ------------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, seed: int | None = None) -> None:
        """Start an episode: draw the plant (under randomization) from ``rng``, put the arm at ``q(0)``.

        :param rng: the env's generator (the noise stream and the randomization draw from it).
        :param seed: the seed ``rng`` was made from, if any (recorded in snapshots).
        """
        config = self.config
        if self.noise is not None:
            self.noise.rewind(0, rng)
        if config.randomization is not None:
            self.parameters = config.randomization.sample(rng, self.nominal)
        else:
            self.parameters = self.nominal
        self.rng = rng
        self.rng_seed = seed
        plant = self.plant
        plant.set_parameters(self.parameters)
        plant.reset(np.asarray(config.initial_joint_positions))
        self.impedance.reset()
        self.steps = 0
        self._force6[:] = 0.0
        self._u[:] = 0.0
        if self.energy_meter is not None:
            self.energy_meter.reset()
        if self.noise is not None:
            self.noise.begin(0, rng)
        self._update_signals()
        self.needs_reset = False
        self.ended = False

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """Advance one control period with the commanded voltages ``action`` (6,) float64 (V, checked finite).

        :returns: ``(u, saturated, code)``: the applied voltages (a buffer reused by the next
            call), which motors saturated, and the termination code.
        """
        plant = self.plant
        self._u, self._previous_u = self._previous_u, self._u  # (the last step's voltages become the previous ones)
        u = _clip(action, -self._v_max, self._v_max, out=self._u)
        saturated = u != action
        force_held = plant.force
        state = plant.state
        self._saved[:] = state
        if self.energy_meter is not None:
            self._saved_energy = self.energy_meter.state()
        self._last_signals[:] = self.signals
        self._last_target[:] = self.impedance.state
        try:
            plant.step(u)
        except (OverflowError, ZeroDivisionError):  # (Python-float arithmetic of a diverging step)
            state[:] = np.nan
        self.steps += 1
        penetration = plant.penetration  # (x - x_e at the new state, from the plant's last contact update)
        w0, w1, w2, w3, w4, w5 = plant.dq.tolist()  # (Python floats: cheaper than a NumPy call for 6 values)
        speed_squared = w0 * w0 + w1 * w1 + w2 * w2 + w3 * w3 + w4 * w4 + w5 * w5
        self.impedance.step_normal_force(force_held)
        self._update_signals()
        terms = self.reward()
        finite = state_finite = signals_finite(self._halves, terms)
        if not finite:
            state_finite = bool(np.isfinite(state).all())
            terms = self._keep_last_finite(terms)
        self.terms = terms
        code = termination_code(state_finite, penetration, speed_squared, self._max_penetration, self._max_dq2, finite)
        self.ended = code > 0
        return u, saturated, code

    def _keep_last_finite(self, terms: tuple[float, ...]) -> tuple[float, ...]:
        """A signal or the reward went non-finite: back to the last finite plant, target and signals.

        :returns: the reward terms of the restored signals (with this step's voltages).
        """
        self.reasons[TERMINATION_NONFINITE_SIGNAL] = nonfinite_signal_reason(self.signals, dict(zip(REWARD_TERMS, terms)))
        plant = self.plant
        plant.set_state(self._saved)
        plant.integrator.impulse = plant.force * self.config.dt  # (``f_ext_mean``: the wall force at the kept state)
        if self.energy_meter is not None:
            self.energy_meter.restore(self._saved_energy)
        self.impedance.state[:] = self._last_target
        self.signals[:] = self._last_signals
        return self.reward()

    def reward(self) -> tuple[float, ...]:
        """:func:`~.core.reward_terms` of the current signals and the last step's voltages."""
        err = np.subtract(self._v_pose, self._v_target6, out=self._err).tolist()
        return reward_terms(err, self._u, self._previous_u, self.config.reward_weights, self._v_max)

    def _update_signals(self) -> None:
        """Fill the signals (observation layout, float64) from the plant's state; add the noise."""
        plant = self.plant
        s = self.signals
        s[0] = self.steps * self._dt
        self._v_state[:] = plant.state
        twist = plant.tip_twist().tolist()
        self._v_pose_and_rate[:] = pose_and_rate(plant.tip_position.tolist(), plant.tip_rotation.tolist(), twist)
        self._v_force[0] = plant.force
        self._v_desired[:] = self.desired.row(self.steps)
        np.add(self._v_desired12, self.impedance.state, out=self._v_target)
        if self.noise is not None:
            self._v_force[1:] = 0.0
            self.noise.add_one(self._v_current, self._v_force)

    # --- snapshot ---------------------------------------------------------------------------------
    def get_state(self) -> EnvState:
        """The kernel's state (see :class:`EnvState`).

        :raises RuntimeError: before the first reset (there is no episode).
        """
        if self.needs_reset:
            raise RuntimeError("get_state() before reset(): there is no episode to take a snapshot of")
        rng = self.rng
        return EnvState(
            config_fingerprint=self.config.state_fingerprint,
            steps=int(self.steps),
            time=self.steps * self.config.dt,
            plant=_frozen(self.plant.state),
            impedance=_frozen(self.impedance.state),
            plant_parameters=self.parameters,
            rng=None if rng is None else rng.bit_generator.state,
            rng_seed=self.rng_seed,
            noise=self.noise.state(0) if self.noise is not None else None,
            signals=_frozen(self.signals),
            voltage=_frozen(self._u),
            energy=self.energy_meter.state() if self.energy_meter is not None else None,
            ended=self.ended,
        )

    def set_state(self, state: EnvState) -> np.random.Generator | None:
        """Continue from ``state`` (checked against this kernel's parameters).

        :returns: the generator the episode now draws from (a new one at the snapshot's
            state), for the env to adopt as its ``np_random``; ``None`` if the snapshot has none.
        :raises ValueError: for a snapshot of an env with other parameters.
        """
        if not isinstance(state, EnvState):
            raise ValueError(f"set_state takes an EnvState (from get_state()), got {type(state).__name__}")
        state.check(self.config)
        rng = None if state.rng is None else generator_from_state(state.rng)
        plant = self.plant
        self.parameters = state.plant_parameters
        plant.set_parameters(self.parameters)
        plant.set_state(np.asarray(state.plant))
        self.impedance.state[:] = state.impedance
        self.steps = int(state.steps)
        self.signals[:] = state.signals
        self._u[:] = state.voltage
        self._force6[:] = 0.0
        if rng is not None:
            if self.noise is not None:
                self.noise.restore(0, rng, state.noise)
            rng.bit_generator.state = state.rng
        self.rng = rng
        self.rng_seed = state.rng_seed
        if self.energy_meter is not None:
            self.energy_meter.restore(state.energy)
        self.needs_reset = False
        self.ended = bool(state.ended)
        return rng


# --------------------------------------------------------------------------------------------
class BatchedSimulator:
    """The kernel of N envs at once (see the module doc); sub-env ``i`` follows a :class:`Simulator`.

    Every sub-env has its own generator (:attr:`rngs`); randomized plants are drawn from it
    at every reset and the measurement noise at every step, in the single kernel's order.

    :param config: the parameters shared by every sub-env.
    :param num_envs: ``N``.
    :param num_threads: threads of Pinocchio's ``abaInParallel`` (shared models only).
    :param table_steps: steps the desired-trajectory table covers at first.
    """

    def __init__(self, config: EnvConfig, num_envs: int, num_threads: int = 1, table_steps: int = 4096) -> None:
        self.config = config
        self.num_envs = n = int(num_envs)
        self.arm = PumaArm(links=config.links)
        self.nominal = config.nominal_plant
        randomization = config.randomization
        per_env_models = randomization is not None and any(getattr(randomization, f) is not None for f in _DYNAMIC)
        self.plant = BatchedPlant(self.arm, self.nominal, config.dt, config.substeps, n, per_env_models, num_threads)
        self.impedance = ImpedanceIntegrator(config.target_impedance, config.dt, batch=n)
        self.desired = DesiredTable(config.trajectory, config.dt, block=max(int(table_steps), 1))
        self.noise = NoiseStreams(config.sensor_noise, n) if config.sensor_noise is not None else None
        self.parameters: list[PlantParameters] = [self.nominal] * n
        """Every sub-env's plant in its current episode."""
        self.rngs: list[np.random.Generator | None] = [None] * n
        """Every sub-env's generator (``None`` until its first reset)."""
        self.rng_seeds: list[int | None] = [None] * n
        self.steps = np.zeros(n, dtype=np.int64)
        """Steps since each sub-env's reset."""
        self.signals = np.zeros((n, OBS_SIZE))
        """The signals of every sub-env (observation layout, float64), noise included."""
        s = self.signals
        self._v_time = s[:, 0]
        self._v_state = s[:, _STATE].reshape(n, 3, 6)
        self._v_pose_and_rate = s[:, _POSE]
        self._v_pose = s[:, OBS_INDEX["x"]]
        self._v_current = s[:, OBS_INDEX["current"]]
        self._v_force = s[:, OBS_INDEX["f_ext"]]
        self._v_desired = s[:, _DESIRED]
        self._v_desired12 = s[:, OBS_INDEX["x_d"].start : OBS_INDEX["dx_d"].stop]
        self._v_target = s[:, _TARGET]
        self._v_target6 = s[:, OBS_INDEX["x_t"]]
        self._u = np.zeros((n, 6))
        """The voltages applied at every sub-env's last step (V; zeros after a reset)."""
        self._previous_u = np.zeros((n, 6))
        self._saved = np.zeros((3, n, 6))
        self._last_signals = np.zeros((n, OBS_SIZE))
        self._last_target = np.zeros((n, 12))
        self._nonfinite_reasons: dict[int, str] = {}
        self._force6 = np.zeros((n, 6))
        self._err = np.zeros((n, 6))
        self._all = np.arange(n)
        self._v_max = config.motor.v_max
        self._max_dq2 = config.max_joint_velocity**2
        self.reasons = np.array(termination_reasons(config.max_penetration, config.max_joint_velocity), dtype=object)
        """Termination reason text of each code (:meth:`reason_texts` names what went non-finite)."""
        self.terms: tuple[np.ndarray, ...] = tuple(np.zeros(n) for _ in range(6))
        """The last step's :func:`~.core.reward_terms_batch` (each (N,))."""
        self.meters: list[EnergyMeter] | None = None
        if config.track_energy:  # a per-env account in Python (slow, for analysis)
            self._shadow = [ElectromechanicalPlant(self.arm, self.nominal, config.dt, config.substeps) for _ in range(n)]
            self.meters = [EnergyMeter(p) for p in self._shadow]
            self.plant.integrator.meters = self.meters

    # --- episodes -------------------------------------------------------------------------------
    def reset(self, rows: np.ndarray, seeds: Sequence[int | None]) -> None:
        """Start new episodes in sub-envs ``rows`` (the others keep their state and signals).

        :param rows: sub-env indices (sorted, distinct).
        :param seeds: one per row: a seed (a new generator), or ``None`` (keep the sub-env's
            generator; a fresh random one at its first reset).
        """
        rows = np.asarray(rows, dtype=np.intp)
        full = len(rows) == self.num_envs
        keep = None if full else self.signals.copy()
        self._reset_rows(rows, seeds)
        self._compute_signals()
        if keep is not None:
            np.copyto(self.signals, keep, where=~np.isin(self._all, rows)[:, None])
        self._add_noise(self._all if full else rows)

    def _reset_rows(self, rows: np.ndarray, seeds: Sequence[int | None]) -> None:
        """The state part of :meth:`reset` (plant draws, initial state, counters); no signals."""
        nominal = self.nominal
        randomization = self.config.randomization
        params = []
        for i, seed in zip(rows.tolist(), seeds):
            if seed is not None or self.rngs[i] is None:
                self.rngs[i], self.rng_seeds[i] = seeding.np_random(None if seed is None else int(seed))
            rng = self.rngs[i]
            assert rng is not None
            if self.noise is not None:
                self.noise.rewind(i, rng)
            par = randomization.sample(rng, nominal) if randomization is not None else nominal
            params.append(par)
            self.parameters[i] = par
            if self.noise is not None:
                self.noise.begin(i, rng)
        q0 = np.asarray(self.config.initial_joint_positions)
        self.plant.set_parameters(rows, params)
        self.plant.reset(rows, q0)
        self.impedance.reset(rows)
        self.steps[rows] = 0
        self._u[rows] = 0.0
        if self.meters is not None:
            for i, par in zip(rows.tolist(), params):
                shadow = self._shadow[i]
                shadow.set_parameters(par)
                shadow.reset(q0)
                self.meters[i].reset()

    def step(
        self, action: np.ndarray, held: np.ndarray | None = None, resetting: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance every sub-env one control period, except the held ones; reset the ``resetting`` ones instead.

        :param action: commanded voltages (N, 6) float64 (V, checked finite where not held).
        :param held: bool (N,): sub-envs that keep their state, counters, target impedance and
            noise stream exactly (their signals too), or ``None``.
        :param resetting: bool (N,): sub-envs that start a new episode (generator kept) in
            place of this step, or ``None``.
        :returns: ``(u, saturated, codes)`` (N, 6), (N, 6), (N,); codes are 0 for held and
            resetting sub-envs.
        """
        plant = self.plant
        self._u, self._previous_u = self._previous_u, self._u  # (the last step's voltages become the previous ones)
        u = np.clip(action, -self._v_max, self._v_max, out=self._u)  # the amplifiers, eq. (4)
        saturated = u != action
        if held is not None:  # a held sub-env keeps its last voltages
            u[held] = self._previous_u[held]
        force_held = plant.force.copy()
        state = plant.state
        np.copyto(self._saved, state)
        if self.meters is not None:
            self._saved_energy = [meter.state() for meter in self.meters]
        np.copyto(self._last_signals, self.signals)
        np.copyto(self._last_target, self.impedance.state)
        if self._nonfinite_reasons:
            self._nonfinite_reasons = {}
        if held is not None:  # what a held sub-env keeps (its noisy signals carry its last noise draw)
            kept_signals = self.signals[held]
            kept_target = self.impedance.state[held]
        with np.errstate(all="ignore"):  # a diverging sub-env is restored below
            try:
                plant.step(u)
            except (OverflowError, ZeroDivisionError):  # (Python-float arithmetic of a diverging sub-env)
                diverged = ~(np.einsum("kni,kni->n", state, state) <= 1e300)
                if not diverged.any():
                    raise
                state[:, diverged] = np.nan
            if held is None:
                self.steps += 1
            else:
                state[:, held] = self._saved[:, held]
                plant.update_contact(plant.q, plant.dq)  # (the same values for the others)
                self.steps += ~held
            penetration = plant.penetration  # (x - x_e at the new state, from the last contact update)
            speed2 = np.einsum("ni,ni->n", plant.dq, plant.dq)
        self._force6[:, 0] = force_held
        self.impedance.step(self._force6)
        if held is not None:
            self.impedance.state[held] = kept_target
        if resetting is not None:
            rows = np.flatnonzero(resetting)
            self._reset_rows(rows, [None] * len(rows))
        with np.errstate(all="ignore"):
            self._compute_signals()
            if held is None:
                self._add_noise(self._all)
            else:
                self.signals[held] = kept_signals
                self._add_noise(np.flatnonzero(~held))
            terms = self.reward()
            finite = state_finite = signals_finite_batch(self.signals, terms)
        if not finite.all():
            state_finite = finite | np.isfinite(state).all(axis=(0, 2))
            terms = self._keep_last_finite(~finite, terms)
        self.terms = terms
        codes = termination_codes(state_finite, penetration, speed2, self.config.max_penetration, self._max_dq2, finite)
        if held is not None:
            codes[held] = 0
        if resetting is not None:
            codes[resetting] = 0
        return u, saturated, codes

    def _keep_last_finite(self, bad: np.ndarray, terms: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        """Sub-envs ``bad`` had a non-finite signal or reward: back to their last finite plant, target and signals.

        :returns: the reward terms of the restored signals (with this step's voltages).
        """
        for i in np.flatnonzero(bad).tolist():
            row_terms = {name: float(term[i]) for name, term in zip(REWARD_TERMS, terms)}
            self._nonfinite_reasons[i] = nonfinite_signal_reason(self.signals[i], row_terms)
        plant = self.plant
        plant.state[:, bad] = self._saved[:, bad]
        plant.update_contact(plant.q, plant.dq)
        impulse = plant.integrator.impulse
        impulse[bad] = plant.force[bad] * self.config.dt  # (``f_ext_mean``: the wall force at the kept state)
        if self.meters is not None:
            for i in np.flatnonzero(bad).tolist():
                self.meters[i].restore(self._saved_energy[i])
        self.impedance.state[bad] = self._last_target[bad]
        self.signals[bad] = self._last_signals[bad]
        return self.reward()

    def reason_texts(self, codes: np.ndarray) -> np.ndarray:
        """``info["termination_reason"]`` of the last step's codes (N,): object array of texts."""
        texts = self.reasons[codes]
        for i, text in self._nonfinite_reasons.items():
            if codes[i] == TERMINATION_NONFINITE_SIGNAL:
                texts[i] = text
        return texts

    def reward(self) -> tuple[np.ndarray, ...]:
        """:func:`~.core.reward_terms_batch` of the current signals and the last step's voltages."""
        err = np.subtract(self._v_pose, self._v_target6, out=self._err)
        return reward_terms_batch(err, self._u, self._previous_u, self.config.reward_weights, self._v_max)

    def energy_balances(self) -> list[dict[str, float]]:
        """Every sub-env's energy account (``track_energy``)."""
        if self.meters is None:
            raise RuntimeError("energy_balances() needs track_energy=True")
        state = self.plant.state
        out = []
        for i, (shadow, meter) in enumerate(zip(self._shadow, self.meters)):
            shadow.state[:] = state[:, i].reshape(18)
            out.append(meter.balance())
        return out

    def _add_noise(self, rows: np.ndarray) -> None:
        if self.noise is not None and len(rows):
            self.noise.add(self._v_current, self._v_force, rows)

    def _compute_signals(self) -> None:
        """The signals of every sub-env from the plant's state, without noise."""
        plant = self.plant
        kin = plant.kinematics
        np.multiply(self.steps, self.config.dt, out=self._v_time)
        np.copyto(self._v_state, plant.state.transpose(1, 0, 2))
        kin.pose_and_rate(plant.dq, out=self._v_pose_and_rate, twist=plant.tip_twist())
        self._v_force[:, 0] = plant.force
        if self.noise is not None:
            self._v_force[:, 1:] = 0.0
        self.desired.take(self.steps, out=self._v_desired)
        np.add(self._v_desired12, self.impedance.state, out=self._v_target)

    # --- snapshot ---------------------------------------------------------------------------------
    def get_state(self, i: int) -> EnvState:
        """Sub-env ``i``'s state (an :class:`EnvState`, as a single env's)."""
        rng = self.rngs[i]
        if rng is None:
            raise RuntimeError(f"get_state({i}) before the sub-env's first reset")
        meters = self.meters
        if meters is not None:
            self._shadow[i].state[:] = self.plant.state[:, i].reshape(18)
        return EnvState(
            config_fingerprint=self.config.state_fingerprint,
            steps=int(self.steps[i]),
            time=int(self.steps[i]) * self.config.dt,
            plant=_frozen(self.plant.state[:, i].reshape(18)),
            impedance=_frozen(self.impedance.state[i]),
            plant_parameters=self.parameters[i],
            rng=rng.bit_generator.state,
            rng_seed=self.rng_seeds[i],
            noise=self.noise.state(i) if self.noise is not None else None,
            signals=_frozen(self.signals[i]),
            voltage=_frozen(self._u[i]),
            energy=meters[i].state() if meters is not None else None,
        )

    def set_state(self, i: int, state: EnvState) -> None:
        """Continue sub-env ``i`` from ``state`` (a snapshot of a sub-env or of a single env with the same arguments)."""
        if not isinstance(state, EnvState):
            raise ValueError(f"set_state takes an EnvState (from get_state()), got {type(state).__name__}")
        state.check(self.config, generator=True)
        rng = generator_from_state(state.rng)
        self.plant.set_parameters(np.array([i]), [state.plant_parameters])
        self.parameters[i] = state.plant_parameters
        self.plant.state[:, i] = np.asarray(state.plant).reshape(3, 6)
        self.plant.update_contact(self.plant.q, self.plant.dq)
        self.impedance.state[i] = state.impedance
        self.steps[i] = int(state.steps)
        self.signals[i] = state.signals
        self._u[i] = state.voltage
        if self.noise is not None:
            self.noise.restore(i, rng, state.noise)
        rng.bit_generator.state = state.rng
        self.rngs[i] = rng
        self.rng_seeds[i] = state.rng_seed
        if self.meters is not None:
            shadow = self._shadow[i]
            shadow.set_parameters(state.plant_parameters)
            shadow.state[:] = state.plant
            self.meters[i].restore(state.energy)
