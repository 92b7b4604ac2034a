"""Integration accuracy against a tight reference solver, and the fused step against its plain formula."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from puma_impedance_env.arm import PAPER_INITIAL_JOINT_POSITIONS, PumaArm
from puma_impedance_env.integration import circuit_coefficients
from puma_impedance_env.reference_solver import reference_trajectory, replay, tip_positions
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


def test_circuit_coefficients_are_the_integrals_of_their_definition_on_both_branches():
    """``c1 = int_0^h exp(-a (h - s)) ds``, ``g = int_0^h exp(-a (h - s)) s ds`` (the response at ``h`` to a unit
    ramp) and ``psi h = int_0^h (ramp response at t) dt``, by quadrature, on the closed forms and the series
    (``a h < 1e-3``: the wrist circuits at many sub-steps)."""
    from scipy.integrate import quad

    h = 1e-3
    R = np.array([0.9, 0.05, 2.0, 4e-3])
    L = np.array([2e-3, 2e-3, 2.5, 10.0])  # a h = 0.45, 0.025 (closed forms); 8e-4, 4e-7 (series)
    c = circuit_coefficients(R, L, h)
    for i, a in enumerate(R / L):

        def ramp_response(t: float, a: float = a) -> float:
            return quad(lambda s: np.exp(-a * (t - s)) * s, 0.0, t, epsabs=0.0, epsrel=1e-13)[0]

        c1 = quad(lambda s: np.exp(-a * (h - s)), 0.0, h, epsabs=0.0, epsrel=1e-13)[0]
        g = ramp_response(h)
        psi_h = quad(ramp_response, 0.0, h, epsabs=0.0, epsrel=1e-13)[0]
        # (the closed form of psi loses digits to cancellation as a h falls towards the switch, about 1e-9 there)
        rtol = 1e-12 if a * h < 1e-3 else 1e-9
        got = [c["E"][i], c["c1"][i], c["g"][i], c["psi_h"][i], c["alpha"][i], c["beta"][i], c["psi"][i]]
        np.testing.assert_allclose(got, [np.exp(-a * h), c1, g, psi_h, c1 / h, g / h, psi_h / h], rtol=rtol)


def test_integrator_follows_dop853_with_distinct_torque_and_back_emf_constants(recorded_voltages):
    """``Km != Kb``: the scheme's torque gain is ``Km / r`` and its back-EMF gain ``Kb / r`` (the defaults have them equal)."""
    nominal = PlantParameters().motor
    motor = nominal.replace(Km=1.5 * nominal.Km, Kb=0.7 * nominal.Kb)
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(motor=motor), DT)
    y0 = np.concatenate([PAPER_INITIAL_JOINT_POSITIONS, np.zeros(12)])
    voltages = 0.5 * recorded_voltages[:250]  # (free motion)
    ref = reference_trajectory(plant, y0, voltages, DT, rtol=1e-10, atol=1e-12)
    fast = replay(plant, PAPER_INITIAL_JOINT_POSITIONS, voltages)
    path = tip_positions(plant, ref)
    assert np.linalg.norm(path[-1] - path[0]) > 0.05  # m: the arm moves
    assert np.linalg.norm(tip_positions(plant, fast) - path, axis=1).max() < 1e-5
    assert np.abs(fast[:, 12:] - ref[:, 12:]).max() < 0.05 * np.abs(ref[:, 12:]).max()


def test_contact_substeps_start_within_the_margin_or_two_periods_of_travel():
    """The rule's ``near``: ``x - x_e + CONTACT_MARGIN + 2 dt max(x', 0) >= 0``, in the single and the batched plant.

    The wall stiffness makes the need 5 sub-steps (``S`` from Pinocchio's frame Jacobian and ``A_j = Jm / r^2``),
    so 8 at the wall; the tip is put just inside or outside the margin, at rest, approaching or leaving at 1 m/s.
    """
    from puma_impedance_env.batched import BatchedPlant
    from puma_impedance_env.contact import WallParameters
    from puma_impedance_env.integration import CONTACT_MARGIN, CONTACT_PHASE

    arm = PumaArm()
    q = np.array(PAPER_INITIAL_JOINT_POSITIONS)
    data = arm.model.createData()
    jx = pin.computeFrameJacobian(arm.model, data, q, arm.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)[0]
    x0 = data.oMf[arm.ee_frame_id].translation[0]
    motor = PlantParameters().motor
    S = float(np.sum(jx**2 * motor.r**2 / motor.Jm))
    stiffness = (5.0 * CONTACT_PHASE / DT) ** 2 / S
    cases = [  # (tip speed along x (m/s), penetration x - x_e (m), sub-steps)
        (0.0, -0.5 * CONTACT_MARGIN, 8), (0.0, -2.0 * CONTACT_MARGIN, 1),
        (1.0, -CONTACT_MARGIN - 1.5 * DT, 8), (1.0, -CONTACT_MARGIN - 2.5 * DT, 1),
        (-1.0, -0.5 * CONTACT_MARGIN, 8), (-1.0, -2.0 * CONTACT_MARGIN, 1),
    ]  # fmt: skip
    for speed, penetration, expected in cases:
        dq = jx * speed / (jx @ jx)
        parameters = PlantParameters(wall=WallParameters(position=x0 - penetration, stiffness=stiffness))
        single = ElectromechanicalPlant(arm, parameters, DT)
        single.reset(q, dq)
        assert abs(single.penetration - penetration) < 1e-12
        assert single.contact_substeps() == expected, (speed, penetration)
        batched = BatchedPlant(arm, parameters, DT, 1, 2)
        batched.state[0] = q
        batched.state[1] = dq
        batched.update_contact(batched.q, batched.dq)
        counts = batched.substep_counts()  # (None: every env the base count)
        assert ([1, 1] if counts is None else counts.tolist()) == [expected] * 2, (speed, penetration)


def test_contact_substeps_at_a_need_of_exactly_a_power_of_two():
    """``n`` is the smallest power of two with ``(dt / n) sqrt(k_e S) / CONTACT_PHASE <= 1``: a need of exactly ``2^k``
    takes ``2^k`` sub-steps, a need just above it ``2^(k+1)`` (at most ``MAX_CONTACT_SUBSTEPS``)."""
    from puma_impedance_env.integration import CONTACT_PHASE, MAX_CONTACT_SUBSTEPS, contact_substeps, contact_substeps_batch

    dt, S = 2.0**-10, 0.25
    checked = 0
    for k in range(1, 11):
        stiffness = (2.0**k * CONTACT_PHASE / dt) ** 2 / S
        for _ in range(50):  # (the stiffness nearest to it whose need is 2^k in floating point)
            need = dt * (np.sqrt(stiffness * S) / CONTACT_PHASE)
            if need == 2.0**k:
                break
            stiffness = np.nextafter(stiffness, np.inf if need < 2.0**k else -np.inf)
        else:
            continue
        assert contact_substeps(1, 0.0, 0.0, S, float(stiffness), 0.0, dt) == 2**k
        batch = contact_substeps_batch(1, np.zeros(1), np.zeros(1), np.full(1, S), np.full(1, stiffness), np.zeros(1), dt)
        assert batch.tolist() == [2**k]
        above = stiffness * (1.0 + 1e-12)
        assert dt * np.sqrt(above * S) / CONTACT_PHASE > 2.0**k
        assert contact_substeps(1, 0.0, 0.0, S, float(above), 0.0, dt) == min(2 ** (k + 1), MAX_CONTACT_SUBSTEPS)
        checked += 1
    assert checked >= 8, checked
