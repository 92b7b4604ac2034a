"""The Lyapunov equation (34) of the FS adaptation law; the reference model (22) lives in :mod:`puma_impedance_env.task`."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from puma_impedance_env.task import SecondOrderReference

__all__ = ["SecondOrderReference", "lyapunov_solution"]


def lyapunov_solution(kp: float, kd: float, Q: np.ndarray | None = None) -> np.ndarray:
    """``P`` of eq. (34), ``A^T P + P A = -Q`` with ``A = [[0, 1], [-Kp, -Kd]]`` (eq. (26)).

    :param kp: ``K_p`` (> 0).
    :param kd: ``K_d`` (> 0).
    :param Q: symmetric positive definite 2x2 (default identity).
    """
    A = np.array([[0.0, 1.0], [-kp, -kd]])
    expected = "lyapunov_q must be a symmetric positive definite 2x2 matrix of finite real numbers, or None"
    if Q is None:
        Q = np.eye(2)
    else:
        try:
            given = np.asarray(Q)
        except (TypeError, ValueError):  # (ragged)
            given = None
        if given is None or given.dtype.kind not in "iuf" or given.shape != (2, 2) or not np.isfinite(given).all():
            raise ValueError(f"{expected}; got {Q!r}")
        Q = given.astype(float)
    if not np.allclose(Q, Q.T) or np.any(np.linalg.eigvalsh(Q) <= 0):
        raise ValueError(f"{expected}; got {Q.tolist()}")
    # SciPy solves A X + X A^H = Q; with A^T in place of A this is eq. (34).
    P = solve_continuous_lyapunov(A.T, -Q)
    return 0.5 * (P + P.T)
