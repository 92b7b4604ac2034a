"""Residual policy learning on ``PumaImpedance-v0``: executed voltage = ``base(s) + scale * a``.

Following Silver et al. (2018), "Residual Policy Learning", and Johannink et al.
(2019), "Residual Reinforcement Learning for Robot Control": a classical controller
(the *base*) runs at the env's rate (1 kHz) and an RL agent adds a bounded correction
``scale * a``, ``a in [-1, 1]^6``, that it updates every ``action_repeat`` env steps.
With ``a = 0`` the executed run is exactly the base controller's.

* :class:`ResidualWrapper` is the training-side view (a ``gymnasium.Wrapper``: one
  agent step = ``action_repeat`` env steps, rewards summed);
* :class:`ResidualPolicy` is the deployment-side view (an SB3-shaped 1 kHz policy on
  the bare env, usable with :func:`puma_impedance_env.evaluation.run_episode`);
* :class:`agents.residual_vec.ResidualVecEnv` is the wrapper's semantics for a batch of
  envs (an SB3 ``VecEnv`` over the batched env, one base call per step for all of them).

All go through :class:`ResidualAction` and
:class:`~agents.observation.AgentObservation`, so they execute the same voltages.

The base is called exactly once per env step, at its start, on the observation its
command is for (the first call of an episode with ``episode_start=True``), and never
otherwise; the agent observation's ``base_voltage`` block is the base command applied
at the last env step (zeros right after a reset).
"""

from __future__ import annotations

from typing import Any, Protocol, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .observation import AgentObservation

__all__ = [
    "BASE_NAMES",
    "DEFAULT_ACTION_REPEAT",
    "DEFAULT_RESIDUAL_SCALE",
    "base_command",
    "make_base",
    "ResidualAction",
    "ResidualWrapper",
    "ResidualPolicy",
    "REWARD_TERMS",
]

#: base controllers available by name (``None`` / ``"none"``: pure RL).
BASE_NAMES: tuple[str, ...] = ("fs", "voltage", "none")
#: env steps per agent step: 10 gives the agent 100 Hz on the env's 1 kHz.
DEFAULT_ACTION_REPEAT = 10
#: residual authority (V) with a base: a quarter of the amplifier's 60 V rail.
DEFAULT_RESIDUAL_SCALE = 15.0
#: the env's reward terms, summed per agent step and per episode by the wrapper.
REWARD_TERMS: tuple[str, ...] = ("reward_position", "reward_orientation", "reward_voltage")


class BasePolicy(Protocol):
    """What a base must offer: the SB3-shaped call of the classical controllers."""

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, Any]: ...


def make_base(env: gym.Env, base: "str | BasePolicy | None", **kwargs: Any) -> "BasePolicy | None":
    """The base controller from a name or an object.

    :param env: the env the controller runs on.
    :param base: ``"fs"`` (Fourier-series impedance controller), ``"voltage"`` (the
        voltage controller), ``None`` or ``"none"`` (no base: pure RL), or a policy
        object with ``predict`` (and optionally ``reset``).
    :param kwargs: overrides for the named controller's constructor.
    """
    if base is None or (isinstance(base, str) and base.lower() == "none"):
        if kwargs:
            raise ValueError(f"base_kwargs given without a base: {sorted(kwargs)}")
        return None
    if isinstance(base, str):
        from controllers import FourierSeriesImpedanceController, VoltageImpedanceController

        classes = {"fs": FourierSeriesImpedanceController, "voltage": VoltageImpedanceController}
        key = base.lower()
        if key not in classes:
            raise ValueError(f"base must be one of {BASE_NAMES}, None or a policy object, got {base!r}")
        return classes[key](env, **kwargs)
    if not callable(getattr(base, "predict", None)):
        raise ValueError(f"base must be one of {BASE_NAMES}, None or an object with predict(), got {type(base).__name__}")
    if kwargs:
        raise ValueError("base_kwargs only apply to a base given by name")
    return base


class ResidualAction:
    """The action mapping ``clip(base + scale * clip(a, -1, 1), -v_max, v_max)`` (float32 volts).

    :param v_max: amplifier rail (V).
    :param scale: residual authority (V), scalar or one per motor (6,), finite and > 0.
    """

    def __init__(self, v_max: float, scale: Any) -> None:
        s = np.asarray(scale, dtype=np.float64)
        if s.ndim > 1 or (s.ndim == 1 and s.shape != (6,)):
            raise ValueError(f"scale must be a scalar or 6 values (V), got shape {s.shape}")
        if not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ValueError(f"scale must be finite and > 0 (V), got {scale!r}")
        self.v_max = float(v_max)
        self.scale = np.broadcast_to(s, (6,)).copy()
        self.scale.setflags(write=False)

    @staticmethod
    def check(action: Any, num_envs: int | None = None) -> np.ndarray:
        """The agent's action as float64 (6,) clipped to ``[-1, 1]``; ``ValueError`` if malformed.

        :param action: one action (6 entries), or with ``num_envs`` one per env.
        :param num_envs: check a batch of actions, returned as (num_envs, 6).
        """
        shape = (6,) if num_envs is None else (int(num_envs), 6)
        a = np.asarray(action, dtype=np.float64)
        if a.shape != shape and a.size == 6 * (num_envs or 1):
            a = a.reshape(shape)
        if a.shape != shape:
            per = "" if num_envs is None else f" for each of {num_envs} envs"
            raise ValueError(f"residual action must have 6 entries (one per motor){per}, got shape {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"residual action must be finite, got {a.tolist()}")
        return np.clip(a, -1.0, 1.0)

    def command(self, base_voltage: np.ndarray | None, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(executed float32 voltages, saturated flags)`` for a checked action (or a batch: (N, 6) each).

        ``saturated`` flags the motors whose ``base + scale * a`` exceeded the rail (the
        amplifier's saturation, as the env reports it for a bare controller).
        """
        raw = self.scale * action if base_voltage is None else np.asarray(base_voltage, np.float64) + self.scale * action
        clipped = np.clip(raw, -self.v_max, self.v_max)
        return clipped.astype(np.float32), clipped != raw


def _setup(
    env: gym.Env, base: Any, scale: Any, action_repeat: Any, base_kwargs: dict[str, Any] | None
) -> tuple["BasePolicy | None", ResidualAction, int]:
    """Validated ``(base, action mapping, action repeat)`` shared by the wrapper and the policy."""
    if isinstance(action_repeat, bool) or int(action_repeat) != action_repeat or action_repeat < 1:
        raise ValueError(f"action_repeat must be an integer >= 1, got {action_repeat!r}")
    policy = make_base(env, base, **(base_kwargs or {}))
    v_max = float(env.unwrapped.motor.v_max)
    if scale is None:
        scale = DEFAULT_RESIDUAL_SCALE if policy is not None else v_max
    return policy, ResidualAction(v_max, scale), int(action_repeat)


def _restart(base: "BasePolicy | None") -> None:
    if base is not None and callable(getattr(base, "reset", None)):
        base.reset()


def base_command(base: "BasePolicy | None", observation: np.ndarray, episode_start: np.ndarray) -> np.ndarray | None:
    """The base's command for ``observation`` (one (67,) or a batch (N, 67)), ``None`` without a base.

    Advances the base by one control period (call it once per env step).

    :param episode_start: bool (1,) or (N,): the rows whose episode starts with this observation.
    """
    if base is None:
        return None
    action, _ = base.predict(observation, episode_start=episode_start, deterministic=True)
    return np.asarray(action)


def _applied(command: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """A base command as float64 (zeros for no base), as the agent observation's ``base_voltage`` block."""
    return np.zeros(shape) if command is None else np.asarray(command, dtype=np.float64)


class ResidualWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Residual RL interface: the agent corrects a base controller's voltages.

    Every env step the base runs on the current observation (at the start of the
    step; see the module doc) and the env receives
    ``clip(base + scale * a, -v_max, v_max)``; the agent's action ``a`` (in
    ``Box(-1, 1, (6,))``) is held for ``action_repeat`` env steps and the agent's reward
    is the sum of their rewards.  Without a base the env receives ``clip(scale * a)``
    and ``scale`` defaults to ``v_max`` (the whole voltage range).  The observation is
    :class:`~agents.observation.AgentObservation` (scaled float32, 42 entries; its
    ``base_voltage`` block is the base command of the last env step, zeros after a
    reset); the env's own observation of the last step is in ``info["env_observation"]``.

    ``info`` is the last env step's, with: ``reward_position``/``_orientation``/
    ``_voltage`` summed over the agent step; ``episode_`` + those terms summed since the
    reset; ``episode_mean_position_error`` (m); ``base_voltage`` (the base's command of
    the last step, V, zeros in the reset info); ``residual`` (``scale * a``, V);
    ``saturated`` (the rail clipped ``base + scale * a``); ``env_steps`` (steps taken
    in this agent step).

    :param env: a ``PumaImpedance-v0`` env (``gym.make``), with its time limit.
    :param base: ``"fs"``, ``"voltage"``, ``None``/``"none"`` or a policy object (see :func:`make_base`).
    :param scale: residual authority (V), scalar or (6,); default 15 V with a base, ``v_max`` without.
    :param action_repeat: env steps per agent step (>= 1); default 10 (100 Hz).
    :param base_kwargs: overrides for a base given by name.
    """

    def __init__(
        self,
        env: gym.Env,
        base: "str | BasePolicy | None" = "fs",
        scale: Any = None,
        action_repeat: int = DEFAULT_ACTION_REPEAT,
        base_kwargs: dict[str, Any] | None = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, base=base, scale=scale, action_repeat=action_repeat, base_kwargs=base_kwargs
        )
        gym.Wrapper.__init__(self, env)
        self.base_name = base if isinstance(base, str) or base is None else type(base).__name__
        self.base, self.mapping, self.action_repeat = _setup(env, base, scale, action_repeat, base_kwargs)
        self.scale = self.mapping.scale
        self.observer = AgentObservation(env)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        self.observation_space = self.observer.space
        self._obs: np.ndarray = np.zeros(0)
        self._start = np.ones(1, dtype=bool)
        self._previous = np.zeros(6)
        self._episode: dict[str, float] = {}
        self._episode_steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        _restart(self.base)
        self._obs = obs
        self._start = np.ones(1, dtype=bool)
        self._previous = np.zeros(6)
        self._episode = {f"episode_{k}": 0.0 for k in REWARD_TERMS}
        self._episode["episode_position_error_sum"] = 0.0
        self._episode_steps = 0
        info = dict(info, env_observation=obs, base_voltage=np.zeros(6))
        return self.observer.build(obs, np.zeros(6), self._previous), info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if not self._episode:
            raise RuntimeError("ResidualWrapper.step() called before reset()")
        a = self.mapping.check(action)
        total = 0.0
        sums = dict.fromkeys(REWARD_TERMS, 0.0)
        terminated = truncated = False
        steps = 0
        obs: np.ndarray = np.zeros(0)
        info: dict[str, Any] = {}
        saturated = np.zeros(6, dtype=bool)
        applied = np.zeros(6)
        while steps < self.action_repeat and not (terminated or truncated):
            base = base_command(self.base, self._obs, self._start)
            self._start = np.zeros(1, dtype=bool)
            command, saturated = self.mapping.command(base, a)
            applied = _applied(base, (6,))
            obs, reward, terminated, truncated, info = self.env.step(command)
            self._obs = obs
            steps += 1
            total += float(reward)
            for k in REWARD_TERMS:
                sums[k] += info[k]
            self._episode["episode_position_error_sum"] += info["position_error"]
        self._episode_steps += steps
        for k in REWARD_TERMS:
            self._episode[f"episode_{k}"] += sums[k]
        self._previous = a
        info = dict(info)
        info.update(sums)
        info.update({k: v for k, v in self._episode.items() if k != "episode_position_error_sum"})
        info["episode_mean_position_error"] = self._episode["episode_position_error_sum"] / self._episode_steps
        info["base_voltage"] = applied
        info["residual"] = self.scale * a
        info["saturated"] = saturated
        info["env_steps"] = steps
        info["env_observation"] = obs
        agent_obs = self.observer.build(obs, applied, a)
        return agent_obs, total, bool(terminated), bool(truncated), info


class AgentModel(Protocol):
    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True) -> tuple[np.ndarray, Any]: ...


class ResidualPolicy:
    """A trained residual agent plus its base as one SB3-shaped 1 kHz policy on the bare env.

    ``predict`` is called once per env step (like the classical controllers): the base
    runs every call, on that call's observation; every ``action_repeat`` calls the agent
    sees the :class:`~agents.observation.AgentObservation` (with the base command of the
    previous call, zeros at an episode's first call) and picks a new residual, held in
    between.  The voltages are those :class:`ResidualWrapper` would execute, so
    ``run_episode(env, ResidualPolicy(...))`` reproduces a wrapped rollout step for step.
    Single observations only (67,).

    :param env: the bare env (or a wrapper of it) the policy runs on.
    :param agent: an object with SB3's ``predict`` (an SB3 model); ``None`` gives the zero residual.
    :param base: as for :class:`ResidualWrapper`.
    :param scale: as for :class:`ResidualWrapper`.
    :param action_repeat: as for :class:`ResidualWrapper`.
    :param base_kwargs: as for :class:`ResidualWrapper`.
    :param deterministic: ask the agent for its deterministic action (default).
    """

    def __init__(
        self,
        env: gym.Env,
        agent: "AgentModel | None",
        base: "str | BasePolicy | None" = "fs",
        scale: Any = None,
        action_repeat: int = DEFAULT_ACTION_REPEAT,
        base_kwargs: dict[str, Any] | None = None,
        deterministic: bool = True,
    ) -> None:
        self.agent = agent
        self.base, self.mapping, self.action_repeat = _setup(env, base, scale, action_repeat, base_kwargs)
        self.observer = AgentObservation(env)
        self.deterministic = bool(deterministic)
        self.observation_space = env.observation_space
        self.action_space = env.unwrapped.action_space
        self.reset()

    def reset(self) -> None:
        """Forget the episode: the next call starts a new one."""
        self._count = 0
        self._action = np.zeros(6)
        self._previous = np.zeros(6)
        self._applied = np.zeros(6)
        _restart(self.base)

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation)
        if obs.shape != self.observation_space.shape:
            raise ValueError(f"ResidualPolicy takes one observation of shape {self.observation_space.shape}, got {obs.shape}")
        start = bool(np.asarray(episode_start).reshape(-1)[0]) if episode_start is not None else obs[0] == 0.0
        if start:
            self.reset()
        if self._count % self.action_repeat == 0:
            if self.agent is None:
                self._action = np.zeros(6)
            else:
                agent_obs = self.observer.build(obs, self._applied, self._previous)
                raw, _ = self.agent.predict(agent_obs, deterministic=self.deterministic)
                self._action = self.mapping.check(raw)
            self._previous = self._action
        self._count += 1
        base = base_command(self.base, obs, np.array([start]))
        self._applied = _applied(base, (6,))
        command, _ = self.mapping.command(base, self._action)
        return command, state

