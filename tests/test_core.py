"""Each law written once: the scalar and batched kernels agree, and both agree with an independent form.

Pose and rate (finite differences of Pinocchio's placement), the angle wrap (IEEE
remainder), the reward (closed forms), the termination codes (every branch), the wall
force (the piecewise law), the batched kinematics (Pinocchio), the noise stream (step by
step draws from a twin generator) and the desired table (the trajectory at ``k dt``).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from puma_impedance_env.arm import PumaArm
from puma_impedance_env.contact import WallParameters, wall_force, wall_force_batch
from puma_impedance_env.core import (
    RewardWeights,
    TERMINATION_NONE,
    TERMINATION_NONFINITE,
    TERMINATION_PENETRATION,
    TERMINATION_SPEED,
    check_action,
    reward_terms,
    reward_terms_batch,
    termination_code,
    termination_codes,
)
from puma_impedance_env.kinematics import (
    BatchedKinematics,
    pose_and_rate,
    pose_and_rate_batch,
    rotation_from_rpy,
    rpy_from_rotation,
    rpy_rate_inverse,
    rpy_rate_matrix,
    rpy_rate_matrix_batch,
    wrap_angle,
    wrap_angles,
)
from puma_impedance_env.randomization import NoiseStreams, SensorNoise
from puma_impedance_env.task import CircleTrajectory, DesiredTable


@pytest.fixture(scope="module")
def arm() -> PumaArm:
    return PumaArm()


def _states(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = np.asarray([2.3358, 1.5480, 0.1431, -1.6952, 0.7725, -0.6125]) + rng.uniform(-0.6, 0.6, (n, 6))
    return q, rng.uniform(-2, 2, (n, 6))


def test_angle_wrap_scalar_batch_and_ieee_remainder() -> None:
    x = np.concatenate(
        [np.random.default_rng(0).uniform(-40, 40, 3000), np.arange(-9, 10) * math.pi, [0.0, -0.0, 1e-300, 3.1, -3.1]]
    )
    batch = wrap_angles(x)
    scalar = np.array([wrap_angle(v) for v in x])
    np.testing.assert_array_equal(batch.view(np.int64), scalar.view(np.int64))  # bit for bit, signs of zero included
    for v, w in zip(x, batch):  # the IEEE remainder (exact); below 4 pi the subtraction is exact too (Sterbenz)
        r = math.remainder(v, 2 * math.pi)
        if abs(v) < 4 * math.pi and abs(r) != math.pi:
            assert w == r, v
        assert abs(w) <= math.pi and abs(w - r) <= 1e-14 * max(1.0, abs(v))
    assert math.isnan(wrap_angle(math.nan)) and wrap_angle(math.inf) == math.inf


def test_pose_and_rate_kernels_agree_and_are_the_derivative_of_the_pose(arm: PumaArm) -> None:
    q, dq = _states(40)
    model, data = arm.model, arm.model.createData()
    rows, parts = [], {k: [] for k in ("p", "r00", "r10", "r20", "r21", "r22", "twist")}
    for qi, vi in zip(q, dq):
        pin.computeJointJacobians(model, data, qi)
        pin.updateFramePlacements(model, data)
        m = data.oMf[arm.ee_frame_id]
        J = pin.getFrameJacobian(model, data, arm.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)
        twist = J @ vi
        rows.append(pose_and_rate(m.translation.tolist(), m.rotation.tolist(), twist.tolist()))
        R = m.rotation
        for key, value in (("p", m.translation), ("r00", R[0, 0]), ("r10", R[1, 0]), ("r20", R[2, 0]),
                           ("r21", R[2, 1]), ("r22", R[2, 2]), ("twist", twist)):  # fmt: skip
            parts[key].append(np.copy(value))
        # independent: the pose from rpy_from_rotation, the rate by central differences of the pose along q'
        h = 1e-6
        plus, minus = arm.pose(qi + h * vi), arm.pose(qi - h * vi)
        np.testing.assert_allclose(rows[-1][:6], arm.pose(qi), rtol=0, atol=1e-15)
        np.testing.assert_allclose(rows[-1][6:], (plus - minus) / (2 * h), rtol=1e-6, atol=1e-7)
    p = {k: np.array(v) for k, v in parts.items()}
    out = pose_and_rate_batch(p["p"], p["r00"], p["r10"], p["r20"], p["r21"], p["r22"], p["twist"], np.zeros((40, 12)))
    np.testing.assert_allclose(out, np.array(rows), rtol=1e-14, atol=1e-15)


def test_rate_maps_are_inverses_and_match_the_rotation_derivative() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        rpy = rng.uniform(-1.2, 1.2, 3)
        E, Einv = rpy_rate_matrix(rpy), rpy_rate_inverse(rpy)
        np.testing.assert_allclose(E @ Einv, np.eye(3), atol=1e-12)
        rate = rng.normal(size=3)
        h = 1e-6
        dR = (rotation_from_rpy(rpy + h * rate) - rotation_from_rpy(rpy - h * rate)) / (2 * h)
        W = dR @ rotation_from_rpy(rpy).T  # the skew matrix of omega
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(E @ rate, omega, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(rpy_from_rotation(rotation_from_rpy(rpy)), rpy, atol=1e-12)


def test_rate_map_scalar_and_batched_kernels_agree() -> None:
    rpy = np.random.default_rng(4).uniform(-3, 3, (25, 3))
    batch = rpy_rate_matrix_batch(rpy, np.full((25, 3, 3), np.nan))
    for k in range(25):
        np.testing.assert_allclose(batch[k], rpy_rate_matrix(rpy[k]), rtol=0, atol=1e-15)


def test_batched_kinematics_match_pinocchio(arm: PumaArm) -> None:
    q, dq = _states(30, seed=2)
    model = arm.model
    kin = BatchedKinematics(model, model.frames[arm.ee_frame_id].placement, 30)
    kin.forward(q)
    J = kin.jacobian(np.zeros((30, 6, 6)))
    jx = kin.jacobian_x(np.zeros((6, 30)))
    twist = kin.twist(dq, np.zeros((30, 6)))
    data = model.createData()
    for i in range(30):
        pin.computeJointJacobians(model, data, q[i])
        pin.updateFramePlacements(model, data)
        Jp = pin.getFrameJacobian(model, data, arm.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(kin.tip_position[i], data.oMf[arm.ee_frame_id].translation, atol=1e-15)
        np.testing.assert_allclose(kin.tip_rotation()[i], data.oMf[arm.ee_frame_id].rotation, atol=1e-15)
        np.testing.assert_allclose(J[i], Jp, atol=1e-15)
        np.testing.assert_allclose(jx[:, i], Jp[0], atol=1e-15)
        np.testing.assert_allclose(twist[i], Jp @ dq[i], atol=1e-14)


@pytest.mark.parametrize("rate_weight", [0.0, 2.0])
def test_reward_kernels_agree_with_the_closed_form(rate_weight: float) -> None:
    rng = np.random.default_rng(3)
    error = rng.normal(0, 0.02, (50, 6))
    error[:5, 3:] += 2 * math.pi  # wrapped angles
    u = rng.uniform(-60, 60, (50, 6))
    previous = rng.uniform(-60, 60, (50, 6))
    weights = RewardWeights(position=100.0, orientation=10.0, voltage=0.1, voltage_rate=rate_weight)
    batch = np.array(reward_terms_batch(error, u, previous, weights, 60.0)).T
    for k in range(50):
        scalar = reward_terms(error[k].tolist(), u[k], previous[k], weights, 60.0)
        np.testing.assert_allclose(batch[k], scalar, rtol=1e-14, atol=1e-15)
        angles = np.array([math.remainder(v, 2 * math.pi) for v in error[k, 3:]])
        expected = (
            -100 * np.linalg.norm(error[k, :3]),
            -10 * np.linalg.norm(angles),
            -0.1 * np.mean((u[k] / 60.0) ** 2),
            -rate_weight * np.mean(np.abs(u[k] - previous[k])) / 60.0,
        )
        np.testing.assert_allclose(scalar[:4], expected, rtol=1e-12)
        assert scalar[4] == pytest.approx(np.linalg.norm(error[k, :3]), rel=1e-14)


def test_voltage_rate_term_in_the_env_is_the_change_of_the_applied_voltage() -> None:
    import gymnasium as gym

    env = gym.make("PumaImpedance-v0", reward_weights={"voltage_rate": 3.0})
    plain = gym.make("PumaImpedance-v0")
    env.reset(seed=0)
    plain.reset(seed=0)
    previous = np.zeros(6)
    for a in np.random.default_rng(0).uniform(-80, 80, (30, 6)):
        _, reward, *_, info = env.step(a)
        _, reward_plain, *_, info_plain = plain.step(a)
        u = np.clip(a, -60, 60)
        assert info["reward_voltage_rate"] == pytest.approx(-3.0 * np.mean(np.abs(u - previous)) / 60.0, rel=1e-12)
        assert reward == pytest.approx(reward_plain + info["reward_voltage_rate"], rel=1e-12)
        assert info_plain["reward_voltage_rate"] == 0.0
        previous = u


def test_termination_kernels_agree_on_every_branch() -> None:
    finite = np.array([True, True, True, False, True, False])
    penetration = np.array([0.0, 0.2, 0.0, 0.0, 0.2, 0.3])
    speed2 = np.array([1.0, 1.0, 3000.0, 1.0, 3000.0, 3000.0])
    codes = termination_codes(finite, penetration, speed2, 0.1, 2500.0)
    expected = [TERMINATION_NONE, TERMINATION_PENETRATION, TERMINATION_SPEED, TERMINATION_NONFINITE,
                TERMINATION_PENETRATION, TERMINATION_NONFINITE]  # fmt: skip
    assert codes.tolist() == expected
    assert [termination_code(bool(f), float(p), float(s), 0.1, 2500.0) for f, p, s in zip(finite, penetration, speed2)] == expected
    # the bounds themselves are allowed ("beyond" them terminates)
    assert termination_code(True, 0.1, 2500.0, 0.1, 2500.0) == TERMINATION_NONE
    assert termination_codes(np.array([True]), np.array([0.1]), np.array([2500.0]), 0.1, 2500.0).tolist() == [TERMINATION_NONE]


def test_wall_force_kernels_and_the_piecewise_law() -> None:
    rng = np.random.default_rng(4)
    pen = rng.uniform(-0.01, 0.01, 200)
    speed = rng.uniform(-1, 1, 200)
    k = rng.uniform(1e3, 1e5, 200)
    c = np.where(rng.random(200) < 0.5, 0.0, rng.uniform(0, 500, 200))
    batch = wall_force_batch(pen, speed, k, c, np.zeros(200))
    scalar = [wall_force(*args) for args in zip(pen, speed, k, c)]
    np.testing.assert_array_equal(batch, scalar)
    law = np.where(pen >= 0, np.maximum(k * pen + c * speed, 0.0), 0.0)  # f = max(k d + c d', 0) in contact
    np.testing.assert_allclose(batch, law, rtol=1e-15)
    assert (batch[c > 0] == 0).any() and (batch > 0).any()  # damping can lift off, never pull
    assert WallParameters(0.5, 1000.0, 0.0).force(0.51) == pytest.approx(10.0)


def test_noise_stream_is_the_step_by_step_draws_with_rewinds() -> None:
    noise = SensorNoise(current_std=0.02, force_std=1.0)
    stream = NoiseStreams(noise, 1, block=7)
    rng, twin = np.random.default_rng(5), np.random.default_rng(5)
    current, force = np.zeros(6), np.zeros(6)
    for episode in range(3):
        stream.rewind(0, rng)
        assert rng.uniform() == twin.uniform()  # a reset's own draw (the randomization) sees the same stream
        stream.begin(0, rng)
        for _ in range(11 + episode):  # crosses block boundaries
            current[:] = 0.0
            force[:] = 0.0
            stream.add_one(current, force)
            np.testing.assert_array_equal(current, twin.normal(0.0, 0.02, 6))
            np.testing.assert_array_equal(force, twin.normal(0.0, 1.0, 6))


def test_desired_table_rows_are_the_trajectory_at_the_control_instants() -> None:
    traj = CircleTrajectory()
    table = DesiredTable(traj, 1e-3, block=50)
    for step in (0, 1, 49, 50, 51, 130, 7, 4000):
        row = table.row(step)
        expected = traj.evaluate(step * 1e-3)
        np.testing.assert_allclose(row.reshape(3, 6), expected, rtol=1e-15, atol=1e-15)
    steps = np.array([3, 900, 0, 77])
    out = table.take(steps, np.zeros((4, 18)))
    for i, s in enumerate(steps):
        np.testing.assert_array_equal(out[i], DesiredTable(traj, 1e-3).row(int(s)))


@pytest.mark.parametrize(
    "action, message",
    [(np.array([1 + 2j] * 6), "real numbers"), (np.array(["1"] * 6), "real numbers"), (None, "real numbers"),
     (np.array(["2020-01-01"] * 6, dtype="datetime64[D]"), "real numbers"), (np.zeros(5), "shape"),
     (np.array([0, 0, np.nan, 0, 0, 0]), "finite")],  # fmt: skip
)
def test_actions_are_real_numbers_of_the_right_shape(action, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        check_action(action, (6,))
    np.testing.assert_array_equal(check_action(np.array([True, 0, 1, 2, 3, 4]), (6,)), [1, 0, 1, 2, 3, 4])


def test_contact_substeps_kernels_agree_and_give_the_smallest_power_of_two() -> None:
    from puma_impedance_env.integration import (
        CONTACT_DAMPING,
        CONTACT_MARGIN,
        CONTACT_PHASE,
        contact_substeps,
        contact_substeps_batch,
    )

    rng = np.random.default_rng(6)
    n = 400
    pen = rng.uniform(-0.02, 0.01, n)
    speed = rng.uniform(-2, 2, n)
    inverse_mass = rng.uniform(0.02, 0.2, n)
    k = 10.0 ** rng.uniform(3, 8, n)
    c = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0, 500, n))
    dt = 1e-3
    for base in (1, 3):
        batch = contact_substeps_batch(base, pen, speed, inverse_mass, k, c, dt)
        scalar = [contact_substeps(base, *map(float, args), dt) for args in zip(pen, speed, inverse_mass, k, c)]
        assert batch.tolist() == scalar
        for counts, p, v, S, ki, ci in zip(batch, pen, speed, inverse_mass, k, c):
            near = p + CONTACT_MARGIN + 2 * dt * max(v, 0.0) >= 0
            load = dt * (math.sqrt(ki * S) / CONTACT_PHASE + ci * S / CONTACT_DAMPING)  # sub-steps needed
            if not near or load <= base:
                assert counts == base
            else:  # the smallest power of two that meets the bound
                assert counts >= load and counts & (counts - 1) == 0 and (counts // 2 < load or counts // 2 < base)
        assert (batch > base).any() and (batch == base).any()
