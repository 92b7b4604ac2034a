"""Linear second-order reference models and the Lyapunov equation of the FS adaptation law."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.linalg import expm, solve_continuous_lyapunov

__all__ = ["SecondOrderReference", "lyapunov_solution"]


def lyapunov_solution(kp: float, kd: float, Q: np.ndarray | None = None) -> np.ndarray:
    """``P`` of eq. (34), ``A^T P + P A = -Q`` with ``A = [[0, 1], [-Kp, -Kd]]`` (eq. (26)).

    :param kp: ``K_p`` (> 0).
    :param kd: ``K_d`` (> 0).
    :param Q: symmetric positive definite 2x2 (default identity).
    """
    A = np.array([[0.0, 1.0], [-kp, -kd]])
    Q = np.eye(2) if Q is None else np.asarray(Q, dtype=float)
    if Q.shape != (2, 2) or not np.allclose(Q, Q.T) or np.any(np.linalg.eigvalsh(Q) <= 0):
        raise ValueError(f"lyapunov_q must be a symmetric positive definite 2x2 matrix, got {Q.tolist()}")
    # SciPy solves A X + X A^H = Q; with A^T in place of A this is eq. (34).
    P = solve_continuous_lyapunov(A.T, -Q)
    return 0.5 * (P + P.T)


class SecondOrderReference:
    """The reference model (22) ``xr'' + Kd xr' + Kp xr = Kp w`` per task axis, discretized exactly.

    The input ``w`` (the target pose ``x_t``) is taken as linear between samples
    (first-order hold), so a ramp input is followed without a discretization lag.
    Works on a batch: states (B, 6).

    :param kp: ``K_p`` (1/s^2).
    :param kd: ``K_d`` (1/s).
    :param dt: control period (s).
    """

    def __init__(self, kp: float, kd: float, dt: float) -> None:
        for name, value in (("kp", kp), ("kd", kd), ("dt", dt)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        self.kp, self.kd, self.dt = float(kp), float(kd), float(dt)
        # augmented state [xr, xr', w, w'] with w' constant over the period (FOH)
        F = np.zeros((4, 4))
        F[0, 1] = 1.0
        F[1, 0] = -kp
        F[1, 1] = -kd
        F[1, 2] = kp
        F[2, 3] = 1.0
        E = expm(F * dt)
        # [xr+, xr'+] = C [xr, xr', w_n, w_{n+1}] with w' = (w_{n+1} - w_n)/dt held
        self.transition = np.array(
            [
                [E[0, 0], E[0, 1], E[0, 2] - E[0, 3] / dt, E[0, 3] / dt],
                [E[1, 0], E[1, 1], E[1, 2] - E[1, 3] / dt, E[1, 3] / dt],
            ]
        )
        self.resize(1)

    def reset(self, position: np.ndarray, velocity: np.ndarray | None = None, index: Any = Ellipsis) -> None:
        """Set the state (rows ``index`` of the batch)."""
        self.position[index] = position
        self.velocity[index] = 0.0 if velocity is None else velocity

    def resize(self, batch: int) -> None:
        """Allocate ``batch`` rows (state zero)."""
        self._stack = np.zeros((4, batch * 6))
        self._rows = self._stack.reshape(4, batch, 6)
        self.position: np.ndarray = self._rows[0]
        """``xr`` (B, 6), a view updated in place."""
        self.velocity: np.ndarray = self._rows[1]
        """``xr'`` (B, 6), a view updated in place."""

    def step(self, w_now: np.ndarray, w_next: np.ndarray) -> None:
        """Advance one period with the input going linearly from ``w_now`` to ``w_next`` (each (B, 6))."""
        rows = self._rows
        rows[2] = w_now
        rows[3] = w_next
        self._stack[:2] = np.dot(self.transition, self._stack)
