"""The electrically driven arm in contact with the wall: eqs. (1)-(4) put together.

Joint-space dynamics (eq. (1) with eq. (2) substituted):

    (D(q) + Jm/r^2) q'' + C(q, q') q' + g(q) + (Bm/r^2) q' + J(q)^T F_ext = (Km/r) Ia
    L Ia' + R Ia + (Kb/r) q' = u,         u = sat(v)                          (3), (4)

``D``, ``C``, ``g`` come from Pinocchio; the reflected rotor inertia ``Jm/r^2`` is
the model's ``armature``.  The state is ``y = [q (rad), q' (rad/s), Ia (A)]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pinocchio as pin

from .arm import PumaArm
from .contact import WallParameters, wall_force
from .integration import CONTACT_MARGIN, ExponentialTrapezoid, circuit_coefficients, contact_substeps
from .motors import MotorParameters
from .validation import real_array, real_number

__all__ = ["PlantParameters", "ElectromechanicalPlant", "EnergyMeter", "configure_model", "reach_bound"]


@dataclass(frozen=True, eq=False)
class PlantParameters:
    """Everything the simulated plant depends on besides the arm's geometry."""

    motor: MotorParameters = field(default_factory=MotorParameters)
    """The six motors (eqs. (2)-(4))."""
    wall: WallParameters = field(default_factory=WallParameters)
    """The wall (section 4)."""
    link_mass_scale: Any = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    """Factor on each link's mass and rotational inertia (dimensionless, > 0); 1 = the nominal table."""

    def __post_init__(self) -> None:
        for name, cls in (("motor", MotorParameters), ("wall", WallParameters)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")
        scale = real_array(self.link_mass_scale, "link_mass_scale", 6, positive=True, what="factors on the links' masses")
        object.__setattr__(self, "link_mass_scale", scale)

    def replace(self, **changes: Any) -> "PlantParameters":
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return {
            "motor": self.motor.as_dict(),
            "wall": {"position": self.wall.position, "stiffness": self.wall.stiffness, "damping": self.wall.damping},
            "link_mass_scale": self.link_mass_scale.tolist(),
        }


def configure_model(model: pin.Model, nominal_inertias: list[pin.Inertia], parameters: PlantParameters) -> None:
    """Write the link inertias and rotor armatures (``Jm / r^2``) of ``parameters`` into a Pinocchio model.

    The integrator's predictor models are copies of it with the implicit back-EMF term added
    to the armature (:class:`~.integration.ExponentialTrapezoid`).

    :param model: the model of the corrector ABA and of the kinematics.
    :param nominal_inertias: the unscaled inertias, indexed by joint (index 0, the universe, unused).
    :param parameters: link mass scales and motors to apply.
    """
    for i in range(1, model.njoints):
        s = float(parameters.link_mass_scale[i - 1])
        base = nominal_inertias[i]
        model.inertias[i] = pin.Inertia(s * base.mass, base.lever.copy(), s * base.inertia)
    model.armature = parameters.motor.reflected_inertia.copy()


def reach_bound(model: pin.Model, tip_placement: pin.SE3) -> float:
    """An upper bound (m) of the distance from any joint axis to the tip: the sum of the joint offsets and the tip's.

    Then ``|x'| <= reach * sum_j |q'_j|`` for the tip's speed along any axis.
    """
    return float(sum(np.linalg.norm(model.jointPlacements[j].translation) for j in range(2, model.njoints))) + float(
        np.linalg.norm(tip_placement.translation)
    )


class ElectromechanicalPlant:
    """Simulated plant: state, parameters, continuous model and the period-step integrator.

    :param arm: the arm (its Pinocchio model is copied; the copy carries the rotor inertia).
    :param parameters: motor, wall and link-mass parameters.
    :param dt: control period (s).
    :param substeps: integrator sub-steps per period (more at the wall: :func:`~.integration.contact_substeps`).
    :param contact_aware: let the integrator cut the periods at the wall (default).
    """

    def __init__(
        self, arm: PumaArm, parameters: PlantParameters, dt: float, substeps: int = 1, contact_aware: bool = True
    ) -> None:
        self.arm = arm
        self.model = arm.model.copy()
        self._nominal_inertias = [self.model.inertias[i].copy() for i in range(self.model.njoints)]
        self.data = self.model.createData()
        self.kinematics_data = self.model.createData()
        self._aux_data = self.model.createData()
        self.ee_joint = arm.ee_joint_id
        self.ee_frame = arm.ee_frame_id
        self._joint_frame = arm.ee_is_joint_frame
        self.state = np.zeros(18)
        """``[q (rad), q' (rad/s), Ia (A)]``."""
        self.q = self.state[:6]
        self.dq = self.state[6:12]
        self.current = self.state[12:]
        self.force = 0.0
        """Wall force ``f`` (N) at the current state (``F_ext = [f, 0, ...]``)."""
        self.penetration = -1.0
        """``x - x_e`` (m) at the current state."""
        self._twist_buffer = np.zeros(6)
        self._twist_cache: np.ndarray | None = None
        self._jacobian_cache = np.zeros((6, 6))
        self.contact_torque = np.zeros(6)
        """``J(q)^T F_ext`` (N m) at the current state."""
        self._zero = np.zeros(6)
        self._zero.setflags(write=False)
        self._bind_tip_view()
        self.parameters = parameters
        configure_model(self.model, self._nominal_inertias, parameters)
        self.integrator = ExponentialTrapezoid(self, dt, substeps, contact_aware)
        self.set_parameters(parameters)

    # --- parameters ----------------------------------------------------------------
    def set_parameters(self, parameters: PlantParameters) -> None:
        """Use new motor, wall and link parameters from now on (e.g. at reset)."""
        self.parameters = parameters
        motor = parameters.motor
        self.wall = parameters.wall
        self._Kt = motor.joint_torque_gain
        self._Ke = motor.joint_emf_gain
        self._Bv = motor.reflected_friction
        self._inverse_armature_list = (1.0 / motor.reflected_inertia).tolist()
        configure_model(self.model, self._nominal_inertias, parameters)
        self.integrator.configure()

    @property
    def model_implicit(self) -> pin.Model:
        """The integrator's current predictor model (armature plus the implicit back-EMF term)."""
        return self.integrator.model_implicit

    @property
    def data_implicit(self) -> pin.Data:
        """Its data."""
        return self.integrator.data_implicit

    def contact_substeps(self) -> int:
        """Sub-steps of the next period by :func:`~.integration.contact_substeps`, at the current state."""
        integrator = self.integrator
        base = integrator.substeps
        pen = self.penetration
        dt = integrator.dt
        speed = float(self.tip_twist()[0])  # (the signals computed it for this state already)
        if pen + CONTACT_MARGIN + 2.0 * dt * max(speed, 0.0) < 0.0:  # away from the wall: the base count
            return base
        j0, j1, j2, j3, j4, j5 = self._jacobian_cache[0].tolist()  # (the tip Jacobian tip_twist read)
        a0, a1, a2, a3, a4, a5 = self._inverse_armature_list
        inverse_mass = j0 * j0 * a0 + j1 * j1 * a1 + j2 * j2 * a2 + j3 * j3 * a3 + j4 * j4 * a4 + j5 * j5 * a5
        wall = self.wall
        return contact_substeps(base, pen, speed, inverse_mass, wall.stiffness, wall.damping, dt)

    # --- kinematics and contact -----------------------------------------------------
    def _bind_tip_view(self) -> None:
        """Hold NumPy views of the tip placement in ``kinematics_data`` if Pinocchio exposes them by reference."""
        data = self.kinematics_data
        placement = data.oMi[self.ee_joint] if self._joint_frame else data.oMf[self.ee_frame]
        self._tip_translation = placement.translation
        self._tip_rotation = placement.rotation
        q = np.zeros(self.model.nq)
        q[1] = 0.3
        self._kinematics(q)
        expected = (data.oMi[self.ee_joint] if self._joint_frame else data.oMf[self.ee_frame]).translation.copy()
        self._tip_view_ok = bool(np.array_equal(self._tip_translation, expected))
        self._fast_tip = self._tip_view_ok and self._joint_frame

    def _kinematics(self, q: np.ndarray) -> None:
        pin.computeJointJacobians(self.model, self.kinematics_data, q)
        if not self._joint_frame:
            pin.updateFramePlacement(self.model, self.kinematics_data, self.ee_frame)

    @property
    def tip_position(self) -> np.ndarray:
        """End-effector position (m) at the last kinematics update (a view: copy it to keep it)."""
        if self._tip_view_ok:
            return self._tip_translation
        data = self.kinematics_data
        return (data.oMi[self.ee_joint] if self._joint_frame else data.oMf[self.ee_frame]).translation

    @property
    def tip_rotation(self) -> np.ndarray:
        """End-effector rotation matrix at the last kinematics update."""
        if self._tip_view_ok:
            return self._tip_rotation
        data = self.kinematics_data
        return (data.oMi[self.ee_joint] if self._joint_frame else data.oMf[self.ee_frame]).rotation

    def tip_jacobian(self) -> np.ndarray:
        """Geometric Jacobian (6, 6), base-frame axes, at the last kinematics update (a new array)."""
        if self._joint_frame:
            return pin.getJointJacobian(self.model, self.kinematics_data, self.ee_joint, pin.LOCAL_WORLD_ALIGNED)
        return pin.getFrameJacobian(self.model, self.kinematics_data, self.ee_frame, pin.LOCAL_WORLD_ALIGNED)

    def tip_twist(self) -> np.ndarray:
        """The tip twist ``J(q) q' = [v; omega]`` (6,) at the current state (m/s, rad/s, base axes).

        Computed once per kinematics update (the signals and the sub-step rule both read it);
        the returned buffer is overwritten by the next computation: copy it to keep it.
        """
        twist = self._twist_cache
        if twist is None:
            self._jacobian_cache = jacobian = self.tip_jacobian()
            twist = self._twist_cache = np.dot(jacobian, self.dq, out=self._twist_buffer)
        return twist

    def update_contact(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Kinematics at ``(q, dq)``, the wall force, and ``J^T F_ext`` (N m), which is returned and cached.

        Hot path: one Pinocchio call (joint Jacobians, which include the placements),
        plus one to read the tip Jacobian while in contact.
        """
        self._twist_cache = None
        pin.computeJointJacobians(self.model, self.kinematics_data, q)
        if self._fast_tip:
            x = self._tip_translation[0]
        else:
            if not self._joint_frame:
                pin.updateFramePlacement(self.model, self.kinematics_data, self.ee_frame)
            x = self.tip_position[0]
        wall = self.wall
        penetration = self.penetration = x - wall.position
        if penetration < 0.0:  # (wall_force would give 0: skip the Jacobian)
            self.force = 0.0
            self.contact_torque = self._zero
            return self._zero
        jx = self.tip_jacobian()[0]
        speed = float(jx @ dq) if wall.damping > 0.0 else 0.0
        f = wall_force(penetration, speed, wall.stiffness, wall.damping)
        self.force = f
        self.contact_torque = f * jx
        return self.contact_torque

    # --- state ----------------------------------------------------------------------
    def reset(self, q: np.ndarray, dq: np.ndarray | None = None, current: np.ndarray | None = None) -> None:
        """Set the state and update the kinematics and contact force (the integrator forgets its last period)."""
        self.state[:6] = q
        self.state[6:12] = 0.0 if dq is None else dq
        self.state[12:] = 0.0 if current is None else current
        self.integrator.clear()
        self.update_contact(self.q, self.dq)

    def set_state(self, state: np.ndarray) -> None:
        """Continue from ``state`` = ``[q, q', Ia]`` (18,): :meth:`reset` from a full state."""
        self.reset(state[:6], state[6:12], state[12:])

    def step(self, u: np.ndarray) -> None:
        """Advance one control period with the held, already saturated voltage ``u`` (V)."""
        self.integrator.step(u)

    # --- continuous model (reference, checks) ----------------------------------------
    def generalized_contact_force(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``J(q)^T F_ext`` (N m) computed from scratch (no caches touched)."""
        data = self._aux_data
        pin.computeJointJacobians(self.model, data, q)
        pin.updateFramePlacements(self.model, data)
        x = data.oMf[self.ee_frame].translation[0]
        J = pin.getFrameJacobian(self.model, data, self.ee_frame, pin.LOCAL_WORLD_ALIGNED)
        f = self.wall.force(x, float(J[0] @ dq))
        return f * J[0]

    def derivative(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Right-hand side ``y'`` of the continuous model for the held voltage ``u`` (V)."""
        q, v, current = y[:6], y[6:12], y[12:]
        motor = self.parameters.motor
        tau = self._Kt * current - self._Bv * v - self.generalized_contact_force(q, v)
        acc = pin.aba(self.model, self._aux_data, q, v, tau)
        dcurrent = (u - motor.R * current - self._Ke * v) / motor.L
        return np.concatenate([v, acc, dcurrent])

    # --- energies ---------------------------------------------------------------------
    def kinetic_energy(self, q: np.ndarray | None = None, dq: np.ndarray | None = None) -> float:
        """Kinetic energy of links and rotors, ``0.5 q'^T (D + Jm/r^2) q'`` (J)."""
        q = self.q if q is None else q
        dq = self.dq if dq is None else dq
        M = pin.crba(self.model, self._aux_data, q)
        M = np.triu(M) + np.triu(M, 1).T
        return 0.5 * float(dq @ M @ dq)

    def potential_energy(self, q: np.ndarray | None = None) -> float:
        """Gravitational potential energy (J)."""
        return float(pin.computePotentialEnergy(self.model, self._aux_data, self.q if q is None else q))

    def magnetic_energy(self, current: np.ndarray | None = None) -> float:
        """Energy in the armature inductances, ``0.5 sum L Ia^2`` (J)."""
        current = self.current if current is None else current
        return 0.5 * float(np.sum(self.parameters.motor.L * current**2))

    def wall_energy(self, q: np.ndarray | None = None) -> float:
        """Elastic energy stored in the wall (J)."""
        data = self._aux_data
        pin.framesForwardKinematics(self.model, data, self.q if q is None else q)
        return self.wall.energy(float(data.oMf[self.ee_frame].translation[0]))

    def stored_energy(self) -> float:
        """Kinetic + potential + magnetic + wall-elastic energy (J) at the current state."""
        return self.kinetic_energy() + self.potential_energy() + self.magnetic_energy() + self.wall_energy()


class EnergyMeter:
    """Electromechanical energy account of a run, integrated period by period.

    Within a period the integrator's own assumptions (velocity linear in time, the
    current the closed-form solution of eq. (3)) give the electrical input
    ``int u.Ia``, the copper loss ``int R Ia^2`` and the rotor friction loss
    ``int Bv q'^2`` in closed form; the wall's damping loss uses the trapezoid rule.
    The balance ``input = copper + friction + wall damping + change of stored energy``
    then holds to the integrator's accuracy.
    """

    def __init__(self, plant: ElectromechanicalPlant) -> None:
        self.plant = plant
        self.reset()

    def reset(self) -> None:
        self.electrical_input = 0.0
        self.copper_loss = 0.0
        self.friction_loss = 0.0
        self.wall_damping_loss = 0.0
        self.initial_stored = self.plant.stored_energy()

    def accumulate(
        self, y0: np.ndarray, y1: np.ndarray, u: np.ndarray, h: float, xdot0: float, xdot1: float, f0: float, f1: float
    ) -> None:
        """Add one (sub-)period from state ``y0`` to ``y1`` with held voltage ``u``.

        :param xdot0: the tip's speed along x at ``y0`` (m/s); ``xdot1`` at ``y1``.
        :param f0: the wall force at ``y0`` (N); ``f1`` at ``y1``.
        """
        motor = self.plant.parameters.motor
        Ke = motor.joint_emf_gain
        Bv = motor.reflected_friction
        R, L = motor.R, motor.L
        a = R / L
        c = circuit_coefficients(R, L, h)
        v0, v1, I0 = y0[6:12], y1[6:12], y0[12:]
        F0 = (u - Ke * v0) / L
        K = Ke * (v1 - v0) / (L * h)
        # Ia(s) = P + Q s + S exp(-a s)
        P = F0 / a + K / a**2
        Q = -K / a
        S = I0 - P
        E = c["E"]
        em1 = -np.expm1(-a * h)
        int_exp = em1 / a
        int_s_exp = (em1 - a * h * E) / a**2
        int_exp2 = -np.expm1(-2 * a * h) / (2 * a)
        mean = c["alpha"] * I0 + c["beta"] * F0 - K * c["psi"]
        int_I2 = P**2 * h + P * Q * h**2 + Q**2 * h**3 / 3 + 2 * P * S * int_exp + 2 * Q * S * int_s_exp + S**2 * int_exp2
        self.electrical_input += float(np.sum(u * mean)) * h
        self.copper_loss += float(np.sum(R * int_I2))
        self.friction_loss += float(np.sum(Bv * (v0**2 + v0 * v1 + v1**2))) * h / 3.0
        wall = self.plant.wall
        if wall.damping > 0:
            # what the wall took (f x', trapezoid) less what it stores: its damping, and the elastic energy
            # it gives up while the force is cut at 0 (the wall never pulls)
            stored0 = wall.energy(self._tip_x(y0))
            stored1 = wall.energy(self._tip_x(y1))
            if f0 > 0.0 or f1 > 0.0 or stored0 > 0.0 or stored1 > 0.0:
                self.wall_damping_loss += 0.5 * h * (f0 * xdot0 + f1 * xdot1) - (stored1 - stored0)

    #: the accumulators that :meth:`state` and :meth:`restore` carry
    _ACCUMULATORS = ("electrical_input", "copper_loss", "friction_loss", "wall_damping_loss", "initial_stored")

    def state(self) -> dict[str, float]:
        """The account so far (J), for a snapshot."""
        return {name: float(getattr(self, name)) for name in self._ACCUMULATORS}

    @classmethod
    def check_state(cls, state: Any, name: str) -> None:
        """Refuse (``ValueError`` naming ``name``) what is not a :meth:`state`: a mapping of the account's finite values."""
        if not isinstance(state, Mapping) or set(state) != set(cls._ACCUMULATORS):
            raise ValueError(f"{name} must be a mapping of {', '.join(cls._ACCUMULATORS)} (J); got {state!r:.120}")
        for key in cls._ACCUMULATORS:
            real_number(state[key], f"{name}[{key!r}]")

    def restore(self, state: dict[str, float]) -> None:
        """Continue the account from :meth:`state`."""
        for name in self._ACCUMULATORS:
            setattr(self, name, float(state[name]))

    def _tip_x(self, y: np.ndarray) -> float:
        data = self.plant._aux_data
        pin.framesForwardKinematics(self.plant.model, data, y[:6])
        return float(data.oMf[self.plant.ee_frame].translation[0])

    def balance(self) -> dict[str, float]:
        """The account: inputs, losses, change of stored energy and the residual (J)."""
        stored = self.plant.stored_energy()
        delta = stored - self.initial_stored
        residual = self.electrical_input - self.copper_loss - self.friction_loss - self.wall_damping_loss - delta
        return {
            "electrical_input": self.electrical_input,
            "copper_loss": self.copper_loss,
            "friction_loss": self.friction_loss,
            "wall_damping_loss": self.wall_damping_loss,
            "stored_change": delta,
            "residual": residual,
        }
