"""The paper's Fourier-series (FS) robust impedance controller (section 3)."""

from __future__ import annotations

import math
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

from puma_impedance_env.arm import PUMA560_LINKS, DHLink
from puma_impedance_env.task import ImpedanceIntegrator, TargetImpedance

from .common import ImpedancePolicy, SecondOrderReference, TaskSpaceKinematics, lyapunov_solution, wrap_angles

__all__ = ["FourierSeriesImpedanceController"]


class FourierSeriesImpedanceController(ImpedancePolicy):
    """Robust impedance control with a Fourier-series uncertainty estimate (eqs. (17)-(31)).

    Per task axis ``i`` (pose ``x = [p; roll, pitch, yaw]``):

    * target impedance (17) integrated from the measured force, ``x_t(0) = x_d(0)``;
    * reference model (22) ``xr'' + Kd xr' + Kp xr = Kp x_t`` (the paper's ``x_i^d``),
      ``xr(0) = x_t(0)``, ``xr'(0) = 0``;
    * control law (20), (28), (29): ``v_i = Kp (x_t,i - x_i) - Kd x_i' - W_i^T Z(t)``;
    * ``Z(t) = [1, cos wt, sin wt, cos 2wt, sin 2wt, ...]`` (the first ``n_terms``);
    * adaptation (31) ``W_i' = Gamma^-1 (Z B^T P h - sigma W_i)``, ``h = [x_i - xr_i,
      x_i' - xr_i']``, ``B = [0, 1]^T``, ``P`` from (34) (explicit Euler per period);
    * joint voltages ``v = J(q)^-1 v_task`` with the controller's own nominal kinematic
      model (``mapping="inverse"``, default) or ``J(q)^T v_task`` (``"transpose"``, the
      paper's eq. (16) read literally).

    Why the inverse is the default: (16) premultiplies by ``J^-T``, so the joint
    voltage that realizes a task-space "voltage" is ``J^T v_task`` only if task and
    joint quantities are dual (forces); the control law (20) is a position/velocity
    loop whose task-space output must be mapped like a velocity, i.e. through
    ``J^-1``.  On this arm ``J^T`` gives errors of several centimetres where the circle
    approaches the shoulder singularity (the README quantifies it).

    The controller knows neither the arm's dynamics nor the motors: only the nominal
    kinematics.  Defaults are the paper's section 4.

    :param env: the env (nominal parameters: control period, desired trajectory frequency).
    :param kp: ``K_p`` (V/m on positions; 1/s^2 in the reference model). Paper: 8000.
    :param kd: ``K_d`` (V s/m). Paper: 80.
    :param gamma: ``Gamma`` (scalar: ``Gamma = gamma I``). Paper: 1e-5.
    :param sigma: sigma-modification ``sigma`` (>= 0). Paper: 0.
    :param n_terms: ``Upsilon``, number of Fourier terms (>= 1). Paper: 5.
    :param frequency: ``w`` (rad/s); default the task's angular frequency (pi rad/s).
    :param lyapunov_q: ``Q`` of (34) (2x2 SPD), default identity.
    :param target_impedance: ``M_R, B_R, K_R``; default the paper's 0.5, 100, 1500.
    :param corrective: keep the FS term (False: the paper's figures 9-10).
    :param mapping: ``"inverse"`` (``J^-1``) or ``"transpose"`` (``J^T``).
    :param links: the controller's nominal DH model.
    """

    def __init__(
        self,
        env: gym.Env,
        kp: float = 8000.0,
        kd: float = 80.0,
        gamma: float = 1e-5,
        sigma: float = 0.0,
        n_terms: int = 5,
        frequency: float | None = None,
        lyapunov_q: Any = None,
        target_impedance: TargetImpedance | dict[str, Any] | None = None,
        corrective: bool = True,
        mapping: str = "inverse",
        links: Sequence[DHLink] = PUMA560_LINKS,
    ) -> None:
        super().__init__(env)
        unwrapped = env.unwrapped
        for name, value in (("kp", kp), ("kd", kd), ("gamma", gamma)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"sigma must be finite and >= 0, got {sigma!r}")
        if int(n_terms) != n_terms or n_terms < 1:
            raise ValueError(f"n_terms must be an integer >= 1, got {n_terms!r}")
        if mapping not in ("inverse", "transpose"):
            raise ValueError(f"mapping must be 'inverse' or 'transpose', got {mapping!r}")
        self.kp, self.kd, self.gamma, self.sigma = float(kp), float(kd), float(gamma), float(sigma)
        self.n_terms = int(n_terms)
        self.frequency = float(unwrapped.trajectory.angular_frequency if frequency is None else frequency)
        if not (math.isfinite(self.frequency) and self.frequency >= 0):
            raise ValueError(f"frequency must be finite and >= 0 rad/s, got {frequency!r}")
        self.corrective = bool(corrective)
        self.mapping = mapping
        self.P = lyapunov_solution(self.kp, self.kd, lyapunov_q)
        self.target_impedance = TargetImpedance.coerce(target_impedance)
        self.kinematics = TaskSpaceKinematics(links)
        self.impedance = ImpedanceIntegrator(self.target_impedance, self.dt, batch=1)
        self.reference = SecondOrderReference(self.kp, self.kd, self.dt)
        self.weights = np.zeros((1, 6, self.n_terms))
        """``W_i`` per batch row and task axis, (B, 6, n_terms)."""

    # --- pieces ----------------------------------------------------------------------
    def basis(self, t: np.ndarray) -> np.ndarray:
        """``Z(t)`` (B, n_terms): ``[1, cos wt, sin wt, cos 2wt, sin 2wt, ...]``."""
        t = np.asarray(t, dtype=float).reshape(-1)
        Z = np.empty((t.shape[0], self.n_terms))
        Z[:, 0] = 1.0
        for k in range(1, self.n_terms):
            harmonic = (k + 1) // 2
            Z[:, k] = np.cos(harmonic * self.frequency * t) if k % 2 == 1 else np.sin(harmonic * self.frequency * t)
        return Z

    def _allocate(self, batch: int) -> None:
        self.impedance = ImpedanceIntegrator(self.target_impedance, self.dt, batch=batch)
        self.reference.resize(batch)
        self.weights = np.zeros((batch, 6, self.n_terms))

    def _reset_rows(self, obs: np.ndarray, rows: np.ndarray) -> None:
        self.impedance.reset(rows)
        self.reference.reset(self.signal(obs, "x_d")[rows], None, rows)
        self.weights[rows] = 0.0

    def _act(self, obs: np.ndarray) -> np.ndarray:
        t = self.signal(obs, "time")[:, 0]
        x_d = self.signal(obs, "x_d")
        dx_d = self.signal(obs, "dx_d")
        force = self.signal(obs, "f_ext")
        x, dx, J = self.kinematics.measure(self.signal(obs, "q"), self.signal(obs, "dq"))
        x_t = x_d + self.impedance.state[:, :6]
        # task-space errors; angles wrapped
        err_t = x_t - x
        err_t[:, 3:] = wrap_angles(err_t[:, 3:])
        h1 = x - self.reference.position
        h1[:, 3:] = wrap_angles(h1[:, 3:])
        h2 = dx - self.reference.velocity
        Z = self.basis(t)
        v_task = self.kp * err_t - self.kd * dx
        if self.corrective:
            v_task -= np.einsum("bik,bk->bi", self.weights, Z)
        if self.mapping == "inverse":
            v = np.linalg.solve(J, v_task[..., None])[..., 0]
        else:
            v = np.einsum("bji,bj->bi", J, v_task)
        # --- updates for the next period ---
        if self.corrective:
            s = self.P[1, 0] * h1 + self.P[1, 1] * h2  # B^T P h, (B, 6)
            dW = s[:, :, None] * Z[:, None, :] - self.sigma * self.weights
            self.weights = self.weights + (self.dt / self.gamma) * dW
        self.impedance.step(force)
        dt = self.dt
        x_d_next = x_d + dx_d * dt + 0.5 * self.signal(obs, "ddx_d") * dt * dt
        self.reference.step(x_t, x_d_next + self.impedance.state[:, :6])
        return v
