"""Base class of the classical controllers: a Stable-Baselines3-shaped policy over the env's observation."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from puma_impedance_env.arm import wrap_angles
from puma_impedance_env.env import OBS_INDEX, OBS_SIZE

__all__ = ["ImpedancePolicy", "wrap_angles"]

_TIME = OBS_INDEX["time"].start
_TRUE = np.ones(1, dtype=bool)
_FALSE = np.zeros(1, dtype=bool)


class ImpedancePolicy:
    """A controller with the call shape of an SB3 model.

    ``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``
    advances the controller by one control period: call it once per env step.  It
    accepts one observation (67,) or a batch (B, 67) and returns float32 voltages of
    the same leading shape.  Internal states (integrated models, adapted weights) are
    per batch row; a row restarts when ``episode_start`` is true for it, or, when
    ``episode_start`` is not given, when the observed time is 0 (an env reset).

    Subclasses implement :meth:`_reset_rows` and :meth:`_act`.

    :param env: the env (or a wrapper of it) whose nominal parameters the controller takes.
    """

    def __init__(self, env: gym.Env) -> None:
        unwrapped = env.unwrapped
        self.obs_index: dict[str, slice] = dict(unwrapped.obs_index)
        self.dt = float(unwrapped.dt)
        self.observation_space = env.observation_space
        self.action_space = env.action_space
        self.batch = 0

    # --- SB3-shaped API --------------------------------------------------------------
    def reset(self) -> None:
        """Forget every internal state; the next call starts new episodes."""
        self.batch = 0

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        if single:
            obs = obs[None, :]
        if obs.ndim != 2 or obs.shape[1] != OBS_SIZE:
            raise ValueError(f"observation must have shape ({OBS_SIZE},) or (B, {OBS_SIZE}), got {np.shape(observation)}")
        flat = obs.ravel()
        if not math.isfinite(float(flat @ flat)) and not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or inf")
        batch = obs.shape[0]
        if batch != self.batch:
            self._allocate(batch)
            self.batch = batch
            starts = np.ones(batch, dtype=bool)
        elif episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(batch)
        elif batch == 1:
            starts = _TRUE if obs[0, _TIME] == 0.0 else _FALSE
        else:
            starts = obs[:, _TIME] == 0.0
        if starts.any():
            self._reset_rows(obs, starts)
        action = self._act(obs)
        action = action.astype(np.float32)
        return (action[0] if single else action), state

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """``predict(observation)[0]``."""
        return self.predict(observation)[0]

    # --- to implement ----------------------------------------------------------------
    def _allocate(self, batch: int) -> None:
        raise NotImplementedError

    def _reset_rows(self, obs: np.ndarray, rows: np.ndarray) -> None:
        raise NotImplementedError

    def _act(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    # --- helpers ---------------------------------------------------------------------
    def signal(self, obs: np.ndarray, name: str) -> np.ndarray:
        """The named block of a batch of observations, (B, size)."""
        return obs[:, self.obs_index[name]]
