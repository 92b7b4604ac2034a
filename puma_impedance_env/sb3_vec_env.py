"""``PumaImpedance-v0`` as a Stable-Baselines3 ``VecEnv`` on top of the batched vector env.

    from stable_baselines3 import PPO
    from puma_impedance_env.sb3_vec_env import PumaSB3VecEnv

    model = PPO("MlpPolicy", PumaSB3VecEnv(64, seed=0), n_steps=64).learn(100_000)

SB3 trains on it directly: it steps all N sub-envs in one call of
:class:`~puma_impedance_env.vector_env.PumaImpedanceVectorEnv` (``SAME_STEP`` autoreset)
and presents the results as :class:`~stable_baselines3.common.vec_env.DummyVecEnv` over
``gym.make("PumaImpedance-v0")`` would: ``done = terminated or truncated``, the
terminal observation in ``infos[i]["terminal_observation"]``,
``infos[i]["TimeLimit.truncated"]``, the reset info of a new episode in
``reset_infos[i]``, float32 rewards, and seeds ``seed + i``.

:class:`BatchedVecEnvBase` holds what such adaptors share (attributes, methods,
rendering); :class:`agents.residual_vec.ResidualVecEnv` is the other one (the residual
agents' interface).
"""

from __future__ import annotations

from typing import Any, Iterable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from .validation import integer
from .vector_env import PumaImpedanceVectorEnv, info_row_dicts

__all__ = ["BatchedVecEnvBase", "PumaSB3VecEnv"]


class BatchedVecEnvBase(VecEnv):
    """What the SB3 ``VecEnv`` s over one :class:`~puma_impedance_env.vector_env.PumaImpedanceVectorEnv` share.

    Subclasses set ``self.venv`` (the batched env) before calling ``VecEnv.__init__``
    and implement ``reset``, ``step_async`` and ``step_wait``; this class answers the
    attribute, method, wrapper and rendering queries for the sub-envs.
    """

    venv: PumaImpedanceVectorEnv
    #: methods of the batched env that :meth:`env_method` refuses (they would bypass the adaptor)
    _PRIVATE_METHODS = ("reset", "step", "close")

    def close(self) -> None:
        self.venv.close()

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        """Seeds of the next reset: ``seed + i`` for sub-env ``i`` (an integer >= 0), or ``None`` (random)."""
        return super().seed(None if seed is None else integer(seed, "seed", minimum=0))

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.venv.render() or ())

    def get_attr(self, attr_name: str, indices: int | Iterable[int] | None = None) -> list[Any]:
        """Attribute of the sub-envs (see :meth:`PumaImpedanceVectorEnv.get_attr`); the spaces are the sub-envs'."""
        idx = list(self._get_indices(indices))
        if attr_name in ("observation_space", "action_space"):
            return [getattr(self, attr_name) for _ in idx]
        values = self.venv.get_attr(attr_name)
        return [values[i] for i in idx]

    def set_attr(self, attr_name: str, value: Any, indices: int | Iterable[int] | None = None) -> None:
        """Set a shared attribute of all sub-envs (the batch shares its parameters).

        :raises ValueError: if ``indices`` selects only some sub-envs.
        """
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"{type(self).__name__}.set_attr: the sub-envs share their parameters; set them for all")
        self.venv.set_attr(attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: int | Iterable[int] | None = None, **method_kwargs: Any
    ) -> list[Any]:
        """``render`` (one frame per sub-env), ``get_wrapper_attr`` (as :meth:`get_attr`), or a method of the batch.

        ``get_state`` and ``set_state`` act per sub-env, as on a ``DummyVecEnv`` of single envs
        (each sub-env's ``EnvState``; ``set_state(state)`` sets every indexed sub-env from it).
        Other names call the vector env's method once (for all sub-envs) and repeat its
        result; ``reset``, ``step`` and ``close`` are refused (use the ``VecEnv``'s own).
        """
        idx = list(self._get_indices(indices))
        if method_name in ("get_state", "render"):  # per sub-env (PumaImpedanceVectorEnv.call)
            values = self.venv.call(method_name, *method_args, **method_kwargs)
            return [values[i] for i in idx]
        if method_name == "set_state":
            for i in idx:
                self.venv.set_state(*method_args, index=i, **method_kwargs)
            return [None for _ in idx]
        if method_name == "get_wrapper_attr":
            return self.get_attr(*method_args, indices=idx)
        method = getattr(self.venv, method_name, None)
        if not callable(method) or method_name.startswith("_") or method_name in self._PRIVATE_METHODS:
            raise AttributeError(f"{type(self).__name__} has no sub-env method {method_name!r}")
        result = method(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: int | Iterable[int] | None = None
    ) -> list[bool]:
        """No gym wrappers; the built-in truncation counts as :class:`~gymnasium.wrappers.TimeLimit`."""
        wrapped = issubclass(wrapper_class, gym.wrappers.TimeLimit) and self.venv.max_episode_steps is not None
        return [wrapped for _ in self._get_indices(indices)]


class PumaSB3VecEnv(BatchedVecEnvBase):
    """N sub-envs of ``PumaImpedance-v0`` behind Stable-Baselines3's ``VecEnv`` interface.

    :param num_envs: number of sub-envs ``N``.
    :param seed: seed of the first reset (sub-env ``i`` gets ``seed + i``); ``None``: random.
    :param max_episode_steps: truncation (steps), 4000 like the registered env; ``None`` for none.
    :param info_keys: the info keys copied into the per-env ``infos`` dicts (``None``:
        all, as the single env reports them; ``()`` keeps only the SB3 keys, which
        saves about a microsecond per env-step at large N).
    :param env_kwargs: arguments of :class:`~puma_impedance_env.vector_env.PumaImpedanceVectorEnv`
        (those of the single env and ``num_threads``).
    """

    def __init__(
        self,
        num_envs: int,
        seed: int | None = None,
        *,
        max_episode_steps: int | None = 4000,
        info_keys: Sequence[str] | None = None,
        **env_kwargs: Any,
    ) -> None:
        if "autoreset_mode" in env_kwargs:
            raise ValueError("PumaSB3VecEnv resets ended sub-envs itself (SB3 semantics); do not pass autoreset_mode")
        self.venv = PumaImpedanceVectorEnv(
            num_envs, max_episode_steps=max_episode_steps, autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs
        )
        self.info_keys = None if info_keys is None else tuple(info_keys)
        self._actions: np.ndarray | None = None
        super().__init__(self.venv.num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self.metadata["render_fps"] = self.venv.metadata["render_fps"]  # (VecVideoRecorder: one frame per step)
        if seed is not None:
            self.seed(seed)

    # --- VecEnv API -------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, info = self.venv.reset(seed=seeds)
        self.reset_infos = info_row_dicts(info, self.num_envs, self.info_keys)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        actions, self._actions = self._actions, None
        obs, reward, terminated, truncated, info = self.venv.step(actions)
        dones = terminated | truncated
        final_info = info.pop("final_info", None)
        final_obs = info.pop("final_obs", None)
        info.pop("_final_info", None)
        info.pop("_final_obs", None)
        infos = info_row_dicts(info, self.num_envs, self.info_keys)
        if final_info is not None:
            finals = info_row_dicts(final_info, self.num_envs, self.info_keys)
            for i in np.flatnonzero(dones).tolist():
                self.reset_infos[i] = infos[i]
                infos[i] = finals[i]
                infos[i]["terminal_observation"] = final_obs[i]
        for row, late in zip(infos, (truncated & ~terminated).tolist()):
            row["TimeLimit.truncated"] = late
        return obs, reward.astype(np.float32), dones, infos
