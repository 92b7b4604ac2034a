"""Physics-core checks that close gaps found by mutation testing (motors, plant, integrator, batched plant, kernels).

Each test holds the code against an independent reference: Pinocchio's own algorithms called here, finite
differences, the documented sub-step rule evaluated from Pinocchio's Jacobian, or a single plant / env against the
batched one.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pinocchio as pin

from puma_impedance_env import ENV_ID, OBS_INDEX
from puma_impedance_env.arm import PAPER_INITIAL_JOINT_POSITIONS, PUMA560_LINKS, DHLink, PumaArm
from puma_impedance_env.batched import BatchedPlant
from puma_impedance_env.contact import WallParameters
from puma_impedance_env.integration import (
    CONTACT_MARGIN,
    CONTACT_PHASE,
    MAX_CONTACT_SUBSTEPS,
    contact_substeps,
    contact_substeps_batch,
)
from puma_impedance_env.motors import GEAR_RATIOS_PUMA560, MotorParameters
from puma_impedance_env.plant import ElectromechanicalPlant, PlantParameters

DT = 1e-3
Q0 = np.array(PAPER_INITIAL_JOINT_POSITIONS)


def _tip_x_and_jx(model: pin.Model, frame: int, q: np.ndarray) -> tuple[float, np.ndarray]:
    data = model.createData()
    jx = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)[0].copy()
    pin.framesForwardKinematics(model, data, q)
    return float(data.oMf[frame].translation[0]), jx


def _expected_count(jx: np.ndarray, jm: np.ndarray, stiffness: float) -> int:
    """The documented rule at the wall (no damping): the smallest power of two n >= dt sqrt(k S) / CONTACT_PHASE,
    ``S = sum_j J_xj^2 / A_j`` with the rotor inertia ``A_j = Jm_j G_j^2`` (G = 1 / r, the toolbox's gear ratios)."""
    S = float(np.sum(jx**2 / (jm * np.asarray(GEAR_RATIOS_PUMA560) ** 2)))
    need = DT * math.sqrt(stiffness * S) / CONTACT_PHASE
    n = 1
    while n < need and n < MAX_CONTACT_SUBSTEPS:
        n *= 2
    return n


def _stiffness_for_need(jx: np.ndarray, jm: np.ndarray, need: float) -> float:
    S = float(np.sum(jx**2 / (jm * np.asarray(GEAR_RATIOS_PUMA560) ** 2)))
    return (need * CONTACT_PHASE / DT) ** 2 / S


def test_single_plant_contact_substeps_weigh_each_joint_by_its_own_rotor_inertia() -> None:
    """At the wall, the single plant's count is the rule's with ``S`` from Pinocchio's Jacobian and each joint's own
    ``Jm / r^2``; needs a hair below and above every power of two tell any wrong weight apart."""
    arm = PumaArm()
    x0, jx = _tip_x_and_jx(arm.model, arm.ee_frame_id, Q0)
    jm = MotorParameters().Jm
    checked = 0
    for k in range(0, 9):
        for factor in (1.0 - 1e-6, 1.0 + 1e-6):
            stiffness = _stiffness_for_need(jx, jm, 2.0**k * factor)
            if stiffness > 1e8:
                continue
            plant = ElectromechanicalPlant(arm, PlantParameters(wall=WallParameters(position=x0, stiffness=stiffness)), DT)
            plant.reset(Q0)
            expected = _expected_count(jx, jm, stiffness)
            assert plant.contact_substeps() == expected, (k, factor)
            plant.step(np.zeros(6))
            assert plant.integrator.last_substeps == expected
            checked += 1
    assert checked >= 12


def test_batched_contact_substeps_use_each_envs_own_rotor_inertia() -> None:
    """A batched env given other rotors (per-env models) takes the count of the rule with ITS rotor inertia."""
    arm = PumaArm()
    x0, jx = _tip_x_and_jx(arm.model, arm.ee_frame_id, Q0)
    nominal = MotorParameters()
    heavy = nominal.replace(Jm=4.0 * nominal.Jm)
    for k in (1, 2, 3):
        stiffness = _stiffness_for_need(jx, heavy.Jm, 2.0**k * (1.0 - 1e-6))
        assert stiffness <= 1e8
        wall = WallParameters(position=x0, stiffness=stiffness)
        plant = BatchedPlant(arm, PlantParameters(wall=wall), DT, 1, 2, per_env_models=True)
        plant.set_parameters(np.array([1]), [PlantParameters(motor=heavy, wall=wall)])
        plant.state[0] = Q0
        plant.state[1:] = 0.0
        plant.update_contact(plant.q, plant.dq)
        counts = plant.substep_counts()
        expected = [_expected_count(jx, nominal.Jm, stiffness), _expected_count(jx, heavy.Jm, stiffness)]
        assert expected[0] != expected[1]
        assert counts is not None and counts.tolist() == expected, k


def test_batch_kernel_counts_the_tip_exactly_at_the_margin_as_near() -> None:
    """``x - x_e + CONTACT_MARGIN + 2 dt max(x', 0) >= 0`` is near (inclusive), in the scalar and the batch kernels."""
    stiffness = (8.0 * CONTACT_PHASE / DT) ** 2 / 0.1 * 0.99
    pen = -CONTACT_MARGIN
    assert pen + CONTACT_MARGIN == 0.0
    scalar = contact_substeps(1, pen, 0.0, 0.1, stiffness, 0.0, DT)
    batch = contact_substeps_batch(1, np.array([pen]), np.zeros(1), np.array([0.1]), np.array([stiffness]), np.zeros(1), DT)
    assert scalar == 8
    assert batch.tolist() == [8]


def test_a_reset_after_a_diverged_period_steps_as_a_fresh_plant() -> None:
    """A NaN left in the integrator's work vector by a diverged period must not reach the period after a reset."""
    arm = PumaArm()
    u = np.array([3.0, -2.0, 1.0, 0.5, -0.5, 0.2])
    fresh = ElectromechanicalPlant(arm, PlantParameters(), DT)
    fresh.reset(Q0)
    fresh.step(u)
    plant = ElectromechanicalPlant(arm, PlantParameters(), DT)
    plant.reset(Q0)
    plant.state[6] = np.nan
    with np.errstate(all="ignore"):
        plant.step(u)
    assert not np.isfinite(plant.state).all()
    plant.reset(Q0)
    plant.step(u)
    assert np.isfinite(plant.state).all()
    np.testing.assert_array_equal(plant.state, fresh.state)


def test_potential_energy_gradient_is_pinocchios_gravity_torque() -> None:
    """d/dq of the arm's and the plant's potential energy is ``g(q)`` = RNEA at zero speed and acceleration."""
    arm = PumaArm()
    plant = ElectromechanicalPlant(arm, PlantParameters(), DT)
    data = arm.model.createData()
    rng = np.random.default_rng(3)
    eps = 1e-6
    for _ in range(3):
        q = Q0 + rng.uniform(-0.5, 0.5, 6)
        g = pin.rnea(arm.model, data, q, np.zeros(6), np.zeros(6))
        assert np.abs(g).max() > 1.0
        for energy in (arm.potential_energy, plant.potential_energy):
            grad = np.array([(energy(q + eps * e) - energy(q - eps * e)) / (2 * eps) for e in np.eye(6)])
            np.testing.assert_allclose(grad, g, rtol=1e-6, atol=1e-6)


def _long_arm() -> PumaArm:
    """A PUMA with 1.5 m upper arm and forearm: the tip moves far more than the sum of the joint turns."""
    links = list(PUMA560_LINKS)
    links[1] = DHLink(0.0, 1.5, 0.0, links[1].mass, links[1].com, links[1].inertia)
    links[3] = DHLink(1.5, 0.0, math.pi / 2, links[3].mass, links[3].com, links[3].inertia)
    return PumaArm(links=tuple(links))


def test_batched_predicted_contact_of_a_long_arm_matches_the_single_plant() -> None:
    """A tip that reaches the wall within the period (from outside it) must get the predicted state's wall force
    in the batched plant as in the single one, however long the links (the contact-free bound's reach)."""
    arm = _long_arm()
    q = np.array([0.0, 1.5, -1.5, 0.0, 0.3, 0.0])  # upper arm and forearm stretched along z: |dx/dq2| = 3 m
    x0, jx = _tip_x_and_jx(arm.model, arm.ee_frame_id, q)
    j = int(np.argmax(np.abs(jx)))
    assert abs(jx[j]) > 2.0
    speed = 1.0  # m/s along +x, by joint j alone
    dq = np.zeros(6)
    dq[j] = speed / jx[j]
    touched = 0
    for gap_fraction in (0.5, 0.7, 0.85):
        wall = WallParameters(position=x0 + gap_fraction * speed * DT, stiffness=5000.0)
        parameters = PlantParameters(wall=wall)
        single = ElectromechanicalPlant(arm, parameters, DT, contact_aware=False)
        single.reset(q, dq)
        assert single.force == 0.0
        batched = BatchedPlant(arm, parameters, DT, 1, 1, contact_aware=False)
        batched.state[0, 0] = q
        batched.state[1, 0] = dq
        batched.state[2] = 0.0
        batched.update_contact(batched.q, batched.dq)
        u = np.zeros(6)
        single.step(u)
        batched.step(u[None])
        touched += single.integrator.impulse > 0
        np.testing.assert_allclose(batched.state.transpose(1, 0, 2).reshape(18), single.state, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(batched.integrator.impulse[0], single.integrator.impulse, rtol=1e-12, atol=1e-15)
    assert touched == 3


def _in_contact(env, n_max: int = 400):
    obs = None
    for _ in range(n_max):
        obs, *_ = env.step(np.array([0.0, 8.0, 0.0, 0.0, 0.0, 0.0]))
        if obs[OBS_INDEX["f_ext"]][0] > 0.5:
            return obs
    raise AssertionError("no contact")


def test_a_diverging_step_in_contact_keeps_the_last_state_its_force_and_names_the_state() -> None:
    """A period that diverges (NaN in the plant) while the tip presses on the wall: the episode terminates as a
    non-finite STATE, the observation is the last finite one, and ``f_ext_mean`` is the wall force at the kept state
    (finite, the observed one); a sub-env of the vector env reports the same as the single env."""
    kwargs = dict(wall_position=0.42, max_penetration=1.0)
    single = gym.make(ENV_ID, **kwargs)
    single.reset(seed=0)
    obs = _in_contact(single)
    sim = single.unwrapped.simulator
    original = sim.plant.integrator.step

    def diverge(u):
        sim.plant.state[6] = np.nan
        original(u)

    sim.plant.integrator.step = diverge
    with np.errstate(all="ignore"):
        obs2, _, terminated, _, info = single.step(np.zeros(6))
    assert terminated
    assert info["termination_reason"].startswith("non-finite state")
    np.testing.assert_array_equal(obs2, obs)
    force = float(obs[OBS_INDEX["f_ext"]][0])
    assert np.isfinite(info["f_ext_mean"]) and abs(info["f_ext_mean"] - force) <= 1e-6 * force

    vec = gym.make_vec(ENV_ID, 2, vectorization_mode="vector_entry_point", **kwargs)
    vec.reset(seed=0)
    for _ in range(400):
        vobs, *_ = vec.step(np.tile(np.array([0.0, 8.0, 0.0, 0.0, 0.0, 0.0]), (2, 1)))
        if vobs[1, OBS_INDEX["f_ext"]][0] > 0.5:
            break
    plant = vec.unwrapped.simulator.plant
    voriginal = plant.integrator.step

    def diverge_one(u):
        plant.state[1, 1, 0] = np.nan
        voriginal(u)

    plant.integrator.step = diverge_one
    with np.errstate(all="ignore"):
        vobs2, _, vterm, _, vinfo = vec.step(np.zeros((2, 6)))
    assert vterm.tolist() == [False, True]
    assert str(vinfo["termination_reason"][1]).startswith("non-finite state")
    np.testing.assert_array_equal(vobs2[1], vobs[1])
    vforce = float(vobs[1, OBS_INDEX["f_ext"]][0])
    assert np.isfinite(vinfo["f_ext_mean"]).all()
    assert abs(vinfo["f_ext_mean"][1] - vforce) <= 1e-6 * vforce
    assert np.isfinite(vobs2[0]).all() and np.isfinite(plant.penetration).all() and np.isfinite(plant.force).all()
