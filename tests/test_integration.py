"""Integration accuracy against a tight reference solver, and the fused step against its plain formula."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from puma_impedance_env.arm import PAPER_INITIAL_JOINT_POSITIONS, PumaArm
from puma_impedance_env.integration import circuit_coefficients, reference_trajectory, replay, tip_positions
from puma_impedance_env.plant import ElectromechanicalPlant, PlantParameters

DT = 1e-3


@pytest.fixture(scope="module")
def reference(recorded_voltages):
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(), DT)
    y0 = np.concatenate([PAPER_INITIAL_JOINT_POSITIONS, np.zeros(12)])
    states = reference_trajectory(plant, y0, recorded_voltages, DT, rtol=1e-10, atol=1e-12)
    return plant, states


def test_end_effector_within_1e5_of_dop853_over_the_4s_scenario(reference, recorded_voltages):
    plant, ref_states = reference
    fast = replay(plant, PAPER_INITIAL_JOINT_POSITIONS, recorded_voltages)
    err = np.linalg.norm(tip_positions(plant, fast) - tip_positions(plant, ref_states), axis=1)
    # the recorded run presses on the wall for most of the time: contact is exercised
    assert np.mean(tip_positions(plant, ref_states)[:, 0] > plant.wall.position) > 0.2
    assert err.max() < 1e-5, f"max end-effector error {err.max():.3e} m"


def test_error_falls_as_h_squared(reference, recorded_voltages):
    """Second order: halving the step divides the error by about four."""
    _, ref_states = reference
    n = 1000
    errors = []
    for substeps in (1, 2):
        plant = ElectromechanicalPlant(PumaArm(), PlantParameters(), DT, substeps=substeps)
        fast = replay(plant, PAPER_INITIAL_JOINT_POSITIONS, recorded_voltages[:n])
        errors.append(np.abs(fast[:, :6] - ref_states[: n + 1, :6]).max())
    ratio = errors[0] / errors[1]
    assert 3.0 < ratio < 5.5, f"error ratio {ratio:.2f} for h -> h/2 (errors {errors})"


def test_explicit_scheme_at_1ms_diverges():
    """The motivation for the exact circuit update: explicit Euler at 1 ms blows up on the wrist circuits."""
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(), DT)
    y = np.concatenate([PAPER_INITIAL_JOINT_POSITIONS, np.zeros(12)])
    u = np.full(6, 5.0)
    with np.errstate(all="ignore"):
        for _ in range(200):
            y = y + DT * plant.derivative(y, u)
            if not np.all(np.isfinite(y)) or np.abs(y[12:]).max() > 1e6:
                break
    assert not np.all(np.isfinite(y)) or np.abs(y[12:]).max() > 1e6


def test_fused_step_equals_the_plain_formula(recorded_voltages):
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(), DT, substeps=2)
    plant.reset(np.array(PAPER_INITIAL_JOINT_POSITIONS))
    for u in recorded_voltages[:400]:  # reaches the wall at ~0.28 s
        plant.step(u)
    for u in recorded_voltages[400:420]:
        before = plant.state.copy()
        expected = plant.integrator.step_reference(before, u, plant.generalized_contact_force)
        plant.step(u)
        assert plant.force > 0
        np.testing.assert_allclose(plant.state, expected, rtol=0, atol=1e-12)


def test_circuit_coefficients_are_the_exact_solution():
    """For constant velocity the current update is the exact solution of L I' + R I = u - Ke v."""
    R, L, h = np.array([2.1, 6.7, 1e-3]), np.array([2e-3, 2e-3, 2e-3]), 1e-3
    c = circuit_coefficients(R, L, h)
    a = R / L
    np.testing.assert_allclose(c["E"], np.exp(-a * h), rtol=1e-14)
    np.testing.assert_allclose(c["c1"], (1 - np.exp(-a * h)) / a, rtol=1e-12)
    # series branch (a h < 1e-3) continuous with the closed form
    small = circuit_coefficients(np.array([1e-3]), np.array([2e-3]), h)
    a_s = 0.5
    closed = h / a_s - (1 - np.exp(-a_s * h)) / a_s**2
    np.testing.assert_allclose(small["g"], closed, rtol=1e-8)


def _fs_run(steps: int, **kwargs):
    """The FS controller on the paper's scenario: tip path and period-mean wall force."""
    import gymnasium as gym

    from controllers import make_controller

    contact_aware = kwargs.pop("contact_aware", True)
    env = gym.make("PumaImpedance-v0", **kwargs)
    env.unwrapped.plant.integrator.contact_aware = contact_aware
    controller = make_controller("fs", env)
    obs, _ = env.reset(seed=0)
    path, force, counts = [], [], []
    for _ in range(steps):
        obs, _, terminated, _, info = env.step(controller.predict(obs)[0])
        assert not terminated
        path.append(info["x"][:3])
        force.append(info["f_ext_mean"])
        counts.append(env.unwrapped.plant.integrator.last_substeps)
    return np.array(path), np.array(force), np.array(counts)


@pytest.mark.parametrize("damping", [0.0, 300.0])
def test_stiff_wall_follows_a_fine_reference_without_choosing_substeps(damping: float) -> None:
    """1e6 N/m: the default env against 64 sub-steps everywhere; one sub-step everywhere misses."""
    steps = 600  # the first contact is at 0.28 s
    ref_path, ref_force, _ = _fs_run(steps, wall_stiffness=1e6, wall_damping=damping, substeps=64, contact_aware=False)
    path, force, counts = _fs_run(steps, wall_stiffness=1e6, wall_damping=damping)
    assert np.linalg.norm(path - ref_path, axis=1).max() < 5e-5
    assert abs(force.mean() / ref_force.mean() - 1) < 5e-3 and ref_force.mean() > 10
    assert counts[:200].max() == 1 and counts.max() >= 8  # one sub-step in free motion, more at the wall
    coarse, coarse_force, _ = _fs_run(steps, wall_stiffness=1e6, wall_damping=damping, contact_aware=False)
    assert np.linalg.norm(coarse - ref_path, axis=1).max() > 1.5e-4  # (what the rule prevents)


def test_stiff_wall_energy_account_balances() -> None:
    import gymnasium as gym

    from controllers import make_controller

    env = gym.make("PumaImpedance-v0", wall_stiffness=1e8, track_energy=True)
    controller = make_controller("fs", env)
    obs, _ = env.reset(seed=0)
    for _ in range(600):
        obs, *_, info = env.step(controller.predict(obs)[0])
    energy = info["energy"]
    assert abs(energy["residual"]) < 5e-5 * energy["electrical_input"]


def test_contact_substeps_weigh_every_joint_of_a_tip_off_the_wrist_centre() -> None:
    """The rule's ``S = sum_j J_xj^2 / A_j`` runs over all six joints, the wrist's too.

    With a tool offset on the last link the wrist joints move the tip along x.  ``S`` is taken here
    from Pinocchio's frame Jacobian and ``A_j = Jm / r^2`` of the raw motor fields; for each joint
    the wall stiffness is chosen so that the module doc's rule asks for just over 16 sub-steps
    (32), while ``S`` without that joint's term would give 16: the single and the batched env take 32.
    """
    import gymnasium as gym

    from puma_impedance_env import MotorParameters
    from puma_impedance_env.arm import PUMA560_LINKS, DHLink
    from puma_impedance_env.integration import CONTACT_PHASE
    from puma_impedance_env.vector_env import PumaImpedanceVectorEnv

    last = PUMA560_LINKS[-1]
    links = PUMA560_LINKS[:-1] + (DHLink(0.06, 0.01, 0.0, last.mass, last.com, last.inertia),)
    probe = gym.make("PumaImpedance-v0", links=links, wall_position=0.3)
    probe.reset(seed=0)
    plant = probe.unwrapped.plant
    model = plant.model.copy()
    jx = pin.computeFrameJacobian(model, model.createData(), plant.q.copy(), probe.unwrapped.arm.ee_frame_id,
                                  pin.LOCAL_WORLD_ALIGNED)[0]  # fmt: skip
    motor = MotorParameters()
    inverse_armature = motor.r**2 / motor.Jm
    terms = jx**2 * inverse_armature
    S = float(np.sum(terms))
    checked = 0
    for joint in range(6):
        share = terms[joint] / S
        if share < 1e-9:  # (a joint that does not move the tip along x here)
            continue
        need = 8.0 * (1.0 + 1.0 / np.sqrt(1.0 - share))  # the rule's need, dt sqrt(k S) / CONTACT_PHASE: above 16,
        stiffness = (need * CONTACT_PHASE / DT) ** 2 / S  # and below it with S less this joint's term
        assert DT * np.sqrt(stiffness * (S - terms[joint])) / CONTACT_PHASE < 16 < need
        kwargs = dict(links=links, wall_position=0.3, wall_stiffness=stiffness)
        env = gym.make("PumaImpedance-v0", **kwargs)
        env.reset(seed=0)
        assert env.unwrapped.plant.penetration > 0 and env.unwrapped.plant.contact_substeps() == 32, joint
        vector = PumaImpedanceVectorEnv(2, **kwargs)
        vector.reset(seed=0)
        assert vector.plant.substep_counts().tolist() == [32, 32], joint
        checked += 1
    assert checked == 6  # (the tool offset puts every joint's motion on x)


def test_reference_solver_stops_on_a_diverging_model(recorded_voltages):
    """A wrong model (back-EMF feeding the current instead of braking it) ends the reference with an error."""
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(), DT)
    right = plant.derivative

    def wrong(y, u):
        dy = right(y, u)
        motor = plant.parameters.motor  # (3): L Ia' = u - R Ia - Kb r^-1 q'; here + Kb r^-1 q'
        dy[12:] += 2.0 * motor.Kb / motor.r * y[6:12] / motor.L
        return dy

    plant.derivative = wrong
    y0 = np.concatenate([PAPER_INITIAL_JOINT_POSITIONS, np.zeros(12)])
    with pytest.raises(RuntimeError, match="diverges"):
        reference_trajectory(plant, y0, recorded_voltages, DT, rtol=1e-10, atol=1e-12)
