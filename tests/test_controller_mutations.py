"""Tests written from a mutation-testing pass over the controllers, the kinematics and the task.

Each test checks behaviour against an independent derivation (a closed form, the N single
controllers for a batch, an exact replay) and kills a mutation the rest of the suite let live.
"""

from __future__ import annotations

import numpy as np
import pytest

import gymnasium as gym

from controllers import FourierSeriesImpedanceController, VoltageImpedanceController
from puma_impedance_env import OBS_INDEX
from puma_impedance_env.task import CircleTrajectory, TargetImpedance, mass_spring_damper_transition

_META = ("controller", "parameters", "batch")


def test_voltage_batch_rows_restart_alone_from_their_own_measured_current():
    """Eq. (9)'s ``L Ia'`` is a backward difference from the row's own previous current; on a restart (``episode_start``)
    it starts from that row's measured current (zero rate).  With sensor noise the rows' currents differ, so a batch of
    two in which only row 1 restarts equals a continuing single controller on row 0 and a fresh one on row 1."""
    envs = [gym.make("PumaImpedance-v0", sensor_noise=True) for _ in range(2)]
    batched = VoltageImpedanceController(envs[0])
    singles = [VoltageImpedanceController(e) for e in envs]
    obs = [e.reset(seed=11 + k)[0].astype(np.float64) for k, e in enumerate(envs)]
    assert not np.array_equal(obs[0][OBS_INDEX["current"]], obs[1][OBS_INDEX["current"]])

    def advance(episode_start=None):
        v = batched.command(np.stack(obs), episode_start)
        for k in range(2):
            np.testing.assert_allclose(v[k], singles[k].command(obs[k]), rtol=0, atol=1e-9)
            obs[k] = envs[k].step(v[k].astype(np.float32))[0].astype(np.float64)

    for _ in range(30):
        advance()
    singles[1] = VoltageImpedanceController(envs[1])  # a fresh controller on row 1: its first call restarts it
    advance(episode_start=np.array([False, True]))
    for _ in range(10):
        advance()
    # and row 0 alone
    singles[0] = VoltageImpedanceController(envs[0])
    advance(episode_start=np.array([True, False]))
    for _ in range(5):
        advance()


def test_fs_state_snapshot_replays_the_same_commands_exactly():
    """``get_state`` / ``set_state`` carry every internal state of a period (impedance, reference position and velocity,
    FS weights): restoring a snapshot taken mid-episode replays the recorded commands bit for bit, for one row and for
    a batch."""
    env = gym.make("PumaImpedance-v0")
    controller = FourierSeriesImpedanceController(env, feedforward=True)
    obs, _ = env.reset(seed=0)
    for _ in range(150):
        obs, *_ = env.step(controller.predict(obs)[0])
    snapshot = controller.get_state()
    assert np.abs(snapshot["reference_velocity"]).max() > 0 and np.abs(snapshot["weights"]).max() > 0
    recorded, commands = [], []
    for _ in range(20):
        o = obs.astype(np.float64)
        recorded.append(o)
        v = controller.command(o)
        commands.append(v)
        obs, *_ = env.step(v.astype(np.float32))
    # a different controller, disturbed, then given the snapshot
    other = FourierSeriesImpedanceController(env, feedforward=True)
    other.command(recorded[-1])
    other.set_state(snapshot)
    for o, v in zip(recorded, commands):
        np.testing.assert_array_equal(other.command(o), v)
    # the batched path: the snapshot in two rows
    batch = FourierSeriesImpedanceController(env, feedforward=True)
    batch.set_state({**snapshot, "batch": 2, **{k: np.concatenate([v, v]) for k, v in snapshot.items() if k not in _META}})
    for o, v in zip(recorded, commands):
        np.testing.assert_allclose(batch.command(np.stack([o, o])), [v, v], rtol=0, atol=1e-9)


@pytest.mark.parametrize("plane", ["xy", "xz", "yz"])
def test_circle_with_a_phase_is_the_closed_form_in_both_evaluations(plane):
    """``p_d(t) = c + r (sin(w t + phi) e1 - cos(w t + phi) e2)`` with ``w = 2 pi / T``: the phase is an angle added to
    ``w t`` (not a time offset), in :meth:`evaluate` and :meth:`evaluate_many` alike; the derivatives are the closed
    form's."""
    c, r, T, phi = np.array([0.1, -0.2, 0.3]), 0.15, 1.3, 1.1
    traj = CircleTrajectory(center=c, radius=r, period=T, plane=plane, phase=phi, orientation=(0.2, -0.3, 0.4))
    i, j = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}[plane]
    t = np.array([0.0, 0.21, 0.9, 2.4])
    w = 2 * np.pi / T
    th = w * t + phi
    x = np.tile(np.r_[c, 0.2, -0.3, 0.4], (len(t), 1))
    dx, ddx = np.zeros((len(t), 6)), np.zeros((len(t), 6))
    x[:, i] += r * np.sin(th)
    x[:, j] -= r * np.cos(th)
    dx[:, i], dx[:, j] = r * w * np.cos(th), r * w * np.sin(th)
    ddx[:, i], ddx[:, j] = -r * w * w * np.sin(th), r * w * w * np.cos(th)
    many = traj.evaluate_many(t)
    for got, expected in zip(many, (x, dx, ddx)):
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-14)
    for k, tk in enumerate(t):
        np.testing.assert_allclose(traj.evaluate(float(tk)), np.stack([x[k], dx[k], ddx[k]]), rtol=0, atol=1e-14)


def test_discretization_cache_hands_out_copies():
    """Changing the ``(Phi, Gamma)`` one caller got must not change what the next caller gets: the second
    :meth:`TargetImpedance.discretize` still returns the closed form of each axis."""
    imp = TargetImpedance(mass=0.37, damping=41.0, stiffness=913.0)  # (parameters no other test caches)
    dt = 1e-3
    imp.discretize(dt)  # (computed and cached)
    phi, gam = imp.discretize(dt)  # (from the cache)
    exact = mass_spring_damper_transition(0.37, 41.0, 913.0, dt)
    np.testing.assert_allclose(phi[np.ix_([0, 6], [0, 6])], exact, rtol=1e-9, atol=1e-12)
    phi[:] = np.nan
    gam[:] = np.nan
    phi2, gam2 = imp.discretize(dt)
    assert np.isfinite(phi2).all() and np.isfinite(gam2).all()
    for i in range(6):
        np.testing.assert_allclose(phi2[np.ix_([i, 6 + i], [i, 6 + i])], exact, rtol=1e-9, atol=1e-12)


def test_impedance_integrator_resets_only_the_given_rows():
    """A batched :class:`ImpedanceIntegrator` restarts the rows it is told to (``x_t = x_d``) and leaves the others on
    the exact step response of (17), which each row follows like a single integrator."""
    from puma_impedance_env.task import ImpedanceIntegrator

    imp = TargetImpedance()
    dt = 1e-3
    batch = ImpedanceIntegrator(imp, dt, batch=3)
    singles = [ImpedanceIntegrator(imp, dt) for _ in range(3)]
    forces = np.array([[10.0, -3.0, 0.0, 0.1, 0.0, -0.2], [0.0, 5.0, 2.0, 0.0, 0.3, 0.0], [-7.0, 0.0, 1.0, 0.0, 0.0, 0.4]])
    for _ in range(25):
        batch.step(forces)
        for k in range(3):
            singles[k].step(forces[k])
    batch.reset(np.array([1]))
    singles[1].reset()
    assert not batch.state[1].any() and batch.state[0].any() and batch.state[2].any()
    for _ in range(5):
        batch.step(forces)
        for k in range(3):
            singles[k].step(forces[k])
    for k in range(3):
        np.testing.assert_allclose(batch.state[k], singles[k].state, rtol=1e-12, atol=1e-15)
    # row 0 after 30 periods of a constant force from rest: the closed form of (17) per axis
    phi = mass_spring_damper_transition(0.5, 100.0, 1500.0, 30 * dt)
    for i in range(6):
        f = forces[0, i]
        e_ss = -f / 1500.0  # static deflection; e - e_ss decays from -e_ss with the free response
        expected = phi @ np.array([-e_ss, 0.0]) + np.array([e_ss, 0.0])
        np.testing.assert_allclose(batch.state[0, [i, 6 + i]], expected, rtol=1e-9, atol=1e-13)


def test_desired_table_rows_far_from_the_window_are_the_circle_at_k_dt():
    """Rows asked for out of order, far before and after the tabulated window (which then moves), are the circle's
    closed form at ``t = k dt``."""
    from puma_impedance_env.task import DesiredTable

    traj = CircleTrajectory()
    dt = 1e-3
    table = DesiredTable(traj, dt, block=16)
    for step in (0, 5, 3000, 40, 41, 7, 100000, 2999, 12):
        t = step * dt
        th = np.pi * t
        x = [0.4 + 0.2 * np.sin(th), -0.2 * np.cos(th), 0.4, np.pi / 2, np.pi / 4, 0.0]
        dx = [0.2 * np.pi * np.cos(th), 0.2 * np.pi * np.sin(th), 0, 0, 0, 0]
        ddx = [-0.2 * np.pi**2 * np.sin(th), 0.2 * np.pi**2 * np.cos(th), 0, 0, 0, 0]
        np.testing.assert_allclose(table.row(step), np.r_[x, dx, ddx], rtol=0, atol=1e-12, err_msg=str(step))
