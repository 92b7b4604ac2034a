"""The physics laws of the task, kinematics, contact and motor modules against independent references.

* the desired circle (``task.CircleTrajectory``) and its table (``task.DesiredTable``):
  numerical derivatives of the circle, the closed form at ``t = k dt``, windows that move;
* the target impedance (17) and its zero-order-hold integrator: ``scipy.signal.cont2discrete``
  of the continuous mass-spring-damper, hand-computed first-order and equilibrium values;
* the reference model (22): its closed-form free response from an initial velocity;
* roll-pitch-yaw, the rate maps and the batched pose rate: ``scipy.spatial.transform.Rotation``
  and central differences of Pinocchio placements;
* the wall force: hand-computed values at chosen penetrations and speeds;
* the motors' joint-side quantities: hand-computed from chosen parameters.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pinocchio as pin
import pytest
from scipy.signal import cont2discrete
from scipy.spatial.transform import Rotation

from puma_impedance_env.arm import PumaArm
from puma_impedance_env.contact import WallParameters, wall_force, wall_force_batch
from puma_impedance_env.kinematics import (
    BatchedKinematics,
    pose_and_rate,
    rotation_from_rpy,
    rpy_from_rotation,
    rpy_rate_inverse,
    rpy_rate_matrix,
    wrap_angle,
    wrap_angles,
)
from puma_impedance_env.motors import MotorParameters
from puma_impedance_env.task import (
    CircleTrajectory,
    DesiredTable,
    ImpedanceIntegrator,
    SecondOrderReference,
    TargetImpedance,
)


# --- the desired circle and its table ---------------------------------------------------------
def _paper_circle(t: float) -> np.ndarray:
    """The paper's ``[x_d, x_d', x_d'']`` written out by hand (section 4)."""
    pi = math.pi
    return np.array(
        [
            [0.4 + 0.2 * math.sin(pi * t), -0.2 * math.cos(pi * t), 0.4, pi / 2, pi / 4, 0.0],
            [0.2 * pi * math.cos(pi * t), 0.2 * pi * math.sin(pi * t), 0.0, 0.0, 0.0, 0.0],
            [-0.2 * pi**2 * math.sin(pi * t), 0.2 * pi**2 * math.cos(pi * t), 0.0, 0.0, 0.0, 0.0],
        ]
    )


def test_circle_evaluated_into_a_reused_buffer_overwrites_every_entry() -> None:
    traj = CircleTrajectory()
    out = np.full((3, 6), 7.5)
    for t in (0.0, 0.31, 1.7):
        out[:] = 7.5  # a stale buffer
        np.testing.assert_allclose(traj.evaluate(t, out=out), _paper_circle(t), rtol=0, atol=1e-14)


@pytest.mark.parametrize("plane", ["xy", "xz", "yz"])
def test_vectorized_circle_velocity_and_acceleration_are_numerical_derivatives(plane: str) -> None:
    traj = CircleTrajectory(center=(0.1, -0.2, 0.3), radius=0.15, period=1.3, plane=plane, phase=-0.7,
                            orientation=(0.3, -0.4, 2.5))  # fmt: skip
    t = np.linspace(0.0, 2.6, 41)
    h = 1e-5
    x, dx, ddx = traj.evaluate_many(t)
    xp, dxp, _ = traj.evaluate_many(t + h)
    xm, dxm, _ = traj.evaluate_many(t - h)
    np.testing.assert_allclose(dx, (xp - xm) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(ddx, (dxp - dxm) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(ddx, (xp - 2 * x + xm) / h**2, atol=2e-4)
    np.testing.assert_allclose(x[:, 3:], np.broadcast_to([0.3, -0.4, 2.5], (41, 3)), rtol=0, atol=0)
    np.testing.assert_allclose(np.linalg.norm(x[:, :3] - [0.1, -0.2, 0.3], axis=1), 0.15, rtol=1e-14)


def test_desired_table_rows_are_the_papers_circle_at_k_dt_across_moving_windows() -> None:
    dt = 1e-3
    table = DesiredTable(CircleTrajectory(), dt, block=50)  # steps 0 ... 50 tabulated
    assert len(table.table) == 51
    # the first step beyond the window, read one row at a time and as a batch
    np.testing.assert_allclose(table.row(51).reshape(3, 6), _paper_circle(51 * dt), rtol=0, atol=1e-13)
    table = DesiredTable(CircleTrajectory(), dt, block=50)
    out = table.take(np.array([51, 50, 3]), np.zeros((3, 18)))
    for row, step in zip(out, (51, 50, 3)):
        np.testing.assert_allclose(row.reshape(3, 6), _paper_circle(step * dt), rtol=0, atol=1e-13)
    # a window that starts far from zero, then reads inside it
    table.row(10_000)
    assert table.start == 10_000
    out = table.take(np.array([10_001, 10_037, 10_000]), np.zeros((3, 18)))
    for row, step in zip(out, (10_001, 10_037, 10_000)):
        np.testing.assert_allclose(row.reshape(3, 6), _paper_circle(step * dt), rtol=0, atol=1e-12)
    np.testing.assert_allclose(table.row(10_050).reshape(3, 6), _paper_circle(10.05), rtol=0, atol=1e-12)


# --- the target impedance (17) and its exact ZOH integrator -----------------------------------
_MASS = np.array([0.5, 2.0, 0.3, 0.0, 1.0, 0.0])
_DAMPING = np.array([100.0, 10.0, 40.0, 50.0, 3.0, 20.0])
_STIFFNESS = np.array([1500.0, 800.0, 0.0, 900.0, 200.0, 0.0])


def _zoh_of_axis(m: float, b: float, k: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gamma)`` of ``m e'' + b e' + k e = -F`` by SciPy's zero-order hold, state ``[e, e']``."""
    A = np.array([[0.0, 1.0], [-k / m, -b / m]])
    B = np.array([[0.0], [-1.0 / m]])
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
    return Ad, Bd[:, 0]


@pytest.mark.parametrize("dt", [1e-3, 4e-3])
def test_impedance_discretization_is_scipys_zero_order_hold_per_axis(dt: float) -> None:
    imp = TargetImpedance(_MASS, _DAMPING, _STIFFNESS)
    TargetImpedance(_MASS, _DAMPING, _STIFFNESS).discretize(2e-3)  # (another period of the same law first)
    phi, gam = imp.discretize(dt)
    for i in range(6):
        m, b, k = _MASS[i], _DAMPING[i], _STIFFNESS[i]
        idx = [i, 6 + i]
        if m > 0:
            Ad, Bd = _zoh_of_axis(m, b, k, dt)
            np.testing.assert_allclose(phi[np.ix_(idx, idx)], Ad, rtol=1e-10, atol=1e-13)
            np.testing.assert_allclose(gam[idx, i], Bd, rtol=1e-10, atol=1e-15)
        else:  # b e' + k e = -F: e+ = e exp(-k dt / b) - F (1 - exp(-k dt / b)) / k (F dt / b when k = 0)
            decay = math.exp(-k * dt / b)
            drive = dt / b if k == 0 else (1 - decay) / k
            np.testing.assert_allclose(phi[i, i], decay, rtol=1e-14)
            np.testing.assert_allclose(gam[i, i], -drive, rtol=1e-12)
            np.testing.assert_allclose(phi[6 + i, i], -k / b * decay, rtol=1e-14, atol=0)
            np.testing.assert_allclose(gam[6 + i, i], -(1.0 - k * drive) / b, rtol=1e-12)
        # no coupling between axes
        others = [j for j in range(12) if j not in idx]
        assert not phi[np.ix_(idx, others)].any() and not phi[np.ix_(others, idx)].any()
        assert not np.delete(gam[:, i], idx).any()


def test_integrator_free_and_forced_response_is_the_continuous_solution() -> None:
    """From an initial error and rate under a held force, against the continuous system's ``expm`` solution."""
    from scipy.linalg import expm

    dt, steps = 1e-3, 40
    imp = TargetImpedance(_MASS, _DAMPING, _STIFFNESS)
    integ = ImpedanceIntegrator(imp, dt, batch=2)
    e0 = np.array([0.01, -0.02, 0.005, 0.03, -0.01, 0.02])
    de0 = np.array([-0.3, 0.1, 0.2, 0.0, 0.4, 0.0])
    force = np.array([[5.0, -3.0, 2.0, 1.0, -0.5, 0.7], [0.0] * 6])
    for row in range(2):
        integ.state[row, :6] = e0
        integ.state[row, 6:] = de0
    for _ in range(steps):
        integ.step(force)
    t = steps * dt
    for i in (0, 1, 2, 4):  # the second-order axes
        m, b, k = _MASS[i], _DAMPING[i], _STIFFNESS[i]
        A = np.array([[0.0, 1.0, 0.0], [-k / m, -b / m, -1.0 / m], [0.0, 0.0, 0.0]])
        for row in range(2):
            expected = expm(A * t) @ [e0[i], de0[i], force[row, i]]
            np.testing.assert_allclose(integ.state[row, [i, 6 + i]], expected[:2], rtol=1e-9, atol=1e-13)


@pytest.mark.parametrize("f", [40.0, -3.0])  # (a noisy force reading can be negative)
def test_single_system_wall_force_step_drives_the_first_axis_only(f: float) -> None:
    """``step_normal_force(f)``: the first axis's step response of eq. (17) from rest, the other axes at rest."""
    M, B, K, dt = 0.5, 100.0, 1500.0, 1e-3
    integ = ImpedanceIntegrator(TargetImpedance(M, B, K), dt)
    for _ in range(300):
        integ.step_normal_force(f)
    t = 300 * dt
    s1, s2 = np.roots([M, B, K])
    e = -f / K * (1 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2))
    assert integ.state[0] == pytest.approx(e, rel=1e-10, abs=1e-14)
    np.testing.assert_array_equal(np.delete(integ.state, [0, 6]), 0.0)


def test_target_pose_is_the_desired_pose_plus_the_impedance_error() -> None:
    integ = ImpedanceIntegrator(TargetImpedance(), 1e-3)
    integ.state[:] = np.arange(1.0, 13.0) * 1e-3
    desired = _paper_circle(0.4)
    x_t = integ.target(desired)
    np.testing.assert_allclose(x_t[0], desired[0] + np.arange(1.0, 7.0) * 1e-3, rtol=0, atol=1e-15)
    np.testing.assert_allclose(x_t[1], desired[1] + np.arange(7.0, 13.0) * 1e-3, rtol=0, atol=1e-15)


def test_equilibrium_force_uses_the_first_axis_stiffness() -> None:
    imp = TargetImpedance(stiffness=[1000.0, 3000.0, 3000.0, 3000.0, 3000.0, 3000.0])
    # K_R (x_t - x_d) = -f, f = k_e (x_t - x_e): f = 4000 * 1000 * 0.02 / 5000 = 16 N
    assert imp.equilibrium_force(0.62, 0.60, 4000.0) == pytest.approx(16.0, rel=1e-14)
    assert imp.equilibrium_force(0.58, 0.60, 4000.0) == 0.0


def test_integrator_reset_of_some_rows_leaves_the_others() -> None:
    integ = ImpedanceIntegrator(TargetImpedance(), 1e-3, batch=3)
    integ.step(np.ones((3, 6)))
    before = integ.state.copy()
    integ.reset(np.array([1]))
    np.testing.assert_array_equal(integ.state[1], 0.0)
    np.testing.assert_array_equal(integ.state[[0, 2]], before[[0, 2]])
    assert before[[0, 2]].any()


# --- the reference model (22) -------------------------------------------------------------------
def test_reference_model_free_response_after_resets_of_all_and_of_some_rows() -> None:
    """``xr'' + Kd xr' + Kp xr = 0``: from ``xr = 0, xr' = v0`` it is ``v0 exp(-zeta wn t) sin(wd t) / wd``;
    from ``xr = x0, xr' = 0`` it is ``x0 exp(-zeta wn t) (cos(wd t) + zeta wn / wd sin(wd t))``."""
    kp, kd, dt = 8000.0, 80.0, 1e-3
    ref = SecondOrderReference(kp, kd, dt)
    ref.resize(3)
    v0 = np.array([[0.5, -1.0, 2.0, 0.0, 0.1, 0.3], [1.0] * 6, [9.0] * 6])
    ref.reset(np.zeros((3, 6)), v0)
    ref.reset(np.full(6, 0.25), index=2)  # row 2 alone: at 0.25, at rest
    np.testing.assert_array_equal(ref.position, [[0.0] * 6, [0.0] * 6, [0.25] * 6])
    np.testing.assert_array_equal(ref.velocity, np.vstack([v0[:2], np.zeros((1, 6))]))
    wn, zeta = math.sqrt(kp), kd / (2 * math.sqrt(kp))
    wd = wn * math.sqrt(1 - zeta**2)
    zero = np.zeros((3, 6))
    for n in range(1, 61):
        ref.step(zero, zero)
        t = n * dt
        decay, c, s = math.exp(-zeta * wn * t), math.cos(wd * t), math.sin(wd * t)
        np.testing.assert_allclose(ref.position[:2], v0[:2] * decay * s / wd, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(ref.velocity[:2], v0[:2] * decay * (c - zeta * wn / wd * s), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ref.position[2], 0.25 * decay * (c + zeta * wn / wd * s), rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(ref.velocity[2], -0.25 * decay * wn**2 / wd * s, rtol=1e-9, atol=1e-11)


# --- the angle wrap, roll, pitch, yaw and the rate maps ------------------------------------------------
def _angles(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-3.1, 3.1, n), rng.uniform(-1.5, 1.5, n), rng.uniform(-3.1, 3.1, n)])


def test_angle_wrap_returns_a_new_array_and_positive_zero_inside_a_half_turn() -> None:
    x = np.array([-0.0, 1.0, -3.0])
    w = wrap_angles(x)
    assert w is not x and not np.shares_memory(w, x)
    np.testing.assert_array_equal(w, x)
    assert math.copysign(1.0, w[0]) == 1.0 and math.copysign(1.0, wrap_angle(-0.0)) == 1.0
    np.testing.assert_allclose(wrap_angles(np.array([7.0, -7.0, 3.5])), [7.0 - 2 * math.pi, 2 * math.pi - 7.0,
                                                                         3.5 - 2 * math.pi], rtol=1e-15)  # fmt: skip


def _check_roll_pitch_yaw_against_scipy() -> None:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` is SciPy's extrinsic ``"xyz"`` sequence."""
    for rpy in _angles(200, 11):
        R = Rotation.from_euler("xyz", rpy).as_matrix()
        np.testing.assert_allclose(rotation_from_rpy(rpy), R, atol=1e-14)
        np.testing.assert_allclose(rpy_from_rotation(R), rpy, atol=1e-11)
    # the paper's orientation: roll pi/2, pitch pi/4, yaw 0
    R = Rotation.from_euler("xyz", [math.pi / 2, math.pi / 4, 0.0]).as_matrix()
    np.testing.assert_allclose(rpy_from_rotation(R), [math.pi / 2, math.pi / 4, 0.0], atol=1e-14)


def _check_rate_maps_against_scipy() -> None:
    """``omega = E rpy'`` and ``rpy' = E^-1 omega`` with omega from central differences of SciPy rotations."""
    rng = np.random.default_rng(12)
    h = 1e-6
    for rpy in _angles(100, 13):
        rate = rng.normal(size=3)
        plus = Rotation.from_euler("xyz", rpy + h * rate)
        minus = Rotation.from_euler("xyz", rpy - h * rate)
        omega = (plus * minus.inv()).as_rotvec() / (2 * h)  # base-frame angular velocity
        tol = 1e-6 * max(1.0, 1.0 / math.cos(rpy[1]) ** 2)
        np.testing.assert_allclose(rpy_rate_matrix(rpy) @ rate, omega, atol=tol)
        np.testing.assert_allclose(rpy_rate_inverse(rpy) @ omega, rate, atol=tol)


def _check_scalar_pose_kernel_angles_against_scipy() -> None:
    """The scalar pose kernel's angles for orientations all round, against SciPy (zero twist: zero rates)."""
    for rpy in _angles(100, 14):
        R = Rotation.from_euler("xyz", rpy).as_matrix()
        out = pose_and_rate([0.1, 0.2, 0.3], R.tolist(), [0.0] * 6)
        np.testing.assert_allclose(out[3:6], rpy, atol=1e-11)
        np.testing.assert_allclose(out[:3], [0.1, 0.2, 0.3], rtol=0, atol=0)


# --- batched kinematics: the pose rate and a tip placement -------------------------------------------
def _pin_pose(model: pin.Model, data: pin.Data, q: np.ndarray, tip: pin.SE3) -> np.ndarray:
    pin.forwardKinematics(model, data, q)
    m = data.oMi[model.njoints - 1] * tip
    return np.concatenate([m.translation, Rotation.from_matrix(m.rotation).as_euler("xyz")])


@pytest.mark.parametrize("identity_tip", [True, False])
def test_pose_and_its_rate_agree_with_scipy_rotations_and_pinocchio_placements(identity_tip: bool) -> None:
    """Roll-pitch-yaw, ``E`` and ``E^-1`` against SciPy over the full range of angles; the batched
    ``[x, x']`` against Pinocchio's tip placement and its central difference along ``q'``."""
    _check_roll_pitch_yaw_against_scipy()
    _check_rate_maps_against_scipy()
    _check_scalar_pose_kernel_angles_against_scipy()
    arm = PumaArm()
    model = arm.model
    data = model.createData()
    tip = pin.SE3.Identity() if identity_tip else pin.SE3(Rotation.from_euler("xyz", [0.3, -0.5, 1.1]).as_matrix(),
                                                          np.array([0.02, -0.05, 0.1]))  # fmt: skip
    rng = np.random.default_rng(21)
    n = 12
    q = np.asarray([2.3358, 1.5480, 0.1431, -1.6952, 0.7725, -0.6125]) + rng.uniform(-0.6, 0.6, (n, 6))
    dq = rng.uniform(-2, 2, (n, 6))
    kin = BatchedKinematics(model, tip, n)
    kin.forward(q)
    out = kin.pose_and_rate(dq, np.zeros((n, 12)))
    h = 1e-6
    for i in range(n):
        pose = _pin_pose(model, data, q[i], tip)
        plus = _pin_pose(model, data, q[i] + h * dq[i], tip)
        minus = _pin_pose(model, data, q[i] - h * dq[i], tip)
        diff = plus - minus
        diff[3:] = (diff[3:] + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(out[i, :6], pose, atol=1e-12)
        np.testing.assert_allclose(out[i, 6:], diff / (2 * h), rtol=1e-6, atol=1e-6)


# --- the wall ----------------------------------------------------------------------------------------
def test_wall_force_by_hand_at_chosen_penetrations_and_speeds() -> None:
    k, c = 5000.0, 200.0
    cases = [  # (d, d', c_e, f)
        (0.0, 0.5, c, 100.0),  # at the surface, moving in: the damping alone pushes
        (0.0, -0.5, c, 0.0),  # at the surface, moving out: never pulls
        (0.01, 0.1, c, 70.0),
        (0.01, -0.2, c, 10.0),
        (0.01, -0.3, c, 0.0),  # lifting off faster than the spring pushes
        (0.01, 0.4, 0.0, 50.0),  # undamped: the speed plays no part
        (-1e-9, 5.0, c, 0.0),  # outside
        (0.002, 0.0, 0.0, 10.0),
    ]
    d, v, ce, f = (np.array(col) for col in zip(*cases))
    for row in cases:
        assert wall_force(row[0], row[1], k, row[2]) == pytest.approx(row[3], rel=1e-14, abs=1e-15)
    batch = wall_force_batch(d, v, np.full(len(d), k), ce, np.full(len(d), np.nan))
    np.testing.assert_allclose(batch, f, rtol=1e-14, atol=1e-15)


def test_undamped_wall_force_ignores_the_speed_and_the_batch_takes_none() -> None:
    assert wall_force(0.01, math.nan, 5000.0, 0.0) == pytest.approx(50.0)
    assert wall_force(-0.01, math.nan, 5000.0, 0.0) == 0.0
    pen = np.array([-0.01, 0.0, 0.002, 0.03])
    out = wall_force_batch(pen, None, np.array([5000.0, 5000.0, 5000.0, 1000.0]), np.zeros(4), np.full(4, np.nan))
    np.testing.assert_allclose(out, [0.0, 0.0, 10.0, 30.0], rtol=1e-14)
    # a batch mixing damped and undamped rows reads the speed of the damped rows only, as the single law
    speed = np.array([math.inf, -math.inf, math.nan, math.inf])
    damping = np.array([0.0, 0.0, 0.0, 100.0])
    mixed = wall_force_batch(pen, speed, np.full(4, 5000.0), damping, np.full(4, np.nan))
    single = [wall_force(*row) for row in zip(pen, speed, np.full(4, 5000.0), damping)]
    np.testing.assert_array_equal(mixed, single)
    np.testing.assert_array_equal(mixed[:3], [0.0, 0.0, 10.0])


def test_wall_parameters_force_and_energy_by_hand() -> None:
    wall = WallParameters(position=0.5, stiffness=2000.0, damping=100.0)
    assert wall.force(0.51, 0.3) == pytest.approx(2000.0 * 0.01 + 100.0 * 0.3, rel=1e-14)
    assert wall.force(0.51, -0.5) == 0.0
    assert wall.force(0.49, 1.0) == 0.0
    assert wall.energy(0.51) == pytest.approx(0.5 * 2000.0 * 1e-4, rel=1e-12)
    assert wall.energy(0.45) == 0.0


# --- the motors ----------------------------------------------------------------------------------------
def test_motor_joint_side_quantities_by_hand() -> None:
    motor = MotorParameters(R=2.0, L=4e-3, Kb=0.1, Km=0.3, Jm=1e-4, Bm=2e-3, r=0.02, v_max=24.0)
    np.testing.assert_allclose(motor.joint_torque_gain, 15.0, rtol=1e-14)  # Km / r
    np.testing.assert_allclose(motor.joint_emf_gain, 5.0, rtol=1e-14)  # Kb / r
    np.testing.assert_allclose(motor.reflected_inertia, 0.25, rtol=1e-14)  # Jm / r^2
    np.testing.assert_allclose(motor.reflected_friction, 5.0, rtol=1e-14)  # Bm / r^2
    np.testing.assert_allclose(motor.electrical_time_constant, 2e-3, rtol=1e-14)  # L / R
    aliases = {"armature_resistance": 2.0, "armature_inductance": 4e-3, "back_emf_constant": 0.1,
               "torque_constant": 0.3, "rotor_inertia": 1e-4, "rotor_friction": 2e-3, "gear_ratio": 0.02}  # fmt: skip
    for name, value in aliases.items():
        np.testing.assert_array_equal(getattr(motor, name), np.full(6, value), err_msg=name)
    np.testing.assert_array_equal(motor.saturate(np.array([-30.0, -24.0, -1.0, 0.0, 23.9, 100.0])),
                                  [-24.0, -24.0, -1.0, 0.0, 23.9, 24.0])  # fmt: skip


def test_default_wrist_electrical_time_constant_is_0_3_ms() -> None:
    """docs/physics.md: the wrist circuits' ``L/R`` (0.3 ms) is below the 1 ms control period."""
    tau = MotorParameters().electrical_time_constant
    np.testing.assert_allclose(tau[3:], 2e-3 / 6.7, rtol=1e-14)
    assert 2.9e-4 < tau[3] < 3.1e-4


@pytest.mark.parametrize(
    "mass, damping, stiffness, t",
    [(0.5, 100.0, 1500.0, 1e-3), (1.0, 2.0 * math.sqrt(1500.0), 1500.0, 1e-3), (1.0, 1e-3, 1e4, 1e-2),
     (1e-3, 1e6, 1e8, 1e-3), (1.34e-4, 6.57e5, 162.0, 0.0747), (2.0, 5.0, 0.0, 1e-3)],
    ids=["paper", "critical", "underdamped", "stiff", "expm-strays", "no-stiffness"],
)  # fmt: skip
def test_mass_spring_damper_transition_against_60_digit_arithmetic(mass, damping, stiffness, t):
    """The closed form of one axis's exp(A t) against mpmath's exponential at 60 digits, in the units of [e, t e']."""
    mp = pytest.importorskip("mpmath")
    from puma_impedance_env.task import mass_spring_damper_transition

    mp.mp.dps = 60
    exact = mp.expm(mp.matrix([[0, 1], [-mp.mpf(stiffness) / mass, -mp.mpf(damping) / mass]]) * t)
    exact = np.array([[float(exact[i, j]) for j in range(2)] for i in range(2)])
    scale = np.array([1.0, t])
    got = mass_spring_damper_transition(mass, damping, stiffness, t)
    np.testing.assert_allclose(got * scale[:, None] / scale[None, :], exact * scale[:, None] / scale[None, :], rtol=1e-13, atol=1e-15)


def test_a_discretization_the_matrix_exponential_cannot_represent_is_refused():
    """A tiny mass under a large damping: the general exponential returns a finite, stable and wrong Phi (its e entry
    1 where the slow mode gives exp(-K/B dt) = 0.905); it is refused at construction, naming the parameter. The
    closed form holds the slow mode there (M K / B^2 = 1e-17: the first-order law to that order)."""
    from puma_impedance_env.task import TargetImpedance, mass_spring_damper_transition

    block = mass_spring_damper_transition(1e-13, 1e6, 1e8, 1e-3)
    assert block[0, 0] == pytest.approx(math.exp(-1e8 / 1e6 * 1e-3), rel=1e-12)
    with pytest.raises(ValueError, match=r"target_impedance .*control_period = 0.001 s is not accurate"):
        TargetImpedance(1e-13, 1e6, 1e8).discretize(1e-3)
    with pytest.raises(ValueError, match="target_impedance"):
        gym.make("PumaImpedance-v0", target_impedance={"mass": 1e-13, "damping": 1e6, "stiffness": 1e8})
    phi, _ = TargetImpedance(1e-3, 1e6, 1e8).discretize(1e-3)  # (stiff but representable: accepted)
    assert phi[0, 0] == pytest.approx(mass_spring_damper_transition(1e-3, 1e6, 1e8, 1e-3)[0, 0], rel=1e-9)
