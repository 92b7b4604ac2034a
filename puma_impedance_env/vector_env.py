"""``PumaImpedance-v0`` as a batched :class:`gymnasium.vector.VectorEnv` (the env's ``vector_entry_point``).

``gym.make_vec("PumaImpedance-v0", num_envs=N)`` (or ``vectorization_mode="vector_entry_point"``)
builds :class:`PumaImpedanceVectorEnv`, a face over the batched kernel
(:class:`~puma_impedance_env.simulator.BatchedSimulator`): one call advances all N envs
with NumPy over the batch and Pinocchio's batched ABA.  Every sub-env follows the single
env's trajectory for the same seed and actions (to rounding: tests check 1e-12, and 1e-9 at a 1e8 N/m wall).  :class:`~puma_impedance_env.sb3_vec_env.PumaSB3VecEnv` presents it
to Stable-Baselines3; ``puma-impedance bench`` measures it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np
from gymnasium import logger, spaces
from gymnasium.envs.registration import EnvSpec
from gymnasium.envs.registration import spec as env_spec
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .arm import PumaArm
from .batched import BatchedPlant
from .config import ConfigParameters, EnvConfig
from .core import OBS_INDEX, RENDER_MODES, SIGNAL_NAMES, action_space, check_action, check_render_mode, observation_space
from .plant import PlantParameters
from .registration import ENV_ID
from .rendering import PumaRenderer, check_render_every, render_fps_of
from .simulator import (
    BatchedSimulator,
    EnvState,
    generator_from_state,
    generator_state,
    restore_space_generators,
    space_generator_states,
)
from .validation import integer

__all__ = ["PumaImpedanceVectorEnv", "VectorEnvState", "select_info_rows", "info_row_dicts", "MAX_NUM_ENVS", "MAX_NUM_THREADS"]

#: upper bound of ``num_envs`` (the batch's arrays are allocated at once)
MAX_NUM_ENVS = 65536
#: upper bound of ``num_threads``
MAX_NUM_THREADS = 256

_VECTOR_NAMES = SIGNAL_NAMES[1:]


def select_info_rows(info: dict[str, Any], keep: np.ndarray) -> dict[str, Any]:
    """A copy of a vector ``info`` in which only the sub-envs ``keep`` (bool (N,)) carry its keys.

    Values of the others are zero (``None`` in object arrays) and their ``_key`` masks
    False, as :class:`~gymnasium.vector.SyncVectorEnv` reports keys a sub-env did not
    return; keys that no kept sub-env carries are left out.

    :param info: a vector info (arrays with a leading axis of size N and ``_key`` masks).
    :param keep: the sub-envs that keep their entries, bool (N,).
    """
    out: dict[str, Any] = {}
    for key, value in info.items():
        if key.startswith("_") and key[1:] in info:
            continue
        mask = info.get(f"_{key}")
        mask = keep.copy() if mask is None else mask & keep
        if not mask.any():
            continue
        if isinstance(value, dict):
            out[key] = select_info_rows(value, keep)
        else:
            array = value.copy()
            array[~keep] = None if array.dtype == object else 0
            out[key] = array
        out[f"_{key}"] = mask
    return out


def info_row_dicts(info: dict[str, Any], num_envs: int, keys: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Split a vector ``info`` into one dict per sub-env (the keys its mask marks), as single envs return them.

    Floats come back as Python floats, vectors as (views of) NumPy rows, nested dicts recursively.

    :param info: a vector info (arrays with a leading axis of size ``num_envs`` and ``_key`` masks).
    :param num_envs: number of sub-envs.
    :param keys: restrict to these top-level keys (default: all).
    """
    rows: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, value in info.items():
        if (key.startswith("_") and key[1:] in info) or (keys is not None and key not in keys):
            continue
        mask = info.get(f"_{key}")
        if isinstance(value, dict):
            column = info_row_dicts(value, num_envs)
        elif value.ndim == 1 and value.dtype != object:
            column = value.tolist()
        else:
            column = list(value)
        if mask is None or mask.all():
            for row, item in zip(rows, column):
                row[key] = item
        else:
            for i in np.flatnonzero(mask).tolist():
                rows[i][key] = column[i]
    return rows


class PumaImpedanceVectorEnv(ConfigParameters, VectorEnv):
    r"""N copies of ``PumaImpedance-v0`` advanced together in one call.

    ## Description

    The simulation of :class:`~puma_impedance_env.env.PumaImpedanceEnv` (the paper's
    PUMA 560 driven by six DC motors against a stiff wall; read its doc) for ``N``
    independent sub-envs at once.  One :meth:`step` advances all of them with NumPy
    over the batch and Pinocchio's ``abaInParallel`` (:mod:`puma_impedance_env.batched`):
    the same integrator with the same coefficient matrices, the same contact law,
    observation, rewards, termination and randomization.  Sub-env ``i`` reset with seed
    ``s`` and fed the actions ``a_i`` follows the single env reset with seed ``s`` and
    fed ``a_i`` (to rounding: the batched kinematics sum in another order than
    Pinocchio's, about 1e-16 relative; a test checks 1e-12 over contact and autoresets, 1e-9 at the stiffest wall, 1e8 N/m).

    ## Action Space

    ``Box(-v_max, v_max, (N, 6), float32)``: row ``i`` holds the six motor voltages (V) of
    sub-env ``i``; ``single_action_space`` is the single env's.  Voltages beyond the limit
    are saturated (``info["saturated"]``); an action of the wrong shape or with a NaN or
    infinite entry raises ``ValueError`` naming the sub-env and motor, and leaves every
    sub-env untouched.

    ## Observation Space

    ``Box(-inf, inf, (N, 67), float32)``: row ``i`` is sub-env ``i``'s observation, in the
    single env's layout (``obs_index``: name -> slice); ``single_observation_space`` is
    the single env's.

    ## Rewards, Starting State, Episode End

    As the single env, per sub-env.  Truncation after ``max_episode_steps`` steps (4000
    by the registration, as the single env's ``TimeLimit``); termination with
    ``info["termination_reason"]``.

    ## Autoreset

    ``autoreset_mode`` (``metadata["autoreset_mode"]``), Gymnasium 1.x semantics:

    * ``NEXT_STEP`` (default, as :class:`~gymnasium.vector.SyncVectorEnv`): the step
      after a sub-env terminated or was truncated resets it instead of stepping it (its
      action is ignored); that step returns the reset observation, reward 0,
      ``terminated = truncated = False`` and the reset info;
    * ``SAME_STEP``: a sub-env that ends is reset in the same step; the step returns the
      reset observation with the terminal reward and flags, the terminal observation
      in ``info["final_obs"]`` (object array) and the terminal info in
      ``info["final_info"]``;
    * ``DISABLED``: no autoreset; reset ended sub-envs with
      ``reset(options={"reset_mask": mask})`` before stepping them again.

    ## Holding sub-envs

    ``step(actions, hold=mask)`` (bool (N,)) leaves the sub-envs of ``mask`` where they
    are: their plant state and contact, step counter and clock, target impedance and
    sensor-noise stream stay exactly as they were (they continue later as if the call
    had not happened), their actions are ignored, and the call returns for them the
    same observation, reward 0, ``terminated = truncated = False`` and an info without
    the step's keys (``voltage``, the reward terms, ...).  A held sub-env keeps a
    pending autoreset (``NEXT_STEP``) and may be an ended one (``DISABLED``).  The other
    sub-envs are stepped as without ``hold``, bit for bit.  Used to step a batch whose
    sub-envs need different numbers of steps (the residual agents' action repeat,
    :class:`agents.residual_vec.ResidualVecEnv`).  Not with ``track_energy``.

    ## Info

    A dict of arrays with a leading axis of size N and a boolean mask ``info["_key"]``
    marking the sub-envs that report ``key`` (Gymnasium's vector convention, the
    layout :class:`~gymnasium.vector.SyncVectorEnv` builds from single envs): the
    signals in float64 (``q``, ``x``, ``f_ext``, ... and ``time``); after a step
    ``voltage``, ``saturated``, the reward terms, ``position_error``,
    ``orientation_error`` and ``termination_reason``; after a reset
    ``plant_parameters`` (a nested dict).  Keys a sub-env did not report hold zeros
    (``None`` in object arrays).  :func:`info_row_dicts` splits an info into per-sub-env dicts.

    ## Seeding

    Every sub-env has its own ``np.random.Generator`` (``np_random`` is the tuple of
    them): ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i`` (a list gives one seed
    per sub-env, ``None`` keeps the generators), as :class:`~gymnasium.vector.SyncVectorEnv`
    does.  Randomized plants are drawn from it at every reset and the sensor noise at
    every step, by the single env's laws (:class:`~puma_impedance_env.randomization.NoiseStreams`).

    ## State

    ``get_state()`` returns a :class:`VectorEnvState` (one
    :class:`~puma_impedance_env.simulator.EnvState` per sub-env and the pending
    autoresets); ``get_state(i)`` sub-env ``i``'s snapshot alone, interchangeable with a
    single env's.  ``set_state(snapshot)`` (all) or ``set_state(snapshot, i)`` (one)
    continue from them bit for bit.  ``copy.deepcopy`` and ``pickle`` go through the same
    snapshots.

    ## Arguments

    ``gym.make_vec("PumaImpedance-v0", num_envs=N, **kwargs)`` or
    ``PumaImpedanceVectorEnv(N, **kwargs)``: every argument of the single env (read its
    table: ``motor``, ``wall_position``, ..., ``randomization``, ``sensor_noise``,
    ``track_energy``, ``render_mode``, ``render_every``), applied to every sub-env, and:

    | Argument | Default | Meaning |
    |---|---|---|
    | ``num_envs`` | 1 | number of sub-envs ``N``, an integer in [1, 65536] |
    | ``max_episode_steps`` | 4000 | truncation (steps), an integer >= 1, ``None`` for none |
    | ``num_threads`` | 1 | threads of Pinocchio's ``abaInParallel``, an integer in [1, 256] |
    | ``autoreset_mode`` | ``NEXT_STEP`` | see Autoreset |

    Performance: with randomized link masses or motors (``randomization=True``) each
    sub-env has its own Pinocchio model, and the ABA calls become a per-env loop
    (``ModelPool`` holds one model per thread, not per env), about twice the cost per
    env-step; ``num_threads`` then has no effect.  ``track_energy`` keeps a per-env
    energy account in Python (slow, for analysis).  ``render_mode="rgb_array"``
    renders every sub-env (a tuple of frames); ``"human"`` shows sub-env 0.  As in the
    single env, ``metadata["render_fps"]`` is ``1 / dt`` and each picture is redrawn
    every ``render_every`` steps of its sub-env.

    ## Version History

    * v0: initial version.
    """

    metadata: dict[str, Any] = {
        "render_modes": RENDER_MODES,
        "render_fps": render_fps_of(1e-3),
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        *,
        max_episode_steps: int | None = 4000,
        num_threads: int = 1,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        render_every: int | None = None,
        **kwargs: Any,
    ) -> None:
        num_envs = integer(num_envs, "num_envs", minimum=1, maximum=MAX_NUM_ENVS)
        if max_episode_steps is not None:
            max_episode_steps = integer(max_episode_steps, "max_episode_steps (or None)", minimum=1)
        num_threads = integer(num_threads, "num_threads", minimum=1, maximum=MAX_NUM_THREADS)
        try:
            mode = autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, got {autoreset_mode!r}"
            ) from None
        check_render_mode(render_mode)
        self.config = EnvConfig.from_kwargs(**kwargs)
        """Every parameter shared by the sub-envs (:class:`~puma_impedance_env.config.EnvConfig`)."""
        self.num_envs = n = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.num_threads = int(num_threads)
        self.autoreset_mode = mode
        self.metadata = dict(type(self).metadata)
        self.metadata["autoreset_mode"] = mode
        self.metadata["render_fps"] = render_fps_of(self.config.dt)
        self.render_mode = render_mode
        self.render_every = check_render_every(render_every, self.config.dt)
        """Steps between two drawings of a sub-env's picture."""
        table_steps = min(self.max_episode_steps or 4096, 4096)  # (the desired-trajectory table moves beyond)
        self.simulator = BatchedSimulator(self.config, n, self.num_threads, table_steps=table_steps)
        """The batched kernel (:class:`~puma_impedance_env.simulator.BatchedSimulator`)."""
        self.single_action_space = action_space(self.config.motor.v_max)
        self.single_observation_space = observation_space()
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.obs_index: dict[str, slice] = dict(OBS_INDEX)
        self._autoreset = np.zeros(n, dtype=bool)
        self._last_step: tuple[Any, ...] | None = None
        self._info_slices = [(name, OBS_INDEX[name]) for name in _VECTOR_NAMES]
        frame_interval = self.render_every * self.config.dt
        self.renderers = [
            PumaRenderer(self.simulator.arm, self.config.trajectory, human=render_mode == "human" and i == 0,
                         frame_interval=frame_interval)
            for i in range(n)
        ]  # fmt: skip
        """One renderer per sub-env (:class:`~.rendering.PumaRenderer`; a figure is made at a sub-env's first
        drawing)."""
        self._needs_reset = True

    arm: PumaArm = property(lambda self: self.simulator.arm)  # type: ignore[assignment]
    plant: BatchedPlant = property(lambda self: self.simulator.plant)  # type: ignore[assignment]

    @property
    def plant_parameters(self) -> list[PlantParameters]:
        """Every sub-env's plant in its current episode."""
        return self.simulator.parameters

    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """The sub-envs' random generators (created with random seeds if not seeded yet)."""
        sim = self.simulator
        for i, rng in enumerate(sim.rngs):
            if rng is None:
                sim.rngs[i], sim.rng_seeds[i] = seeding.np_random()
        return tuple(sim.rngs)  # type: ignore[arg-type]

    @property
    def np_random_seed(self) -> tuple[int | None, ...]:
        """The seeds of the sub-envs' generators."""
        self.np_random
        return tuple(self.simulator.rng_seeds)

    @property
    def elapsed_steps(self) -> np.ndarray:
        """Steps since each sub-env's reset (N,) (a copy)."""
        return self.simulator.steps.copy()

    #: attributes of every sub-env that :meth:`get_attr` returns one by one
    _PER_ENV = ("plant_parameters", "np_random", "np_random_seed", "elapsed_steps")
    #: shared attributes :meth:`set_attr` may change (one value for all sub-envs)
    _SETTABLE = ("reward_weights",)

    #: the batch's own attributes, which a sub-env (a single env) does not have
    _BATCH_ONLY = ("num_envs", "num_threads", "autoreset_mode", "closed", "max_episode_steps", "single_observation_space",
                   "single_action_space", "single_spec", "reward_terms")  # fmt: skip
    #: a single env's objects that the batch does not hold per sub-env
    _NOT_PER_ENV = ("unwrapped", "plant", "simulator", "energy_meter")

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Attribute ``name`` of every sub-env, as :meth:`SyncVectorEnv.get_attr` returns it.

        Per-env attributes (``plant_parameters``, ``np_random``, ``np_random_seed``,
        ``elapsed_steps``) differ between sub-envs; the others (``motor``, ``dt``, ``config``,
        ...) are shared and repeated. ``observation_space``, ``action_space``, ``spec`` and
        ``metadata`` are a sub-env's (the single env's), not the batch's.

        :raises AttributeError: if a sub-env has no such attribute, for the batch's own attributes
            (``num_envs``, ...), and for the single env's objects that the batch does not hold per
            sub-env (``unwrapped``, ``plant``, ``simulator``; :meth:`get_state` gives a sub-env's state).
        """
        n = self.num_envs
        if name in self._PER_ENV:
            return tuple(getattr(self, name))
        if name in self._NOT_PER_ENV:
            raise AttributeError(
                f"{type(self).__name__}.get_attr({name!r}): the batch holds no per-sub-env {name}; "
                "get_state(i) gives sub-env i's state, get_attr('config') its parameters"
            )
        if name in self._BATCH_ONLY:
            raise AttributeError(f"{name!r} is the vector env's own attribute (venv.{name}), not a sub-env's")
        if name in ("spec", "observation_space", "action_space"):  # a sub-env's, as a SyncVectorEnv's carry them
            value = getattr(self, f"single_{name}")
        elif name == "metadata":
            value = {k: v for k, v in self.metadata.items() if k != "autoreset_mode"}
        elif name.startswith("_") or not hasattr(self, name):
            raise AttributeError(f"{type(self).__name__} has no sub-env attribute {name!r}")
        else:
            value = getattr(self, name)
        return tuple(value for _ in range(n))

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """A sub-env method of every sub-env, or an attribute, as :meth:`SyncVectorEnv.call` returns it.

        ``get_state`` gives each sub-env's ``EnvState``; ``set_state(state)`` sets every sub-env from
        one ``EnvState``; ``render`` gives each sub-env's frame; an attribute's name gives
        :meth:`get_attr`'s answer.

        :raises AttributeError: for other methods (``reset``, ``step`` and ``close`` are the vector env's own).
        """
        n = self.num_envs
        if name == "get_state":
            return tuple(self.get_state(i, *args, **kwargs) for i in range(n))
        if name == "set_state":
            for i in range(n):
                self.set_state(*args, index=i, **kwargs)
            return tuple(None for _ in range(n))
        if name == "render":
            frames = self.render(*args, **kwargs)
            return tuple(None for _ in range(n)) if frames is None else tuple(frames)
        if name in ("reset", "step", "close"):
            raise AttributeError(f"call({name!r}): use the vector env's own {name}(), which acts on every sub-env")
        value = self.get_attr(name)
        if callable(value[0]) and not isinstance(value[0], type):
            raise AttributeError(f"call({name!r}): the batch has no per-sub-env method {name!r}; "
                                 "supported: get_state, set_state, render, and attribute names")  # fmt: skip
        return value

    @property
    def single_spec(self) -> EnvSpec:
        """The single env's spec with this batch's arguments: ``gym.make(venv.single_spec)`` builds one sub-env.

        It is the registered ``PumaImpedance-v0`` (or this env's registered id) with the sub-envs'
        parameters, render mode and ``max_episode_steps``, as a ``SyncVectorEnv``'s sub-envs carry it.
        """
        registered = env_spec(self.spec.id if self.spec is not None else ENV_ID)
        kwargs = dict(self.config.kwargs())
        if self.render_mode is not None:
            kwargs.update(render_mode=self.render_mode, render_every=self.render_every)
        return replace(registered, kwargs=kwargs, max_episode_steps=self.max_episode_steps)

    def set_attr(self, name: str, values: Any) -> None:
        """Set a shared attribute; ``values`` is one value, or a list/tuple of N equal values.

        :raises AttributeError: for attributes that cannot be changed after construction.
        :raises ValueError: for different values per sub-env (the batch shares them).
        """
        if name not in self._SETTABLE:
            raise AttributeError(f"{type(self).__name__} cannot set {name!r}; settable: {list(self._SETTABLE)}")
        if isinstance(values, (list, tuple)):
            if len(values) != self.num_envs:
                raise ValueError(f"set_attr({name!r}): expected {self.num_envs} values, got {len(values)}")
            if any(v is not values[0] and v != values[0] for v in values):
                raise ValueError(f"set_attr({name!r}): the sub-envs of a batched env share one value")
            values = values[0]
        self.reward_weights = values

    # --- gymnasium API ------------------------------------------------------------------
    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all sub-envs, or those of ``options["reset_mask"]`` (bool (N,)).

        :param seed: ``None`` (keep the generators), an int ``s`` (sub-env ``i`` gets
            ``s + i``) or a list of N seeds/``None``.
        :param options: ``{"reset_mask": mask}`` resets only the masked sub-envs
            (the others keep their state and observation); other options are ignored,
            as by the single env.
        :returns: the observations (N, 67) and the info of the reset sub-envs.
        """
        n = self.num_envs
        seeds = self._seeds_of(seed)
        mask = np.ones(n, dtype=bool)
        if options is not None and "reset_mask" in options:
            mask = options["reset_mask"]
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,):
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},), got {mask!r}")
            if not mask.any():
                raise ValueError("options['reset_mask'] must select at least one sub-env")
            if self._needs_reset and not mask.all():
                raise ValueError("the first reset must reset every sub-env (no reset_mask)")
        rows = np.flatnonzero(mask)
        self.simulator.reset(rows, [seeds[i] for i in rows.tolist()])
        for i in rows.tolist():
            self.renderers[i].clear_trail()
        self._autoreset[rows] = False
        self._needs_reset = False
        self._last_step = None
        info = self._signal_info()
        if not mask.all():
            info = select_info_rows(info, mask)
        self._add_reset_info(info, rows)
        return self.simulator.signals.astype(np.float32), info

    def _seeds_of(self, seed: Any) -> list[int | None]:
        """Every sub-env's seed of :meth:`reset`, all checked before anything changes."""
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            return [integer(seed, "seed", minimum=0) + i for i in range(n)]
        if not isinstance(seed, (list, tuple, np.ndarray)):
            raise ValueError(
                f"seed must be None, an integer >= 0 (sub-env i gets seed + i) or a list of num_envs = {n} "
                f"integers >= 0 or None; got {seed!r} ({type(seed).__name__})"
            )
        if len(seed) != n:
            raise ValueError(f"seed: a list of seeds must have num_envs = {n} entries, got {len(seed)}")
        return [None if s is None else integer(s, f"seed[{i}]", minimum=0) for i, s in enumerate(seed)]

    def step(
        self, actions: np.ndarray, hold: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every sub-env one control period (see the class doc for autoreset), except held ones.

        :param actions: motor voltages (N, 6) (V); the rows of held sub-envs are ignored
            (not even checked).
        :param hold: optional bool (N,): sub-envs that do not advance in this call (see
            "Holding sub-envs" in the class doc).
        :returns: observations (N, 67) float32, rewards (N,) float64, terminated and
            truncated (N,) bool, info.
        :raises ValueError: for a bad action or ``hold`` (nothing is changed).
        """
        obs, reward, terminated, truncated = self._advance(actions, hold)
        info = self.step_info()
        done = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            obs, info = self._reset_same_step(obs, info, done)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def advance(
        self, actions: np.ndarray, hold: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`step` without building the info dict: ``(obs, reward, terminated, truncated)``.

        The step is the same (:meth:`step` is this plus :meth:`step_info`); the info of
        the last step can still be had from :meth:`step_info`, and its reward terms from
        :attr:`reward_terms`.  For a caller that reads the info only at some steps (the
        residual layer reads it once per agent step).  Not with ``SAME_STEP`` autoreset,
        whose reset needs the terminal step's info (``ValueError``).
        """
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            raise ValueError("advance() does not support autoreset_mode=SAME_STEP (its reset reports the info): use step()")
        obs, reward, terminated, truncated = self._advance(actions, hold)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated

    @property
    def reward_terms(self) -> dict[str, np.ndarray]:
        """The last step's reward terms and errors, (N,) each: the info's ``reward_*``, ``position_error`` and
        ``orientation_error`` (held sub-envs keep their last values here; the info reports 0 for them)."""
        r_pos, r_ori, r_volt, r_rate, pos_err, ori_err = self.simulator.terms
        return {
            "reward_position": r_pos,
            "reward_orientation": r_ori,
            "reward_voltage": r_volt,
            "reward_voltage_rate": r_rate,
            "position_error": pos_err,
            "orientation_error": ori_err,
        }

    def _advance(
        self, actions: np.ndarray, hold: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The step itself, in every mode (``SAME_STEP``'s reset is left to :meth:`step`).

        Remembers what :meth:`step_info` reports.
        """
        if self._needs_reset:
            raise ResetNeeded("Cannot call PumaImpedanceVectorEnv.step() before calling reset()")
        held = self._check_hold(hold)
        a = check_action(actions, (self.num_envs, 6), "actions", ignore=held)
        mode = self.autoreset_mode
        pending = self._autoreset if held is None else self._autoreset & ~held
        if mode == AutoresetMode.DISABLED and pending.any():
            raise RuntimeError(
                f"autoreset_mode=DISABLED: sub-env(s) {np.flatnonzero(pending).tolist()} ended; "
                "reset them with reset(options={'reset_mask': mask}) (or hold them) before stepping"
            )
        resetting = pending.copy() if mode == AutoresetMode.NEXT_STEP and pending.any() else None
        sim = self.simulator
        u, saturated, codes = sim.step(a, held, resetting)
        obs = sim.signals.astype(np.float32)
        r_pos, r_ori, r_volt, r_rate = sim.terms[:4]
        reward = r_pos + r_ori + r_volt
        if self.config.reward_weights.voltage_rate > 0.0:
            reward += r_rate
        terminated = codes > 0
        if self.max_episode_steps is not None:
            truncated = sim.steps >= self.max_episode_steps
        else:
            truncated = np.zeros_like(terminated)
        if held is not None:
            reward[held] = 0.0
            truncated[held] = False
        quiet = held  # sub-envs without the step's keys: held and autoreset ones
        if resetting is not None:
            reward[resetting] = 0.0
            terminated[resetting] = False
            truncated[resetting] = False
            quiet = resetting if held is None else resetting | held
        self._last_step = (u, saturated, codes, quiet, resetting)
        done = terminated | truncated
        if mode != AutoresetMode.SAME_STEP:
            self._autoreset = done if held is None else done | (self._autoreset & held)
        return obs, reward, terminated, truncated

    def step_info(self) -> dict[str, Any]:
        """The info of the last :meth:`step` / :meth:`advance` (before a ``SAME_STEP`` reset), built now."""
        if self._last_step is None:
            raise RuntimeError("step_info(): no step since the last reset (or set_state)")
        u, saturated, codes, quiet, resetting = self._last_step
        sim = self.simulator
        step_info = {
            "voltage": u.copy(),
            "saturated": saturated,
            **self.reward_terms,
            "termination_reason": sim.reason_texts(codes),
            "f_ext_mean": sim.plant.integrator.impulse / self.config.dt,
        }
        ones = np.ones((len(step_info), self.num_envs), dtype=bool)
        for key, m in zip(list(step_info), ones):
            step_info[f"_{key}"] = m
        if sim.meters is not None:
            for i, balance in enumerate(sim.energy_balances()):
                self._add_info(step_info, {"energy": balance}, i)
        info = self._signal_info()
        if quiet is None:
            info.update(step_info)
        else:
            info.update(select_info_rows(step_info, ~quiet))
        if resetting is not None:
            self._add_reset_info(info, np.flatnonzero(resetting))
        return info

    # --- state ------------------------------------------------------------------------------------
    def get_state(self, index: int | None = None) -> "VectorEnvState | EnvState":
        """A snapshot of every sub-env (:class:`VectorEnvState`), or of sub-env ``index`` alone (an ``EnvState``).

        :raises RuntimeError: before the first reset.
        """
        if self._needs_reset:
            raise RuntimeError("get_state() before reset(): there is no episode to take a snapshot of")
        if index is not None:
            return self._sub_state(self._check_index(index))
        envs = tuple(self._sub_state(i) for i in range(self.num_envs))
        autoreset = self._autoreset.copy()
        autoreset.setflags(write=False)
        return VectorEnvState(envs, autoreset)

    def set_state(self, state: "VectorEnvState | EnvState", index: int | None = None) -> None:
        """Continue every sub-env from a :class:`VectorEnvState`, or sub-env ``index`` from an ``EnvState``.

        An ``EnvState`` may come from a sub-env or from a single env made with the same
        arguments.  Setting one sub-env of an env that was never reset is refused (the
        others would have no episode).

        :raises ValueError: for a snapshot of an env with other arguments or another size.
        """
        if index is not None:
            i = self._check_index(index)
            if not isinstance(state, EnvState):
                raise ValueError(f"set_state(state, index) takes an EnvState, got {type(state).__name__}")
            if self._needs_reset:
                raise RuntimeError("set_state(state, index) before the first reset(): reset (or set every sub-env) first")
            ended = bool(state.ended) or (self.max_episode_steps is not None and state.steps >= self.max_episode_steps)
            self._check_ended_allowed(np.array([ended]), "set_state(state, index)")
            self.simulator.set_state(i, state)
            self._autoreset[i] = ended
            self.renderers[i].set_picture_state(state.picture)
            return
        if not isinstance(state, VectorEnvState):
            raise ValueError(f"set_state(state) takes a VectorEnvState (from get_state()), got {type(state).__name__}")
        if len(state.envs) != self.num_envs:
            raise ValueError(f"set_state: the snapshot holds {len(state.envs)} sub-envs, this env {self.num_envs}")
        for sub in state.envs:  # (every sub-env's snapshot checked before any is written)
            if not isinstance(sub, EnvState):
                raise ValueError(f"set_state: the snapshot's sub-envs must be EnvStates, got {type(sub).__name__}")
            sub.check(self.config, generator=True)
        self._check_ended_allowed(np.asarray(state.autoreset), "set_state(state)")
        for i, sub in enumerate(state.envs):
            self.simulator.set_state(i, sub)
            self.renderers[i].set_picture_state(sub.picture)
        self._autoreset[:] = state.autoreset
        self._needs_reset = False
        self._last_step = None

    def _check_ended_allowed(self, ended: np.ndarray, where: str) -> None:
        """Refuse restoring ended episodes under ``SAME_STEP``, where a sub-env never stands at one."""
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            raise ValueError(
                f"{where}: sub-env(s) {np.flatnonzero(ended).tolist()} of the snapshot ended their episode, and with "
                "autoreset_mode=SAME_STEP a sub-env never stands at an ended episode; reset instead, or take the "
                "snapshot from an env with the same autoreset mode"
            )

    def _sub_state(self, i: int) -> EnvState:
        """Sub-env ``i``'s snapshot, with whether its episode ended at the last step (a pending autoreset) and its
        picture's state."""
        picture = self.renderers[i].picture_state()
        return replace(self.simulator.get_state(i), ended=bool(self._autoreset[i]), picture=picture)

    def _check_index(self, index: Any) -> int:
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < self.num_envs:
            raise ValueError(f"index must be a sub-env index in [0, {self.num_envs - 1}], got {index!r}")
        return int(index)

    def __reduce__(self) -> tuple[Any, ...]:
        """Copies and pickles rebuild the env from its arguments and continue from its snapshot."""
        state = None if self._needs_reset else self.get_state()
        kwargs = dict(
            self.config.kwargs(),
            max_episode_steps=self.max_episode_steps,
            num_threads=self.num_threads,
            autoreset_mode=self.autoreset_mode,
            render_mode=self.render_mode,
            render_every=self.render_every,
        )
        sim = self.simulator
        generators = {
            "rngs": [generator_state(rng) for rng in sim.rngs] if state is None else None,  # (the snapshot carries them)
            "rng_seeds": list(sim.rng_seeds),
            "spaces": space_generator_states(self._spaces()),
        }
        return (_rebuild, (type(self), self.num_envs, kwargs, state, self.spec, generators))

    def _spaces(self) -> tuple[spaces.Space, ...]:
        return (self.action_space, self.observation_space, self.single_action_space, self.single_observation_space)

    # --- rendering ----------------------------------------------------------------------------------
    def render(self) -> tuple[np.ndarray, ...] | None:
        """``rgb_array``: one frame per sub-env; ``human``: draws sub-env 0 in a window."""
        if self.render_mode is None:
            logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        human = self.render_mode == "human"
        sim = self.simulator
        plant = sim.plant
        frames = []
        for i in [0] if human else range(self.num_envs):
            frames.append(
                self.renderers[i].draw(
                    plant.q[i], plant.kinematics.tip_position[i], float(plant.wall_position[i]),
                    float(plant.force[i]), float(sim.steps[i]) * self.config.dt,
                )
            )  # fmt: skip
        return None if human else tuple(frames)

    def close_extras(self, **kwargs: Any) -> None:
        """Close the renderers."""
        for renderer in self.renderers:
            renderer.close()

    def __repr__(self) -> str:
        name = self.spec.id if self.spec is not None else "PumaImpedance-v0"
        return f"{type(self).__name__}({name}, num_envs={self.num_envs})"

    # --- internals ----------------------------------------------------------------------
    def _check_hold(self, hold: np.ndarray | None) -> np.ndarray | None:
        """``hold`` as a bool (N,) copy, or ``None`` if it holds no sub-env."""
        if hold is None:
            return None
        n = self.num_envs
        if not isinstance(hold, np.ndarray) or hold.dtype != np.bool_ or hold.shape != (n,):
            raise ValueError(f"hold must be a bool array of shape ({n},), got {hold!r}")
        if self.simulator.meters is not None:
            raise ValueError("hold is not supported with track_energy=True (the energy account advances every sub-env)")
        return hold.copy() if hold.any() else None

    def _signal_info(self) -> dict[str, Any]:
        """The signals part of the info of every sub-env (float64 copies), as the single env's."""
        sim = self.simulator
        c = sim.signals.copy()
        n = self.num_envs
        info: dict[str, Any] = {}
        noisy = sim.noise is not None
        masks = iter(np.ones((len(self._info_slices) + (3 if noisy else 1), n), dtype=bool))
        for name, sl in self._info_slices:
            info[name] = c[:, sl]
            info[f"_{name}"] = next(masks)
        info["time"] = c[:, 0]
        info["_time"] = next(masks)
        if noisy:
            info["current_true"] = sim.plant.current.copy()
            info["_current_true"] = next(masks)
            f = np.zeros((n, 6))
            f[:, 0] = sim.plant.force
            info["f_ext_true"] = f
            info["_f_ext_true"] = next(masks)
        return info

    def _add_reset_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        for i in rows.tolist():
            self._add_info(info, {"plant_parameters": self.simulator.parameters[i].as_dict()}, i)

    def _reset_same_step(self, obs: np.ndarray, info: dict[str, Any], done: np.ndarray) -> tuple[np.ndarray, dict]:
        """SAME_STEP: report the terminal step of ``done`` sub-envs in ``final_obs``/``final_info``, reset them."""
        rows = np.flatnonzero(done)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in rows.tolist():
            final_obs[i] = obs[i]
        final_info = select_info_rows(info, done)
        self.simulator.reset(rows, [None] * len(rows))
        self._autoreset[:] = False
        new_info = self._signal_info()
        step_keys = {k: v for k, v in info.items() if k not in new_info}
        new_info.update(select_info_rows(step_keys, ~done))
        self._add_reset_info(new_info, rows)
        new_info["final_obs"] = final_obs
        new_info["_final_obs"] = done.copy()
        new_info["final_info"] = final_info
        new_info["_final_info"] = done.copy()
        return self.simulator.signals.astype(np.float32), new_info


@dataclass(frozen=True, eq=False)
class VectorEnvState:
    """A snapshot of a :class:`PumaImpedanceVectorEnv`: one ``EnvState`` per sub-env and the pending autoresets.

    :param envs: every sub-env's snapshot.
    :param autoreset: bool (N,): the sub-envs whose episode ended at the last step
        (``NEXT_STEP`` resets them at the next one).
    """

    envs: tuple[EnvState, ...]
    autoreset: np.ndarray


def _rebuild(
    cls: type,
    num_envs: int,
    kwargs: dict[str, Any],
    state: VectorEnvState | None,
    spec: Any,
    generators: dict[str, Any] | None = None,
) -> Any:
    """Unpickle/copy a vector env: build it from its arguments and continue from its snapshot.

    :param generators: the spaces' generators, and before the first reset the sub-envs' own
        (what the snapshot does not carry).
    """
    venv = cls(num_envs, **kwargs)
    if state is not None:
        venv.set_state(state)
    venv.spec = spec
    if generators is not None:
        sim = venv.simulator
        if generators["rngs"] is not None:
            for i, (rng, seed) in enumerate(zip(generators["rngs"], generators["rng_seeds"])):
                if rng is not None:
                    sim.rngs[i], sim.rng_seeds[i] = generator_from_state(rng), seed
        restore_space_generators(venv._spaces(), generators["spaces"])
    return venv
