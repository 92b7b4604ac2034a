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
