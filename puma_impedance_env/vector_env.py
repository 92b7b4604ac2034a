"""``PumaImpedance-v0`` as a batched :class:`gymnasium.vector.VectorEnv` (the env's ``vector_entry_point``).

``gym.make_vec("PumaImpedance-v0", num_envs=N)`` (or ``vectorization_mode="vector_entry_point"``)
builds :class:`PumaImpedanceVectorEnv`: one call advances all N envs with NumPy over the
batch and Pinocchio's batched ABA (:mod:`puma_impedance_env.batched`).  Every sub-env
follows the single env's trajectory for the same seed and actions (to rounding, a
test checks 1e-12).  :class:`~puma_impedance_env.sb3_vec_env.PumaSB3VecEnv` presents it
to Stable-Baselines3; ``puma-impedance bench`` measures it.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from gymnasium import logger
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .batched import BatchedPlant
from .env import _DESIRED_BLOCK, _INFO_VECTOR_NAMES, OBS_INDEX, OBS_SIZE, PumaImpedanceEnv
from .plant import ElectromechanicalPlant, EnergyMeter, PlantParameters
from .task import ImpedanceIntegrator

__all__ = ["PumaImpedanceVectorEnv", "select_info_rows", "info_row_dicts"]

_TAU = 2.0 * math.pi
#: randomization fields that change the Pinocchio models (the others change the wall only)
_DYNAMIC = ("resistance", "inductance", "motor_constant", "link_mass")
_STATE = slice(OBS_INDEX["q"].start, OBS_INDEX["current"].stop)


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


def _ieee_remainder(x: np.ndarray, y: float) -> np.ndarray:
    """``math.remainder(x, y)`` elementwise (exactly), for ``y > 0``; ``x`` itself when nothing needs wrapping."""
    half = 0.5 * y
    if np.abs(x).max() < half:  # the common case (a NaN takes the general path)
        return x
    wrap = ~(np.abs(x) < half)
    out = x.copy()
    v = x[wrap]
    r = np.fmod(v, y)  # exact, |r| < y, sign of v
    odd = np.rint((v - r) / y) % 2 != 0  # parity of the truncated quotient, for the ties
    up = (r > half) | ((r == half) & odd)
    down = (r < -half) | ((r == -half) & odd)
    out[wrap] = np.where(up, r - y, np.where(down, r + y, r))  # Sterbenz: r -+ y is exact here
    return out


class _SubEnvView:
    """What :class:`~puma_impedance_env.rendering.PumaRenderer` reads of an env, for sub-env ``index``."""

    def __init__(self, venv: "PumaImpedanceVectorEnv", index: int) -> None:
        self._venv = venv
        self._index = index
        self.arm = venv.arm
        self.trajectory = venv.trajectory
        self.plant = self

    model = property(lambda self: self._venv.plant.model)
    q = property(lambda self: self._venv.plant.q[self._index].copy())
    tip_position = property(lambda self: self._venv.plant.kinematics.tip_position[self._index].copy())
    wall = property(lambda self: self._venv.plant.parameters[self._index].wall)
    force = property(lambda self: float(self._venv.plant.force[self._index]))
    _time = property(lambda self: float(self._venv.elapsed_steps[self._index]) * self._venv.dt)


class PumaImpedanceVectorEnv(VectorEnv):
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
    Pinocchio's, about 1e-16 relative; a test checks 1e-12 over contact and autoresets).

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
    every step, in the single env's order; the noise is drawn ahead in blocks, and
    rewound at reset, so the streams stay those of the single env.

    ## Arguments

    ``gym.make_vec("PumaImpedance-v0", num_envs=N, **kwargs)`` or
    ``PumaImpedanceVectorEnv(N, **kwargs)``: every argument of the single env (read its
    table: ``motor``, ``wall_position``, ..., ``randomization``, ``sensor_noise``,
    ``track_energy``, ``render_mode``), applied to every sub-env, and:

    | Argument | Default | Meaning |
    |---|---|---|
    | ``num_envs`` | 1 | number of sub-envs ``N`` |
    | ``max_episode_steps`` | 4000 | truncation (steps), ``None`` for none |
    | ``num_threads`` | 1 | threads of Pinocchio's ``abaInParallel`` |
    | ``autoreset_mode`` | ``NEXT_STEP`` | see Autoreset |

    Performance: with randomized link masses or motors (``randomization=True``) each
    sub-env has its own Pinocchio model, and the ABA calls become a per-env loop
    (``ModelPool`` holds one model per thread, not per env), about twice the cost per
    env-step; ``num_threads`` then has no effect.  ``track_energy`` keeps a per-env
    energy account in Python (slow, for analysis).  ``render_mode="rgb_array"``
    renders every sub-env (a tuple of frames); ``"human"`` shows sub-env 0.

    ## Version History

    * v0: initial version.
    """

    metadata: dict[str, Any] = {
        "render_modes": ["human", "rgb_array"],
        "render_fps": 25,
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
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if max_episode_steps is not None and (int(max_episode_steps) != max_episode_steps or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be an integer >= 1 or None, got {max_episode_steps!r}")
        try:
            mode = autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, got {autoreset_mode!r}"
            ) from None
        # the single env validates and holds every parameter (and builds the arm once)
        template = PumaImpedanceEnv(render_mode=render_mode, **kwargs)
        self._template = template
        self.num_envs = n = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.autoreset_mode = mode
        self.metadata = dict(type(self).metadata)
        self.metadata["autoreset_mode"] = mode
        self.render_mode = render_mode
        for name in (
            "motor", "wall", "trajectory", "target_impedance", "reward_weights", "randomization", "sensor_noise",
            "dt", "max_penetration", "max_joint_velocity", "initial_joint_positions", "arm", "nominal_parameters",
            "obs_index",
        ):  # fmt: skip
            setattr(self, name, getattr(template, name))
        self.single_action_space = template.action_space
        self.single_observation_space = template.observation_space
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)

        randomization = self.randomization
        per_env_models = randomization is not None and any(getattr(randomization, f) is not None for f in _DYNAMIC)
        substeps = template.plant.integrator.substeps
        self.plant = BatchedPlant(self.arm, self.nominal_parameters, self.dt, substeps, n, per_env_models, num_threads)
        self.impedance = ImpedanceIntegrator(self.target_impedance, self.dt, batch=n)
        self.plant_parameters: list[PlantParameters] = [self.nominal_parameters] * n
        """Parameters of every sub-env's plant in the current episode."""

        self._signals = np.zeros((n, OBS_SIZE))
        s = self._signals
        self._v_state = s[:, _STATE].reshape(n, 3, 6)
        self._v_time = s[:, 0]
        self._v_tip = s[:, OBS_INDEX["x"].start : OBS_INDEX["x"].start + 3]
        x0 = OBS_INDEX["x"].start
        self._v_roll, self._v_pitch, self._v_yaw = s[:, x0 + 3], s[:, x0 + 4], s[:, x0 + 5]
        self._v_angles = s[:, x0 + 4 : x0 + 6]  # pitch, yaw
        dx0 = OBS_INDEX["dx"].start
        self._v_dx_lin = s[:, dx0 : dx0 + 3]
        self._v_roll_rate, self._v_pitch_rate, self._v_yaw_rate = s[:, dx0 + 3], s[:, dx0 + 4], s[:, dx0 + 5]
        self._v_force = s[:, OBS_INDEX["f_ext"]]
        self._v_desired = s[:, OBS_INDEX["x_d"].start : OBS_INDEX["ddx_d"].stop]
        self._v_desired12 = s[:, OBS_INDEX["x_d"].start : OBS_INDEX["dx_d"].stop]
        self._v_target = s[:, OBS_INDEX["x_t"].start : OBS_INDEX["dx_t"].stop]
        self._v_pose = s[:, OBS_INDEX["x"]]
        self._v_target6 = s[:, OBS_INDEX["x_t"]]
        self._v_current = s[:, OBS_INDEX["current"]]
        self._info_slices = [(name, OBS_INDEX[name]) for name in _INFO_VECTOR_NAMES]

        self._steps = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._u = np.zeros((n, 6))
        self._saved = np.zeros((3, n, 6))
        self._force6 = np.zeros((n, 6))
        self._twist = np.zeros((n, 6))
        self._err = np.zeros((n, 6))
        self._t1 = np.zeros(n)
        self._t2 = np.zeros(n)
        self._cos2 = np.zeros((n, 2))
        self._sin2 = np.zeros((n, 2))
        self._max_dq2 = self.max_joint_velocity**2
        self._inv_6vmax2 = 1.0 / (6.0 * self.motor.v_max**2)
        self._reason_text = np.array(
            [
                "",
                "non-finite state (the last finite state is kept)",
                f"wall penetration beyond max_penetration = {self.max_penetration} m",
                f"joint speed norm beyond max_joint_velocity = {self.max_joint_velocity} rad/s",
            ],
            dtype=object,
        )
        self._desired_table = self._desired_rows(0, (self.max_episode_steps or _DESIRED_BLOCK) + 1)

        # per-sub-env random streams and the sensor noise drawn ahead from them
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._rng_seeds: list[int | None] = [None] * n
        noise = self.sensor_noise
        self._noise_std = [] if noise is None else [noise.current_std, noise.force_std]  # in the single env's order
        self._noise_width = 6 * sum(std > 0 for std in self._noise_std)
        self._noise_block = 256
        self._noise = np.zeros((n, self._noise_block, self._noise_width))
        self._noise_cursor = np.zeros(n, dtype=np.int64)
        self._noise_start: list[dict | None] = [None] * n
        self._all = np.arange(n)

        self._meters: list[EnergyMeter] | None = None
        if template.energy_meter is not None:
            nominal = self.nominal_parameters
            self._shadow = [ElectromechanicalPlant(self.arm, nominal, self.dt, substeps) for _ in range(n)]
            self._meters = [EnergyMeter(p) for p in self._shadow]
            self.plant.integrator.meters = self._meters
        self._renderers: dict[int, Any] = {}
        self._needs_reset = True

    # --- per-sub-env attributes -----------------------------------------------------------
    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """The sub-envs' random generators (created with random seeds if not seeded yet)."""
        for i, rng in enumerate(self._rngs):
            if rng is None:
                self._rngs[i], self._rng_seeds[i] = seeding.np_random()
        return tuple(self._rngs)  # type: ignore[arg-type]

    @property
    def np_random_seed(self) -> tuple[int | None, ...]:
        """The seeds of the sub-envs' generators."""
        self.np_random
        return tuple(self._rng_seeds)

    @property
    def elapsed_steps(self) -> np.ndarray:
        """Steps since each sub-env's reset (N,) (a copy)."""
        return self._steps.copy()

    #: attributes of every sub-env that :meth:`get_attr` returns one by one
    _PER_ENV = ("plant_parameters", "np_random", "np_random_seed", "elapsed_steps")
    #: shared attributes :meth:`set_attr` may change (one value for all sub-envs)
    _SETTABLE = ("reward_weights",)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Attribute ``name`` of every sub-env, as :meth:`SyncVectorEnv.get_attr` returns it.

        Per-env attributes (``plant_parameters``, ``np_random``, ``np_random_seed``,
        ``elapsed_steps``) differ between sub-envs; the others (``motor``, ``dt``, ...)
        are shared and repeated.

        :raises AttributeError: if the env has no such attribute.
        """
        if name in self._PER_ENV:
            return tuple(getattr(self, name))
        if name.startswith("_") or not hasattr(self, name):
            raise AttributeError(f"{type(self).__name__} has no sub-env attribute {name!r}")
        value = getattr(self, name)
        return tuple(value for _ in range(self.num_envs))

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
        if name == "reward_weights":
            from .env import RewardWeights

            if isinstance(values, dict):
                values = RewardWeights(**values)
            if not isinstance(values, RewardWeights):
                raise ValueError(f"reward_weights must be RewardWeights or a dict, got {type(values).__name__}")
        setattr(self, name, values)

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
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed: a list of seeds must have num_envs = {n} entries, got {len(seeds)}")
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
        if mask.all():
            self._reset_rows(rows, seeds)
            self._compute_signals()
            self._add_noise(None)
        else:
            keep = self._signals.copy()
            self._reset_rows(rows, [seeds[i] for i in rows.tolist()])
            self._compute_signals()
            np.copyto(self._signals, keep, where=~mask[:, None])
            self._add_noise(rows)
        self._autoreset[rows] = False
        self._needs_reset = False
        info = self._signal_info()
        if not mask.all():
            info = select_info_rows(info, mask)
        self._add_reset_info(info, rows)
        return self._signals.astype(np.float32), info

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
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        held = self._check_hold(hold)
        a = self._check_actions(actions, held)
        mode = self.autoreset_mode
        pending = self._autoreset if held is None else self._autoreset & ~held
        if mode == AutoresetMode.DISABLED and pending.any():
            raise RuntimeError(
                f"autoreset_mode=DISABLED: sub-env(s) {np.flatnonzero(pending).tolist()} ended; "
                "reset them with reset(options={'reset_mask': mask}) (or hold them) before stepping"
            )
        resetting = pending.copy() if mode == AutoresetMode.NEXT_STEP and pending.any() else None
        plant = self.plant
        v_max = self.motor.v_max
        u = np.clip(a, -v_max, v_max, out=self._u)  # the amplifiers, eq. (4)
        saturated = u != a
        force_held = plant.force.copy()
        state = plant.state
        np.copyto(self._saved, state)
        if held is not None:  # what a held sub-env keeps (its noisy signals carry its last noise draw)
            kept_signals = self._signals[held]
            kept_target = self.impedance.state[held]
        with np.errstate(all="ignore"):  # a diverging sub-env is restored below, as the single env does
            plant.step(u)
            if held is None:
                self._steps += 1
            else:
                state[:, held] = self._saved[:, held]
                plant.update_contact(plant.q, plant.dq)  # (the same values for the others)
                self._steps += ~held
            codes = self._terminations()
        self._force6[:, 0] = force_held
        self.impedance.step(self._force6)
        if held is not None:
            self.impedance.state[held] = kept_target
            codes[held] = 0
        if resetting is not None:
            rows = np.flatnonzero(resetting)
            self._reset_rows(rows, [None] * len(rows))
        self._compute_signals()
        if held is None:
            self._add_noise(None)
        else:
            self._signals[held] = kept_signals
            self._add_noise(np.flatnonzero(~held))
        obs = self._signals.astype(np.float32)
        r_pos, r_ori, r_volt, pos_err, ori_err = self._rewards(u)
        reward = r_pos + r_ori + r_volt
        terminated = codes > 0
        truncated = (
            self._steps >= self.max_episode_steps if self.max_episode_steps is not None else np.zeros_like(terminated)
        )
        if held is not None:
            reward[held] = 0.0
            truncated[held] = False
        step_info = {
            "voltage": u.copy(),
            "saturated": saturated,
            "reward_position": r_pos,
            "reward_orientation": r_ori,
            "reward_voltage": r_volt,
            "position_error": pos_err,
            "orientation_error": ori_err,
            "termination_reason": self._reason_text[codes],
        }
        ones = np.ones((len(step_info), self.num_envs), dtype=bool)
        for key, m in zip(list(step_info), ones):
            step_info[f"_{key}"] = m
        if self._meters is not None:
            self._add_energy_info(step_info)
        info = self._signal_info()
        quiet = held  # sub-envs without the step's keys: held and autoreset ones
        if resetting is not None:
            reward[resetting] = 0.0
            terminated[resetting] = False
            truncated[resetting] = False
            quiet = resetting if held is None else resetting | held
        if quiet is None:
            info.update(step_info)
        else:
            info.update(select_info_rows(step_info, ~quiet))
        if resetting is not None:
            self._add_reset_info(info, rows)
        done = terminated | truncated
        if mode == AutoresetMode.SAME_STEP and done.any():
            obs, info = self._reset_same_step(obs, info, done)
        elif held is None:
            self._autoreset = done
        else:
            self._autoreset = done | (self._autoreset & held)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """``rgb_array``: one frame per sub-env; ``human``: draws sub-env 0 in a window."""
        if self.render_mode is None:
            logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from .rendering import PumaRenderer

        human = self.render_mode == "human"
        indices = [0] if human else range(self.num_envs)
        frames = []
        for i in indices:
            renderer = self._renderers.get(i)
            if renderer is None:
                view: Any = _SubEnvView(self, i)
                renderer = self._renderers[i] = PumaRenderer(view, human=human)
            frames.append(renderer.draw())
        return None if human else tuple(frames)

    def close_extras(self, **kwargs: Any) -> None:
        """Close the renderers."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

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
        if self._meters is not None:
            raise ValueError("hold is not supported with track_energy=True (the energy account advances every sub-env)")
        return hold.copy() if hold.any() else None

    def _check_actions(self, actions: np.ndarray, held: np.ndarray | None = None) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 6):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, 6) (six voltages per sub-env), got shape {a.shape}"
            )
        if held is not None:  # their rows are ignored
            a = np.where(held[:, None], 0.0, a)
        if not np.isfinite(a).all():
            bad = [tuple(ix) for ix in np.argwhere(~np.isfinite(a)).tolist()]
            raise ValueError(f"actions must be finite (volts): NaN or inf at (sub-env, motor) {bad}")
        return a

    def _desired_rows(self, start: int, count: int) -> np.ndarray:
        """``[x_d, x_d', x_d'']`` (count, 18) for steps ``start ...`` (the single env's table)."""
        t = (start + np.arange(count)) * self.dt
        x, dx, ddx = self.trajectory.evaluate_many(t)
        return np.concatenate([x, dx, ddx], axis=1)

    def _terminations(self) -> np.ndarray:
        """Termination code per sub-env (0: none, 1: non-finite, 2: penetration, 3: speed); restores non-finite ones."""
        plant = self.plant
        state = plant.state
        size = np.einsum("kni,kni->n", state, state)
        nonfinite = ~np.isfinite(size)
        if nonfinite.any():
            state[:, nonfinite] = self._saved[:, nonfinite]
            plant.update_contact(plant.q, plant.dq)
        penetration = plant.kinematics.tip_position[:, 0] - plant.wall_position > self.max_penetration
        speed = np.einsum("ni,ni->n", plant.dq, plant.dq) > self._max_dq2
        codes = np.where(speed, 3, 0)
        codes[penetration] = 2
        codes[nonfinite] = 1
        return codes

    def _reset_rows(self, rows: np.ndarray, seeds: Sequence[int | None]) -> None:
        """Reset sub-envs ``rows`` (new plant draws, initial state); updates every sub-env's contact."""
        nominal = self.nominal_parameters
        params = []
        for i, seed in zip(rows.tolist(), seeds):
            if seed is not None:
                self._rngs[i], self._rng_seeds[i] = seeding.np_random(int(seed))
                self._noise_start[i] = None
            elif self._rngs[i] is None:
                self._rngs[i], self._rng_seeds[i] = seeding.np_random()
                self._noise_start[i] = None
            else:
                self._rewind_noise(i)
            rng = self._rngs[i]
            par = self.randomization.sample(rng, nominal) if self.randomization is not None else nominal
            params.append(par)
            self.plant_parameters[i] = par
            if self._noise_width:
                self._draw_noise(i)
        self.plant.set_parameters(rows, params)
        self.plant.reset(rows, self.initial_joint_positions)
        self.impedance.reset(rows)
        self._steps[rows] = 0
        if self._meters is not None:
            for i, par in zip(rows.tolist(), params):
                shadow = self._shadow[i]
                shadow.set_parameters(par)
                shadow.reset(self.initial_joint_positions)
                self._meters[i].reset()

    def _extend_desired(self) -> None:
        """Grow the desired-trajectory table past the longest episode (only without truncation)."""
        table = self._desired_table
        size = max(2 * len(table), int(self._steps.max()) + 1)
        self._desired_table = np.concatenate([table, self._desired_rows(len(table), size - len(table))])

    # sensor noise: sub-env i draws its standard normals in blocks; a reset rewinds the
    # generator to the draws actually used, so the stream is the single env's
    def _draw_noise(self, i: int) -> None:
        rng = self._rngs[i]
        assert rng is not None
        self._noise_start[i] = rng.bit_generator.state
        self._noise[i] = rng.standard_normal((self._noise_block, self._noise_width))
        self._noise_cursor[i] = 0

    def _rewind_noise(self, i: int) -> None:
        start = self._noise_start[i]
        if start is None or not self._noise_width:
            return
        rng = self._rngs[i]
        assert rng is not None
        rng.bit_generator.state = start
        rng.standard_normal(int(self._noise_cursor[i]) * self._noise_width)
        self._noise_start[i] = None

    def _add_noise(self, rows: np.ndarray | None) -> None:
        """Add the measurement noise of sub-envs ``rows`` (default all) to the signals, one draw each."""
        if not self._noise_width:
            return
        rows = self._all if rows is None else rows
        cursor = self._noise_cursor
        for i in rows[cursor[rows] >= self._noise_block].tolist():
            self._draw_noise(i)
        z = self._noise[rows, cursor[rows]]
        cursor[rows] += 1
        col = 0
        for std, view in zip(self._noise_std, (self._v_current, self._v_force)):
            if std > 0:
                view[rows] += std * z[:, col : col + 6]
                col += 6

    def _compute_signals(self) -> None:
        """The signals (observation layout, float64) of every sub-env from the plant's state, without noise."""
        plant = self.plant
        kin = plant.kinematics
        np.multiply(self._steps, self.dt, out=self._v_time)
        np.copyto(self._v_state, plant.state.transpose(1, 0, 2))
        np.copyto(self._v_tip, kin.tip_position)
        r21, r22 = kin.rotation(2, 1), kin.rotation(2, 2)
        np.arctan2(r21, r22, out=self._v_roll)
        t1, t2 = self._t1, self._t2
        np.multiply(r21, r21, out=t1)
        np.multiply(r22, r22, out=t2)
        np.add(t1, t2, out=t1)
        np.sqrt(t1, out=t1)
        np.negative(kin.rotation(2, 0), out=t2)
        np.arctan2(t2, t1, out=self._v_pitch)
        np.arctan2(kin.rotation(1, 0), kin.rotation(0, 0), out=self._v_yaw)
        twist = kin.twist(plant.dq, out=self._twist)
        wx, wy, wz = twist[:, 3], twist[:, 4], twist[:, 5]
        c = np.cos(self._v_angles, out=self._cos2)
        sn = np.sin(self._v_angles, out=self._sin2)
        cp, cy, sp, sy = c[:, 0], c[:, 1], sn[:, 0], sn[:, 1]
        np.copyto(self._v_dx_lin, twist[:, :3])
        roll_rate = self._v_roll_rate
        np.multiply(cy, wx, out=t1)
        np.multiply(sy, wy, out=t2)
        np.add(t1, t2, out=t1)
        np.divide(t1, cp, out=roll_rate)
        np.multiply(cy, wy, out=t1)
        np.multiply(sy, wx, out=t2)
        np.subtract(t1, t2, out=self._v_pitch_rate)
        np.multiply(sp, roll_rate, out=t1)
        np.add(wz, t1, out=self._v_yaw_rate)
        self._v_force[:, 0] = plant.force
        if self._noise_width:
            self._v_force[:, 1:] = 0.0
        if self.max_episode_steps is None and int(self._steps.max()) >= len(self._desired_table):
            self._extend_desired()
        np.take(self._desired_table, self._steps, axis=0, out=self._v_desired, mode="clip")  # (rows exist)
        np.add(self._v_desired12, self.impedance.state, out=self._v_target)

    def _rewards(self, u: np.ndarray) -> tuple[np.ndarray, ...]:
        err = np.subtract(self._v_pose, self._v_target6, out=self._err)
        p = err[:, :3]
        pos_err = np.sqrt(np.einsum("ni,ni->n", p, p))
        r = _ieee_remainder(err[:, 3:], _TAU)
        ori_err = np.sqrt(np.einsum("ni,ni->n", r, r))
        w = self.reward_weights
        r_pos = -w.position * pos_err
        r_ori = -w.orientation * ori_err
        r_volt = -w.voltage * np.einsum("ni,ni->n", u, u) * self._inv_6vmax2
        return r_pos, r_ori, r_volt, pos_err, ori_err

    def _signal_info(self) -> dict[str, Any]:
        """The signals part of the info of every sub-env (float64 copies), as the single env's ``_info``."""
        c = self._signals.copy()
        n = self.num_envs
        info: dict[str, Any] = {}
        extra = 3 if self._noise_width else 1
        masks = iter(np.ones((len(self._info_slices) + extra, n), dtype=bool))
        for name, sl in self._info_slices:
            info[name] = c[:, sl]
            info[f"_{name}"] = next(masks)
        info["time"] = c[:, 0]
        info["_time"] = next(masks)
        if self._noise_width:
            info["current_true"] = self.plant.current.copy()
            info["_current_true"] = next(masks)
            f = np.zeros((n, 6))
            f[:, 0] = self.plant.force
            info["f_ext_true"] = f
            info["_f_ext_true"] = next(masks)
        return info

    def _add_reset_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        for i in rows.tolist():
            self._add_info(info, {"plant_parameters": self.plant_parameters[i].as_dict()}, i)

    def _add_energy_info(self, step_info: dict[str, Any]) -> None:
        state = self.plant.state
        for i, (shadow, meter) in enumerate(zip(self._shadow, self._meters or ())):
            shadow.state[:] = state[:, i].reshape(18)
            self._add_info(step_info, {"energy": meter.balance()}, i)

    def _reset_same_step(self, obs: np.ndarray, info: dict[str, Any], done: np.ndarray) -> tuple[np.ndarray, dict]:
        """SAME_STEP: report the terminal step of ``done`` sub-envs in ``final_obs``/``final_info``, reset them."""
        rows = np.flatnonzero(done)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in rows.tolist():
            final_obs[i] = obs[i]
        final_info = select_info_rows(info, done)
        keep = self._signals.copy()
        self._reset_rows(rows, [None] * len(rows))
        self._compute_signals()
        np.copyto(self._signals, keep, where=~done[:, None])
        self._add_noise(rows)
        self._autoreset[:] = False
        new_info = self._signal_info()
        step_keys = {k: v for k, v in info.items() if k not in new_info}
        new_info.update(select_info_rows(step_keys, ~done))
        self._add_reset_info(new_info, rows)
        new_info["final_obs"] = final_obs
        new_info["_final_obs"] = done.copy()
        new_info["final_info"] = final_info
        new_info["_final_info"] = done.copy()
        return self._signals.astype(np.float32), new_info
