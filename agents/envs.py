"""Env construction for training and evaluation: conditions, residual envs and held-out seeds.

Seeds: training env ``i`` of a run with seed ``S`` is seeded ``S + i`` (SB3's
``make_vec_env``); the ``EvalCallback`` during training uses the fixed seeds
``EVAL_CALLBACK_SEED + j``; the final evaluation (``evaluate``, ``compare``) resets
episode ``j`` with ``HELD_OUT_SEED + S + j``.  The three ranges never meet for
``S <= MAX_TRAINING_SEED`` (99,999; ``train`` refuses more) and at most
``MAX_EVAL_CALLBACK_EPISODES`` (100,000) episodes per EvalCallback evaluation, so evaluation plants (under
randomization) are held out.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym

from puma_impedance_env.registration import ENV_ID

__all__ = [
    "CONDITIONS",
    "CONDITION_SPECS",
    "TRAINING_CONDITIONS",
    "HELD_OUT_CONDITIONS",
    "STOCHASTIC_CONDITIONS",
    "EVAL_CALLBACK_SEED",
    "HELD_OUT_SEED",
    "MAX_EVAL_CALLBACK_EPISODES",
    "MAX_TRAINING_SEED",
    "condition_kwargs",
    "make_env",
    "make_residual_env",
    "SeedCycle",
]

#: condition name -> (``gym.make`` keyword arguments, what it is).  ``nominal`` and ``randomized`` are the
#: training conditions; the others are held out: no policy ever trains on them.
CONDITION_SPECS: dict[str, tuple[dict[str, Any], str]] = {
    "nominal": ({}, "the nominal plant and wall (5 kN/m at 0.55 m), no sensor noise"),
    "randomized": (
        {"randomization": True, "sensor_noise": True},
        "domain randomization (motor R, L, Km = Kb x0.7-1.3, link masses x0.8-1.2, wall 2-20 kN/m at 0.55 +- 0.02 m) "
        "with sensor noise",
    ),
    "stiff_wall": ({"wall_stiffness": 2.0e4, "wall_position": 0.53}, "held out: a stiff, close wall, 20 kN/m at 0.53 m"),
    "soft_wall": ({"wall_stiffness": 2.0e3, "wall_position": 0.56}, "held out: a soft, far wall, 2 kN/m at 0.56 m"),
    "beyond_ranges": (
        {
            "randomization": {
                "resistance": (1.4, 1.4),
                "motor_constant": (1.4, 1.4),
                "link_mass": (1.3, 1.3),
                "inductance": None,
                "wall_stiffness": None,
                "wall_position": None,
            }
        },
        "held out: a plant beyond the training ranges, R and Km = Kb x1.4, link masses x1.3 (nominal wall, no noise)",
    ),
}
#: evaluation conditions, in table order.
CONDITIONS: tuple[str, ...] = tuple(CONDITION_SPECS)
#: the conditions a policy may train on (``--randomize`` picks the second).
TRAINING_CONDITIONS: tuple[str, ...] = ("nominal", "randomized")
#: the conditions never seen in training.
HELD_OUT_CONDITIONS: tuple[str, ...] = tuple(c for c in CONDITIONS if c not in TRAINING_CONDITIONS)
#: the conditions whose episodes differ from seed to seed (the others are deterministic: one episode tells all).
STOCHASTIC_CONDITIONS: tuple[str, ...] = ("randomized",)
EVAL_CALLBACK_SEED = 900_000
HELD_OUT_SEED = 1_000_000
#: the largest training seed: below it the training, EvalCallback and held-out seed ranges never meet
MAX_TRAINING_SEED = 99_999
#: the most EvalCallback episodes per evaluation: their seeds stay below the held-out ones
MAX_EVAL_CALLBACK_EPISODES = HELD_OUT_SEED - EVAL_CALLBACK_SEED


def condition_kwargs(condition: str) -> dict[str, Any]:
    """``gym.make`` keyword arguments of a condition (one of :data:`CONDITIONS`)."""
    if condition not in CONDITION_SPECS:
        raise ValueError(f"condition must be one of {', '.join(CONDITIONS)}, got {condition!r}")
    kwargs, _ = CONDITION_SPECS[condition]
    return {k: (dict(v) if isinstance(v, dict) else v) for k, v in kwargs.items()}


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
