"""The paper's Fourier-series (FS) robust impedance controller (section 3)."""

from __future__ import annotations

import math
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

from puma_impedance_env.arm import PUMA560_LINKS, DHLink, dh_links
from puma_impedance_env.core import OBS_INDEX
from puma_impedance_env.kinematics import wrap_angle, wrap_angles
from puma_impedance_env.task import ImpedanceIntegrator, SecondOrderReference, TargetImpedance
from puma_impedance_env.validation import flag, integer, real_number

from .common import MAX_GAIN, ImpedancePolicy, TaskSpaceKinematics, lyapunov_solution

__all__ = ["FourierSeriesImpedanceController", "FourierSeriesEstimator", "PeriodLayout", "MAX_TERMS"]

#: the most Fourier terms of the estimate (28) (the paper uses 5)
MAX_TERMS = 1000


class FourierSeriesEstimator:
    """The FS estimate ``W_i^T Z(t)`` of the lumped uncertainty and its adaptation law (27)-(31).

    Per batch row and task axis, ``W_i`` (``n_terms`` weights) follows
    ``W_i' = Gamma^-1 (Z B^T P h_i - sigma W_i)`` with ``B = [0, 1]^T``, integrated by
    explicit Euler over the control period:
    ``W_i <- (1 - dt sigma / gamma) W_i + Z dt B^T P h_i / gamma``.
    The increment ``dt B^T P h_i / gamma`` (:meth:`increment`) is linear in ``h``; the
    controller folds it into its period map and passes it to :meth:`adapt`.  Batched
    methods and their one-row forms (``*_one``, row 0) stand side by side.

    :param n_terms: ``Upsilon``, number of Fourier terms, in [1, 1000].
    :param frequency: ``w`` (rad/s, in [0, 1e6]) of ``Z(t) = [1, cos wt, sin wt, cos 2wt, sin 2wt, ...]``.
    :param gamma: ``Gamma = gamma I``, in [1e-12, 1e12].
    :param sigma: sigma-modification, in [0, gamma / dt] (the decay per period in [0, 1]).
    :param P: the 2x2 solution of (34).
    :param dt: control period (s).
    """

    def __init__(self, n_terms: int, frequency: float, gamma: float, sigma: float, P: np.ndarray, dt: float) -> None:
        self.n_terms = integer(n_terms, "n_terms", minimum=1, maximum=MAX_TERMS)
        self.frequency = real_number(frequency, "frequency", minimum=0.0, maximum=1e6, unit="rad/s")
        # (the paper's 1e-5, and 1e-6 for a faster adaptation, well inside; below 1e-12 the step dt/gamma of (31) blows up)
        self.gamma = real_number(gamma, "gamma", minimum=1e-12, maximum=1e12)
        self.dt = float(dt)
        self.sigma = real_number(sigma, "sigma", minimum=0.0, maximum=self.gamma / self.dt)
        self.P = np.asarray(P, dtype=float)
        self.gain = self.dt / self.gamma
        """``dt / gamma``, the Euler step of (31)."""
        self.decay = 1.0 - self.gain * self.sigma
        """``1 - dt sigma / gamma``, the sigma-modification's factor per period (in [0, 1]: ``sigma <= gamma / dt``)."""
        self._harmonics = np.arange(1, self.n_terms // 2 + 1, dtype=float)
        self._Z = np.zeros(self.n_terms)
        self._Z[0] = 1.0
        self._estimate = np.zeros(6)
        self._outer = np.zeros((6, self.n_terms))
        self.weights = np.zeros((1, 6, self.n_terms))
        """``W_i`` per batch row and task axis, (B, 6, n_terms)."""

    def resize(self, batch: int) -> None:
        self.weights = np.zeros((batch, 6, self.n_terms))

    def reset(self, rows: object = Ellipsis) -> None:
        """``W(0) = 0``."""
        self.weights[rows] = 0.0

    # --- the basis Z(t) ----------------------------------------------------------------------
    def basis(self, t: np.ndarray) -> np.ndarray:
        """``Z(t)`` (B, n_terms) for times ``t`` (B,) (s)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        Z = np.empty((t.shape[0], self.n_terms))
        Z[:, 0] = 1.0
        if self.n_terms > 1:
            phase = t[:, None] * (self.frequency * self._harmonics)[None, :]
            n_cos = (self.n_terms) // 2
            n_sin = (self.n_terms - 1) // 2
            Z[:, 1::2] = np.cos(phase[:, :n_cos])
            Z[:, 2::2] = np.sin(phase[:, :n_sin])
        return Z

    def basis_one(self, t: float) -> np.ndarray:
        """``Z(t)`` (n_terms,) for one time ``t`` (s) (a buffer, overwritten by the next call)."""
        Z = self._Z
        n = self.n_terms
        wt = self.frequency * t
        for k in range(1, n // 2 + 1):
            Z[2 * k - 1] = math.cos(k * wt)
            if 2 * k < n:
                Z[2 * k] = math.sin(k * wt)
        return Z

    # --- the estimate and the adaptation law -------------------------------------------------
    def estimate(self, Z: np.ndarray) -> np.ndarray:
        """``W_i^T Z`` per batch row and axis, (B, 6)."""
        return np.matmul(self.weights, Z[:, :, None])[..., 0]

    def estimate_one(self, Z: np.ndarray) -> np.ndarray:
        """``W_i^T Z`` (6,) of row 0 (a buffer)."""
        return np.dot(self.weights[0], Z, out=self._estimate)

    def increment(self, h_position: np.ndarray, h_velocity: np.ndarray) -> np.ndarray:
        """``dt B^T P h / gamma`` per row and axis for ``h = [h_position, h_velocity]`` (each (..., 6))."""
        return self.gain * (self.P[1, 0] * h_position + self.P[1, 1] * h_velocity)

    def adapt(self, Z: np.ndarray, increment: np.ndarray) -> None:
        """One period of (31) given :meth:`increment` (B, 6) and ``Z`` (B, n_terms)."""
        if self.sigma > 0:
            self.weights *= self.decay
        self.weights += increment[:, :, None] * Z[:, None, :]

    def adapt_one(self, Z: np.ndarray, increment: np.ndarray) -> None:
        """:meth:`adapt` of row 0, ``Z`` (n_terms,) and ``increment`` (6,)."""
        W = self.weights[0]
        if self.sigma > 0:
            W *= self.decay
        np.multiply(increment[:, None], Z[None, :], out=self._outer)
        np.add(W, self._outer, out=W)

    def update(self, Z: np.ndarray, h_position: np.ndarray, h_velocity: np.ndarray) -> None:
        """One period of (31) with ``h = [h_position, h_velocity]`` (each (B, 6))."""
        self.adapt(Z, self.increment(h_position, h_velocity))


class PeriodLayout:
    """Columns of the FS controller's period input ``u`` and rows of its output ``y`` (per batch row).

    ``u``: the measured pose ``x`` and rate ``x'`` (12), the observed force, ``x_d``,
    ``x_d'``, ``x_d''`` (24, in the observation's order), the state (24: the target
    impedance's ``[x_t - x_d, x_t' - x_d']``, the reference model's ``xr``, ``xr'``) and the
    angle-wrap corrections (6: of ``x_t - x`` and of ``x - xr`` on the three angles; zero
    unless an angle difference leaves ``[-pi, pi]``).

    ``y``: the task command of (20) without the FS term (6), the adaptation increment
    ``dt B^T P h / gamma`` (6), the raw angle differences ``x_t - x`` and ``x - xr`` (6,
    to detect a wrap) and the next state (24).
    """

    x = slice(0, 12)
    observed = slice(12, 36)
    impedance = slice(36, 48)
    reference_position = slice(48, 54)
    reference_velocity = slice(54, 60)
    state = slice(36, 60)
    wrap = slice(60, 66)
    inputs = 66

    command = slice(0, 6)
    increment = slice(6, 12)
    angle_differences = slice(12, 18)
    next_state = slice(18, 42)
    outputs = 42


#: the observation's contiguous block [f_ext, x_d, x_d', x_d''] copied into ``u``
_OBSERVED = slice(OBS_INDEX["f_ext"].start, OBS_INDEX["ddx_d"].stop)
assert (
    OBS_INDEX["f_ext"].stop == OBS_INDEX["x_d"].start
    and OBS_INDEX["x_d"].stop == OBS_INDEX["dx_d"].start
    and OBS_INDEX["dx_d"].stop == OBS_INDEX["ddx_d"].start
)
_Q, _DQ, _XD = OBS_INDEX["q"], OBS_INDEX["dq"], OBS_INDEX["x_d"]
_TIME = OBS_INDEX["time"].start
_PI = math.pi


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

    **Feedforward** (``feedforward=True``, beyond the paper; ``docs/feedforward.md``).  The
    paper drives (20), (29) and the reference model (22) with ``wp^d = x_t`` (``wp^d``: the
    paper's reference input of (29), the ``x_i^d`` of (22) being its output ``xr``).  (22) is the
    filter ``xr = Kp / (s^2 + Kd s + Kp) x_t``, whose output trails its input: at a speed
    ``V`` it lags by ``(Kd / Kp) V`` (6.3 mm at the circle's 0.63 m/s), and as ``h = x - xr``
    goes to zero the arm inherits the lag.  With ``wp^d = x_t + (Kd / Kp) x_t'`` in both:

    * the law (20), (28), (29) becomes ``v_i = Kp (x_t,i - x_i) + Kd (x_t,i' - x_i') -
      W_i^T Z(t)``: the target's velocity fed forward;
    * (22) becomes ``xr'' + Kd xr' + Kp xr = Kp x_t + Kd x_t'``, so ``eps = xr - x_t``
      obeys ``eps'' + Kd eps' + Kp eps = -x_t''``: the reference trails ``x_t`` by about
      ``|x_t''| / Kp`` (0.25 mm on the circle) instead of ``(Kd / Kp) |x_t'|``;
    * (21) - (22) cancels ``wp^d`` as before, so the error dynamics (23)-(26), (30) of
      ``h = x - xr`` and the adaptation law (31) with its Lyapunov argument (32)-(36) are
      unchanged, and ``x - x_t = h + eps``.

    On this simulator the motors act almost as velocity sources (``x' ~ c v`` per axis):
    without the feedforward the arm lags by ``(Kd/Kp + 1/(c Kp)) V`` at a speed ``V``, with it
    by ``V / (c Kp)``; the ``(Kd/Kp) V`` part goes whatever ``c``, and the rest is what the FS
    term's feedback on ``h`` acts on (7.46 -> 1.46 mm RMS on the nominal scenario).

    Feeding ``Kd x_t'`` to the law alone, with (22) unchanged, leaves the term as an input
    of (23) that the adaptation learns to cancel (``x_t'`` is a sinusoid of the FS basis),
    pulling the arm back toward the lagging reference; adding ``x_t''`` as well (``wp^d``
    the full inverse of (22), ``eps = 0``) carries the measured force's steps (``x_t''``
    has ``F_ext / M_R`` in it) into the voltages.  Both are measured worse
    (``benchmarks/feedforward.py``) and not used.

    Why the inverse is the default: (16) premultiplies by ``J^-T``, so the joint
    voltage that realizes a task-space "voltage" is ``J^T v_task`` only if task and
    joint quantities are dual (forces); the control law (20) is a position/velocity
    loop whose task-space output must be mapped like a velocity, i.e. through
    ``J^-1``.  On this arm ``J^T`` gives errors of several centimetres where the circle
    approaches the shoulder singularity (docs/physics.md quantifies it: up to 4.9 cm).

    **How a period is computed.**  Everything in a period but the kinematics, the angle
    wrap, the FS product ``W^T Z`` and the joint map is linear: the impedance step (17),
    the reference-model step (22), the command of (20) without its FS term and the
    adaptation increment of (31) are one linear map ``y = M u`` of the measured pose and
    rate, the observed force and desired trajectory, the state and the wrap corrections
    (:class:`PeriodLayout`).  The map is written once, readably, in :meth:`period_law`
    (over a batch, reusing :class:`~puma_impedance_env.task.ImpedanceIntegrator` and
    :class:`~puma_impedance_env.task.SecondOrderReference`), and ``M`` is that law applied
    to the unit vectors.  One observation applies ``M`` as one matrix-vector product
    (Pinocchio kinematics, a LAPACK solve: the scalar path), a batch as one matrix
    product (:class:`~puma_impedance_env.kinematics.BatchedKinematics`, stacked solves).

    The controller knows neither the arm's dynamics nor the motors: only the nominal
    kinematics.  Defaults are the paper's section 4.

    :param env: the env in any form, or its ``EnvConfig`` (nominal parameters: control period,
        desired trajectory frequency); see :class:`~controllers.common.base.ImpedancePolicy`.
    :param kp: ``K_p`` (V/m on positions; 1/s^2 in the reference model). in (0, 1e12]. Paper: 8000.
    :param kd: ``K_d`` (V s/m), in (0, 1e12]. Paper: 80.
    :param gamma: ``Gamma`` (scalar: ``Gamma = gamma I``), in [1e-12, 1e12]. Paper: 1e-5.
    :param sigma: sigma-modification ``sigma``, in [0, gamma / dt]. Paper: 0.
    :param n_terms: ``Upsilon``, number of Fourier terms, in [1, 1000]. Paper: 5.
    :param frequency: ``w`` (rad/s); default the task's angular frequency (pi rad/s).
    :param lyapunov_q: ``Q`` of (34) (2x2 SPD), default identity.
    :param target_impedance: ``M_R, B_R, K_R``; default the paper's 0.5, 100, 1500.
    :param corrective: keep the FS term (False: the paper's figures 9-10).
    :param mapping: ``"inverse"`` (``J^-1``) or ``"transpose"`` (``J^T``).
    :param links: the controller's nominal DH model.
    :param feedforward: feed the target impedance's velocity forward, in the law (20) and the
        reference model (22) (False: the paper's law).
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
        feedforward: bool = False,
    ) -> None:
        super().__init__(env)
        links = dh_links(links)
        self.parameters = dict(
            kp=kp, kd=kd, gamma=gamma, sigma=sigma, n_terms=n_terms, frequency=frequency, lyapunov_q=lyapunov_q,
            target_impedance=target_impedance, corrective=corrective, mapping=mapping, links=links,
            feedforward=feedforward,
        )  # fmt: skip
        self.kp = real_number(kp, "kp", positive=True, maximum=MAX_GAIN)
        self.kd = real_number(kd, "kd", positive=True, maximum=MAX_GAIN)
        if not isinstance(mapping, str) or mapping not in ("inverse", "transpose"):
            raise ValueError(f"mapping must be 'inverse' or 'transpose', got {mapping!r}")
        self.corrective = flag(corrective, "corrective")
        self.feedforward = flag(feedforward, "feedforward")
        self.mapping = mapping
        self.P = lyapunov_solution(self.kp, self.kd, lyapunov_q)
        w = self.config.trajectory.angular_frequency if frequency is None else frequency
        self.estimator = FourierSeriesEstimator(n_terms, float(w), gamma, sigma, self.P, self.dt)
        self.target_impedance = TargetImpedance.coerce(target_impedance)
        self.kinematics = TaskSpaceKinematics(links)
        L = PeriodLayout
        # M (outputs x inputs) and its transpose, from the law applied to the unit vectors
        self.period_matrix = np.ascontiguousarray(self.period_law(np.eye(L.inputs)).T)
        """``M`` of ``y = M u`` (:class:`PeriodLayout`), (42, 66)."""
        self._period_matrix_t = np.ascontiguousarray(self.period_matrix.T)
        self._allocate(1)

    @property
    def weights(self) -> np.ndarray:
        """The FS weights ``W_i`` (B, 6, n_terms)."""
        return self.estimator.weights

    # --- the linear part of a period, written once --------------------------------------------
    def period_law(self, u: np.ndarray) -> np.ndarray:
        """The linear part of one control period over a batch: ``y`` (B, 42) from ``u`` (B, 66) (:class:`PeriodLayout`).

        With ``x_t = x_d + e`` and ``x_t' = x_d' + e'`` from the target impedance's state
        ``[e, e']`` (17) and the wrap corrections ``c_t``, ``c_h`` (zero unless an angle
        difference leaves ``[-pi, pi]``):

        * command of (20) with (29), the FS term (28) apart:
          ``Kp (x_t - x + c_t) - Kd x' + Kp (wp^d - x_t)``, with ``wp^d = x_t`` (the paper)
          or ``x_t + (Kd / Kp) x_t'`` (``feedforward``);
        * adaptation increment of (31): ``dt B^T P h / gamma`` with
          ``h = [x - xr + c_h, x' - xr']``;
        * next state: (17) advanced over the period with the force held, and (22)
          advanced with its input ``wp^d`` going linearly to ``wp^d`` of the next period
          (``x_d`` extrapolated to second order, the force held).
        """
        L = PeriodLayout
        batch = u.shape[0]
        dt, kp, kd = self.dt, self.kp, self.kd
        x, dx, force, x_d, dx_d, ddx_d = (u[:, 6 * k : 6 * k + 6] for k in range(6))
        impedance = ImpedanceIntegrator(self.target_impedance, dt, batch=batch)
        impedance.state[:] = u[:, L.impedance]
        reference = SecondOrderReference(kp, kd, dt)
        reference.resize(batch)
        reference.reset(u[:, L.reference_position], u[:, L.reference_velocity])
        wrap_target = np.zeros((batch, 6))
        wrap_target[:, 3:] = u[:, L.wrap][:, :3]
        wrap_reference = np.zeros((batch, 6))
        wrap_reference[:, 3:] = u[:, L.wrap][:, 3:]
        y = np.zeros((batch, L.outputs))
        x_t, dx_t, ddx_t = self._target_signals(impedance, x_d, dx_d, ddx_d, force)
        h_position = x - reference.position
        y[:, L.command] = kp * (x_t - x + wrap_target) - kd * dx + self._law_feedforward(dx_t, ddx_t)
        y[:, L.increment] = self.estimator.increment(h_position + wrap_reference, dx - reference.velocity)
        y[:, L.angle_differences] = np.hstack([(x_t - x)[:, 3:], h_position[:, 3:]])
        impedance.step(force)
        x_d_next = x_d + dx_d * dt + 0.5 * ddx_d * dt * dt
        dx_d_next = dx_d + ddx_d * dt
        x_t_next, dx_t_next, ddx_t_next = self._target_signals(impedance, x_d_next, dx_d_next, ddx_d, force)
        reference.step(
            x_t + self._reference_feedforward(dx_t, ddx_t) / kp,
            x_t_next + self._reference_feedforward(dx_t_next, ddx_t_next) / kp,
        )
        y[:, L.next_state] = np.hstack([impedance.state, reference.position, reference.velocity])
        return y

    def _target_signals(
        self, impedance: ImpedanceIntegrator, x_d: np.ndarray, dx_d: np.ndarray, ddx_d: np.ndarray, force: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``x_t``, ``x_t'`` and ``x_t''`` (each (B, 6)) from the state ``[e, e']`` of (17) and ``x_d, x_d', x_d''``.

        ``x_t'' = x_d'' - M_R^-1 (B_R e' + K_R e + F_ext)`` (17) on the axes with ``M_R > 0``,
        ``x_d''`` on the others.
        """
        e, de = impedance.state[:, :6], impedance.state[:, 6:]
        imp = self.target_impedance
        inertial = imp.mass > 0
        dde = -(imp.damping * de + imp.stiffness * e + force) / np.where(inertial, imp.mass, 1.0)
        return x_d + e, dx_d + de, ddx_d + np.where(inertial, dde, 0.0)

    def _law_feedforward(self, dx_t: np.ndarray, ddx_t: np.ndarray) -> np.ndarray:
        """``Kp (wp^d - x_t)``, what (20) with (29) adds to ``Kp (x_t - x) - Kd x'``: ``Kd x_t'`` or zero."""
        return self.kd * dx_t if self.feedforward else np.zeros_like(dx_t)

    def _reference_feedforward(self, dx_t: np.ndarray, ddx_t: np.ndarray) -> np.ndarray:
        """``Kp (wp^d - x_t)`` in the input of (22): the law's, so that (21) - (22) is still (23)."""
        return self._law_feedforward(dx_t, ddx_t)

    # --- state ----------------------------------------------------------------------------
    def _allocate(self, batch: int) -> None:
        L = PeriodLayout
        self._inputs = np.zeros((batch, L.inputs))
        self._outputs = np.zeros((batch, L.outputs))
        u, y = self._inputs[0], self._outputs[0]  # row 0: the scalar path's views
        self._u, self._y = u, y
        self._u_x, self._u_observed, self._u_state, self._u_wrap = u[L.x], u[L.observed], u[L.state], u[L.wrap]
        self._y_command, self._y_increment = y[L.command], y[L.increment]
        self._y_angles, self._y_next = y[L.angle_differences], y[L.next_state]
        self._task = np.zeros(6)
        self.estimator.resize(batch)

    def _reset_rows(self, obs: np.ndarray, rows: np.ndarray) -> None:
        L = PeriodLayout
        u = self._inputs
        u[rows, L.state] = 0.0
        u[rows, L.reference_position] = obs[rows, _XD]
        self.estimator.reset(rows)

    def _state_arrays(self) -> dict[str, np.ndarray]:
        L = PeriodLayout
        u = self._inputs
        return {
            "impedance": u[:, L.impedance],
            "reference_position": u[:, L.reference_position],
            "reference_velocity": u[:, L.reference_velocity],
            "weights": self.estimator.weights,
        }

    def _set_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        L = PeriodLayout
        u = self._inputs
        u[:, L.impedance] = arrays["impedance"]
        u[:, L.reference_position] = arrays["reference_position"]
        u[:, L.reference_velocity] = arrays["reference_velocity"]
        self.estimator.weights[:] = arrays["weights"]

    # --- one period: scalar and batched paths side by side -------------------------------------
    def _act_one(self, obs: np.ndarray) -> np.ndarray:
        u, y, M = self._u, self._y, self.period_matrix
        kin = self.kinematics
        self._u_x[:] = kin.measure_one(obs[_Q], obs[_DQ])
        self._u_observed[:] = obs[_OBSERVED]
        np.dot(M, u, out=y)
        angles = self._y_angles.tolist()
        if max(angles) >= _PI or min(angles) <= -_PI:  # an angle difference to wrap: correct, recompute
            self._u_wrap[:] = [wrap_angle(d) - d for d in angles]
            np.dot(M, u, out=y)
            self._u_wrap[:] = 0.0
        task = self._task
        if self.corrective:
            est = self.estimator
            Z = est.basis_one(float(obs[_TIME]))
            np.subtract(self._y_command, est.estimate_one(Z), out=task)
            est.adapt_one(Z, self._y_increment)
        else:
            task[:] = self._y_command
        self._u_state[:] = self._y_next
        if self.mapping == "inverse":
            return kin.inverse_map_one(task)
        return kin.transpose_map_one(task)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        L = PeriodLayout
        u, y = self._inputs, self._outputs
        kin = self.kinematics
        kin.measure(obs[:, _Q], obs[:, _DQ], out=u[:, L.x])
        u[:, L.observed] = obs[:, _OBSERVED]
        np.matmul(u, self._period_matrix_t, out=y)
        raw = y[:, L.angle_differences]
        if not np.abs(raw).max() < _PI:  # angle differences to wrap: correct and recompute
            u[:, L.wrap] = wrap_angles(raw) - raw
            np.matmul(u, self._period_matrix_t, out=y)
            u[:, L.wrap] = 0.0
        if self.corrective:
            est = self.estimator
            Z = est.basis(obs[:, _TIME])
            task = y[:, L.command] - est.estimate(Z)
            est.adapt(Z, y[:, L.increment])
        else:
            task = y[:, L.command].copy()
        u[:, L.state] = y[:, L.next_state]
        if self.mapping == "inverse":
            return kin.inverse_map(task)
        return kin.transpose_map(task)
