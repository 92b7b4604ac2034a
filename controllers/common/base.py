"""Base class of the classical controllers: a Stable-Baselines3-shaped policy over the env's observation."""

from __future__ import annotations

import copy
import math
from typing import Any

import gymnasium as gym
import numpy as np

from puma_impedance_env import EnvConfig, config_of
from puma_impedance_env.config import canonical
from puma_impedance_env.core import OBS_INDEX, OBS_SIZE, action_space, observation_space
from puma_impedance_env.evaluation import Policy
from puma_impedance_env.validation import integer

__all__ = ["ImpedancePolicy", "Policy", "MAX_GAIN"]

#: the largest gain a controller takes (1e8 times the paper's Kp = 8000): beyond it the law's
#: products (gains squared in the Lyapunov solution (34), say) leave the float range
MAX_GAIN = 1e12

#: the keys of a controller's state besides its arrays
_STATE_META = ("controller", "parameters", "batch")
_TIME = OBS_INDEX["time"].start
_SINGLE_SHAPE = (OBS_SIZE,)
_TRUE = np.ones(1, dtype=bool)
_FALSE = np.zeros(1, dtype=bool)


def _rebuild(cls: type, config: EnvConfig, parameters: dict[str, Any], state: dict[str, Any]) -> "ImpedancePolicy":
    """Unpickle/copy a controller: build it from its env's config and parameters, then restore its state."""
    policy = cls(config, **parameters)
    policy.set_state(state)
    return policy


class ImpedancePolicy:
    """A controller with the call shape of an SB3 model (:class:`~puma_impedance_env.evaluation.Policy`).

    ``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``
    advances the controller by one control period: call it once per env step.  It
    accepts one observation (67,) or a batch (B, 67) and returns float32 voltages of
    the same leading shape.  Internal states (integrated models, adapted weights) are
    per batch row; a row restarts when ``episode_start`` is true for it, or, when
    ``episode_start`` is not given, when the observed time is 0 (an env reset).

    The controller is built from what it needs of the env, its nominal parameters
    (:func:`puma_impedance_env.config_of`): from a single env (wrapped or not), a
    Gymnasium vector env, an SB3 ``VecEnv`` or an ``EnvConfig``; a wrapper that changes
    the observations or actions is refused at construction, naming it.  Its state is
    explicit (:meth:`get_state`, :meth:`set_state`); copies and pickles carry it.

    Subclasses record their constructor arguments in ``self.parameters`` and implement
    :meth:`_allocate`, :meth:`_reset_rows`, :meth:`_act` (a batch), optionally
    :meth:`_act_one` (one observation: the scalar fast path, which must equal the batched
    path to rounding; ``tests/test_controllers.py`` holds them equal), and the state of
    their rows (:meth:`_state_arrays`, :meth:`_set_state_arrays`); their constructor allocates one row
    (``self._allocate(1)``), so that a fresh controller can check a state (:meth:`check_state`) and take it.

    :param env: the env in any form (or its ``EnvConfig``): nominal parameters.
    """

    def __init__(self, env: gym.Env | Any) -> None:
        self.config: EnvConfig = config_of(env)
        """The env's parameters the controller takes its nominal values from."""
        self.obs_index: dict[str, slice] = dict(OBS_INDEX)
        self.dt = float(self.config.dt)
        self.observation_space = observation_space()
        self.action_space = action_space(self.config.motor.v_max)
        self.parameters: dict[str, Any] = {}
        """The constructor's keyword arguments (besides the env)."""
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
        return self.command(observation, episode_start).astype(np.float32), state

    def command(self, observation: np.ndarray, episode_start: np.ndarray | None = None) -> np.ndarray:
        """The voltages (V) of one control period in float64, of the observation's leading shape.

        What :meth:`predict` returns before its float32 cast (and advances the same state).
        One observation (67,), or a batch of one, runs the scalar path (:meth:`_act_one`),
        a batch of B > 1 the batched path (:meth:`_act`); both update the same per-row
        state arrays.
        """
        if type(observation) is np.ndarray and observation.dtype == np.float64:
            obs = observation
        else:
            obs = np.asarray(observation, dtype=np.float64)
        if obs.shape == _SINGLE_SHAPE:
            single = True
            batch = 1
        elif obs.ndim == 2 and obs.shape[1] == OBS_SIZE:
            single = False
            batch = obs.shape[0]
        else:
            raise ValueError(f"observation must have shape ({OBS_SIZE},) or (B, {OBS_SIZE}), got {np.shape(observation)}")
        if batch == 0:  # an empty batch: no voltages, and the state of the last batch stays as it is
            return np.zeros((0, 6))
        flat = obs.reshape(-1)
        # (a dot product is the cheapest check of one row; a batch avoids BLAS threads)
        if not (math.isfinite(float(flat @ flat)) if batch == 1 else np.isfinite(flat).all()):
            if not np.all(np.isfinite(obs)):
                raise ValueError("observation contains NaN or inf")
        if batch != self.batch:
            self._allocate(batch)
            self.batch = batch
            starts = None
        elif episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(batch)
        elif batch == 1:
            starts = _TRUE if flat[_TIME] == 0.0 else _FALSE
        else:
            starts = obs[:, _TIME] == 0.0
        if batch == 1:
            row = flat[:OBS_SIZE]
            if starts is None or starts[0]:
                self._reset_rows(row[None, :], _TRUE)
            action = self._act_one(row)
            return action if single else action[None, :]
        if starts is None:
            starts = np.ones(batch, dtype=bool)
        if starts.any():
            self._reset_rows(obs, starts)
        return self._act(obs)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """``predict(observation)[0]``."""
        return self.predict(observation)[0]

    # --- explicit state --------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """The controller's state: its kind and arguments, the batch size and every row's integrated models and
        weights (copies)."""
        return {
            "controller": type(self).__name__,
            "parameters": copy.deepcopy(self.parameters),
            "batch": self.batch,
            **{k: np.array(v, copy=True) for k, v in self._state_arrays().items()},
        }

    def check_state(self, state: Any) -> int:
        """Refuse a state that :meth:`set_state` cannot continue from exactly (changing nothing); its batch size.

        :raises ValueError: for a state of another kind of controller, of one built with other arguments, or of
            another layout (keys, shapes).
        """
        name = type(self).__name__
        if not isinstance(state, dict) or state.get("controller") != name:
            theirs = state.get("controller") if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"set_state takes the state of a {name} (from get_state()), got {theirs!r}")
        if canonical(state.get("parameters")) != canonical(self.parameters):
            theirs = state.get("parameters") if isinstance(state.get("parameters"), dict) else {}
            differ = sorted(k for k in {*self.parameters, *theirs} if canonical(theirs.get(k)) != canonical(self.parameters.get(k)))
            raise ValueError(f"set_state: the state comes from a {name} built with other arguments ({', '.join(differ)})")
        batch = integer(state.get("batch"), "set_state: the state's batch", minimum=0)
        if batch:  # (every state array has one row per batch row)
            expected = {k: (batch, *np.shape(v)[1:]) for k, v in self._state_arrays().items()}
            arrays = {k: v for k, v in state.items() if k not in _STATE_META}
            if set(arrays) != set(expected) or any(np.shape(arrays[k]) != shape for k, shape in expected.items()):
                raise ValueError(
                    f"set_state: the state's arrays ({ {k: np.shape(v) for k, v in arrays.items()} }) are not those of a "
                    f"{name} of batch {batch} ({expected})"
                )
        return batch

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`get_state` (of this controller or of one built with the same arguments).

        :raises ValueError: see :meth:`check_state` (the controller is then left as it was).
        """
        batch = self.check_state(state)
        if batch:
            self._allocate(batch)
            self._set_state_arrays({k: np.array(v, dtype=np.float64, copy=True) for k, v in state.items() if k not in _STATE_META})
        self.batch = batch

    def __reduce__(self) -> tuple[Any, ...]:
        """Copies and pickles rebuild the controller from its env's config and continue from its state."""
        return (_rebuild, (type(self), self.config, copy.copy(self.parameters), self.get_state()))

    # --- to implement ----------------------------------------------------------------
    def _allocate(self, batch: int) -> None:
        raise NotImplementedError

    def _reset_rows(self, obs: np.ndarray, rows: np.ndarray) -> None:
        raise NotImplementedError

    def _act(self, obs: np.ndarray) -> np.ndarray:
        """The voltages (B, 6) for a batch of observations (B, 67), float64; advances every row."""
        raise NotImplementedError

    def _act_one(self, obs: np.ndarray) -> np.ndarray:
        """The voltages (6,) for one observation (67,), float64 (state: row 0); by default the batched path."""
        return self._act(obs[None, :])[0]

    def _state_arrays(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _set_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        raise NotImplementedError

    # --- helpers ---------------------------------------------------------------------
    def signal(self, obs: np.ndarray, name: str) -> np.ndarray:
        """The named block of a batch of observations, (B, size)."""
        return obs[:, self.obs_index[name]]
