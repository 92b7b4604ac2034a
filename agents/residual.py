"""Residual policy learning on ``PumaImpedance-v0``: executed voltage = ``base(s) + scale * a``.

Following Silver et al. (2018), "Residual Policy Learning", and Johannink et al.
(2019), "Residual Reinforcement Learning for Robot Control": a classical controller
(the *base*) runs at the env's rate (1 kHz) and an RL agent adds a bounded correction
``scale * a``, ``a in [-1, 1]^6``, that it updates every ``action_repeat`` env steps.
With ``a = 0`` the executed run is exactly the base controller's.

The rule is written once, in :class:`ResidualRule` (for N envs at once); its faces are

* :class:`ResidualWrapper`, the training-side view of one env (a ``gymnasium.Wrapper``:
  one agent step = ``action_repeat`` env steps, rewards summed);
* :class:`agents.residual_vec.ResidualVecEnv`, the same for N envs (an SB3 ``VecEnv`` over
  the batched env, one base call per step for all of them);
* :class:`ResidualPolicy`, the deployment-side view (an SB3-shaped 1 kHz policy on the
  bare env, usable with :func:`puma_impedance_env.evaluation.run_episode`).

The base is called exactly once per env step, at its start, on the observation its
command is for (the first call of an episode with ``episode_start=True``), and never
otherwise; the agent observation's ``base_voltage`` block is the base command applied
at the last env step (zeros right after a reset).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from controllers.registry import CONTROLLERS, make_controller
import puma_impedance_env as pe
from puma_impedance_env import EnvConfig, config_of
from puma_impedance_env.core import REWARD_TERMS, action_space, observation_space
from puma_impedance_env.evaluation import Policy
from puma_impedance_env.rendering import render_fps_of
from puma_impedance_env.validation import integer, real_array

from .observation import AgentObservation

__all__ = [
    "BASE_NAMES",
    "DEFAULT_ACTION_REPEAT",
    "DEFAULT_RESIDUAL_SCALE",
    "MAX_ACTION_REPEAT",
    "REWARD_TERMS",
    "make_base",
    "ResidualAction",
    "ResidualRule",
    "ResidualState",
    "ResidualWrapper",
    "ResidualPolicy",
]

#: base controllers available by name: the registered controllers, and ``"none"`` (pure RL).
BASE_NAMES: tuple[str, ...] = (*CONTROLLERS, "none")
#: env steps per agent step: 10 gives the agent 100 Hz on the env's 1 kHz.
DEFAULT_ACTION_REPEAT = 10
#: the largest ``action_repeat``: the agent at 50 Hz (1 is the env's 1 kHz), the interface's studied range
MAX_ACTION_REPEAT = 20
#: residual authority (V) with a base: a quarter of the amplifier's 60 V rail.
DEFAULT_RESIDUAL_SCALE = 15.0


def make_base(env: Any, base: "str | Policy | None", **kwargs: Any) -> "Policy | None":
    """The base controller from a registered name or an object.

    :param env: the env the controller runs on (any form, or its ``EnvConfig``).
    :param base: a registered controller name (``"fs"``, ``"voltage"``, ...: see
        :data:`controllers.CONTROLLERS`), ``None`` or ``"none"`` (no base: pure RL), or a
        policy object with ``predict`` (and optionally ``reset``).
    :param kwargs: overrides for the named controller's constructor.
    """
    if base is None or (isinstance(base, str) and base.lower() == "none"):
        if kwargs:
            raise ValueError(f"base_kwargs given without a base: {sorted(kwargs)}")
        return None
    if isinstance(base, str):
        if base not in CONTROLLERS:
            raise ValueError(f"base must be one of {BASE_NAMES}, None or a policy object, got {base!r}")
        return make_controller(base, env, **kwargs)
    if not callable(getattr(base, "predict", None)):
        raise ValueError(f"base must be one of {BASE_NAMES}, None or an object with predict(), got {type(base).__name__}")
    if kwargs:
        raise ValueError("base_kwargs only apply to a base given by name")
    return base


class ResidualAction:
    """The action mapping ``clip(base + scale * clip(a, -1, 1), -v_max, v_max)`` (float32 volts).

    :param v_max: amplifier rail (V).
    :param scale: residual authority (V), scalar or one per motor (6,), in (0, 2 v_max].
    """

    def __init__(self, v_max: float, scale: Any) -> None:
        self.v_max = float(v_max)
        # (more than 2 v_max moves a command from one rail past the other: the same as 2 v_max)
        self.scale = real_array(scale, "scale", 6, positive=True, maximum=2.0 * self.v_max, unit="V", what="residual authority per motor")

    @staticmethod
    def check(action: Any, num_envs: int | None = None) -> np.ndarray:
        """The agent's action as float64 (6,) clipped to ``[-1, 1]``; ``ValueError`` if malformed.

        :param action: one action (6,), or with ``num_envs`` one per env (num_envs, 6); for one env (6,) too.
        :param num_envs: check a batch of actions, returned as (num_envs, 6).
        """
        shape = (6,) if num_envs is None else (int(num_envs), 6)
        a = np.asarray(action)
        if a.dtype.kind not in "biuf":
            raise ValueError(f"residual action must be real numbers, got {action!r} (dtype {a.dtype})")
        a = a.astype(np.float64, copy=False)
        if num_envs == 1 and a.shape == (6,):  # (one env's action, as a DummyVecEnv of one would take it)
            a = a.reshape(shape)
        if a.shape != shape:
            per = "" if num_envs is None else f" for each of {num_envs} envs"
            raise ValueError(f"residual action must have 6 entries (one per motor){per}, got shape {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"residual action must be finite, got {a.reshape(np.shape(action)).tolist()}")
        return np.clip(a, -1.0, 1.0)

    def command(
        self, base_voltage: np.ndarray | None, action: np.ndarray, clip: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(float32 voltages, saturated flags)`` for a checked action (or a batch: (N, 6) each).

        ``saturated`` flags the motors whose ``base + scale * a`` exceeded the rail (the
        amplifier's saturation, as the env reports it for a bare controller).

        :param clip: return the executed voltages, clipped to the rail (default); ``False``
            returns the requested ``base + scale * a`` itself, for the env to clip and flag.
        """
        raw = self.scale * action if base_voltage is None else np.asarray(base_voltage, np.float64) + self.scale * action
        clipped = np.clip(raw, -self.v_max, self.v_max)
        return (clipped if clip else raw).astype(np.float32), clipped != raw


class ResidualRule:
    """The residual rule over N envs: the base once per env step, the agent's action held, the rewards summed.

    Per env (row) it holds the agent's current action ``a`` (held over the agent step; it is
    also the agent observation's ``previous_action``), the base command applied at the
    last env step, and the sums of the reward terms over the agent step and the episode.

    :param env: the env in any form (or its ``EnvConfig``): ``v_max``, the observation layout, the base's model.
    :param base: a registered controller name, ``None``/``"none"`` or a policy object (see :func:`make_base`);
        with N > 1 an object must accept a batch (N, 67) with per-row states restarted by ``episode_start``.
    :param scale: residual authority (V), scalar or (6,); default 15 V with a base, ``v_max`` without.
    :param action_repeat: env steps per agent step, 1 to :data:`MAX_ACTION_REPEAT`.
    :param num_envs: ``N``.
    :param base_kwargs: overrides for a base given by name.
    """

    def __init__(
        self,
        env: Any,
        base: "str | Policy | None" = "fs",
        scale: Any = None,
        action_repeat: int = DEFAULT_ACTION_REPEAT,
        num_envs: int = 1,
        base_kwargs: dict[str, Any] | None = None,
    ) -> None:
        action_repeat = integer(action_repeat, "action_repeat (env steps per agent step)", minimum=1, maximum=MAX_ACTION_REPEAT)
        if base_kwargs is not None and (not isinstance(base_kwargs, Mapping) or not all(isinstance(k, str) for k in base_kwargs)):
            raise ValueError(f"base_kwargs must be a mapping of the base controller's argument names to values, got {base_kwargs!r}")
        self.config: EnvConfig = config_of(env)
        self.base_name = base if isinstance(base, str) or base is None else type(base).__name__
        self.base = make_base(self.config, base, **(base_kwargs or {}))
        v_max = self.config.motor.v_max
        if scale is None:
            scale = DEFAULT_RESIDUAL_SCALE if self.base is not None else v_max
        self.mapping = ResidualAction(v_max, scale)
        self.scale = self.mapping.scale
        self.action_repeat = int(action_repeat)
        self.render_fps = render_fps_of(self.config.dt * self.action_repeat)
        """``metadata["render_fps"]`` of the agent's env: one frame per agent step, ``1 / (dt action_repeat)``."""
        self.observer = AgentObservation(self.config)
        self.num_envs = n = int(num_envs)
        self.action = np.zeros((n, 6))
        """The agent's current action per env, in [-1, 1] (zeros after a reset)."""
        self.applied = np.zeros((n, 6))
        """The base command applied at each env's last env step (V; zeros after a reset and without a base)."""
        self.saturated = np.zeros((n, 6), dtype=bool)
        """Which motors the rail clipped at each env's last env step."""
        self.starts = np.ones(n, dtype=bool)
        """Envs whose base restarts at the next command (a new episode)."""
        self.sums = {k: np.zeros(n) for k in REWARD_TERMS}
        """Reward terms summed over the current agent step."""
        self.episode = {f"episode_{k}": np.zeros(n) for k in REWARD_TERMS}
        """Reward terms summed since each env's reset."""
        self.position_error_sum = np.zeros(n)
        self.episode_steps = np.zeros(n, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        """Env steps taken in the current agent step."""
        self.arguments = {
            "base": self.base_name, "base_kwargs": repr(sorted((base_kwargs or {}).items())),
            "scale": self.scale.tolist(), "action_repeat": self.action_repeat, "num_envs": n,
        }  # fmt: skip
        """What a state of this rule belongs to (:meth:`get_state` carries it, :meth:`set_state` checks it)."""

    # --- episodes and agent steps -----------------------------------------------------------
    def begin(self, rows: np.ndarray | None = None) -> None:
        """New episodes in ``rows`` (bool (N,), default all): zero actions and sums, the base restarts."""
        if rows is None:
            rows = slice(None)
            if self.base is not None and callable(getattr(self.base, "reset", None)):
                self.base.reset()
        self.action[rows] = 0.0
        self.applied[rows] = 0.0
        self.saturated[rows] = False
        self.starts[rows] = True
        for value in self.episode.values():
            value[rows] = 0.0
        self.position_error_sum[rows] = 0.0
        self.episode_steps[rows] = 0

    def decide(self, action: Any, rows: np.ndarray | None = None) -> np.ndarray:
        """The agent's new action (checked, clipped to [-1, 1]) for every env, or for ``rows`` (bool (N,)).

        Starts an agent step: the step sums restart.  :returns: the checked action (N, 6).
        """
        a = self.mapping.check(action, self.num_envs)  # (one env: (6,) or (1, 6))
        if rows is None:
            self.action[:] = a
        else:
            self.action[rows] = a[rows]
        for value in self.sums.values():
            value[:] = 0.0
        self.steps[:] = 0
        return a

    def command(self, observation: np.ndarray, active: np.ndarray | None = None, clip: bool = True) -> np.ndarray:
        """The voltages of one env step, float32 (N, 6): ``clip(base(obs) + scale * a)``; the base is called once.

        :param observation: the envs' observations (N, 67).
        :param active: bool (N,): the envs that take this step (``None``: all); the others
            keep their applied base command and saturation flags.
        :param clip: as for :meth:`ResidualAction.command`.
        """
        base = None
        if self.base is not None:
            base, _ = self.base.predict(
                observation if self.num_envs > 1 else observation[0], episode_start=self.starts.copy(), deterministic=True
            )
            base = np.asarray(base, dtype=np.float64).reshape(self.num_envs, 6)
        self.starts[:] = False
        command, saturated = self.mapping.command(base, self.action, clip)
        applied = np.zeros((self.num_envs, 6)) if base is None else base
        if active is None:
            self.applied[:] = applied
            self.saturated[:] = saturated
        else:
            np.copyto(self.applied, applied, where=active[:, None])
            np.copyto(self.saturated, saturated, where=active[:, None])
        return command

    def record(self, info_terms: dict[str, np.ndarray], position_error: np.ndarray, active: np.ndarray | None = None) -> None:
        """Add one env step's reward terms (N,) each to the agent-step and episode sums (only the ``active`` rows)."""
        if active is None:
            for key in REWARD_TERMS:
                self.sums[key] += info_terms[key]
            self.position_error_sum += position_error
        else:
            for key in REWARD_TERMS:
                self.sums[key] += np.where(active, info_terms[key], 0.0)
            self.position_error_sum += np.where(active, position_error, 0.0)
        taken = 1 if active is None else active
        self.steps += taken
        self.episode_steps += taken

    def end_agent_step(self) -> None:
        """Close the agent step: its sums join the episode sums."""
        for key in REWARD_TERMS:
            self.episode[f"episode_{key}"] += self.sums[key]

    def step_info(self) -> dict[str, np.ndarray]:
        """The residual layer's info columns (N rows each) after an agent step."""
        info: dict[str, np.ndarray] = {key: self.sums[key] for key in REWARD_TERMS}
        info.update(self.episode)
        info["episode_mean_position_error"] = self.position_error_sum / np.maximum(self.episode_steps, 1)
        info["base_voltage"] = self.applied
        info["residual"] = self.scale * self.action
        info["saturated"] = self.saturated
        info["env_steps"] = self.steps
        return info

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """The agent's observations (N, 42) float32 from the envs' (N, 67), the applied base commands and ``a``."""
        return self.observer.build_batch(observation, self.applied, self.action)

    # --- explicit state -----------------------------------------------------------------------------
    def _arrays(self) -> dict[str, np.ndarray]:
        """The rule's per-env state by name (the arrays themselves, not copies)."""
        return {
            "action": self.action, "applied": self.applied, "saturated": self.saturated, "starts": self.starts,
            "position_error_sum": self.position_error_sum, "episode_steps": self.episode_steps, "steps": self.steps,
            **{f"sum:{k}": v for k, v in self.sums.items()}, **{f"episode:{k}": v for k, v in self.episode.items()},
        }  # fmt: skip

    def get_state(self) -> dict[str, Any]:
        """The rule's per-env state and its base's (copies)."""
        state: dict[str, Any] = {k: np.array(v, copy=True) for k, v in self._arrays().items()}
        get_base = getattr(self.base, "get_state", None)
        state["base"] = get_base() if callable(get_base) else None
        state["arguments"] = dict(self.arguments)
        return state

    def check_state(self, state: Any) -> None:
        """Refuse a state that :meth:`set_state` cannot continue from exactly (changing nothing).

        :raises ValueError: for a state of a rule with other arguments (base, its arguments,
            scale, action repeat, number of envs) or another layout.
        """
        mine = self._arrays()
        if not isinstance(state, dict) or set(state) != {*mine, "base", "arguments"}:
            raise ValueError("set_state: not a state of the residual rule (from get_state())")
        theirs = state["arguments"]
        if theirs != self.arguments:
            differ = sorted(k for k in self.arguments if not isinstance(theirs, dict) or theirs.get(k) != self.arguments[k])
            raise ValueError(
                f"set_state: the snapshot comes from a residual layer made with other arguments ({', '.join(differ)}: "
                f"{ {k: theirs.get(k) for k in differ} if isinstance(theirs, dict) else theirs} against "
                f"{ {k: self.arguments[k] for k in differ} }); make it with the same arguments"
            )
        for key, value in mine.items():
            if np.shape(state[key]) != np.shape(value):
                raise ValueError(f"set_state: the rule's {key} has shape {np.shape(state[key])}, this rule's {np.shape(value)}")
        check_base = getattr(self.base, "check_state", None)
        if state["base"] is not None and callable(check_base):
            check_base(state["base"])  # (the base's state too, before anything changes)

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`get_state` (of this rule or of one made with the same arguments and N).

        A base object without ``get_state``/``set_state`` is taken as stateless (an SB3 model, say).

        :raises ValueError: see :meth:`check_state`.
        """
        self.check_state(state)
        for key, target in self._arrays().items():
            target[...] = state[key]
        set_base = getattr(self.base, "set_state", None)
        if state["base"] is not None and callable(set_base):
            set_base(state["base"])


@dataclass(frozen=True, eq=False)
class ResidualState:
    """A snapshot of the residual layer over one env or N: the env's, the rule's (with its base's) and the last observation.

    Taken by :meth:`ResidualWrapper.get_state` (or ``puma_impedance_env.get_state(env)`` of an
    env wrapped in one) and :meth:`agents.residual_vec.ResidualVecEnv.get_state`; plain and picklable.

    :param env: the env's snapshot (an ``EnvState`` or a ``VectorEnvState``).
    :param rule: :meth:`ResidualRule.get_state`.
    :param observation: the env's last observation(s), float32 ((67,) or (N, 67)).
    """

    env: Any
    rule: dict[str, Any]
    observation: np.ndarray


class ResidualWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Residual RL interface: the agent corrects a base controller's voltages (one env; :class:`ResidualRule`).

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
    :param base: a registered controller name, ``None``/``"none"`` or a policy object (see :func:`make_base`).
    :param scale: residual authority (V), scalar or (6,); default 15 V with a base, ``v_max`` without.
    :param action_repeat: env steps per agent step, 1 (1 kHz) to :data:`MAX_ACTION_REPEAT` (50 Hz); default 10 (100 Hz).
    :param base_kwargs: overrides for a base given by name.
    """

    def __init__(
        self,
        env: gym.Env,
        base: "str | Policy | None" = "fs",
        scale: Any = None,
        action_repeat: int = DEFAULT_ACTION_REPEAT,
        base_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(env, gym.Env):
            vector = isinstance(env, gym.vector.VectorEnv) or callable(getattr(env, "step_async", None))
            hint = "; for a vector env use agents.ResidualVecEnv" if vector else ""
            raise ValueError(f"env must be one PumaImpedance-v0 env (a gymnasium.Env){hint}; got {type(env).__name__}")
        gym.utils.RecordConstructorArgs.__init__(
            self, base=base, scale=scale, action_repeat=action_repeat, base_kwargs=base_kwargs
        )
        gym.Wrapper.__init__(self, env)
        self.rule = ResidualRule(env, base, scale, action_repeat, 1, base_kwargs)
        self.metadata = dict(env.metadata, render_fps=self.rule.render_fps)  # (a video plays at real time)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        self.observation_space = self.rule.observer.space
        self._obs: np.ndarray = np.zeros((1, 0))
        self._needs_reset = True

    base = property(lambda self: self.rule.base)
    base_name = property(lambda self: self.rule.base_name)
    scale = property(lambda self: self.rule.scale)
    mapping = property(lambda self: self.rule.mapping)
    action_repeat = property(lambda self: self.rule.action_repeat)
    observer = property(lambda self: self.rule.observer)

    @property
    def reward_weights(self) -> Any:
        """The env's reward weights; setting them sets the env's (as ``set_attr("reward_weights", ...)`` does on a
        ``ResidualVecEnv``), so a ``DummyVecEnv`` of wrappers and the batched face answer alike."""
        return self.env.unwrapped.reward_weights

    @reward_weights.setter
    def reward_weights(self, value: Any) -> None:
        self.env.unwrapped.reward_weights = value

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        rule = self.rule
        rule.begin()
        self._obs = obs[None]
        self._needs_reset = False
        info = dict(info, env_observation=obs, base_voltage=np.zeros(6))
        return rule.observation(self._obs)[0], info

    def get_state(self) -> ResidualState:
        """A snapshot of the env, the rule and its base: :meth:`set_state` continues from it bit for bit.

        :raises RuntimeError: before the first reset.
        """
        if self._needs_reset:
            raise RuntimeError("ResidualWrapper.get_state() before reset(): there is no episode to take a snapshot of")
        return ResidualState(pe.get_state(self.env), self.rule.get_state(), self._obs[0].copy())

    def set_state(self, state: ResidualState) -> None:
        """Continue from :meth:`get_state` of this wrapper or of one made with the same arguments (on the same env's)."""
        if not isinstance(state, ResidualState) or np.ndim(state.observation) != 1:
            raise ValueError(
                f"ResidualWrapper.set_state takes a ResidualState of one env (from get_state()), got {type(state).__name__}"
            )
        self.rule.check_state(state.rule)  # (before anything changes)
        pe.set_state(self.env, state.env)
        self.rule.set_state(state.rule)
        self._obs = np.array(state.observation, copy=True)[None]
        self._needs_reset = False

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("ResidualWrapper.step() called before reset()")
        rule = self.rule
        rule.decide(action)
        total = 0.0
        terminated = truncated = False
        obs: np.ndarray = self._obs[0]
        info: dict[str, Any] = {}
        while rule.steps[0] < rule.action_repeat and not (terminated or truncated):
            command = rule.command(self._obs)
            obs, reward, terminated, truncated, info = self.env.step(command[0])
            self._obs = obs[None]
            total += float(reward)
            rule.record({k: np.array([info[k]]) for k in REWARD_TERMS}, np.array([info["position_error"]]))
        rule.end_agent_step()
        info = dict(info)
        for key, column in rule.step_info().items():
            value = column[0]
            info[key] = value.copy() if isinstance(value, np.ndarray) else value.item()
        info["env_observation"] = obs
        return rule.observation(self._obs)[0], total, bool(terminated), bool(truncated), info


class ResidualPolicy:
    """A trained residual agent plus its base as one SB3-shaped 1 kHz policy on the bare env (:class:`ResidualRule`).

    ``predict`` is called once per env step (like the classical controllers): the base
    runs every call, on that call's observation; every ``action_repeat`` calls of an
    episode the agent sees the :class:`~agents.observation.AgentObservation` (with the
    base command of the previous call, zeros at an episode's first call) and picks a new
    residual, held in between.  It returns the requested ``base + scale * a`` unclipped, as
    the classical controllers do: the env's amplifier clips it to the rail and reports
    ``info["saturated"]``, so the executed voltages are those :class:`ResidualWrapper`
    would execute and ``run_episode(env, ResidualPolicy(...))`` reproduces a wrapped
    rollout step for step, with the saturation a bare controller's run would show.

    On a batched env (``num_envs`` N, taken from the env) ``predict`` takes the N
    observations (N, 67) (with N = 1 also one observation (67,), answered in the same
    shape) with ``episode_start`` (N,) and keeps every row's episode apart
    (its own agent-step phase, held residual and base state); the agent sees the rows whose
    agent step begins, as one batch.

    :param env: the bare env in any form (or its ``EnvConfig``) the policy runs on.
    :param agent: an object with SB3's ``predict`` (an SB3 model); ``None`` gives the zero residual.
    :param base: as for :class:`ResidualWrapper`.
    :param scale: as for :class:`ResidualWrapper`.
    :param action_repeat: as for :class:`ResidualWrapper`.
    :param base_kwargs: as for :class:`ResidualWrapper`.
    :param deterministic: ask the agent for its deterministic action (default).
    :param num_envs: rows per call; default the env's ``num_envs`` (1 for a single env).
    """

    def __init__(
        self,
        env: Any,
        agent: "Policy | None",
        base: "str | Policy | None" = "fs",
        scale: Any = None,
        action_repeat: int = DEFAULT_ACTION_REPEAT,
        base_kwargs: dict[str, Any] | None = None,
        deterministic: bool = True,
        num_envs: int | None = None,
    ) -> None:
        self.agent = agent
        n = integer(getattr(env, "num_envs", 1) if num_envs is None else num_envs, "num_envs", minimum=1)
        self.num_envs = n
        self.rule = ResidualRule(env, base, scale, action_repeat, n, base_kwargs)
        self.deterministic = bool(deterministic)
        self.observation_space = observation_space()
        self.action_space = action_space(self.rule.config.motor.v_max)
        self._count = np.zeros(n, dtype=np.int64)
        self.reset()

    base = property(lambda self: self.rule.base)
    action_repeat = property(lambda self: self.rule.action_repeat)

    def reset(self) -> None:
        """Forget the episodes: the next call starts new ones."""
        self.rule.begin()
        self._count[:] = 0

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool | None = None
    ) -> tuple[np.ndarray, Any]:
        """The 1 kHz voltages for ``observation``; ``deterministic`` (``None``: the constructor's) asks the agent for
        its deterministic action."""
        deterministic = self.deterministic if deterministic is None else bool(deterministic)
        obs = np.asarray(observation)
        n = self.num_envs
        single = obs.shape == (67,)
        if obs.shape != (n, 67) and not (single and n == 1):
            what = "one observation (67,) or (1, 67)" if n == 1 else f"{n} observations (one per env), shape ({n}, 67)"
            raise ValueError(f"ResidualPolicy takes {what}, got shape {obs.shape}")
        batch = obs.reshape(n, 67)
        if episode_start is None:
            starts = batch[:, 0] == 0.0  # (the time entry: 0 at a reset)
        else:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            if starts.size == 1 and n > 1:
                starts = np.repeat(starts, n)
            if starts.shape != (n,):
                raise ValueError(f"episode_start must have one entry per env ({n}), got shape {np.shape(episode_start)}")
        rule = self.rule
        if starts.any():
            if starts.all():
                self.reset()
            else:
                rule.begin(starts)
                self._count[starts] = 0
        deciding = self._count % rule.action_repeat == 0
        if deciding.any():
            if self.agent is None:
                raw = np.zeros((n, 6))
            else:
                seen = rule.observation(batch)
                raw, _ = self.agent.predict(seen[0] if n == 1 else seen, deterministic=deterministic)
            rule.decide(np.asarray(raw).reshape(n, 6), None if deciding.all() else deciding)
        self._count += 1
        command = rule.command(batch, clip=False)
        return (command[0] if single else command), state
