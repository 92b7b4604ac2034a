"""The earlier voltage-based impedance law (the paper's eq. (9)), implemented digitally."""

from __future__ import annotations

import math
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

from puma_impedance_env.arm import PUMA560_LINKS, DHLink, dh_links
from puma_impedance_env.core import OBS_INDEX
from puma_impedance_env.kinematics import wrap_angles
from puma_impedance_env.motors import MotorParameters
from puma_impedance_env.validation import real_array

from .common import MAX_GAIN, ImpedancePolicy, TaskSpaceKinematics

_Q, _DQ, _CURRENT = OBS_INDEX["q"], OBS_INDEX["dq"], OBS_INDEX["current"]
_XD, _DXD, _FORCE = OBS_INDEX["x_d"], OBS_INDEX["dx_d"], OBS_INDEX["f_ext"]
_PI = math.pi

__all__ = ["VoltageImpedanceController"]


class VoltageImpedanceController(ImpedancePolicy):
    """``v = R Ia + L Ia' + Kb r^-1 J(q)^-1 (x_d' - B_R^-1 F_ext + B_R^-1 K_R (x_d - x))``, eq. (9).

    The law assumes the amplifier never saturates and the motor constants are known
    exactly (its nominal ``motor``, by default the env's nominal one); ``M_R = 0``.
    ``Ia'`` is the backward difference of the measured current over the control
    period (zero on the first period of an episode), as a digital implementation must
    compute it.  Section 2 of the paper shows the resulting loop has an infinite-gain
    inner loop; on the simulator this shows as rail-to-rail chattering.

    :param env: the env in any form, or its ``EnvConfig`` (nominal motor parameters and control
        period); see :class:`~controllers.common.base.ImpedancePolicy`.
    :param damping: ``B_R`` (N s/m), scalar or (6,), each in [1e-6, 1e12]. Paper: 100.
    :param stiffness: ``K_R`` (N/m), scalar or (6,), each in [0, 1e12]. Paper: 1500.
    :param motor: the controller's nominal motor model (default ``env.unwrapped.motor``).
    :param links: the controller's nominal DH model.
    """

    def __init__(
        self,
        env: gym.Env,
        damping: Any = 100.0,
        stiffness: Any = 1500.0,
        motor: MotorParameters | dict[str, Any] | None = None,
        links: Sequence[DHLink] = PUMA560_LINKS,
    ) -> None:
        super().__init__(env)
        links = dh_links(links)
        self.parameters = dict(damping=damping, stiffness=stiffness, motor=motor, links=links)
        # (B_R divides the force and K_R in the rate (9): below 1e-6 N s/m the command leaves the float range)
        self.damping = real_array(damping, "damping (B_R)", 6, minimum=1e-6, maximum=MAX_GAIN).copy()
        self.stiffness = real_array(stiffness, "stiffness (K_R)", 6, minimum=0.0, maximum=MAX_GAIN).copy()
        if motor is None:
            self.motor = self.config.motor
        else:
            self.motor = MotorParameters.coerce(motor)
        self.kinematics = TaskSpaceKinematics(links)
        m = self.motor
        self._R = np.asarray(m.R, dtype=float) * np.ones(6)
        self._L_dt = np.asarray(m.L, dtype=float) * np.ones(6) / self.dt
        self._emf = np.asarray(m.joint_emf_gain, dtype=float) * np.ones(6)
        self._stiffness_over_damping = self.stiffness / self.damping
        self._err = np.zeros(6)
        self._rate = np.zeros(6)
        self._volts = np.zeros(6)
        self._di = np.zeros(6)
        self._allocate(1)

    def _allocate(self, batch: int) -> None:
        self.previous_current = np.zeros((batch, 6))

    def _reset_rows(self, obs: np.ndarray, rows: np.ndarray) -> None:
        self.previous_current[rows] = obs[rows, _CURRENT]

    def _state_arrays(self) -> dict[str, np.ndarray]:
        return {"previous_current": self.previous_current}

    def _set_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        self.previous_current[:] = arrays["previous_current"]

    # --- the law (9): scalar and batched paths side by side --------------------------------
    def _act_one(self, obs: np.ndarray) -> np.ndarray:
        x = self.kinematics.measure_one(obs[_Q], obs[_DQ])
        err = np.subtract(obs[_XD], x[:6], out=self._err)
        for d in err[3:].tolist():
            if not -_PI < d < _PI:
                err[3:] = wrap_angles(err[3:])
                break
        # x_d' + B_R^-1 (K_R (x_d - x) - F_ext)
        rate = np.multiply(self._stiffness_over_damping, err, out=self._rate)
        rate -= obs[_FORCE] / self.damping
        rate += obs[_DXD]
        joint_rate = self.kinematics.inverse_map_one(rate)
        current = obs[_CURRENT]
        previous = self.previous_current[0]
        # R Ia + L (Ia - Ia_prev) / dt + Kb r^-1 J^-1 (...)
        di = np.subtract(current, previous, out=self._di)
        di *= self._L_dt
        v = np.multiply(self._R, current)
        v += di
        joint_rate *= self._emf
        v += joint_rate
        previous[:] = current
        return v

    def _act(self, obs: np.ndarray) -> np.ndarray:
        x, _ = self.kinematics.measure(obs[:, _Q], obs[:, _DQ])
        err = obs[:, _XD] - x
        err[:, 3:] = wrap_angles(err[:, 3:])
        rate = self._stiffness_over_damping * err - obs[:, _FORCE] / self.damping + obs[:, _DXD]
        joint_rate = self.kinematics.inverse_map(rate)
        current = obs[:, _CURRENT]
        v = self._R * current + self._L_dt * (current - self.previous_current) + self._emf * joint_rate
        self.previous_current[:] = current
        return v
