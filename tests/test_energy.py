"""Electromechanical energy balance: input = copper + friction losses + change of stored energy (+ wall losses)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

import gymnasium as gym

from puma_impedance_env.arm import PAPER_INITIAL_JOINT_POSITIONS, PumaArm
from puma_impedance_env.plant import ElectromechanicalPlant, PlantParameters


def test_continuous_model_conserves_energy(recorded_voltages):
    """The model itself (independent of the fast integrator): power terms integrated with DOP853."""
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(), 1e-3)
    motor = plant.parameters.motor
    n = 600  # into the wall contact

    def rhs(_t, z, u):
        y = z[:18]
        dy = plant.derivative(y, u)
        v, current = y[6:12], y[12:]
        return np.concatenate([dy, [u @ current, motor.R @ current**2, motor.reflected_friction @ v**2]])

    y0 = np.concatenate([PAPER_INITIAL_JOINT_POSITIONS, np.zeros(12)])
    plant.reset(y0[:6])
    stored0 = plant.stored_energy()
    z = np.concatenate([y0, np.zeros(3)])
    for k, u in enumerate(recorded_voltages[:n]):
        z = solve_ivp(rhs, (0.0, 1e-3), z, args=(u,), method="DOP853", rtol=1e-10, atol=1e-12).y[:, -1]
        # a diverging model (a wrong sign) fails here at once instead of taking ever smaller steps
        assert np.abs(z[6:18]).max() < 1e4, f"the model diverges at period {k}"
    plant.reset(z[:6], z[6:12], z[12:18])
    assert plant.force > 0, "the run should end in contact with the wall"
    e_in, copper, friction = z[18:]
    residual = e_in - copper - friction - (plant.stored_energy() - stored0)
    assert abs(residual) < 1e-6 * e_in, (residual, e_in)


def test_env_energy_account_balances_over_the_4s_run(recorded_voltages):
    env = gym.make("PumaImpedance-v0", track_energy=True)
    env.reset(seed=0)
    for u in recorded_voltages:
        _, _, terminated, _, info = env.step(u)
        assert not terminated
    e = info["energy"]
    assert e["electrical_input"] > 100.0  # J: a real run
    assert e["copper_loss"] > 0 and e["friction_loss"] > 0
    assert abs(e["residual"]) < 1e-5 * e["electrical_input"], e


def test_energy_account_with_wall_damping(recorded_voltages):
    env = gym.make("PumaImpedance-v0", track_energy=True, wall_damping=200.0)
    env.reset(seed=0)
    for u in recorded_voltages[:1500]:
        _, _, _, _, info = env.step(u)
    e = info["energy"]
    assert e["wall_damping_loss"] > 0
    # the wall's loss counts its damping and the elastic energy it gives up while its force is cut at 0
    assert abs(e["residual"]) < 1e-5 * e["electrical_input"], e


def test_energy_meter_integrals_are_those_of_the_integrators_period_profiles():
    """One sub-period of the meter against DOP853 quadrature of what the integrator assumes over it.

    The joint velocity is linear from ``v0`` to ``v1``, the current solves (3), ``L Ia' = u - R Ia - Kb r^-1 v(s)``
    from ``Ia0``: the electrical input ``int u.Ia``, the copper loss ``int R Ia^2`` and the rotor friction loss
    ``int Bm r^-2 v^2`` are integrated along with it.  ``Km != Kb`` here, so that the back-EMF gain is told
    from the torque gain; one sub-period is the wrist circuits' series branch (``a h < 1e-3``).
    """
    from puma_impedance_env.plant import EnergyMeter

    nominal = PlantParameters().motor
    motor = nominal.replace(Km=1.5 * nominal.Km, Kb=0.7 * nominal.Kb)
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(motor=motor), 1e-3)
    plant.reset(np.array(PAPER_INITIAL_JOINT_POSITIONS))
    Ke, Bv, R, L = motor.Kb / motor.r, motor.Bm / motor.r**2, motor.R, motor.L
    rng = np.random.default_rng(11)
    for h in (1e-3, 1e-3 / 512):
        y0, y1 = np.zeros(18), np.zeros(18)
        y0[:6] = y1[:6] = PAPER_INITIAL_JOINT_POSITIONS
        y0[6:12], y1[6:12] = rng.uniform(-2.0, 2.0, 6), rng.uniform(-2.0, 2.0, 6)
        y0[12:] = rng.uniform(-5.0, 5.0, 6)
        u = rng.uniform(-40.0, 40.0, 6)

        def rhs(s, z):
            v = y0[6:12] + (y1[6:12] - y0[6:12]) * s / h
            current = z[:6]
            return np.concatenate([(u - R * current - Ke * v) / L, [u @ current, R @ current**2, Bv @ v**2]])

        z0 = np.concatenate([y0[12:], np.zeros(3)])
        z = solve_ivp(rhs, (0.0, h), z0, method="DOP853", rtol=1e-12, atol=1e-16).y[:, -1]
        meter = EnergyMeter(plant)
        meter.accumulate(y0, y1, u, h, 0.0, 0.0, 0.0, 0.0)
        np.testing.assert_allclose([meter.electrical_input, meter.copper_loss, meter.friction_loss], z[6:], rtol=1e-9)


def test_energy_account_with_wall_damping_balances_at_every_step_in_contact(recorded_voltages):
    """While the tip is in the (damped) wall, part of the stored energy is the wall's elastic energy: the account
    must balance at each such step, not only once the tip has left the wall again."""
    env = gym.make("PumaImpedance-v0", track_energy=True, wall_damping=200.0)
    env.reset(seed=0)
    plant = env.unwrapped.plant
    in_contact, stored = 0, 0.0
    for u in recorded_voltages[:800]:
        _, _, _, _, info = env.step(u)
        if plant.force > 0:
            e = info["energy"]
            in_contact += 1
            stored = max(stored, plant.wall_energy())
            assert abs(e["residual"]) < 1e-5 * e["electrical_input"], e
    assert in_contact > 300 and stored > 0.1  # J: the wall holds a real share of the energy
