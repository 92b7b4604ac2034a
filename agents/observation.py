"""The residual agent's observation: a scaled float32 vector built from the env's observation.

The env's raw 67-vector mixes metres, radians, newtons and amperes, absolute poses
that barely change over the task and signals that span four orders of magnitude.
A small MLP learns much better from errors and rates divided by their typical
magnitude on this task (so most entries live in about ``[-1, 1]``), plus the base
controller's own command and the task's phase.  Every block is divided by the scale
in :data:`AGENT_OBSERVATION_SCALES` and the result is clipped to
``[-OBSERVATION_CLIP, OBSERVATION_CLIP]``.

``base_voltage`` is the command the base sent with the voltages that led to this
observation (so the base runs once per env step, on the observation its command is
for, and a batch of envs needs one base call per step); the agent sees the base's
reaction to its residual one step late, as it sees everything else.

| Block | Size | Signal | Scale |
|---|---|---|---|
| ``position_error`` | 3 | ``p_t - p`` (target impedance minus end effector) | 0.01 m |
| ``orientation_error`` | 3 | ``wrap(phi_t - phi)`` | 0.01 rad |
| ``position_error_rate`` | 3 | ``p_t' - p'`` | 0.1 m/s |
| ``orientation_error_rate`` | 3 | ``phi_t' - phi'`` | 1 rad/s |
| ``velocity`` | 3 | end-effector velocity ``p'`` | 1 m/s |
| ``joint_velocity`` | 6 | ``q'`` | 5 rad/s |
| ``force`` | 1 | measured contact force ``f`` | 50 N |
| ``current`` | 6 | measured armature currents | 10 A |
| ``base_voltage`` | 6 | the base controller's command applied at the last env step (0 after a reset and without a base) | ``v_max`` |
| ``previous_action`` | 6 | the agent's previous action (0 after a reset) | 1 |
| ``phase`` | 2 | ``sin, cos`` of ``2 pi t / T`` (``T`` the circle's period) | 1 |
"""

from __future__ import annotations

import math

from typing import Any

import numpy as np
from gymnasium import spaces

from puma_impedance_env import config_of
from puma_impedance_env.core import OBS_INDEX, layout_index
from puma_impedance_env.kinematics import wrap_angles

__all__ = ["AgentObservation", "AGENT_OBSERVATION_LAYOUT", "AGENT_OBSERVATION_SIZE", "AGENT_OBSERVATION_SCALES", "OBSERVATION_CLIP"]

#: block name -> size, in order.
AGENT_OBSERVATION_LAYOUT: tuple[tuple[str, int], ...] = (
    ("position_error", 3),
    ("orientation_error", 3),
    ("position_error_rate", 3),
    ("orientation_error_rate", 3),
    ("velocity", 3),
    ("joint_velocity", 6),
    ("force", 1),
    ("current", 6),
    ("base_voltage", 6),
    ("previous_action", 6),
    ("phase", 2),
)

#: entries of the agent's observation
AGENT_OBSERVATION_SIZE: int = sum(size for _, size in AGENT_OBSERVATION_LAYOUT)

#: block name -> the typical magnitude each block is divided by (SI units; ``base_voltage`` uses ``v_max``).
AGENT_OBSERVATION_SCALES: dict[str, float] = {
    "position_error": 0.01,
    "orientation_error": 0.01,
    "position_error_rate": 0.1,
    "orientation_error_rate": 1.0,
    "velocity": 1.0,
    "joint_velocity": 5.0,
    "force": 50.0,
    "current": 10.0,
    "previous_action": 1.0,
    "phase": 1.0,
}

#: bound of every entry after scaling.
OBSERVATION_CLIP = 10.0


class AgentObservation:
    """Builds the agent's observation (see the module docstring) from the env's observation.

    :param env: the env in any form, or its ``EnvConfig``: ``v_max`` and the task's period.
    """

    def __init__(self, env: Any) -> None:
        config = config_of(env)
        self.env_index: dict[str, slice] = dict(OBS_INDEX)
        self.v_max = float(config.motor.v_max)
        self.angular_frequency = 2.0 * math.pi / float(config.trajectory.period)
        self.index: dict[str, slice] = layout_index(AGENT_OBSERVATION_LAYOUT)
        self.size = AGENT_OBSERVATION_SIZE
        self.space = spaces.Box(-OBSERVATION_CLIP, OBSERVATION_CLIP, shape=(self.size,), dtype=np.float32)
        scales = dict(AGENT_OBSERVATION_SCALES, base_voltage=self.v_max)
        self._inverse_scale = np.concatenate(
            [np.full(size, 1.0 / scales[name]) for name, size in AGENT_OBSERVATION_LAYOUT]
        )

    def build(self, observation: np.ndarray, base_voltage: np.ndarray, previous_action: np.ndarray) -> np.ndarray:
        """The agent's observation, float32 ``(size,)`` (:meth:`build_batch` of one row: the same numbers).

        :param observation: the env's observation (67,).
        :param base_voltage: the base's command applied at the last env step (6,) volts (zeros after
            a reset and without a base).
        :param previous_action: the agent's previous action (6,) in ``[-1, 1]``.
        """
        return self.build_batch(
            np.asarray(observation)[None], np.asarray(base_voltage)[None], np.asarray(previous_action)[None]
        )[0]

    def build_batch(self, observation: np.ndarray, base_voltage: np.ndarray, previous_action: np.ndarray) -> np.ndarray:
        """The agent's observations of a batch of envs, float32 ``(B, size)``.

        :param observation: the envs' observations (B, 67).
        :param base_voltage: the base's commands applied at their last env step (B, 6) volts.
        :param previous_action: the agent's previous actions (B, 6) in ``[-1, 1]``.
        """
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim != 2:
            raise ValueError(f"build_batch takes observations of shape (B, 67), got {obs.shape}")
        batch = obs.shape[0]
        i = self.env_index
        x, dx, x_t, dx_t = obs[:, i["x"]], obs[:, i["dx"]], obs[:, i["x_t"]], obs[:, i["dx_t"]]
        error = x_t - x
        error[:, 3:] = wrap_angles(error[:, 3:])
        phase = self.angular_frequency * obs[:, i["time"].start]
        force = i["f_ext"].start
        raw = np.concatenate(
            [
                error,
                dx_t - dx,
                dx[:, :3],
                obs[:, i["dq"]],
                obs[:, force : force + 1],
                obs[:, i["current"]],
                np.broadcast_to(np.asarray(base_voltage, dtype=np.float64), (batch, 6)),
                np.broadcast_to(np.asarray(previous_action, dtype=np.float64), (batch, 6)),
                np.sin(phase)[:, None],
                np.cos(phase)[:, None],
            ],
            axis=1,
        )
        scaled = raw * self._inverse_scale
        return np.clip(scaled, -OBSERVATION_CLIP, OBSERVATION_CLIP).astype(np.float32)
