"""Desired trajectory and target impedance (eq. (17)) against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from puma_impedance_env.task import CircleTrajectory, ImpedanceIntegrator, TargetImpedance


def test_default_trajectory_is_the_papers_circle():
    traj = CircleTrajectory()
    for t in (0.0, 0.27, 0.5, 1.3, 3.9):
        x, dx, ddx = traj.evaluate(t)
        expected = [0.4 + 0.2 * np.sin(np.pi * t), -0.2 * np.cos(np.pi * t), 0.4, np.pi / 2, np.pi / 4, 0.0]
        np.testing.assert_allclose(x, expected, atol=1e-15)
        np.testing.assert_allclose(dx[:2], [0.2 * np.pi * np.cos(np.pi * t), 0.2 * np.pi * np.sin(np.pi * t)], atol=1e-14)
        np.testing.assert_allclose(ddx[:2], [-0.2 * np.pi**2 * np.sin(np.pi * t), 0.2 * np.pi**2 * np.cos(np.pi * t)], atol=1e-14)


@pytest.mark.parametrize("plane", ["xy", "xz", "yz"])
def test_trajectory_derivatives_are_consistent(plane):
    traj = CircleTrajectory(plane=plane, radius=0.1, period=1.5, phase=0.3)
    t, eps = 0.7, 1e-6
    x0, dx, ddx = traj.evaluate(t)
    xp, dxp, _ = traj.evaluate(t + eps)
    xm, dxm, _ = traj.evaluate(t - eps)
    np.testing.assert_allclose((xp - xm) / (2 * eps), dx, atol=1e-8)
    np.testing.assert_allclose((dxp - dxm) / (2 * eps), ddx, atol=1e-6)
    many = traj.evaluate_many(np.array([t]))
    np.testing.assert_allclose(many[0][0], x0, atol=1e-15)
    assert np.isclose(np.linalg.norm(x0[:3] - traj.center), 0.1)


def test_first_touch_of_the_wall_is_near_0_27_s():
    """x_d reaches the wall plane x_e = 0.55 m when 0.2 sin(pi t) = 0.15: t = asin(0.75)/pi."""
    t = np.linspace(0, 0.5, 50001)
    x, _, _ = CircleTrajectory().evaluate_many(t)
    first = t[np.argmax(x[:, 0] >= 0.55)]
    assert abs(first - np.arcsin(0.75) / np.pi) < 1e-4
    assert 0.26 < first < 0.28


def _step_response(impedance: TargetImpedance, force: float, steps: int, dt: float) -> np.ndarray:
    integ = ImpedanceIntegrator(impedance, dt)
    F = np.zeros(6)
    F[0] = force
    out = []
    for _ in range(steps):
        integ.step(F)
        out.append(integ.state[[0, 6]].copy())
    return np.array(out)


def test_impedance_step_response_matches_closed_form():
    """M e'' + B e' + K e = -F from rest (overdamped with the paper's 0.5, 100, 1500)."""
    M, B, K, F, dt = 0.5, 100.0, 1500.0, 40.0, 1e-3
    resp = _step_response(TargetImpedance(M, B, K), F, 500, dt)
    t = dt * np.arange(1, 501)
    disc = np.sqrt(B**2 - 4 * M * K)
    s1, s2 = (-B + disc) / (2 * M), (-B - disc) / (2 * M)
    e = -F / K * (1 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2))
    de = -F / K * (s1 * s2 * (np.exp(s1 * t) - np.exp(s2 * t)) / (s1 - s2))
    np.testing.assert_allclose(resp[:, 0], e, atol=1e-12)
    np.testing.assert_allclose(resp[:, 1], de, atol=1e-10)
    assert np.isclose(resp[-1, 0], -F / K, rtol=1e-3)


def test_first_order_impedance_when_mass_is_zero():
    B, K, F, dt = 100.0, 1500.0, 30.0, 1e-3
    resp = _step_response(TargetImpedance(0.0, B, K), F, 200, dt)
    t = dt * np.arange(1, 201)
    np.testing.assert_allclose(resp[:, 0], -F / K * (1 - np.exp(-K * t / B)), atol=1e-12)
    np.testing.assert_allclose(resp[:, 1], -(K * resp[:, 0] + F) / B, atol=1e-12)


def test_batched_integrator_matches_single():
    imp = TargetImpedance()
    rng = np.random.default_rng(0)
    forces = rng.normal(size=(50, 3, 6))
    batch = ImpedanceIntegrator(imp, 1e-3, batch=3)
    singles = [ImpedanceIntegrator(imp, 1e-3) for _ in range(3)]
    for f in forces:
        batch.step(f)
        for k, s in enumerate(singles):
            s.step(f[k])
    for k, s in enumerate(singles):
        np.testing.assert_allclose(batch.state[k], s.state, atol=1e-14)


def test_equilibrium_force_is_about_58_N():
    f = TargetImpedance().equilibrium_force(0.6, 0.55, 5000.0)
    assert abs(f - 5000 * 1500 * 0.05 / 6500) < 1e-12
    assert 57 < f < 59


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"radius": -0.1}, "radius"),
        ({"period": 0.0}, "period"),
        ({"plane": "xx"}, "plane"),
        ({"center": (0.1, 0.2)}, "center"),
        ({"orientation": (0.0, np.pi / 2, 0.0)}, "pitch"),
    ],
)
def test_invalid_trajectory_parameters_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CircleTrajectory(**kwargs)


def test_invalid_impedance_parameters_are_named():
    with pytest.raises(ValueError, match="damping"):
        TargetImpedance(damping=0.0)
    with pytest.raises(ValueError, match="mass"):
        TargetImpedance(mass=-1.0)
    with pytest.raises(ValueError, match="stiffness"):
        TargetImpedance(stiffness=[1.0, 2.0])
