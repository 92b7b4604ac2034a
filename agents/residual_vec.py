"""The residual interface for a batch of envs: a Stable-Baselines3 ``VecEnv`` over the batched env.

    from stable_baselines3 import SAC
    from agents.residual_vec import ResidualVecEnv

    model = SAC("MlpPolicy", ResidualVecEnv(8, base="fs", seed=0)).learn(20_000)

:class:`ResidualVecEnv` (N envs) is ``DummyVecEnv([ResidualWrapper(gym.make(...)) ...])``
with the same seeds, computed differently: one
:class:`~puma_impedance_env.vector_env.PumaImpedanceVectorEnv` steps all N plants per
call and one batched base controller computes all N base commands per call (the
classical controllers accept a batch with per-row states), so the Python overhead of an
env step is paid once per batch instead of once per env.

One agent step is up to ``action_repeat`` calls of the batched env.  A sub-env whose
episode ends (terminated or truncated) in the middle of an agent step is held
(``step(actions, hold=...)``: it does not advance) for the rest of it, so every sub-env
takes exactly the env steps its single-env counterpart takes.  At the end of the agent
step the ended sub-envs are reported as SB3's ``DummyVecEnv`` reports them
(``done``, ``infos[i]["terminal_observation"]``, ``infos[i]["TimeLimit.truncated"]``,
the reset info in ``reset_infos[i]``) and reset (``reset_mask``); their base rows
restart (``episode_start``) at the next base call.  Rewards are float32 as in
``DummyVecEnv``; the observations and ``infos`` are those of
:class:`~agents.residual.ResidualWrapper` (a test checks both against ``DummyVecEnv``
of wrappers, nominal and randomized with sensor noise, through mid-repeat terminations).

Use :class:`~stable_baselines3.common.vec_env.VecMonitor` for episode statistics
(``puma-impedance train --vec-env batched`` does, with the same ``info_keywords`` as
its per-env ``Monitor`` s).
"""

from __future__ import annotations

from typing import Any, Iterable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from puma_impedance_env.evaluation import Policy
from puma_impedance_env.sb3_vec_env import BatchedVecEnvBase
from puma_impedance_env.vector_env import PumaImpedanceVectorEnv, info_row_dicts

from .residual import DEFAULT_ACTION_REPEAT, REWARD_TERMS, ResidualRule, ResidualState, ResidualWrapper

__all__ = ["ResidualVecEnv", "WRAPPER_INFO_KEYS"]

#: the keys :class:`~agents.residual.ResidualWrapper` adds to (or replaces in) the env's step info
WRAPPER_INFO_KEYS: tuple[str, ...] = (
    *REWARD_TERMS,
    *(f"episode_{k}" for k in REWARD_TERMS),
    "episode_mean_position_error",
    "base_voltage",
    "residual",
    "saturated",
    "env_steps",
    "env_observation",
)


class ResidualVecEnv(BatchedVecEnvBase):
    """N residual envs (:class:`~agents.residual.ResidualWrapper` semantics) behind SB3's ``VecEnv`` interface.

    See the module doc.  ``get_attr`` answers the wrapper's attributes (``base``,
    ``base_name``, ``scale``, ``action_repeat``, ``mapping``, ``observer``, the agent's
    spaces; ``base`` is the one batched controller) and the env's (per sub-env
    ``plant_parameters``, ``np_random``, ...); ``set_attr`` changes shared env
    parameters (``reward_weights``) for all sub-envs; ``env_is_wrapped`` is true for
    :class:`~agents.residual.ResidualWrapper` and (with a time limit)
    :class:`~gymnasium.wrappers.TimeLimit`.  A base given as an object must accept a
    batch (N, 67) with per-row states restarted by ``episode_start`` (as the classical
    controllers do).

    :param num_envs: number of envs ``N``.
    :param base: ``"fs"``, ``"voltage"``, ``None``/``"none"`` or a batch-capable policy object.
    :param scale: residual authority (V), scalar or (6,); default 15 V with a base, ``v_max`` without.
    :param action_repeat: env steps per agent step (>= 1).
    :param seed: seed of the first reset (env ``i`` gets ``seed + i``, as ``make_vec_env``); ``None``: random.
    :param base_kwargs: overrides for a base given by name.
    :param max_episode_steps: truncation (env steps), 4000 like the registered env; ``None`` for none.
    :param info_keys: keys kept in the per-env ``infos`` (``None``: all those of the
        wrapper's info; SB3's ``terminal_observation`` and ``TimeLimit.truncated`` always).
    :param env_kwargs: arguments of the single env (``randomization``, ``sensor_noise``,
        ...) and ``num_threads``; not ``track_energy``.
    """

    _WRAPPER_ATTRS = ("base", "base_name", "scale", "action_repeat", "mapping", "observer", "rule")

    def __init__(
        self,
        num_envs: int,
        base: "str | Policy | None" = "fs",
        scale: Any = None,
        action_repeat: int = DEFAULT_ACTION_REPEAT,
        seed: int | None = None,
        base_kwargs: dict[str, Any] | None = None,
        max_episode_steps: int | None = 4000,
        info_keys: Sequence[str] | None = None,
        **env_kwargs: Any,
    ) -> None:
        if "autoreset_mode" in env_kwargs:
            raise ValueError("ResidualVecEnv resets ended envs itself (SB3 semantics); do not pass autoreset_mode")
        if env_kwargs.get("track_energy"):
            raise ValueError("ResidualVecEnv holds ended envs, which track_energy does not support")
        self.venv = venv = PumaImpedanceVectorEnv(
            num_envs, max_episode_steps=max_episode_steps, autoreset_mode=AutoresetMode.DISABLED, **env_kwargs
        )
        self.rule = ResidualRule(venv, base, scale, action_repeat, venv.num_envs, base_kwargs)
        """The residual rule over the N envs (:class:`~agents.residual.ResidualRule`)."""
        self.info_keys = None if info_keys is None else tuple(info_keys)
        self._wrapper_keys = [k for k in WRAPPER_INFO_KEYS if self.info_keys is None or k in self.info_keys]
        n = venv.num_envs
        self._obs = np.zeros((n,) + venv.single_observation_space.shape, dtype=np.float32)
        self._actions: np.ndarray | None = None
        self._needs_reset = True
        super().__init__(n, self.rule.observer.space, spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32))
        self.metadata["render_fps"] = self.rule.render_fps  # (VecVideoRecorder: one frame per agent step)
        if seed is not None:
            self.seed(seed)

    base = property(lambda self: self.rule.base)
    base_name = property(lambda self: self.rule.base_name)
    scale = property(lambda self: self.rule.scale)
    mapping = property(lambda self: self.rule.mapping)
    action_repeat = property(lambda self: self.rule.action_repeat)
    observer = property(lambda self: self.rule.observer)

    # --- VecEnv API -------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, info = self.venv.reset(seed=seeds)
        self.rule.begin()
        self._obs = obs
        self.reset_infos = self._reset_infos(obs, info, range(self.num_envs))
        self._reset_seeds()
        self._reset_options()  # (the env takes no reset options)
        self._needs_reset = False
        return self.rule.observation(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        if self._needs_reset:
            raise RuntimeError("ResidualVecEnv.step() called before reset()")
        actions, self._actions = self._actions, None
        n = self.num_envs
        rule = self.rule
        rule.decide(actions)
        venv = self.venv
        ended = np.zeros(n, dtype=bool)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        total = np.zeros(n)
        early: dict[int, dict[str, Any]] = {}  # the last env step's info of envs that ended before the last call
        obs = self._obs
        for k in range(rule.action_repeat):
            hold = ended.copy() if ended.any() else None
            active = None if hold is None else ~hold
            command = rule.command(obs, active)
            obs, reward, term, trunc = venv.advance(command, hold)
            # held envs report reward 0 and add nothing to the sums (record masks them)
            total += reward
            terms = venv.reward_terms
            rule.record(terms, terms["position_error"], active)
            end = term | trunc
            if end.any():
                terminated |= term
                truncated |= trunc
                ended |= end
                if ended.all():
                    break
                if k < rule.action_repeat - 1:
                    rows = info_row_dicts(venv.step_info(), n, self.info_keys)
                    for i in np.flatnonzero(end).tolist():
                        early[i] = rows[i]
        rule.end_agent_step()
        infos = info_row_dicts(venv.step_info(), n, self.info_keys)
        for i, row in early.items():
            infos[i] = row
        columns: dict[str, list[Any]] = {}
        for key, value in rule.step_info().items():
            columns[key] = value.tolist() if value.ndim == 1 else [row.copy() for row in value]
        columns["env_observation"] = list(obs)
        for key in self._wrapper_keys:
            for row, value in zip(infos, columns[key]):
                row[key] = value
        for row, late in zip(infos, (truncated & ~terminated).tolist()):
            row["TimeLimit.truncated"] = late
        agent_obs = rule.observation(obs)
        if ended.any():
            rows = np.flatnonzero(ended)
            for i in rows.tolist():
                infos[i]["terminal_observation"] = agent_obs[i].copy()
            obs, reset_info = venv.reset(options={"reset_mask": ended})
            for i, row in zip(rows.tolist(), self._reset_infos(obs, reset_info, rows.tolist())):
                self.reset_infos[i] = row
            rule.begin(ended)
            agent_obs[ended] = rule.observation(obs)[ended]
        self._obs = obs
        return agent_obs, total.astype(np.float32), ended, infos

    # --- explicit state -------------------------------------------------------------------
    def get_state(self) -> ResidualState:
        """A snapshot of the N envs, the rule and its base: :meth:`set_state` continues from it bit for bit.

        (SB3's per-env bookkeeping, ``reset_infos`` and pending seeds, is not part of it.)

        :raises RuntimeError: before the first reset.
        """
        if self._needs_reset:
            raise RuntimeError("ResidualVecEnv.get_state() before reset(): there is no episode to take a snapshot of")
        return ResidualState(self.venv.get_state(), self.rule.get_state(), self._obs.copy())

    def set_state(self, state: ResidualState) -> None:
        """Continue from :meth:`get_state` of this env or of one made with the same arguments."""
        if not isinstance(state, ResidualState) or np.shape(state.observation) != self._obs.shape:
            raise ValueError(
                f"ResidualVecEnv.set_state takes a ResidualState of {self.num_envs} envs (from get_state()), "
                f"got {type(state).__name__}"
            )
        self.rule.check_state(state.rule)  # (before anything changes)
        self.venv.set_state(state.env)
        self.rule.set_state(state.rule)
        self._obs = np.array(state.observation, copy=True)
        self._actions = None
        self._needs_reset = False

    def get_attr(self, attr_name: str, indices: int | Iterable[int] | None = None) -> list[Any]:
        """The wrapper's attributes (shared; ``metadata`` too, whose ``render_fps`` is the agent's), else the env's
        (see :class:`ResidualVecEnv`)."""
        if attr_name in self._WRAPPER_ATTRS or attr_name == "metadata":
            return [getattr(self, attr_name) for _ in self._get_indices(indices)]
        return super().get_attr(attr_name, indices)

    def env_method(
        self, method_name: str, *method_args: Any, indices: int | Iterable[int] | None = None, **method_kwargs: Any
    ) -> list[Any]:
        """As the env's (:meth:`PumaSB3VecEnv.env_method`), but ``get_state``/``set_state`` per env are refused: an
        env's snapshot here must hold the residual rule's and the base's state of its row, which the batch keeps
        together; use :meth:`get_state`/:meth:`set_state` (all envs at once)."""
        if method_name in ("get_state", "set_state"):
            raise ValueError(f"ResidualVecEnv.env_method({method_name!r}) is not supported per env (it would miss the "
                             f"residual rule's and the base's state): use ResidualVecEnv.{method_name}() for all envs "
                             "at once")  # fmt: skip
        return super().env_method(method_name, *method_args, indices=indices, **method_kwargs)

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: int | Iterable[int] | None = None
    ) -> list[bool]:
        """True for :class:`~agents.residual.ResidualWrapper` and, with a time limit, ``TimeLimit``."""
        if issubclass(ResidualWrapper, wrapper_class):
            return [True for _ in self._get_indices(indices)]
        return super().env_is_wrapped(wrapper_class, indices)

    # --- internals ----------------------------------------------------------------------
    def _reset_infos(self, obs: np.ndarray, info: dict[str, Any], rows: Iterable[int]) -> list[dict[str, Any]]:
        """The wrapper's reset infos of ``rows``: the env's, ``env_observation`` and ``base_voltage`` (zeros)."""
        dicts = info_row_dicts(info, self.num_envs, self.info_keys)
        out = []
        for i in rows:
            row = dicts[i]
            if "env_observation" in self._wrapper_keys:
                row["env_observation"] = obs[i].copy()
            if "base_voltage" in self._wrapper_keys:
                row["base_voltage"] = np.zeros(6)
            out.append(row)
        return out
