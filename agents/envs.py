"""Env construction for training and evaluation: conditions, residual envs and held-out seeds.

Seeds: training env ``i`` of a run with seed ``S`` is seeded ``S + i`` (SB3's
``make_vec_env``); the ``EvalCallback`` during training uses the fixed seeds
``EVAL_CALLBACK_SEED + j``; the final evaluation (``evaluate``, ``compare``) resets
episode ``j`` with ``HELD_OUT_SEED + S + j``.  The three ranges never meet for
``S < 100_000``, so evaluation plants (under randomization) are held out.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym

from puma_impedance_env.registration import ENV_ID

__all__ = [
    "CONDITIONS",
    "EVAL_CALLBACK_SEED",
    "HELD_OUT_SEED",
    "condition_kwargs",
    "make_env",
    "make_residual_env",
    "SeedCycle",
]

#: evaluation conditions: nominal plant, or domain randomization with sensor noise.
CONDITIONS: tuple[str, ...] = ("nominal", "randomized")
EVAL_CALLBACK_SEED = 900_000
HELD_OUT_SEED = 1_000_000


def condition_kwargs(condition: str) -> dict[str, Any]:
    """``gym.make`` keyword arguments of a condition (``"nominal"`` or ``"randomized"``)."""
    if condition == "nominal":
        return {}
    if condition == "randomized":
        return {"randomization": True, "sensor_noise": True}
    raise ValueError(f"condition must be one of {CONDITIONS}, got {condition!r}")


def make_env(env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """``gym.make("PumaImpedance-v0", **env_kwargs)`` (with its 4000-step time limit)."""
    return gym.make(ENV_ID, **(env_kwargs or {}))


def make_residual_env(wrapper_kwargs: dict[str, Any], env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """A :class:`~agents.residual.ResidualWrapper` around a fresh env (picklable as a ``functools.partial``).

    :param wrapper_kwargs: keyword arguments of the wrapper (``base``, ``scale``, ``action_repeat``, ``base_kwargs``).
    :param env_kwargs: keyword arguments of ``gym.make``.
    """
    from .residual import ResidualWrapper

    return ResidualWrapper(make_env(env_kwargs), **wrapper_kwargs)


class SeedCycle(gym.Wrapper):
    """Resets without an explicit seed take the next seed of a fixed list, cyclically.

    An evaluation of ``len(seeds)`` consecutive episodes then always covers the same
    held-out set, whatever the offset at which it starts.

    :param env: the env.
    :param seeds: the seeds to cycle through (non-empty).
    """

    def __init__(self, env: gym.Env, seeds: Sequence[int]) -> None:
        super().__init__(env)
        if len(seeds) == 0:
            raise ValueError("SeedCycle needs at least one seed")
        self.seeds = [int(s) for s in seeds]
        self._next = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if seed is None:
            seed = self.seeds[self._next % len(self.seeds)]
            self._next += 1
        return self.env.reset(seed=seed, options=options)
