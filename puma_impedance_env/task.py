"""The task: the desired circular trajectory and the target impedance (paper, section 4, eq. (17)).

* :class:`CircleTrajectory` gives the desired pose ``x_d(t)`` and its first two time
  derivatives.  The default is the paper's ``x_d(t) = [0.4 + 0.2 sin(pi t),
  -0.2 cos(pi t), 0.4, pi/2, pi/4, 0]``: a 0.2 m circle in the horizontal plane
  ``z = 0.4 m``, 2 s per lap, constant orientation (roll, pitch, yaw).
* :class:`DesiredTable` tabulates ``[x_d, x_d', x_d'']`` at the control instants ``t = k dt``
  (the single and the batched env read the same rows);
* :class:`TargetImpedance` holds the target impedance of eq. (17),
  ``M_R (x_t'' - x_d'') + B_R (x_t' - x_d') + K_R (x_t - x_d) = -F_ext``, with the
  paper's ``M_R = 0.5``, ``B_R = 100``, ``K_R = 1500`` on every axis.
* :class:`ImpedanceIntegrator` advances ``x_t`` exactly over one control period with
  the measured force held (zero-order hold), as a digital controller would.  The env
  and the controllers share it.
* :class:`SecondOrderReference` is the reference model (22) that follows ``x_t``; the FS
  controller tracks it, and the evaluation metrics measure every policy against it.

Units: positions m, angles rad, forces N (torques N m on the angular axes); the
impedance parameters are per axis (``M_R`` in kg, ``B_R`` in N s/m, ``K_R`` in N/m on
the translational axes, the rotational analogues on the angular ones).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from scipy.linalg import expm

from .validation import coerce_dataclass, real_array, real_number

__all__ = [
    "CircleTrajectory",
    "DesiredTable",
    "TargetImpedance",
    "IMPEDANCE_LIMITS",
    "TRAJECTORY_LIMITS",
    "ImpedanceIntegrator",
    "SecondOrderReference",
]

_PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


#: allowed range of the trajectory's numbers: (minimum, maximum, unit) per value; minimum None: > 0
TRAJECTORY_LIMITS: dict[str, tuple[float | None, float, str]] = {
    "center": (-2.0, 2.0, "m"),
    "radius": (0.0, 1.0, "m"),
    "period": (None, 1e6, "s"),
    "orientation": (-2.0 * math.pi, 2.0 * math.pi, "rad"),
    "phase": (-2.0 * math.pi, 2.0 * math.pi, "rad"),
}


@dataclass(frozen=True, eq=False)
class CircleTrajectory:
    """Desired end-effector pose moving on a circle at constant orientation.

    ``p_d(t) = center + radius (sin(w t + phase) e1 - cos(w t + phase) e2)`` with
    ``w = 2 pi / period`` and ``(e1, e2)`` the axes of ``plane``; the orientation is
    constant.  Default: the paper's section 4.
    """

    center: Any = (0.4, 0.0, 0.4)
    """Circle centre in the base frame (m), 3 values each in [-2, 2] (the PUMA reaches about 0.9 m)."""
    radius: float = 0.2
    """Circle radius (m), in [0, 1]."""
    period: float = 2.0
    """Time per lap (s), in (0, 1e6]; the env also requires at least 100 control periods per lap."""
    plane: str = "xy"
    """Plane of the circle: ``"xy"``, ``"xz"`` or ``"yz"``."""
    orientation: Any = (math.pi / 2, math.pi / 4, 0.0)
    """Constant ``[roll, pitch, yaw]`` (rad), each in [-2 pi, 2 pi], the pitch away from +-pi/2."""
    phase: float = 0.0
    """Phase at ``t = 0`` (rad), in [-2 pi, 2 pi]."""

    def __post_init__(self) -> None:
        low, high, unit = TRAJECTORY_LIMITS["center"]
        center = real_array(self.center, "trajectory.center", 3, minimum=low, maximum=high, unit=unit, scalar=False,
                            what="x, y, z")  # fmt: skip
        low, high, unit = TRAJECTORY_LIMITS["orientation"]
        orientation = real_array(self.orientation, "trajectory.orientation", 3, minimum=low, maximum=high, unit=unit,
                                 scalar=False, what="roll, pitch, yaw")  # fmt: skip
        if abs(math.cos(orientation[1])) < 1e-6:
            raise ValueError(
                "trajectory.orientation: the pitch must stay away from +-pi/2 (the roll-pitch-yaw singularity), "
                f"got {float(orientation[1])!r} rad"
            )
        scalars = {}
        for name in ("radius", "period", "phase"):
            low, high, unit = TRAJECTORY_LIMITS[name]
            scalars[name] = real_number(getattr(self, name), f"trajectory.{name}", minimum=low, positive=low is None,
                                        maximum=high, unit=unit)  # fmt: skip
        radius, period, phase = scalars["radius"], scalars["period"], scalars["phase"]
        if not isinstance(self.plane, str) or self.plane not in _PLANES:
            raise ValueError(f"trajectory.plane must be one of {', '.join(map(repr, _PLANES))}; got {self.plane!r}")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "orientation", orientation)
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "period", period)
        object.__setattr__(self, "phase", phase)

    @property
    def angular_frequency(self) -> float:
        """``w = 2 pi / period`` (rad/s)."""
        return 2.0 * math.pi / self.period

    def evaluate(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """``[x_d, x_d', x_d'']`` at time ``t`` (s), as a (3, 6) array (m, m/s, m/s^2; rad ...)."""
        if out is None:
            out = np.zeros((3, 6))
        w = 2.0 * math.pi / self.period
        th = w * t + self.phase
        s, c = math.sin(th), math.cos(th)
        i, j = _PLANES[self.plane]
        rad = self.radius
        out[0, :3] = self.center
        out[0, i] += rad * s
        out[0, j] -= rad * c
        out[0, 3:] = self.orientation
        out[1, :] = 0.0
        out[1, i] = rad * w * c
        out[1, j] = rad * w * s
        out[2, :] = 0.0
        out[2, i] = -rad * w * w * s
        out[2, j] = rad * w * w * c
        return out

    def evaluate_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorized :meth:`evaluate`: ``(x_d, x_d', x_d'')`` each of shape ``t.shape + (6,)``."""
        t = np.asarray(t, dtype=float)
        w = 2.0 * math.pi / self.period
        th = w * t + self.phase
        s, c = np.sin(th), np.cos(th)
        i, j = _PLANES[self.plane]
        x = np.zeros(t.shape + (6,))
        dx = np.zeros_like(x)
        ddx = np.zeros_like(x)
        x[..., :3] = self.center
        x[..., i] += self.radius * s
        x[..., j] -= self.radius * c
        x[..., 3:] = self.orientation
        dx[..., i] = self.radius * w * c
        dx[..., j] = self.radius * w * s
        ddx[..., i] = -self.radius * w * w * s
        ddx[..., j] = self.radius * w * w * c
        return x, dx, ddx

    def replace(self, **changes: Any) -> "CircleTrajectory":
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return {
            f.name: (getattr(self, f.name).tolist() if isinstance(getattr(self, f.name), np.ndarray) else getattr(self, f.name))
            for f in fields(self)
        }

    @classmethod
    def coerce(cls, value: "CircleTrajectory | dict[str, Any] | None") -> "CircleTrajectory":
        """From an instance, a dict of overrides or ``None`` (the paper's circle)."""
        return coerce_dataclass(cls, value, "trajectory")


class DesiredTable:
    """``[x_d, x_d', x_d'']`` (18 values) at ``t = k dt`` for step ``k``, tabulated ahead in a window of steps.

    Row ``k`` is :meth:`CircleTrajectory.evaluate_many` at ``t = float(k) * dt``, so every
    reader of step ``k`` sees the same numbers whatever window it was computed in.

    :param trajectory: the desired trajectory.
    :param dt: control period (s).
    :param block: steps tabulated beyond the last one asked for when the window moves.
    """

    def __init__(self, trajectory: CircleTrajectory, dt: float, block: int = 4096) -> None:
        self.trajectory = trajectory
        self.dt = float(dt)
        self.block = int(block)
        self.start = 0
        self.table = np.zeros((0, 18))
        self.cover(0, 0)

    def cover(self, first: int, last: int) -> None:
        """Make the window hold steps ``first ... last`` (it moves to start at ``first`` if needed)."""
        if first >= self.start and last < self.start + len(self.table):
            return
        self.start = int(first)
        t = (self.start + np.arange(int(last) - self.start + 1 + self.block)) * self.dt
        x, dx, ddx = self.trajectory.evaluate_many(t)
        self.table = np.concatenate([x, dx, ddx], axis=1)

    def row(self, step: int) -> np.ndarray:
        """``[x_d, x_d', x_d'']`` (18,) at step ``step`` (a view of the table)."""
        k = step - self.start
        if k < 0 or k >= len(self.table):
            self.cover(step, step)
            k = 0
        return self.table[k]

    def take(self, steps: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The rows of ``steps`` (N,) into ``out`` (N, 18)."""
        self.cover(int(steps.min()), int(steps.max()))
        if self.start:
            steps = steps - self.start
        return np.take(self.table, steps, axis=0, out=out, mode="clip")  # (every index is in the window)


#: allowed range of each target-impedance field per axis: (minimum, maximum, unit on the translational axes)
IMPEDANCE_LIMITS: dict[str, tuple[float, float, str]] = {
    "mass": (0.0, 1e4, "kg"),
    "damping": (1e-3, 1e6, "N s/m"),
    "stiffness": (0.0, 1e8, "N/m"),
}


#: the discretizations computed so far: (mass, damping, stiffness bytes, dt) -> (Phi, Gamma)
_DISCRETIZATIONS: dict[tuple[bytes, bytes, bytes, float], tuple[np.ndarray, np.ndarray]] = {}
#: how far (relative, in the units of ``[e, dt e']``) the matrix exponential of an axis may stray from its
#: closed form before the discretization is refused as not representable
DISCRETIZATION_TOLERANCE = 1e-8


def mass_spring_damper_transition(mass: float, damping: float, stiffness: float, t: float) -> np.ndarray:
    """``exp(A t)`` of ``A = [[0, 1], [-K/M, -B/M]]`` (one axis of (17) with ``M > 0``) in closed form, (2, 2).

    From the roots of ``M s^2 + B s + K``: ``exp(A t) = c0 I + c1 A`` with, for real roots (the slow one
    ``s2 = K / q``, the fast one ``s1 = q / M``, ``q = -(B + sqrt(B^2 - 4 M K)) / 2``: no cancellation),
    ``c1 = exp(s2 t) expm1((s1 - s2) t) / (s1 - s2)`` and ``c0 = exp(s2 t) - s2 c1``, and for complex roots
    ``a +- i w``, ``c1 = exp(a t) sin(w t) / w`` and ``c0 = exp(a t) (cos(w t) - a sin(w t) / w)``.  It stays
    accurate where the scaling of a general matrix exponential does not (time constants many orders below ``t``):
    :meth:`TargetImpedance.discretize` checks the exponential against it.
    """
    m, b, k = float(mass), float(damping), float(stiffness)
    a = np.array([[0.0, 1.0], [-k / m, -b / m]])
    disc = b * b - 4.0 * m * k
    if disc >= 0.0:
        root = math.sqrt(disc)
        q = -0.5 * (b + root)
        slow = k / q if q != 0.0 else 0.0
        gap = -root / m  # (fast - slow)
        decay = math.exp(slow * t)
        c1 = decay * (t if gap == 0.0 else math.expm1(gap * t) / gap)
        c0 = decay - slow * c1
    else:
        w = 0.5 * math.sqrt(-disc) / m
        alpha = -0.5 * b / m
        decay = math.exp(alpha * t)
        sinc = math.sin(w * t) / w
        c1 = decay * sinc
        c0 = decay * (math.cos(w * t) - alpha * sinc)
    return c0 * np.eye(2) + c1 * a


@dataclass(frozen=True, eq=False)
class TargetImpedance:
    """Target impedance of eq. (17): ``M_R e'' + B_R e' + K_R e = -F_ext`` with ``e = x_t - x_d``.

    Diagonal: one value per task axis (a scalar applies to all six).
    """

    mass: Any = 0.5
    """Desired inertia ``M_R`` (kg on the translational axes), in [0, 1e4] (0: first-order axis). Paper, section 4: 0.5."""
    damping: Any = 100.0
    """Desired damping ``B_R`` (N s/m), in [1e-3, 1e6]. Paper: 100."""
    stiffness: Any = 1500.0
    """Desired stiffness ``K_R`` (N/m), in [0, 1e8]. Paper: 1500."""

    def __post_init__(self) -> None:
        for name, (minimum, maximum, unit) in IMPEDANCE_LIMITS.items():
            value = real_array(getattr(self, name), f"target_impedance.{name}", 6, minimum=minimum, maximum=maximum,
                               unit=unit, what="one per task axis")  # fmt: skip
            object.__setattr__(self, name, value)

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretization over ``dt`` (s).

        Returns ``(Phi, Gamma)`` of shapes (12, 12) and (12, 6) such that the state
        ``s = [e (6); e' (6)]`` advances as ``s+ = Phi s + Gamma F`` with the force ``F``
        held over the period.  Axes with ``M_R = 0`` follow the first-order law
        ``B_R e' + K_R e = -F``; their ``e'`` is the algebraic value with the held force.

        :raises ValueError: naming ``target_impedance`` if the discretization is not finite,
            not stable, or not accurate: time constants far below ``dt`` that the matrix
            exponential cannot represent (e.g. a tiny mass with a large damping or stiffness), found
            where an axis's exponential strays from :func:`mass_spring_damper_transition` by more
            than :data:`DISCRETIZATION_TOLERANCE`.
        """
        dt = real_number(dt, "control_period", positive=True, unit="s")
        key = (self.mass.tobytes(), self.damping.tobytes(), self.stiffness.tobytes(), dt)
        cached = _DISCRETIZATIONS.get(key)
        if cached is not None:  # (the env checks it when its config is made, the integrator uses it again)
            return cached[0].copy(), cached[1].copy()
        phi = np.zeros((12, 12))
        gam = np.zeros((12, 6))
        with np.errstate(all="ignore"):
            try:
                for i in range(6):
                    self._discretize_axis(i, dt, phi, gam)
                finite = bool(np.isfinite(phi).all() and np.isfinite(gam).all())
                stable = finite and float(np.max(np.abs(np.linalg.eigvals(phi)))) <= 1.0 + 1e-9
                accurate = stable and all(self._axis_accurate(i, dt, phi) for i in range(6))
            except (ArithmeticError, ValueError, np.linalg.LinAlgError):
                finite = stable = accurate = False
        if not accurate:
            problem = "not accurate (the matrix exponential cannot represent it)" if stable else "not stable" if finite else "not finite"
            raise ValueError(
                f"target_impedance (mass {self.mass.tolist()}, damping {self.damping.tolist()}, stiffness "
                f"{self.stiffness.tolist()}): the exact discretization over control_period = {dt:g} s is "
                f"{problem}; use a larger mass (or 0 for a first-order axis) or a smaller damping and stiffness"
            )
        if len(_DISCRETIZATIONS) >= 64:
            _DISCRETIZATIONS.clear()
        _DISCRETIZATIONS[key] = (phi.copy(), gam.copy())
        return phi, gam

    def _discretize_axis(self, i: int, dt: float, phi: np.ndarray, gam: np.ndarray) -> None:
        """Write axis ``i``'s entries of ``(Phi, Gamma)`` (see :meth:`discretize`)."""
        m, b, k = float(self.mass[i]), float(self.damping[i]), float(self.stiffness[i])
        if m > 0:
            aug = np.array([[0.0, 1.0, 0.0], [-k / m, -b / m, -1.0 / m], [0.0, 0.0, 0.0]])
            ex = expm(aug * dt)
            phi[np.ix_([i, 6 + i], [i, 6 + i])] = ex[:2, :2]
            gam[[i, 6 + i], i] = ex[:2, 2]
        else:
            lam = k / b
            decay = math.exp(-lam * dt)
            # e+ = decay e - F * integral_0^dt exp(-lam s) ds / b
            integral = dt if lam == 0 else -math.expm1(-lam * dt) / lam
            phi[i, i] = decay
            gam[i, i] = -integral / b
            # e'+ = -(K e+ + F) / b
            phi[6 + i, i] = -k / b * decay
            gam[6 + i, i] = -k / b * gam[i, i] - 1.0 / b

    def _axis_accurate(self, i: int, dt: float, phi: np.ndarray) -> bool:
        """Whether axis ``i``'s block of ``Phi`` is its closed form to :data:`DISCRETIZATION_TOLERANCE` (first-order
        axes are closed forms already)."""
        if self.mass[i] == 0:
            return True
        scale = np.array([1.0, dt])  # (in the units of [e, dt e'])
        block = phi[np.ix_([i, 6 + i], [i, 6 + i])] * scale[:, None] / scale[None, :]
        exact = mass_spring_damper_transition(self.mass[i], self.damping[i], self.stiffness[i], dt) * scale[:, None] / scale[None, :]
        return bool(np.all(np.abs(block - exact) <= DISCRETIZATION_TOLERANCE * (1.0 + np.abs(exact))))

    def equilibrium_force(self, desired_x: float, wall_position: float, wall_stiffness: float) -> float:
        """Steady contact force (N) on the wall when ``x = x_t`` and ``x_d`` rests at ``desired_x`` (m).

        From ``K_R (x_t - x_d) = -f`` and ``f = k_e (x_t - x_e)``:
        ``f = k_e K_R (x_d - x_e) / (K_R + k_e)`` (first task axis).
        """
        k = float(self.stiffness[0])
        pen = desired_x - wall_position
        if pen <= 0:
            return 0.0
        return wall_stiffness * k * pen / (k + wall_stiffness)

    def replace(self, **changes: Any) -> "TargetImpedance":
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name).tolist() for f in fields(self)}

    @classmethod
    def coerce(cls, value: "TargetImpedance | dict[str, Any] | None") -> "TargetImpedance":
        """From an instance, a dict of overrides or ``None`` (the paper's values)."""
        return coerce_dataclass(cls, value, "target_impedance")


class ImpedanceIntegrator:
    """Advances the target pose ``x_t`` of eq. (17) over control periods (force held).

    Works on one system (state shape (12,)) or a batch (``batch=N``: state (N, 12)).
    The state is ``[x_t - x_d, x_t' - x_d']``; ``x_t = x_d + state[:6]``.

    :param impedance: the target impedance.
    :param dt: control period (s).
    :param batch: number of independent copies, or ``None`` for a single one.
    """

    def __init__(self, impedance: TargetImpedance, dt: float, batch: int | None = None) -> None:
        self.impedance = impedance
        self.dt = float(dt)
        self.phi, self.gamma = impedance.discretize(self.dt)
        # one product per step: [state; F] -> state+
        self._transition = np.ascontiguousarray(np.hstack([self.phi, self.gamma]))
        self._transition_t = np.ascontiguousarray(self._transition.T)
        shape = (18,) if batch is None else (int(batch), 18)
        self._augmented = np.zeros(shape)
        self.state = self._augmented[..., :12]
        """``[x_t - x_d, x_t' - x_d']`` (a view, updated in place)."""
        self._next = np.zeros(shape[:-1] + (12,))

    def reset(self, index: Any = Ellipsis) -> None:
        """Start at ``x_t = x_d``, ``x_t' = x_d'`` (eq. (17) at rest), for all or some batch rows."""
        self._augmented[index] = 0.0

    def step(self, force: np.ndarray) -> np.ndarray:
        """Advance one period with the generalized force ``F_ext`` (6,) or (N, 6) held; returns the state."""
        aug = self._augmented
        aug[..., 12:] = force
        if aug.ndim == 1:
            np.dot(self._transition, aug, out=self._next)
        else:
            np.dot(aug, self._transition_t, out=self._next)
        aug[..., :12] = self._next
        return self.state

    def step_normal_force(self, f: float) -> np.ndarray:
        """:meth:`step` of one system with ``F_ext = [f, 0, 0, 0, 0, 0]`` (the wall's force, N), the same numbers."""
        aug = self._augmented
        aug[12] = f  # (the other force entries stay 0: this system only ever gets the wall's normal force)
        np.dot(self._transition, aug, out=self._next)
        aug[:12] = self._next
        return self.state

    def target(self, desired: np.ndarray) -> np.ndarray:
        """``[x_t, x_t']`` as (2, 6) (or (N, 2, 6)) from ``desired`` whose first two rows are ``[x_d, x_d']``."""
        s = self.state.reshape(self.state.shape[:-1] + (2, 6))
        return desired[..., :2, :] + s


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
