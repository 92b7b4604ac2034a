"""Mutation-hardening of the controller interface, the reference model (22), the reference solver and the energy meter.

* :class:`controllers.common.ImpedancePolicy`: SB3's ``predict`` conventions (the given state handed back,
  ``deterministic`` changing nothing for these deterministic laws), ``reset``, a new batch size restarting every
  row, observation shapes refused, state layouts refused, ``set_state`` taking a copy;
* :class:`puma_impedance_env.task.SecondOrderReference`: rows reset alone, checked against ``solve_ivp`` of
  ``xr'' + Kd xr' + Kp xr = Kp w`` with ``w`` linear over each period; its arguments refused at 0;
* :func:`puma_impedance_env.reference_solver.reference_trajectory` against a model written here from Pinocchio's
  ``crba``/``rnea`` and the motor and wall laws, integrated by ``solve_ivp`` at ``rtol = 1e-12`` in damped contact;
  its divergence guard on the joint speeds; :func:`tip_positions` of a tip frame off the last joint;
* :class:`puma_impedance_env.plant.EnergyMeter`: a restored account closes the balance on another plant.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from controllers import make_controller
from controllers.common import ImpedancePolicy
from puma_impedance_env.arm import PAPER_INITIAL_JOINT_POSITIONS, PUMA560_LINKS, DHLink, PumaArm
from puma_impedance_env.contact import WallParameters
from puma_impedance_env.plant import ElectromechanicalPlant, EnergyMeter, PlantParameters
from puma_impedance_env.reference_solver import reference_trajectory, tip_positions
from puma_impedance_env.task import SecondOrderReference

DT = 1e-3
_META = ("controller", "parameters", "batch")


@pytest.fixture(scope="module")
def closed_loop():
    """Two envs (other walls) and the FS controller's observations of them over 60 steps: (61, 2, 67) float32."""
    envs = [gym.make("PumaImpedance-v0", wall_position=0.5 + 0.04 * k) for k in range(2)]
    controller = make_controller("fs", envs[0])
    obs = [e.reset(seed=k)[0] for k, e in enumerate(envs)]
    out = [np.stack(obs)]
    for _ in range(60):
        actions = controller.predict(np.stack(obs))[0]
        obs = [e.step(a)[0] for e, a in zip(envs, actions)]
        out.append(np.stack(obs))
    return envs[0], np.array(out)


# --- SB3's predict conventions ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["fs", "voltage"])
def test_predict_hands_back_the_given_state_and_ignores_deterministic(closed_loop, name):
    """SB3's ``BasePolicy.predict`` returns ``(actions, state)`` with the state it was given; these laws have no
    stochastic part, so ``deterministic=False`` acts as ``True`` (float32, the observation's leading shape)."""
    env, observations = closed_loop
    a, b = make_controller(name, env), make_controller(name, env)
    hidden = ("a recurrent state", 3)
    for obs in observations[:20, 0]:
        act_a, state_a = a.predict(obs, state=hidden, deterministic=False)
        act_b, state_b = b.predict(obs, deterministic=True)
        assert state_a is hidden and state_b is None
        assert act_a.shape == (6,) and act_a.dtype == np.float32
        np.testing.assert_array_equal(act_a, act_b)
    act, state = a.predict(observations[20], state=hidden, episode_start=np.array([False, False]), deterministic=False)
    assert state is hidden and act.shape == (2, 6) and act.dtype == np.float32


# --- restarts ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["fs", "voltage"])
def test_reset_makes_the_next_call_a_fresh_controllers_even_past_time_zero(closed_loop, name):
    """After ``reset()``, a call on an observation past t = 0 (no ``episode_start``) commands what a fresh controller
    does, single and batched."""
    env, observations = closed_loop
    for pick in (lambda o: o[:, 0], lambda o: o):  # one observation, then a batch of two
        controller = make_controller(name, env)
        for obs in pick(observations[:40]):
            controller.command(obs)
        obs = pick(observations[40:41])[0]
        assert np.all(np.asarray(obs)[..., 0] > 0)
        continuing = make_controller(name, env)
        continuing.set_state(controller.get_state())
        controller.reset()
        fresh = make_controller(name, env).command(obs)
        np.testing.assert_array_equal(controller.command(obs), fresh)
        assert np.abs(continuing.command(obs) - fresh).max() > 1e-6  # (the restart matters)


@pytest.mark.parametrize("name", ["fs", "voltage"])
def test_a_new_batch_size_restarts_every_row(closed_loop, name):
    """A controller that ran a batch of two restarts when it is given one observation (or a batch of one), and a
    batch of two after that restarts both rows: each call equals a fresh controller's."""
    env, observations = closed_loop
    controller = make_controller(name, env)
    for obs in observations[:30]:
        controller.command(obs)
    single = observations[30, 1]
    np.testing.assert_array_equal(controller.command(single), make_controller(name, env).command(single))
    for obs in observations[31:35, 1]:
        controller.command(obs)
    batch = observations[35]
    np.testing.assert_array_equal(controller.command(batch), make_controller(name, env).command(batch))
    three = np.concatenate([observations[36], observations[36, :1]])
    controller.command(three)
    np.testing.assert_array_equal(controller.command(observations[37]), make_controller(name, env).command(observations[37]))


# --- refusals ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", [(2, 66), (2, 68), (67, 1), (1, 1, 67), (66,), ()])
def test_observations_of_other_shapes_are_refused(closed_loop, shape):
    env, _ = closed_loop
    controller = make_controller("fs", env)
    with pytest.raises(ValueError, match=r"observation must have shape \(67,\) or \(B, 67\)"):
        controller.predict(np.zeros(shape, dtype=np.float32))


@pytest.mark.parametrize("name", ["fs", "voltage"])
def test_a_state_with_an_extra_array_is_refused_changing_nothing(closed_loop, name):
    env, observations = closed_loop
    controller, twin = make_controller(name, env), make_controller(name, env)
    for obs in observations[:10]:
        controller.command(obs)
        twin.command(obs)
    state = controller.get_state()
    extra = {**state, "extra": np.zeros((state["batch"], 3))}
    for bad in (extra, {k: v for k, v in extra.items() if k != next(k for k in state if k not in _META)}):
        with pytest.raises(ValueError, match="set_state"):
            controller.check_state(bad)
        with pytest.raises(ValueError, match="set_state"):
            controller.set_state(bad)
    np.testing.assert_array_equal(controller.command(observations[10]), twin.command(observations[10]))


class _KeepsArrays(ImpedancePolicy):
    """A stateful toy law whose ``_set_state_arrays`` keeps the arrays it is given (a subclass may: the base hands it
    its own copies)."""

    def __init__(self, env):
        super().__init__(env)
        self._allocate(1)

    def _allocate(self, batch):
        self.steps = np.zeros((batch, 1))

    def _reset_rows(self, obs, rows):
        self.steps[rows] = 0.0

    def _act(self, obs):
        self.steps += 1.0
        return np.repeat(self.steps, 6, axis=1)

    def _state_arrays(self):
        return {"steps": self.steps}

    def _set_state_arrays(self, arrays):
        self.steps = arrays["steps"]


def test_set_state_takes_a_copy_so_one_snapshot_restores_twice(closed_loop):
    env, observations = closed_loop
    controller = _KeepsArrays(env)
    for obs in observations[:5]:
        controller.command(obs)
    snapshot = controller.get_state()
    np.testing.assert_array_equal(snapshot["steps"], [[5.0], [5.0]])
    for _ in range(2):
        controller.set_state(snapshot)
        np.testing.assert_array_equal(controller.command(observations[5]), np.full((2, 6), 6.0))
        controller.command(observations[6])
    np.testing.assert_array_equal(snapshot["steps"], [[5.0], [5.0]])


# --- the reference model (22) --------------------------------------------------------------------------------------
def _exact_reference_step(kp, kd, x, v, w0, w1):
    """``xr'' + Kd xr' + Kp xr = Kp w`` over one period with ``w`` linear from ``w0`` to ``w1``, by ``solve_ivp``."""
    shape = x.shape
    n = x.size

    def rhs(t, y):
        w = w0.ravel() + (w1 - w0).ravel() * t / DT
        return np.concatenate([y[n:], kp * (w - y[:n]) - kd * y[n:]])

    y = solve_ivp(rhs, (0.0, DT), np.concatenate([x.ravel(), v.ravel()]), method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    return y[:n].reshape(shape), y[n:].reshape(shape)


def test_reference_model_rows_reset_alone_and_follow_the_continuous_model():
    """Rows of a batch reset alone (by index and by mask, velocity 0 unless given) and every row follows the
    continuous model (22) under first-order-hold inputs."""
    kp, kd = 8000.0, 80.0
    rng = np.random.default_rng(5)
    ref = SecondOrderReference(kp, kd, DT)
    ref.resize(3)
    x, v = rng.normal(size=(3, 6)), rng.normal(size=(3, 6))
    ref.reset(x, v)
    w = rng.normal(size=(3, 6))

    def advance(k):
        nonlocal x, v, w
        for _ in range(k):
            w_next = w + 0.01 * rng.normal(size=(3, 6))
            ref.step(w, w_next)
            x, v = _exact_reference_step(kp, kd, x, v, w, w_next)
            w = w_next
            np.testing.assert_allclose(ref.position, x, rtol=0, atol=1e-10)
            np.testing.assert_allclose(ref.velocity, v, rtol=0, atol=1e-8)

    advance(4)
    p1 = rng.normal(size=6)
    ref.reset(p1, index=1)
    x, v = x.copy(), v.copy()
    x[1], v[1] = p1, 0.0
    np.testing.assert_array_equal(ref.position[1], p1)
    np.testing.assert_array_equal(ref.velocity[1], 0.0)
    np.testing.assert_allclose(ref.position, x, rtol=0, atol=1e-10)  # (rows 0 and 2 kept)
    np.testing.assert_allclose(ref.velocity, v, rtol=0, atol=1e-8)
    advance(3)
    mask = np.array([False, False, True])
    p2, v2 = rng.normal(size=(1, 6)), rng.normal(size=(1, 6))
    ref.reset(p2, v2, index=mask)
    x[2], v[2] = p2[0], v2[0]
    np.testing.assert_array_equal(ref.position[2], p2[0])
    np.testing.assert_array_equal(ref.velocity[2], v2[0])
    np.testing.assert_allclose(ref.position, x, rtol=0, atol=1e-10)  # (rows 0 and 1 kept)
    np.testing.assert_allclose(ref.velocity, v, rtol=0, atol=1e-8)
    advance(3)


@pytest.mark.parametrize("kp, kd, dt", [(0.0, 80.0, DT), (8000.0, 0.0, DT), (8000.0, 80.0, 0.0), (-1.0, 80.0, DT)])
def test_reference_model_refuses_gains_and_periods_not_above_zero(kp, kd, dt):
    with pytest.raises(ValueError, match="must be finite and > 0"):
        SecondOrderReference(kp, kd, dt)


# --- the reference solver ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def damped_contact():
    """A plant starting 2 mm deep in a damped wall (``Km != Kb``), a model of it written here, and 20 periods of
    random voltages with the model's ``solve_ivp`` solution at ``rtol = 1e-12``."""
    arm = PumaArm()
    q0 = np.array(PAPER_INITIAL_JOINT_POSITIONS, dtype=float)
    bare = arm.model.copy()
    bare.armature = np.zeros(6)
    data = bare.createData()
    fid = arm.ee_frame_id
    pin.framesForwardKinematics(bare, data, q0)
    k_e, c_e = 5000.0, 300.0
    wall = WallParameters(position=float(data.oMf[fid].translation[0]) - 0.002, stiffness=k_e, damping=c_e)
    nominal = PlantParameters().motor
    motor = nominal.replace(Km=1.3 * nominal.Km, Kb=0.8 * nominal.Kb)
    plant = ElectromechanicalPlant(arm, PlantParameters(motor=motor, wall=wall), DT)
    Kt, Ke, Bv, A = motor.Km / motor.r, motor.Kb / motor.r, motor.Bm / motor.r**2, motor.Jm / motor.r**2

    def rhs(_t, y, u):
        q, v, current = y[:6], y[6:12], y[12:]
        M = pin.crba(bare, data, q)
        M = np.triu(M) + np.triu(M, 1).T + np.diag(A)
        n = pin.rnea(bare, data, q, v, np.zeros(6))
        pin.computeJointJacobians(bare, data, q)
        pin.updateFramePlacements(bare, data)
        jx = pin.getFrameJacobian(bare, data, fid, pin.LOCAL_WORLD_ALIGNED)[0]
        depth = data.oMf[fid].translation[0] - wall.position
        f = max(k_e * depth + c_e * (jx @ v), 0.0) if depth >= 0.0 else 0.0
        tau = Kt * current - Bv * v - jx * f
        return np.concatenate([v, np.linalg.solve(M, tau - n), (u - motor.R * current - Ke * v) / motor.L])

    voltages = np.random.default_rng(3).uniform(-30.0, 30.0, (20, 6))
    y = y0 = np.concatenate([q0, np.zeros(12)])
    states = [y0]
    for u in voltages:
        y = solve_ivp(rhs, (0.0, DT), y, args=(u,), method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
        states.append(y)
    assert plant.wall.force(wall.position + 0.002, 0.0) == pytest.approx(10.0)
    return plant, y0, voltages, np.array(states)


def test_reference_solver_defaults_follow_the_continuous_model_tightly(damped_contact):
    """At its defaults (DOP853, rtol 1e-10, atol 1e-12) the reference solves the model (motor back-EMF, friction,
    the damped wall) to a few 1e-10 over 20 periods; passed tolerances are used."""
    plant, y0, voltages, exact = damped_contact
    states = reference_trajectory(plant, y0, voltages, DT)
    assert states.shape == (21, 18)
    assert np.abs(states - exact).max() < 6e-10
    tight = reference_trajectory(plant, y0, voltages, DT, rtol=1e-12, atol=1e-14)
    assert np.abs(tight - exact).max() < 2e-11


def test_reference_solver_stops_when_a_joint_speed_passes_the_bound():
    """A joint speed beyond ``max_speed_and_current`` ends the solution even while every current stays small: here the
    voltage cancels the back-EMF of a joint spinning at 2 rad/s about the vertical axis."""
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(), DT)
    motor = plant.parameters.motor
    speed = np.array([2.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    y0 = np.concatenate([PAPER_INITIAL_JOINT_POSITIONS, speed, np.zeros(6)])
    voltages = np.tile(motor.Kb / motor.r * speed, (3, 1))
    states = reference_trajectory(plant, y0, voltages, DT, max_speed_and_current=3.0)
    assert np.abs(states[:, 12:]).max() < 1.0 < np.abs(states[:, 6:12]).min(axis=0)[0]
    with pytest.raises(RuntimeError, match="diverges at period 0"):
        reference_trajectory(plant, y0, voltages, DT, max_speed_and_current=1.0)


def test_tip_positions_are_the_tip_frames_off_the_last_joint():
    """With a tool offset the tip is the last joint's placement composed with the frame's own placement."""
    last = PUMA560_LINKS[-1]
    arm = PumaArm(links=PUMA560_LINKS[:-1] + (DHLink(0.06, 0.01, 0.0, last.mass, last.com, last.inertia),), from_urdf=False)
    assert not arm.ee_is_joint_frame
    plant = ElectromechanicalPlant(arm, PlantParameters(), DT)
    model = plant.model
    data = model.createData()
    frame = model.frames[arm.ee_frame_id]
    states = np.zeros((4, 18))
    states[:, :6] = np.random.default_rng(2).uniform(-2.0, 2.0, (4, 6))
    expected = []
    for y in states:
        pin.forwardKinematics(model, data, y[:6])
        expected.append((data.oMi[frame.parentJoint] * frame.placement).translation.copy())
        assert np.linalg.norm(expected[-1] - data.oMi[frame.parentJoint].translation) > 0.05  # (the offset matters)
    np.testing.assert_allclose(tip_positions(plant, states), expected, rtol=0, atol=1e-14)


# --- the energy meter --------------------------------------------------------------------------------------------
def test_a_restored_energy_account_balances_on_another_plant(recorded_voltages):
    """The account of a run (``state()``) restored onto a meter of another plant set to the same state (``restore``)
    carries the initial stored energy: its balance closes to the integrator's accuracy, now and as it continues."""
    source = ElectromechanicalPlant(PumaArm(), PlantParameters(), DT)
    source.reset(np.array(PAPER_INITIAL_JOINT_POSITIONS))
    source.integrator.meter = meter = EnergyMeter(source)
    for u in recorded_voltages[:300]:
        source.step(u)
    target = ElectromechanicalPlant(PumaArm(), PlantParameters(), DT)
    target.reset(np.zeros(6))  # (another stored energy: the arm stretched up)
    target.integrator.meter = restored = EnergyMeter(target)
    assert abs(restored.initial_stored - meter.initial_stored) > 1.0
    target.set_state(source.state.copy())
    restored.restore(meter.state())
    for k in range(2):
        e = restored.balance()
        assert e["electrical_input"] > 1.0
        assert abs(e["residual"]) < 1e-4 * e["electrical_input"], (k, e)  # (the run is short: 17 J in)
        assert e == meter.balance()
        for u in recorded_voltages[300:400]:
            source.step(u)
            target.step(u)
