"""Reference solutions that check the plant's integrator.

:func:`reference_trajectory` solves the continuous model of
:meth:`~puma_impedance_env.plant.ElectromechanicalPlant.derivative` tightly with SciPy
(DOP853 at ``rtol = 1e-10`` by default) under the same held voltages that :func:`replay`
feeds the plant's own integrator (:class:`~puma_impedance_env.integration.ExponentialTrapezoid`);
:func:`tip_positions` maps either's states to end-effector positions with Pinocchio.
``tests/test_integration.py`` and ``benchmarks/verification.py`` hold the two against each other.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .plant import ElectromechanicalPlant

__all__ = ["reference_trajectory", "replay", "tip_positions"]


def reference_trajectory(
    plant: ElectromechanicalPlant,
    state0: np.ndarray,
    voltages: np.ndarray,
    dt: float,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "DOP853",
    max_speed_and_current: float = 1e4,
) -> np.ndarray:
    """Tight reference solution with SciPy's ``solve_ivp`` and the same held voltages.

    Integrates the continuous model :meth:`ElectromechanicalPlant.derivative` over
    each control period separately (the voltage jumps at period boundaries).

    :param plant: supplies the model and parameters (its own state is not touched).
    :param state0: initial ``[q, q', Ia]`` (18,).
    :param voltages: applied (saturated) voltages, shape (T, 6) (V).
    :param dt: control period (s).
    :param max_speed_and_current: a joint speed (rad/s) or current (A) beyond this ends the
        solution with an error: a diverging model would otherwise take ever smaller steps.
    :returns: states at the period boundaries, shape (T + 1, 18).
    :raises RuntimeError: if the solver fails or the solution diverges.
    """
    from scipy.integrate import solve_ivp

    voltages = np.asarray(voltages, dtype=float)
    out = np.empty((len(voltages) + 1, 18))
    y = np.array(state0, dtype=float)
    out[0] = y
    for n, u in enumerate(voltages):
        sol = solve_ivp(lambda t, yy: plant.derivative(yy, u), (0.0, dt), y, method=method, rtol=rtol, atol=atol)
        if not sol.success:  # pragma: no cover
            raise RuntimeError(f"reference solver failed at period {n}: {sol.message}")
        y = sol.y[:, -1]
        if not np.abs(y[6:]).max() <= max_speed_and_current:  # (NaN included)
            raise RuntimeError(
                f"reference solution diverges at period {n}: |q'| or |Ia| = {np.abs(y[6:]).max():.3g} "
                f"> {max_speed_and_current:g}"
            )
        out[n + 1] = y
    return out


def replay(plant: ElectromechanicalPlant, q0: np.ndarray, voltages: np.ndarray) -> np.ndarray:
    """The plant's own integrator from rest at ``q0`` under held voltages: what :func:`reference_trajectory` checks.

    :param plant: the plant (its state is reset and advanced).
    :param q0: joint positions at rest (rad), (6,).
    :param voltages: applied (saturated) voltages, shape (T, 6) (V).
    :returns: states at the period boundaries, shape (T + 1, 18).
    """
    plant.reset(np.asarray(q0, dtype=float))
    out = np.empty((len(voltages) + 1, 18))
    out[0] = plant.state
    for n, u in enumerate(voltages):
        plant.step(u)
        out[n + 1] = plant.state
    return out


def tip_positions(plant: ElectromechanicalPlant, states: np.ndarray) -> np.ndarray:
    """End-effector positions (m) of states ``[q, q', Ia]`` (T, 18), from Pinocchio's frame placement: (T, 3)."""
    data = plant.model.createData()
    out = np.empty((len(states), 3))
    for k, y in enumerate(states):
        pin.framesForwardKinematics(plant.model, data, y[:6])
        out[k] = data.oMf[plant.ee_frame].translation
    return out
