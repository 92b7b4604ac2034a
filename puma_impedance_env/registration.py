"""Gymnasium registration of ``PumaImpedance-v0`` (``max_episode_steps=4000``: 4 s at 1 ms)."""

from puma_impedance_hook import ENV_ID, REGISTRATION, register_envs

__all__ = ["ENV_ID", "REGISTRATION", "register_envs"]
