"""Time integration of the electrically driven arm over one control period.

The state is ``y = [q, q', Ia]``; the voltage ``u`` is held over the period ``h``.
The armature circuit (3) is stiff (``L/R`` is 0.3 ms on the wrist, less than the
1 ms period, so explicit schemes at 1 ms diverge) but *linear* in the current, so
the scheme below advances it exactly and integrates the slow mechanics with the
trapezoidal rule.

**Exponential-trapezoidal predictor-corrector** (second order, stiffly accurate).
Over ``[0, h]`` assume the joint velocity is linear, ``v(s) = v0 + (v1 - v0) s / h``.
Then (3), ``Ia' = -a Ia + (u - Ke v(s)) / L`` with ``a = R/L`` and ``Ke = Kb / r``, has
the closed-form solution

    Ia(h)  = E Ia0 + c1 (u - Ke v0)/L - Ke (v1 - v0)/(L h) g
    mean Ia = alpha Ia0 + beta (u - Ke v0)/L - Ke (v1 - v0) psi / (L h)

with ``E = exp(-a h)``, ``c1 = (1 - E)/a``, ``g = h/a - (1 - E)/a^2``,
``alpha = (1 - E)/(a h)``, ``beta = g / h`` and
``psi = (h^2/(2a) - h/a^2 + (1 - E)/a^3) / h``.  The mechanics use the exact mean
current in both trapezoid nodes:

1. predictor: ``(M(q0) + diag(Kt Ke psi / L)) a0 = Kt Ib0 - Bv v0 - n(q0, v0) - J0^T F0``
   where ``Ib0`` is the mean current for ``v1 = v0`` and ``Kt = Km / r``,
   ``Bv = Bm / r^2``; the extra diagonal makes the back-EMF coupling implicit and is
   solved by one ABA call on a copy of the model whose armature carries it.  With
   this choice ``a0`` is also exactly the acceleration at ``t = 0`` for the mean current
   of step 3, so no second call at ``q0`` is needed;
2. ``v1* = v0 + h a0``, ``q1* = q0 + h v0 + h^2 a0 / 2``;
3. corrector: ``a1 = ABA(q1*, v1*, Kt Ib - Bv v1* - J1*^T F1*)``, ``Ib = Ib0 - Ke psi a0 / L``;
4. ``v1 = v0 + h (a0 + a1)/2``, ``q1 = q0 + h (v0 + v1)/2`` and ``Ia(h)`` from the
   closed form with this ``v1``.

Two ABA calls and one kinematics call per period.  On the paper's 4 s scenario with
a recorded voltage sequence the end-effector position stays within about 4e-6 m of a
DOP853 solution at ``rtol = 1e-10`` (tests/test_integration.py); the error falls as
``h^2`` when the period is sub-divided (``substeps``).

All steps are written as products of precomputed coefficient matrices with one
work vector, so a step is a handful of NumPy calls (see :meth:`step_reference` for
the same scheme written term by term).

**Contact-aware sub-steps** (:func:`contact_substeps`).  A stiff wall adds a fast mode:
the tip's effective mass ``m`` on the wall's spring ``k_e`` oscillates at
``omega_c = sqrt(k_e / m)`` (and the damping adds the rate ``c_e / m``).  At the nominal
5 kN/m ``omega_c dt`` is about 0.015, but at 1e8 N/m it is about 2: one sub-step per period
then misses the contact entirely.  While the tip is at the wall, or can reach it within
two periods at its current speed, a period is therefore cut into ``n`` equal sub-steps
with ``n`` the smallest power of two (at least the configured ``substeps``) for which
``(dt / n) (sqrt(k_e S) / CONTACT_PHASE + c_e S / CONTACT_DAMPING) <= 1``, where ``1 / S`` with
``S = sum_j J_xj^2 / A_j`` (``A_j`` the rotor inertia at joint ``j``) is a lower bound of
the tip's effective mass (``M >= A``), so the bound errs on the safe side.  Away from the
wall nothing changes.  Each sub-step count has its own coefficients and predictor model,
built once and kept.  With damping the force jumps by ``c_e x'`` at touch-down, where the
trapezoid takes an error of the order of ``h c_e / m`` of the speed: the second term keeps it
small (``benchmarks/contact_accuracy.py`` measures both).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Callable, NamedTuple, Protocol

import numpy as np
import pinocchio as pin

from .validation import integer

if TYPE_CHECKING:  # pragma: no cover
    from .motors import MotorParameters

__all__ = [
    "CONTACT_PHASE",
    "CONTACT_DAMPING",
    "CONTACT_MARGIN",
    "MAX_CONTACT_SUBSTEPS",
    "contact_substeps",
    "contact_substeps_batch",
    "ExponentialTrapezoid",
    "PeriodCoefficients",
    "WORK_SLOTS",
    "check_period",
    "circuit_coefficients",
    "period_coefficients",
    "SteppedPlant",
]

#: Names of the 6-vectors in the work vector, in order: state ``q0, v0, I0``, held
#: voltage ``u``, contact torques ``F0, F1`` (``J^T F_ext`` at the start and at the
#: predicted state) and the accelerations ``a0, a1`` of the two ABA calls.
WORK_SLOTS: tuple[str, ...] = ("q0", "v0", "i0", "u", "f0", "a0", "f1", "a1")
_Q0, _V0, _I0, _U, _F0, _A0, _F1, _A1 = (slice(6 * k, 6 * k + 6) for k in range(len(WORK_SLOTS)))
_NWORK = 6 * len(WORK_SLOTS)


#: phase of the contact mode per sub-step that the contact-aware rule keeps: ``h sqrt(k_e S) <= CONTACT_PHASE`` (rad)
CONTACT_PHASE = 0.05
#: the damping's share per sub-step that the rule keeps, ``h c_e S <= CONTACT_DAMPING`` (the force jumps by
#: ``c_e x'`` at touch-down, where the trapezoid errs by the order of ``h c_e / m`` of the speed)
CONTACT_DAMPING = 0.0015
#: the tip counts as near the wall within this distance of it (m), besides what it can travel in two periods
CONTACT_MARGIN = 1e-4
#: the most sub-steps the contact-aware rule asks for in one period
MAX_CONTACT_SUBSTEPS = 1024


def _power_of_two_at_least(x: float) -> int:
    n = 1
    while n < x and n < MAX_CONTACT_SUBSTEPS:
        n *= 2
    return n


def contact_substeps(
    base: int, penetration: float, speed: float, inverse_mass: float, stiffness: float, damping: float, dt: float
) -> int:
    """Sub-steps of the next period (see the module doc): ``base`` away from the wall, more at it.

    :param base: the configured sub-steps (>= 1).
    :param penetration: ``x - x_e`` (m) at the period's start.
    :param speed: ``x'`` (m/s) at the period's start.
    :param inverse_mass: ``S = sum_j J_xj^2 / A_j`` (1/kg), ``1 / S`` a lower bound of the tip's effective mass.
    :param stiffness: ``k_e`` (N/m).
    :param damping: ``c_e`` (N s/m).
    :param dt: the control period (s).
    """
    if penetration + CONTACT_MARGIN + 2.0 * dt * max(speed, 0.0) < 0.0:
        return base
    need = dt * (math.sqrt(stiffness * inverse_mass) / CONTACT_PHASE + damping * inverse_mass / CONTACT_DAMPING)
    return base if need <= base else max(base, _power_of_two_at_least(need))


def contact_substeps_batch(
    base: int,
    penetration: np.ndarray,
    speed: np.ndarray,
    inverse_mass: np.ndarray,
    stiffness: np.ndarray,
    damping: np.ndarray,
    dt: float,
) -> np.ndarray:
    """:func:`contact_substeps` of N plants (each argument (N,) but ``base`` and ``dt``); int (N,)."""
    near = penetration + CONTACT_MARGIN + 2.0 * dt * np.maximum(speed, 0.0) >= 0.0
    counts = np.full(len(penetration), base, dtype=np.int64)
    if near.any():
        need = dt * (np.sqrt(stiffness * inverse_mass) / CONTACT_PHASE + damping * inverse_mass / CONTACT_DAMPING)
        for i in np.flatnonzero(near & (need > base)).tolist():
            counts[i] = max(base, _power_of_two_at_least(float(need[i])))
    return counts


def circuit_coefficients(resistance: np.ndarray, inductance: np.ndarray, h: float) -> dict[str, np.ndarray]:
    """Exact coefficients of the armature circuit over a period ``h`` (s) (see the module doc).

    For ``a h`` small the closed forms lose digits to cancellation; below ``a h = 1e-3``
    they are evaluated by their Taylor series (to 1e-15 relative).  Just above the switch
    the closed form of ``psi`` keeps about 1e-9 relative (``tests/test_integration.py``
    checks both branches by quadrature), far below the scheme's own error per period.
    """
    a = np.asarray(resistance, dtype=float) / np.asarray(inductance, dtype=float)
    x = a * h
    E = np.exp(-x)
    em1 = -np.expm1(-x)  # 1 - E, accurate
    with np.errstate(divide="ignore", invalid="ignore"):
        c1 = em1 / a
        g = h / a - em1 / a**2
        psi_h = h**2 / (2 * a) - h / a**2 + em1 / a**3
    small = x < 1e-3
    if np.any(small):
        xs = x[small]
        hs = np.full_like(xs, h)
        # series in x = a h
        c1[small] = hs * (1 - xs / 2 + xs**2 / 6 - xs**3 / 24)
        g[small] = hs**2 * (0.5 - xs / 6 + xs**2 / 24 - xs**3 / 120)
        psi_h[small] = hs**3 * (1 / 6 - xs / 24 + xs**2 / 120 - xs**3 / 720)
    return {
        "E": E,  # Ia0 -> Ia(h)
        "c1": c1,  # forcing (u - Ke v0)/L -> Ia(h)
        "g": g,  # ramp Ke (v1 - v0)/(L h) -> Ia(h)
        "alpha": c1 / h,  # Ia0 -> mean current
        "beta": g / h,  # forcing -> mean current
        "psi": psi_h / h,  # ramp -> mean current (times h)
        "psi_h": psi_h,
    }


def check_period(dt: float, substeps: int) -> tuple[float, int, float]:
    """Validate the control period ``dt`` (s) and the number of sub-steps.

    :returns: ``(dt, substeps, h)`` as float, int and the sub-period ``h = dt / substeps`` (s).
    :raises ValueError: naming ``control_period`` or ``substeps``.
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"control_period must be finite and > 0 s, got {dt!r}")
    substeps = integer(substeps, "substeps", minimum=1)
    return float(dt), substeps, float(dt) / substeps


class PeriodCoefficients(NamedTuple):
    """The matrices of one integrator (sub-)period, acting on the work vector ``w`` (48,) (see :data:`WORK_SLOTS`).

    Every 6 x 6 block of them is diagonal (the motors are decoupled), which the batched
    integrator (:mod:`puma_impedance_env.batched`) relies on.
    """

    T0: np.ndarray
    """(6, 48): ``tau0 = T0 w``, the predictor's joint torque (N m)."""
    P: np.ndarray
    """(12, 48): ``[q1*; v1*] = P w``, the predicted state (rad, rad/s)."""
    T1: np.ndarray
    """(6, 48): ``tau1 = T1 w``, the corrector's joint torque (N m)."""
    Y: np.ndarray
    """(18, 48): ``[q1; v1; I1] = Y w``, the state at the end of the period."""
    implicit_armature: np.ndarray
    """(6,): ``Kt Ke psi / L`` (kg m^2), added to the predictor model's armature (implicit back-EMF)."""
    circuit: dict[str, np.ndarray]
    """The exact circuit coefficients of :func:`circuit_coefficients`."""


def period_coefficients(motor: "MotorParameters", h: float) -> PeriodCoefficients:
    """Coefficient matrices of the scheme of the module doc for the motors ``motor`` over a period ``h`` (s).

    :param motor: the six motors (their joint-side gains, friction, ``R`` and ``L`` enter).
    :param h: (sub-)period over which the voltage is held (s).
    :returns: the matrices ``T0, P, T1, Y``, the implicit armature and the circuit coefficients.
    """
    Kt = motor.joint_torque_gain
    Ke = motor.joint_emf_gain
    Bv = motor.reflected_friction
    invL = 1.0 / motor.L
    c = circuit_coefficients(motor.R, motor.L, h)
    eye = np.eye(6)

    def diag(v: np.ndarray) -> np.ndarray:
        return np.diag(np.asarray(v, dtype=float))

    # tau0 = Kt (alpha I0 + beta (u - Ke v0)/L) - Bv v0 - F0
    T0 = np.zeros((6, _NWORK))
    T0[:, _I0] = diag(Kt * c["alpha"])
    T0[:, _U] = diag(Kt * c["beta"] * invL)
    T0[:, _V0] = diag(-(Kt * c["beta"] * invL * Ke + Bv))
    T0[:, _F0] = -eye
    # predictor [q1*; v1*]
    P = np.zeros((12, _NWORK))
    P[:6, _Q0] = eye
    P[:6, _V0] = h * eye
    P[:6, _A0] = 0.5 * h * h * eye
    P[6:, _V0] = eye
    P[6:, _A0] = h * eye
    # tau1 = Kt (Ib0 - Ke psi a0 / L) - Bv (v0 + h a0) - F1
    T1 = T0.copy()
    T1[:, _F0] = 0.0
    T1[:, _F1] = -eye
    T1[:, _A0] = diag(-(Kt * Ke * c["psi"] * invL + Bv * h))
    # final state [q1; v1; I1]
    Y = np.zeros((18, _NWORK))
    Y[:6, _Q0] = eye
    Y[:6, _V0] = h * eye
    Y[:6, _A0] = 0.25 * h * h * eye
    Y[:6, _A1] = 0.25 * h * h * eye
    Y[6:12, _V0] = eye
    Y[6:12, _A0] = 0.5 * h * eye
    Y[6:12, _A1] = 0.5 * h * eye
    Y[12:, _I0] = diag(c["E"])
    Y[12:, _U] = diag(c["c1"] * invL)
    Y[12:, _V0] = diag(-c["c1"] * invL * Ke)
    ramp = -Ke * c["g"] * invL / h  # times (v1 - v0) = h (a0 + a1) / 2
    Y[12:, _A0] = diag(0.5 * h * ramp)
    Y[12:, _A1] = diag(0.5 * h * ramp)
    # predictor model: armature + Kt Ke psi / L (implicit back-EMF)
    return PeriodCoefficients(T0, P, T1, Y, Kt * Ke * c["psi"] * invL, c)


class SteppedPlant(Protocol):
    """What :class:`ExponentialTrapezoid` reads and writes of the plant it advances.

    :class:`~puma_impedance_env.plant.ElectromechanicalPlant` is the one plant of the project.
    """

    model: pin.Model
    """Its Pinocchio model (the rotor inertia in the armature)."""
    data: pin.Data
    parameters: Any
    """Its parameters; ``parameters.motor`` is a :class:`~puma_impedance_env.motors.MotorParameters`."""
    state: np.ndarray
    """``[q, q', Ia]`` (18,), advanced in place; ``q`` and ``dq`` are views of it."""
    q: np.ndarray
    dq: np.ndarray
    force: float
    """Wall force (N) at the state of the last :meth:`update_contact`."""
    contact_torque: np.ndarray
    """``J^T F_ext`` (N m) at that state."""

    def contact_substeps(self) -> int:
        """Sub-steps of the next period at the current state."""

    def update_contact(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Kinematics and wall force at ``(q, dq)``; returns ``J^T F_ext`` (N m)."""

    def tip_jacobian(self) -> np.ndarray:
        """Geometric tip Jacobian (6, 6) at the last kinematics update."""


class ExponentialTrapezoid:
    """The integrator of the module doc, bound to one plant.

    :param plant: the plant it advances (its parameters are read at :meth:`configure`).
    :param dt: control period (s), the voltage is held over it.
    :param substeps: number of equal sub-steps per period (>= 1); more at the wall (see the module doc).
    :param contact_aware: cut the periods at the wall as the module doc says (default); ``False`` keeps
        ``substeps`` everywhere (for studies of the scheme itself).
    """

    def __init__(self, plant: SteppedPlant, dt: float, substeps: int = 1, contact_aware: bool = True) -> None:
        self.plant = plant
        self.dt, self.substeps, self.h = check_period(dt, substeps)
        self.contact_aware = bool(contact_aware)
        self.work = np.zeros(_NWORK)
        self._q1p = np.zeros(12)
        self._q1p_q, self._q1p_v = self._q1p[:6], self._q1p[6:]
        self._tau = np.zeros(6)
        self.meter = None
        """Optional :class:`~puma_impedance_env.plant.EnergyMeter` fed after every sub-step."""
        self.impulse = 0.0
        """The wall's impulse on the tip over the last period (N s), as the scheme applied it."""
        self.last_substeps = self.substeps
        """Sub-steps taken in the last period."""
        self._levels: dict[int, tuple] = {}
        self._current = 0
        self.configure()

    def configure(self) -> None:
        """(Re)compute every sub-step level's coefficients and predictor model from the plant's parameters.

        Call after the plant's model holds the episode's inertias and rotor armature.
        """
        self._levels = {}
        self._current = 0
        self._select(self.substeps)

    def _select(self, n: int) -> None:
        """Use ``n`` sub-steps per period from now on (coefficients and predictor model built once per ``n``)."""
        level = self._levels.get(n)
        if level is None:
            c = period_coefficients(self.plant.parameters.motor, self.dt / n)
            model = self.plant.model.copy()
            model.armature = self.plant.model.armature + c.implicit_armature
            level = self._levels[n] = (c, model, model.createData())
        c, self.model_implicit, self.data_implicit = level
        self.coefficients = c.circuit
        self._T0, self._P, self._T1, self._Y = c.T0, c.P, c.T1, c.Y
        self.implicit_armature = c.implicit_armature
        self.h = self.dt / n
        self._current = n

    def clear(self) -> None:
        """Forget the last period: zero the work vector and the impulse (at a reset or a restored state).

        The products ``T w`` read every slot, the ones with zero coefficients too, so a
        non-finite value left in a slot by a diverged period would otherwise reach the next one.
        """
        self.work[:] = 0.0
        self.impulse = 0.0

    def step(self, u: np.ndarray) -> None:
        """Advance the plant by one control period with the held (saturated) voltage ``u`` (V)."""
        self.work[_U] = u
        n = self.plant.contact_substeps() if self.contact_aware else self.substeps
        if n != self._current:
            self._select(n)
        self.last_substeps = n
        meter = self.meter
        impulse = 0.0
        if meter is None:
            for _ in range(n):
                impulse += self._substep()
            self.impulse = impulse
            return
        p = self.plant
        y = p.state
        with np.errstate(all="ignore"):  # (a diverging period overflows the account; the env ends the episode)
            for _ in range(n):
                y_before = y.copy()
                f0 = p.force
                xdot0 = float(p.tip_jacobian()[0] @ p.dq)
                impulse += self._substep()
                xdot1 = float(p.tip_jacobian()[0] @ p.dq)
                meter.accumulate(y_before, y, u, self.h, xdot0, xdot1, f0, p.force)
        self.impulse = impulse

    def _substep(self) -> float:
        """One (sub-)period with the voltage already in the work vector (the hot path, fewest Python calls).

        :returns: the wall impulse the trapezoid applied, ``h (f0 + f1*) / 2`` (N s).
        """
        p = self.plant
        w = self.work
        y = p.state
        q, v = p.q, p.dq
        tau = self._tau
        q1p, v1p = self._q1p_q, self._q1p_v
        w[:18] = y
        w[_F0] = p.contact_torque
        f0 = p.force
        np.dot(self._T0, w, out=tau)
        w[_A0] = pin.aba(self.model_implicit, self.data_implicit, q, v, tau)
        np.dot(self._P, w, out=self._q1p)
        w[_F1] = p.update_contact(q1p, v1p)
        f1 = p.force
        np.dot(self._T1, w, out=tau)
        w[_A1] = pin.aba(p.model, p.data, q1p, v1p, tau)
        np.dot(self._Y, w, out=y)
        p.update_contact(q, v)
        return 0.5 * self.h * (f0 + f1)

    def step_reference(self, state: np.ndarray, u: np.ndarray, force: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
        """The same scheme written term by term (slow; used by the tests to check :meth:`step`).

        :param state: ``[q, q', Ia]`` (18,).
        :param u: held voltage (6,) (V).
        :param force: ``(q, v) -> J(q)^T F_ext`` (6,) (N m).
        :returns: the state after one period.
        """
        p = self.plant
        motor = p.parameters.motor
        Kt, Ke, Bv, L = motor.joint_torque_gain, motor.joint_emf_gain, motor.reflected_friction, motor.L
        c = self.coefficients
        h = self.h
        y = np.array(state, dtype=float)
        for _ in range(self.substeps):
            q0, v0, I0 = y[:6], y[6:12], y[12:]
            forcing = (u - Ke * v0) / L
            Ib0 = c["alpha"] * I0 + c["beta"] * forcing
            a0 = pin.aba(self.model_implicit, self.data_implicit, q0, v0, Kt * Ib0 - Bv * v0 - force(q0, v0))
            v1p = v0 + h * a0
            q1p = q0 + h * v0 + 0.5 * h * h * a0
            Ib = Ib0 - Ke * c["psi"] * a0 / L
            a1 = pin.aba(p.model, p.data, q1p, v1p, Kt * Ib - Bv * v1p - force(q1p, v1p))
            v1 = v0 + 0.5 * h * (a0 + a1)
            q1 = q0 + 0.5 * h * (v0 + v1)
            I1 = c["E"] * I0 + c["c1"] * forcing - Ke * (v1 - v0) / (L * h) * c["g"]
            y = np.concatenate([q1, v1, I1])
        return y
