"""Stable-Baselines3 policies whose untrained deterministic action is exactly zero.

Residual policy learning starts training at the base controller: the layer that
outputs the action (mean) is zero-initialized, so ``a = 0`` whatever the
observation until the first gradient step (the hidden layers keep their usual
initialization, so gradients reach the zero layer and it learns).

* SAC (:class:`ResidualSACPolicy`): the actor's mean layer is zero, so the
  deterministic action ``tanh(0) = 0``.  The state-dependent log-std layer gets zero
  weights and the bias ``log_std_init`` (default -1: ``std = 0.37`` before the tanh),
  so exploration starts moderate and uniform over the state space; SAC's entropy
  tuning takes it from there.
* TD3 (:class:`ResidualTD3Policy`): the last linear layer before the tanh is zero, and
  the target actor is synchronized with it.
* PPO/A2C (:class:`ResidualActorCriticPolicy`): the action net (the Gaussian's mean)
  is zero; PPO's deterministic action is the mean.  Its state-independent log-std
  starts at the SB3 ``log_std_init`` policy argument (set it in the hyperparameters).

Use them by class, or by dotted name in the RL Zoo hyperparameter files
(``policy: agents.policies.ResidualSACPolicy``).
"""

from __future__ import annotations

from typing import Any

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

__all__ = ["ResidualSACPolicy", "ResidualTD3Policy", "ResidualActorCriticPolicy", "zero_last_linear", "POLICY_CLASSES"]


def zero_last_linear(module: nn.Module, bias: float = 0.0) -> nn.Linear:
    """Zero the weights of the last ``nn.Linear`` in ``module`` and set its bias to ``bias``; returns it."""
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
    if not linears:
        raise ValueError(f"{type(module).__name__} has no nn.Linear layer to zero")
    last = linears[-1]
    with torch.no_grad():
        last.weight.zero_()
        if last.bias is not None:
            last.bias.fill_(bias)
    return last


class ResidualSACPolicy(SACPolicy):
    """SAC policy with a zero mean layer (deterministic action 0) and a constant initial log-std.

    :param log_std_init: initial log standard deviation of the (pre-tanh) Gaussian; with gSDE
        (``use_sde``) it is passed on as SB3's own ``log_std_init`` (the exploration matrix's).
    :param args: :class:`stable_baselines3.sac.policies.SACPolicy` arguments.
    :param kwargs: :class:`stable_baselines3.sac.policies.SACPolicy` arguments.
    """

    def __init__(self, *args: Any, log_std_init: float = -1.0, **kwargs: Any) -> None:
        self.residual_log_std_init = float(log_std_init)
        if kwargs.get("use_sde"):
            kwargs["log_std_init"] = self.residual_log_std_init
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        zero_last_linear(self.actor.mu)
        if isinstance(self.actor.log_std, nn.Module):
            zero_last_linear(self.actor.log_std, bias=self.residual_log_std_init)


class ResidualTD3Policy(TD3Policy):
    """TD3 policy whose actor's output layer is zero (deterministic action ``tanh(0) = 0``), target synchronized.

    :param args: :class:`stable_baselines3.td3.policies.TD3Policy` arguments.
    :param kwargs: :class:`stable_baselines3.td3.policies.TD3Policy` arguments.
    """

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        zero_last_linear(self.actor.mu)
        self.actor_target.load_state_dict(self.actor.state_dict())


class ResidualActorCriticPolicy(ActorCriticPolicy):
    """Actor-critic (PPO, A2C) policy whose action net (the Gaussian's mean) is zero.

    :param args: :class:`stable_baselines3.common.policies.ActorCriticPolicy` arguments.
    :param kwargs: :class:`stable_baselines3.common.policies.ActorCriticPolicy` arguments.
    """

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        zero_last_linear(self.action_net)


#: algorithm name -> its residual policy class.
POLICY_CLASSES: dict[str, type] = {
    "sac": ResidualSACPolicy,
    "td3": ResidualTD3Policy,
    "ppo": ResidualActorCriticPolicy,
}
