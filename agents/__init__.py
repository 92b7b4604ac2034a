"""Residual reinforcement learning on top of the classical controllers (Stable-Baselines3).

* :class:`ResidualRule` -- the residual rule itself (N envs), of which the three below are faces;
* :class:`ResidualWrapper` -- the agent's env: ``base(s) + scale * a`` at 1 kHz, agent at 1 kHz / ``action_repeat``;
* :class:`ResidualVecEnv` -- N of those envs as one SB3 ``VecEnv`` over the batched env (one base call per step);
* :class:`ResidualPolicy` -- a trained agent plus its base as one 1 kHz SB3-shaped policy;
* :class:`AgentObservation` -- the agent's scaled observation;
* :mod:`agents.policies` -- SB3 policies with a zero-initialized output layer;
* :mod:`agents.training`, :mod:`agents.evaluation`, :mod:`agents.compare` -- the ``train``,
  ``evaluate`` and ``compare`` commands; :mod:`agents.bench` -- ``bench``;
* :mod:`agents.cli` -- the ``puma-impedance`` command line (every command's parser).

Attributes load lazily, so importing ``agents`` (e.g. for the command line) stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "ResidualRule",
    "ResidualWrapper",
    "ResidualState",
    "ResidualVecEnv",
    "ResidualPolicy",
    "ResidualAction",
    "AgentObservation",
    "make_base",
]

_LAZY = {
    "ResidualRule": "agents.residual",
    "ResidualWrapper": "agents.residual",
    "ResidualState": "agents.residual",
    "ResidualVecEnv": "agents.residual_vec",
    "ResidualPolicy": "agents.residual",
    "ResidualAction": "agents.residual",
    "make_base": "agents.residual",
    "AgentObservation": "agents.observation",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
