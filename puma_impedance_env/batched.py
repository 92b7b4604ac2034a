"""N copies of the electrically driven arm advanced together: the plant of the vector env.

Same model and same scheme as :class:`~.plant.ElectromechanicalPlant` with
:class:`~.integration.ExponentialTrapezoid` (read that module's doc), evaluated over a
batch with NumPy and Pinocchio's batched ABA:

* **integrator coefficients**: the very matrices of :func:`~.integration.period_coefficients`
  are built for every env.  All their 6 x 6 blocks are diagonal, so each product
  ``T w`` is applied as a short list of elementwise terms ``c (N, 6) * w_slot (N, 6)``
  (:class:`BlockDiagonalProduct`); per-env coefficients cost nothing extra.  The work
  vector is stored slot-major, ``(8, N, 6)``, so every slot is a contiguous array.
* **dynamics**: the two ABA calls per (sub-)period go to ``pin.abaInParallel`` over
  the whole batch when all envs share their Pinocchio models (no randomized link
  masses or motors).  Pinocchio's ``ModelPool`` holds one model per *thread*, not per
  env, so envs with different models are advanced by a loop of per-env calls instead
  (one pool of size 1 per env, in place on preallocated rows).
* **kinematics**: Pinocchio 4.1 has no batched kinematics, so the tip placement, the
  joint axes and the tip Jacobian are evaluated over the batch in NumPy
  (:class:`~.kinematics.BatchedKinematics`) from the model's joint placements.
* **contact**: :func:`~.contact.wall_force_batch`, the single plant's law over the batch.

Shapes: ``N`` envs, arrays indexed ``[env, joint]`` unless stated.  SI units.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
import pinocchio as pin

from .contact import wall_force_batch
from .integration import CONTACT_MARGIN, WORK_SLOTS, PeriodCoefficients, check_period, contact_substeps_batch, period_coefficients
from .kinematics import BatchedKinematics
from .plant import PlantParameters, configure_model, reach_bound
from .validation import integer

if TYPE_CHECKING:  # pragma: no cover
    from .arm import PumaArm
    from .motors import MotorParameters
    from .plant import EnergyMeter

__all__ = ["BlockDiagonalProduct", "BatchedExponentialTrapezoid", "BatchedPlant"]

_NSLOT = len(WORK_SLOTS)
_SLOT = {name: k for k, name in enumerate(WORK_SLOTS)}
assert WORK_SLOTS[:3] == ("q0", "v0", "i0")  # the state [q, q', Ia] is the first three slots


class BlockDiagonalProduct:
    """``out[b] = sum_k c[b, k] * w[k]`` over a batch: a product ``M w`` whose 6 x 6 blocks are all diagonal.

    ``M`` is one of the (6 m, 48) matrices of :func:`~.integration.period_coefficients`,
    one per env; ``w`` is the work vector stored slot-major (8, N, 6) and ``out`` has
    shape (m, N, 6).  Blocks that are zero in every env are skipped, blocks that are
    the identity (or minus it) in every env are added without a multiplication, all
    others multiply per-env diagonals (N, 6).  Two slots whose coefficients are equal in
    every block and env (the accelerations ``a0`` and ``a1`` of the final update) are added
    once and multiplied together.  A block starts with a multiplied term where it has one
    (then adds the others in slot order), so no copy is needed.

    :param work: the work vector (8, N, 6).
    :param out: the result (m, N, 6).
    :param tmp: scratch (N, 6).
    """

    def __init__(self, work: np.ndarray, out: np.ndarray, tmp: np.ndarray) -> None:
        self.blocks = out.shape[0]
        self.batch = out.shape[1]
        self._arrays = (work, out, tmp)
        # (block, slot) -> +1.0 / -1.0 (the same in every env) or per-env diagonals (N, 6)
        self._terms: dict[tuple[int, int], float | np.ndarray] = {}
        self._ops: list[tuple] = []
        self._stale = True

    def set_rows(self, rows: np.ndarray, matrices: np.ndarray) -> None:
        """Use new coefficient matrices for some envs.

        :param rows: env indices.
        :param matrices: their matrices, (len(rows), 6 m, 48), or one (6 m, 48) for all of them.
        :raises ValueError: if a 6 x 6 block is not diagonal.
        """
        rows = np.atleast_1d(np.asarray(rows, dtype=np.intp))
        M = np.broadcast_to(matrices, (len(rows), 6 * self.blocks, 6 * _NSLOT))
        blocks = M.reshape(len(rows), self.blocks, 6, _NSLOT, 6)  # [env, block, i, slot, j]
        eye = np.eye(6, dtype=bool)
        if np.any(np.where(eye[None, None, :, None, :], 0.0, blocks)):
            raise ValueError("BlockDiagonalProduct: a 6 x 6 block of the coefficient matrix is not diagonal")
        diag = np.einsum("rbjkj->rbkj", blocks)  # [env, block, slot, j]
        for b in range(self.blocks):
            for k in range(_NSLOT):
                d = diag[:, b, k]
                term = self._terms.get((b, k))
                if term is None:
                    if not np.any(d):
                        continue
                    term = np.zeros((self.batch, 6))
                elif not isinstance(term, np.ndarray):
                    if np.all(d == term):
                        continue
                    term = np.full((self.batch, 6), term)
                term[rows] = d
                if np.all(term == 1.0) or np.all(term == -1.0):
                    term = float(term[0, 0])
                self._terms[(b, k)] = term
        self._stale = True  # (values may have made slots equal or different: compile again)

    def _same(self, k1: int, k2: int) -> bool:
        """Slots ``k1`` and ``k2`` carry equal coefficients in every block (both absent, or equal everywhere)."""
        for b in range(self.blocks):
            t1, t2 = self._terms.get((b, k1)), self._terms.get((b, k2))
            if t1 is None and t2 is None:
                continue
            if t1 is None or t2 is None or type(t1) is not type(t2):
                return False
            if not (np.array_equal(t1, t2) if isinstance(t1, np.ndarray) else t1 == t2):
                return False
        return True

    def _compile(self) -> None:
        work, out, tmp = self._arrays
        ops: list[tuple] = []
        sources = {k: work[k] for k in range(_NSLOT)}
        skip: set[int] = set()
        used = [k for k in range(_NSLOT) if any((b, k) in self._terms for b in range(self.blocks))]
        for i, k1 in enumerate(used):  # slots with equal coefficients: add them once
            for k2 in used[i + 1 :]:
                if k1 not in skip and k2 not in skip and self._same(k1, k2):
                    pair = np.zeros_like(work[k1])
                    ops.append((np.add, work[k1], work[k2], pair))
                    sources[k1] = pair
                    skip.add(k2)
        for b in range(self.blocks):
            o = out[b]
            terms = [(k, self._terms[(b, k)]) for k in range(_NSLOT) if (b, k) in self._terms and k not in skip]
            general = [(k, t) for k, t in terms if isinstance(t, np.ndarray)]
            if not terms:  # the block is zero
                ops.append((np.positive, np.zeros_like(o), None, o))
                continue
            if general:  # start with a multiplied term: no copy
                k0, t0 = general[0]
                ops.append((np.multiply, t0, sources[k0], o))
                rest = [(k, t) for k, t in terms if k != k0]
            else:
                k0, t0 = terms[0]
                ops.append((np.positive if t0 == 1.0 else np.negative, sources[k0], None, o))
                rest = terms[1:]
            for k, t in rest:
                if isinstance(t, np.ndarray):
                    ops.append((np.multiply, t, sources[k], tmp))
                    ops.append((np.add, o, tmp, o))
                else:
                    ops.append((np.add if t == 1.0 else np.subtract, o, sources[k], o))
        self._ops = ops
        self._stale = False

    def __call__(self) -> None:
        """Evaluate into ``out`` from ``work``."""
        if self._stale:
            self._compile()
        for f, a, b, o in self._ops:
            if b is None:
                f(a, out=o)
            else:
                f(a, b, out=o)


class _Level:
    """The coefficient products of one sub-step count ``n`` for every env (``h = dt / n``)."""

    def __init__(self, n: int, work: np.ndarray, pq: np.ndarray, tau: np.ndarray, tmp: np.ndarray, state: np.ndarray) -> None:
        self.n = n
        self.T0 = BlockDiagonalProduct(work, tau, tmp)
        self.P = BlockDiagonalProduct(work, pq, tmp)
        self.T1 = BlockDiagonalProduct(work, tau, tmp)
        self.Y = BlockDiagonalProduct(work, state, tmp)
        self.implicit_armature = np.zeros((state.shape[1], 6))
        """Per-env ``Kt Ke psi / L`` (kg m^2) of this level's predictor model."""


class BatchedExponentialTrapezoid:
    """:class:`~.integration.ExponentialTrapezoid` over a batch of N plants (see the module doc).

    Every env takes the sub-steps :func:`~.integration.contact_substeps_batch` gives it (the
    single integrator's rule): when they differ, each distinct count runs over the batch
    from the period's start and each env keeps the result of its own count.

    :param plant: the batched plant it advances.
    :param dt: control period (s), the voltage is held over it.
    :param substeps: number of equal sub-steps per period (>= 1); more at the wall.
    :param contact_aware: cut the periods at the wall (default).
    """

    def __init__(self, plant: "BatchedPlant", dt: float, substeps: int = 1, contact_aware: bool = True) -> None:
        self.plant = plant
        self.dt, self.substeps, self.h = check_period(dt, substeps)
        self.contact_aware = bool(contact_aware)
        n = plant.batch
        self.work = np.zeros((_NSLOT, n, 6))
        """Work vector, slot-major (8, N, 6): slot ``k`` is ``WORK_SLOTS[k]`` of every env."""
        self._pq = np.zeros((2, n, 6))
        self._tau = np.zeros((1, n, 6))
        self._tmp = np.zeros((n, 6))
        self._motors: list["MotorParameters | None"] = [None] * n
        self._levels: dict[int, _Level] = {}
        self._cache: dict[tuple["MotorParameters", int], PeriodCoefficients] = {}
        self.meters: list["EnergyMeter"] | None = None
        """Optional per-env :class:`~.plant.EnergyMeter` fed after every sub-step (a per-env loop: slow)."""
        self.impulse = np.zeros(n)
        """The wall's impulse on each tip over the last period (N s), as the scheme applied it."""
        self.last_substeps = np.full(n, self.substeps, dtype=np.int64)
        """Sub-steps each env took in the last period."""
        w = self.work
        s = _SLOT
        tau = self._tau[0]
        # (q, v, tau, out) of the predictor and corrector ABA calls, and their per-env rows
        self._stage0 = (w[s["q0"]], w[s["v0"]], tau, w[s["a0"]])
        self._stage1 = (self._pq[0], self._pq[1], tau, w[s["a1"]])
        self._rows0 = tuple(list(a) for a in self._stage0) if plant.per_env_models else None
        self._rows1 = tuple(list(a) for a in self._stage1) if plant.per_env_models else None
        self._f1 = np.zeros(n)

    def coefficients(self, motor: "MotorParameters", n: int) -> PeriodCoefficients:
        """:func:`~.integration.period_coefficients` of ``n`` sub-steps per period (cached).

        :param motor: the motors.
        :param n: sub-steps per period.
        """
        key = (motor, n)
        c = self._cache.get(key)
        if c is None:
            if len(self._cache) > 8 * self.plant.batch:
                self._cache.clear()
            c = self._cache[key] = period_coefficients(motor, self.dt / n)
        return c

    def level(self, n: int) -> _Level:
        """The products of ``n`` sub-steps per period (built for every env at first use)."""
        level = self._levels.get(n)
        if level is None:
            level = self._levels[n] = _Level(n, self.work, self._pq, self._tau, self._tmp, self.plant.state)
            self._configure_level(level, np.arange(self.plant.batch), self._motors)  # type: ignore[arg-type]
            self.plant.build_predictor(level)
        return level

    def configure(self, rows: np.ndarray, motors: Sequence["MotorParameters"]) -> None:
        """(Re)compute the coefficients of some envs at every level in use.

        :param rows: env indices.
        :param motors: their motors, one per index.
        """
        rows = np.atleast_1d(np.asarray(rows, dtype=np.intp))
        for i, m in zip(rows.tolist(), motors):
            self._motors[i] = m
        if not self._levels:
            self.level(self.substeps)
            return
        for level in self._levels.values():
            self._configure_level(level, rows, motors)

    def _configure_level(self, level: _Level, rows: np.ndarray, motors: Sequence["MotorParameters"]) -> None:
        coeffs = [self.coefficients(m, level.n) for m in motors]
        distinct = coeffs[:1] if all(c is coeffs[0] for c in coeffs) else coeffs
        for name in ("T0", "P", "T1", "Y"):
            matrices = [getattr(c, name) for c in distinct]
            getattr(level, name).set_rows(rows, np.array(matrices) if len(matrices) > 1 else matrices[0])
        level.implicit_armature[rows] = [c.implicit_armature for c in coeffs]

    @property
    def implicit_armature(self) -> np.ndarray:
        """Per-env ``Kt Ke psi / L`` (kg m^2) of the configured sub-step count's predictor model."""
        return self.level(self.substeps).implicit_armature

    def step(self, u: np.ndarray) -> None:
        """Advance every plant by one control period.

        :param u: the held, already saturated voltages (V), (N, 6).
        """
        p = self.plant
        self.work[_SLOT["u"]] = u
        counts = p.substep_counts() if self.contact_aware else None
        if counts is None:
            self.last_substeps[:] = self.substeps
            self._run(self.level(self.substeps), None)
            return
        self.last_substeps[:] = counts
        levels = np.unique(counts).tolist()
        if len(levels) == 1:
            self._run(self.level(levels[0]), None)
            return
        state = p.state
        start = state.copy()
        result = np.empty_like(state)
        impulse = np.zeros(p.batch)
        for n in levels:
            np.copyto(state, start)
            # everything derived from the state (kinematics, penetration, force, J^T F) back at the start too:
            # the first sub-step's contact-free test and the energy meters read them
            p.update_contact(state[0], state[1])
            mine = counts == n
            self._run(self.level(n), mine)
            result[:, mine] = state[:, mine]
            impulse[mine] = self.impulse[mine]
        np.copyto(state, result)
        self.impulse[:] = impulse
        p.update_contact(state[0], state[1])

    def _run(self, level: _Level, mine: np.ndarray | None) -> None:
        """``level.n`` sub-steps of every env (the energy meters of the envs ``mine`` only, if given)."""
        p = self.plant
        w = self.work
        state = p.state
        s = _SLOT
        meters = self.meters
        w_state, f0, f1 = w[:3], w[s["f0"]], w[s["f1"]]
        pq = self._pq
        h = self.dt / level.n
        impulse = self.impulse
        impulse[:] = 0.0
        T0, P, T1, Y = level.T0, level.P, level.T1, level.Y
        u = w[s["u"]]
        for _ in range(level.n):
            if meters is not None:
                before = (state.copy(), p.force.copy(), p.tip_speed_x())
            np.copyto(w_state, state)  # slots q0, v0, i0
            np.copyto(f0, p.contact_torque)
            impulse += p.force
            T0()
            p.forward_dynamics(level, True, *self._stage0, rows=self._rows0)
            P()
            if p.contact_free(pq[0]):  # no env can reach its wall at the predicted state: F1* = 0
                f1[:] = 0.0
            else:
                p.update_contact(pq[0], pq[1], out=f1)
                impulse += p.force
            T1()
            p.forward_dynamics(level, False, *self._stage1, rows=self._rows1)
            Y()
            p.update_contact(state[0], state[1])
            if meters is not None:
                y0, force0, xdot0 = before
                xdot1 = p.tip_speed_x()
                y0 = y0.transpose(1, 0, 2).reshape(p.batch, 18)
                y1 = state.transpose(1, 0, 2).reshape(p.batch, 18)
                for i, meter in enumerate(meters):
                    if mine is None or mine[i]:
                        meter.accumulate(
                            y0[i], y1[i], u[i], h, float(xdot0[i]), float(xdot1[i]), float(force0[i]), float(p.force[i])
                        )
        impulse *= 0.5 * h


class BatchedPlant:
    """N simulated plants: states, per-env parameters, contact, and the period-step integrator.

    :param arm: the arm (its Pinocchio model is copied).
    :param parameters: the nominal parameters (every env starts with them).
    :param dt: control period (s).
    :param substeps: integrator sub-steps per period.
    :param batch: number of envs ``N`` (>= 1).
    :param per_env_models: give every env its own Pinocchio models (needed when link
        masses or motors differ between envs); otherwise all envs share one pair and
        the ABA calls are batched.
    :param num_threads: threads of ``pin.abaInParallel`` (shared models only).
    :param contact_aware: let the integrator cut the periods at the wall (default).
    """

    def __init__(
        self,
        arm: "PumaArm",
        parameters: PlantParameters,
        dt: float,
        substeps: int,
        batch: int,
        per_env_models: bool = False,
        num_threads: int = 1,
        contact_aware: bool = True,
    ) -> None:
        self.batch = n = integer(batch, "num_envs", minimum=1)
        self.num_threads = integer(num_threads, "num_threads", minimum=1)
        self.arm = arm
        self.model = arm.model.copy()
        self._nominal_inertias = [self.model.inertias[i].copy() for i in range(self.model.njoints)]
        tip = self.model.frames[arm.ee_frame_id]
        if tip.parentJoint != self.model.njoints - 1:
            raise ValueError("batched kinematics needs the tip frame on the last joint")
        self.kinematics = BatchedKinematics(self.model, tip.placement, n)
        self.state = np.zeros((3, n, 6))
        """``[q (rad), q' (rad/s), Ia (A)]`` of every env, block-major (3, N, 6)."""
        self.q, self.dq, self.current = self.state
        self.force = np.zeros(n)
        """Wall force ``f`` (N) of every env at its current state."""
        self.contact_torque = np.zeros((n, 6))
        """``J(q)^T F_ext`` (N m) of every env at its current state."""
        self.wall_position = np.zeros(n)
        self.wall_stiffness = np.zeros(n)
        self.wall_damping = np.zeros(n)
        self.parameters: list[PlantParameters] = [parameters] * n
        """Parameters of every env's plant."""
        self.per_env_models = bool(per_env_models)
        self._nominal = parameters
        self._jx = np.zeros((6, n))
        self._pen = np.zeros(n)
        self.penetration = self._pen
        """``x - x_e`` (m) of every env at its current state (updated in place)."""
        self._free = np.zeros(n, dtype=bool)
        self._xdot = np.zeros(n)
        self._any_damping = False
        self._reach = reach_bound(self.model, tip.placement)
        self._dq_scratch = np.zeros((n, 6))
        self._moved = np.zeros(n)
        self._speed_scratch = np.zeros(n)
        self._twist_buffer = np.zeros((n, 6))
        self._twist_valid = False
        self._inverse_armature = np.zeros((6, n))
        self._configured: list[PlantParameters | None] = [None] * n  # (what the coefficients and models hold)
        # corrector pools: one shared by every env, or one per env; predictor pools per sub-step level
        configure_model(self.model, self._nominal_inertias, parameters)
        if self.per_env_models:
            self._pools = [pin.ModelPool(self.model, 1) for _ in range(n)]
            self._predictors: dict[int, list[pin.ModelPool]] = {}
        else:
            self._pool = pin.ModelPool(self.model, self.num_threads)
            self._predictors_shared: dict[int, pin.ModelPool] = {}
        self.integrator = BatchedExponentialTrapezoid(self, dt, substeps, contact_aware)
        self.set_parameters(np.arange(n), [parameters] * n)

    # --- parameters ----------------------------------------------------------------
    def set_parameters(self, rows: np.ndarray, parameters: Sequence[PlantParameters]) -> None:
        """Use new parameters for envs ``rows`` from now on (e.g. at reset).

        :param rows: env indices.
        :param parameters: one :class:`~.plant.PlantParameters` per index.
        :raises ValueError: if the models are shared and the parameters change link masses or motors.
        """
        rows = np.atleast_1d(np.asarray(rows, dtype=np.intp))
        parameters = list(parameters)
        nominal = self._nominal
        if not self.per_env_models:
            for par in parameters:
                if par.motor != nominal.motor or not np.array_equal(par.link_mass_scale, nominal.link_mass_scale):
                    raise ValueError("per_env_models=False: every env must keep the nominal link masses and motors")
        for i, par in zip(rows.tolist(), parameters):
            self.parameters[i] = par
            wall = par.wall
            self.wall_position[i] = wall.position
            self.wall_stiffness[i] = wall.stiffness
            self.wall_damping[i] = wall.damping
        self._any_damping = bool(np.any(self.wall_damping > 0.0))
        # only the envs whose motors or link masses change need new coefficients and models (a reset of a
        # nominal env changes nothing but its wall)
        changed = [
            (i, par)
            for i, par in zip(rows.tolist(), parameters)
            if self._configured[i] is None
            or par.motor != self._configured[i].motor
            or not np.array_equal(par.link_mass_scale, self._configured[i].link_mass_scale)
        ]
        if not changed:
            return
        rows = np.array([i for i, _ in changed], dtype=np.intp)
        parameters = [par for _, par in changed]
        for i, par in changed:
            self._configured[i] = par
            self._inverse_armature[:, i] = 1.0 / par.motor.reflected_inertia
        if self.per_env_models:
            for i, par in changed:
                configure_model(self._pools[i].getModel(0), self._nominal_inertias, par)
        self.integrator.configure(rows, [par.motor for par in parameters])
        if self.per_env_models:
            for n, pools in self._predictors.items():
                implicit = self.integrator.level(n).implicit_armature
                for i in rows.tolist():
                    self._configure_predictor(pools[i].getModel(0), self._pools[i].getModel(0), implicit[i])

    @staticmethod
    def _configure_predictor(predictor: pin.Model, corrector: pin.Model, implicit_armature: np.ndarray) -> None:
        """A predictor model: the corrector's inertias, its armature plus the implicit back-EMF term."""
        for j in range(1, corrector.njoints):
            predictor.inertias[j] = corrector.inertias[j].copy()
        predictor.armature = corrector.armature + implicit_armature

    def build_predictor(self, level: Any) -> None:
        """The predictor ABA models of a new sub-step level (called by the integrator)."""
        if self.per_env_models:
            pools = []
            for i in range(self.batch):
                corrector = self._pools[i].getModel(0)
                model = corrector.copy()
                self._configure_predictor(model, corrector, level.implicit_armature[i])
                pools.append(pin.ModelPool(model, 1))
            self._predictors[level.n] = pools
        else:
            model = self.model.copy()
            model.armature = self.model.armature + level.implicit_armature[0]
            self._predictors_shared[level.n] = pin.ModelPool(model, self.num_threads)

    @property
    def shared_pools(self) -> tuple[pin.ModelPool, pin.ModelPool]:
        """The ``ModelPool`` s of the corrector and predictor ABA calls at the configured sub-steps (shared models only)."""
        if self.per_env_models:
            raise AttributeError("per-env models: every env has its own pools")
        self.integrator.level(self.integrator.substeps)
        return self._pool, self._predictors_shared[self.integrator.substeps]

    def substep_counts(self) -> np.ndarray | None:
        """Sub-steps of every env's next period (:func:`~.integration.contact_substeps_batch`); ``None``: all the base count."""
        integrator = self.integrator
        base, dt = integrator.substeps, integrator.dt
        pen = self._pen
        speed = self.tip_twist()[:, 0]  # (the signals computed it for this state already)
        reach = np.maximum(speed, 0.0, out=self._speed_scratch)
        reach *= 2.0 * dt
        reach += pen
        if reach.max() < -CONTACT_MARGIN:  # every env away from its wall: the base count (a NaN takes the rule)
            return None
        jx = self.kinematics.jacobian_x(self._jx)
        inverse_mass = np.einsum("jn,jn->n", jx * jx, self._inverse_armature)
        counts = contact_substeps_batch(base, pen, speed, inverse_mass, self.wall_stiffness, self.wall_damping, dt)
        return None if (counts == base).all() else counts

    # --- dynamics, kinematics and contact -------------------------------------------
    def forward_dynamics(
        self,
        level: Any,
        implicit: bool,
        q: np.ndarray,
        v: np.ndarray,
        tau: np.ndarray,
        out: np.ndarray,
        rows: tuple[list[np.ndarray], ...] | None = None,
    ) -> None:
        """ABA of every env, ``(q, v, tau)`` (N, 6) each, into ``out`` (N, 6) (rad/s^2).

        :param level: the integrator's sub-step level (its predictor models).
        :param implicit: use the predictor's model (armature with the implicit back-EMF term).
        :param rows: with per-env models, the per-env row views of ``(q, v, tau, out)``
            (made from them when omitted).
        """
        if not self.per_env_models:
            pool = self._predictors_shared[level.n] if implicit else self._pool
            pin.abaInParallel(self.num_threads, pool, q.T, v.T, tau.T, out.T)
            return
        if rows is None:
            rows = (list(q), list(v), list(tau), list(out))
        aba = pin.abaInParallel
        pools = self._predictors[level.n] if implicit else self._pools
        for pool, qi, vi, ti, oi in zip(pools, *rows):
            aba(1, pool, qi, vi, ti, oi)

    def update_contact(self, q: np.ndarray, dq: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Kinematics at ``(q, dq)`` (N, 6), the wall forces (:attr:`force`) and ``J^T F_ext`` (N m).

        :param out: where to write ``J^T F_ext`` (N, 6); default :attr:`contact_torque`.
        :returns: ``out``.
        """
        if out is None:
            out = self.contact_torque
        self._twist_valid = False
        kin = self.kinematics
        kin.forward(q)
        f = self.force
        pen = np.subtract(kin.tip_position[:, 0], self.wall_position, out=self._pen)
        if pen.max() < 0.0:  # no env at its wall (a NaN takes the general path)
            f[:] = 0.0
            out[:] = 0.0
            return out
        jx = kin.jacobian_x(self._jx)
        xdot = np.einsum("jn,nj->n", jx, dq, out=self._xdot) if self._any_damping else None
        wall_force_batch(pen, xdot, self.wall_stiffness, self.wall_damping, out=f)
        np.multiply(jx.T, f[:, None], out=out)
        return out

    def contact_free(self, q: np.ndarray) -> bool:
        """True if no env can touch its wall at joint positions ``q`` (N, 6), from the current state's penetration.

        The tip moves by at most ``reach * sum_j |q_j - q_j(now)|`` (each joint turns it on a circle of radius
        at most ``reach``), so ``d(now) + reach * sum_j |dq_j| < 0`` for every env rules contact out.
        """
        bound = np.subtract(q, self.q, out=self._dq_scratch)
        np.abs(bound, out=bound)
        moved = np.add.reduce(bound, axis=1, out=self._moved)
        moved *= self._reach
        moved += self._pen
        return bool(moved.max() < 0.0)

    def tip_twist(self) -> np.ndarray:
        """Every tip's twist ``J(q) q'`` (N, 6) at the current state, computed once per kinematics update.

        The returned buffer is overwritten by the next computation: copy it to keep it.
        """
        if not self._twist_valid:
            self.kinematics.twist(self.dq, out=self._twist_buffer)
            self._twist_valid = True
        return self._twist_buffer

    def tip_speed_x(self) -> np.ndarray:
        """Tip speed along x (m/s), (N,), at the last kinematics update and the current joint speeds (a new array)."""
        jx = self.kinematics.jacobian_x(np.zeros((6, self.batch)))
        return np.einsum("jn,nj->n", jx, self.dq)

    # --- state ----------------------------------------------------------------------
    def reset(self, rows: np.ndarray, q: np.ndarray) -> None:
        """Put some envs at rest with zero current, then update every env's kinematics and contact.

        :param rows: env indices.
        :param q: their joint positions (rad), (6,) or (len(rows), 6).
        """
        self.state[0, rows] = q
        self.state[1:, rows] = 0.0
        self.update_contact(self.q, self.dq)

    def step(self, u: np.ndarray) -> None:
        """Advance every env one control period.

        :param u: the held, already saturated voltages (V), (N, 6).
        """
        self.integrator.step(u)
