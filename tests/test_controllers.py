"""The paper's controllers as policies: acceptance numbers, building blocks against closed forms, API."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import gymnasium as gym

from controllers import FourierSeriesImpedanceController, VoltageImpedanceController, make_controller
from controllers.common import SecondOrderReference, TaskSpaceKinematics, lyapunov_solution
from controllers.fourier import FourierSeriesEstimator, PeriodLayout
from controllers.registry import CONTROLLERS
from puma_impedance_env import OBS_INDEX
from puma_impedance_env.arm import PumaArm
from puma_impedance_env.evaluation import episode_metrics, run_episode

#: the keys of a controller state that are not per-row arrays
_META = ("controller", "parameters", "batch")


@pytest.fixture(scope="module")
def fs_metrics():
    env = gym.make("PumaImpedance-v0")
    return episode_metrics(run_episode(env, FourierSeriesImpedanceController(env), seed=0))


@pytest.fixture(scope="module")
def voltage_metrics():
    env = gym.make("PumaImpedance-v0")
    return episode_metrics(run_episode(env, VoltageImpedanceController(env), seed=0))


def test_fs_controller_meets_the_papers_numbers(fs_metrics):
    m = fs_metrics
    assert m["steps"] == 4000 and m["termination_reason"] == ""
    assert 0.26 <= m["first_contact_time"] <= 0.31
    assert 50.0 <= m["peak_force"] <= 70.0  # paper ~60 N, impedance equilibrium 57.7 N
    assert m["rms_error_reference"] <= 2.5e-3
    assert max(m["saturation_percent"]) == 0.0
    assert max(m["max_voltage"]) < 60.0
    # smooth: sub-0.1 V changes per period, slow dominant frequencies
    assert m["mean_voltage_step"] < 0.2
    assert max(m["dominant_frequency"]) < 5.0


def test_voltage_controller_chatters_and_saturates_but_stays_bounded(voltage_metrics):
    m = voltage_metrics
    assert m["termination_reason"] == ""
    assert min(m["saturation_percent"]) > 5.0  # every motor hits the rails
    assert np.mean(m["saturation_percent"]) > 15.0
    assert m["mean_voltage_step"] > 2.0  # V per period: rail-to-rail swings
    assert max(m["dominant_frequency"]) > 10.0
    assert m["max_error_desired"] < 0.1  # bounded: within 10 cm


def test_removing_the_corrective_term_degrades_tracking(fs_metrics):
    env = gym.make("PumaImpedance-v0")
    m = episode_metrics(run_episode(env, FourierSeriesImpedanceController(env, corrective=False), seed=0))
    assert m["rms_error_reference"] > fs_metrics["rms_error_reference"]


def test_transpose_mapping_tracks_much_worse(fs_metrics):
    env = gym.make("PumaImpedance-v0")
    m = episode_metrics(run_episode(env, FourierSeriesImpedanceController(env, mapping="transpose"), seed=0))
    assert m["max_error_target"] > 0.02 > fs_metrics["max_error_target"]


def test_lyapunov_solution_satisfies_eq_34():
    for kp, kd, Q in ((8000.0, 80.0, None), (100.0, 5.0, np.array([[2.0, 0.3], [0.3, 1.0]]))):
        P = lyapunov_solution(kp, kd, Q)
        A = np.array([[0.0, 1.0], [-kp, -kd]])
        Qm = np.eye(2) if Q is None else Q
        np.testing.assert_allclose(A.T @ P + P @ A, -Qm, atol=1e-9 * np.abs(P).max())
        assert np.all(np.linalg.eigvalsh(P) > 0)
    P = lyapunov_solution(8000.0, 80.0)
    assert P[0, 1] == pytest.approx(1 / (2 * 8000.0), rel=1e-10)  # closed form for Q = I
    assert P[1, 1] == pytest.approx((1 + 2 * P[0, 1]) / (2 * 80.0), rel=1e-10)
    for Q in (-np.eye(2), np.diag([1.0, 0.0]), np.array([[1.0, 0.5], [0.4, 1.0]])):  # (only semidefinite; not symmetric)
        with pytest.raises(ValueError, match="lyapunov_q"):
            lyapunov_solution(1.0, 1.0, Q)


def test_adaptation_law_matches_its_closed_form():
    """Constant h and sigma > 0: W' = (Z s - sigma W)/gamma gives W = Z s / sigma (1 - exp(-sigma t / gamma))."""
    P = lyapunov_solution(8000.0, 80.0)
    gamma, sigma, dt = 1e-2, 0.5, 1e-4
    est = FourierSeriesEstimator(5, np.pi, gamma, sigma, P, dt)
    Z = est.basis(np.array([0.3]))
    h1, h2 = np.full((1, 6), 2e-3), np.full((1, 6), -1e-2)
    s = P[1, 0] * h1[0, 0] + P[1, 1] * h2[0, 0]
    n = 2000
    for _ in range(n):
        est.update(Z, h1, h2)
    t = n * dt
    expected = Z[0] * s / sigma * (1 - np.exp(-sigma * t / gamma))
    np.testing.assert_allclose(est.weights[0, 2], expected, rtol=2e-3)
    # discrete law exactly: geometric sum
    exact = Z[0] * s / sigma * (1 - (1 - dt * sigma / gamma) ** n)
    np.testing.assert_allclose(est.weights[0, 2], exact, rtol=1e-10)
    # the single-row path (the single controller's) is the same law
    one = FourierSeriesEstimator(5, np.pi, gamma, sigma, P, dt)
    Z1 = one.basis_one(0.3)
    for _ in range(n):
        one.adapt_one(Z1, one.increment(h1[0], h2[0]))
    np.testing.assert_allclose(one.weights[0], np.tile(exact, (6, 1)), rtol=1e-10)


def test_fourier_basis():
    est = FourierSeriesEstimator(5, 2.0, 1e-5, 0.0, np.eye(2), 1e-3)
    t = np.array([0.0, 0.4, 1.7])
    Z = est.basis(t)
    np.testing.assert_allclose(Z, np.column_stack([np.ones(3), np.cos(2 * t), np.sin(2 * t), np.cos(4 * t), np.sin(4 * t)]), atol=1e-15)
    np.testing.assert_allclose(est.basis(t[1:2]), Z[1:2], atol=1e-15)
    assert FourierSeriesEstimator(3, 2.0, 1e-5, 0.0, np.eye(2), 1e-3).basis(t).shape == (3, 3)


def test_reference_model_matches_closed_form():
    """xr'' + Kd xr' + Kp xr = Kp w: unit step from rest, and a ramp (exact under first-order hold)."""
    kp, kd, dt = 8000.0, 80.0, 1e-3
    ref = SecondOrderReference(kp, kd, dt)
    ref.resize(1)
    ref.reset(np.zeros((1, 6)))
    n = 200
    positions = []
    for _ in range(n):
        ref.step(np.ones((1, 6)), np.ones((1, 6)))
        positions.append(ref.position[0, 0])
    t = dt * np.arange(1, n + 1)
    wn, zeta = np.sqrt(kp), kd / (2 * np.sqrt(kp))
    wd = wn * np.sqrt(1 - zeta**2)
    step = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    np.testing.assert_allclose(positions, step, atol=1e-12)
    # ramp w = 0.5 t
    ref.reset(np.zeros((1, 6)))
    for k in range(n):
        ref.step(np.full((1, 6), 0.5 * k * dt), np.full((1, 6), 0.5 * (k + 1) * dt))
    sol = solve_ivp(lambda tt, y: [y[1], kp * 0.5 * tt - kd * y[1] - kp * y[0]], (0, n * dt), [0.0, 0.0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ref.position[0, 0], sol.y[0, -1], atol=1e-12)
    np.testing.assert_allclose(ref.velocity[0, 0], sol.y[1, -1], atol=1e-10)


def test_task_space_kinematics_agree_with_the_arm_model():
    kin = TaskSpaceKinematics()
    arm = PumaArm()
    rng = np.random.default_rng(5)
    q = rng.uniform(-2, 2, (4, 6))
    dq = rng.normal(size=(4, 6))
    x, dx = kin.measure(q, dq)
    J = kin.analytical_jacobian()
    v = rng.normal(size=(4, 6))
    for b in range(4):
        np.testing.assert_allclose(x[b], arm.pose(q[b]), atol=1e-12)
        np.testing.assert_allclose(J[b], arm.jacobian(q[b]), atol=1e-12)
        np.testing.assert_allclose(dx[b], arm.jacobian(q[b]) @ dq[b], atol=1e-12)
    np.testing.assert_allclose(np.einsum("bij,bj->bi", J, kin.inverse_map(v)), v, atol=1e-9)
    np.testing.assert_allclose(kin.transpose_map(v), np.einsum("bji,bj->bi", J, v), atol=1e-12)
    kin.measure(q[:1], dq[:1])
    np.testing.assert_allclose(arm.jacobian(q[0]) @ kin.inverse_map(v[:1])[0], v[0], atol=1e-9)
    # the scalar path equals the batched one
    x, dx = kin.measure(q, dq)
    inverse, transpose = kin.inverse_map(v), kin.transpose_map(v)
    for b in range(4):
        row = kin.measure_one(q[b], dq[b])
        np.testing.assert_allclose(row, np.concatenate([x[b], dx[b]]), rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(kin.geometric_one, kin.geometric[b], rtol=0, atol=1e-14)
        np.testing.assert_allclose(kin.inverse_map_one(v[b]), inverse[b], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(kin.transpose_map_one(v[b]), transpose[b], rtol=1e-12, atol=1e-12)


def _actions(controller, env, steps: int, seed: int = 0) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        a, _ = controller.predict(obs)
        out.append(a)
        obs, *_ = env.step(a)
    return np.array(out)


@pytest.mark.parametrize("cls", [FourierSeriesImpedanceController, VoltageImpedanceController])
def test_reset_restores_the_initial_state_exactly(cls):
    env = gym.make("PumaImpedance-v0")
    fresh = _actions(cls(env), env, 400)
    controller = cls(env)
    _actions(controller, env, 250)
    controller.reset()
    np.testing.assert_array_equal(_actions(controller, env, 400), fresh)
    # an episode start (time 0 observed) also restarts the internal states
    _actions(controller, env, 123)
    np.testing.assert_array_equal(_actions(controller, env, 400), fresh)


@pytest.mark.parametrize("name", ["fs", "fs_no_corrective", "fs_transpose", "fs_ff", "voltage"])
def test_batched_commands_equal_single_controllers_to_1e_9(name):
    """The batched path (B = 3) and three scalar paths on the same closed-loop observations, through contact."""
    n, steps = 3, 350
    envs = [gym.make("PumaImpedance-v0", wall_position=0.45 + 0.03 * k, wall_stiffness=5000.0 * (k + 1)) for k in range(n)]
    batched = make_controller(name, envs[0])
    singles = [make_controller(name, e) for e in envs]
    obs = [e.reset(seed=k)[0] for k, e in enumerate(envs)]
    contact = np.zeros(n, dtype=bool)
    for _ in range(steps):
        v_batch = batched.command(np.stack(obs))
        assert v_batch.shape == (n, 6) and v_batch.dtype == np.float64
        for k in range(n):
            v_single = singles[k].command(obs[k])
            np.testing.assert_allclose(v_batch[k], v_single, rtol=0, atol=1e-9)
            obs[k], *_ = envs[k].step(v_single.astype(np.float32))
            contact[k] |= obs[k][31] > 0
    assert contact.all()
    state = batched.get_state()
    for k in range(n):
        for key, value in singles[k].get_state().items():
            if key not in _META:
                np.testing.assert_allclose(state[key][k], value[0], rtol=1e-9, atol=1e-12, err_msg=key)
    # predict is command cast to float32, with the batch's shape
    a, _ = make_controller(name, envs[0]).predict(np.stack(obs))
    assert a.shape == (n, 6) and a.dtype == np.float32


@pytest.mark.parametrize("name", ["fs", "fs_ff", "voltage"])
def test_commands_depend_on_angles_only_modulo_2_pi(name):
    """x_d's angles shifted by 2 pi (so x_t's and xr's too) change nothing: both paths wrap the angle differences."""
    env = gym.make("PumaImpedance-v0")
    controller = make_controller(name, env)
    obs, _ = env.reset(seed=0)
    observations = []
    for _ in range(120):
        observations.append(obs.astype(np.float64))
        obs, *_ = env.step(controller.predict(obs)[0])
    # x_d's roll, pitch, yaw together, then one angle alone each way (a wrap check on one side only fails there)
    for shift in ([2 * np.pi, -2 * np.pi, 4 * np.pi], [2 * np.pi, 0.0, 0.0], [0.0, 0.0, -2 * np.pi]):
        shifted = [o.copy() for o in observations]
        for o in shifted:
            o[40:43] += np.array(shift)
        plain, single, batched = (make_controller(name, env) for _ in range(3))
        for o, s in zip(observations, shifted):
            expected = plain.command(o)
            np.testing.assert_allclose(single.command(s), expected, rtol=0, atol=1e-9)
            both = batched.command(np.stack([s, o]))
            np.testing.assert_allclose(both, [expected, expected], rtol=0, atol=1e-9)


def test_period_matrix_is_the_period_law():
    """``M u`` equals the period law on random inputs (the law is linear, and M is its matrix)."""
    env = gym.make("PumaImpedance-v0")
    rng = np.random.default_rng(3)
    first_order = {"kp": 4000.0, "kd": 50.0, "target_impedance": {"mass": [0.5, 0.0, 0.5, 0.0, 0.5, 0.5]}}
    for kwargs in ({}, first_order, {"feedforward": True}, {**first_order, "feedforward": True}):
        controller = FourierSeriesImpedanceController(env, **kwargs)
        u = rng.normal(size=(7, PeriodLayout.inputs))
        y = controller.period_law(u)
        np.testing.assert_allclose(u @ controller.period_matrix.T, y, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(controller.period_law(2.0 * u[:1] - u[1:2]), 2.0 * y[:1] - y[1:2], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("cls", [FourierSeriesImpedanceController, VoltageImpedanceController])
def test_policies_work_through_sb3_evaluate_policy(cls):
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env("PumaImpedance-v0", n_envs=2, seed=0, env_kwargs={"max_episode_steps": 300})
    controller = cls(venv.envs[0])
    mean, std = evaluate_policy(controller, venv, n_eval_episodes=2, deterministic=True)
    assert np.isfinite(mean) and mean < 0
    env = gym.make("PumaImpedance-v0", max_episode_steps=300)
    single = cls(env)
    ref_mean, _ = evaluate_policy(single, env, n_eval_episodes=1)
    assert mean == pytest.approx(ref_mean, rel=1e-5)


def test_controllers_validate_their_parameters():
    env = gym.make("PumaImpedance-v0")
    for kwargs, message in (
        ({"kp": -1.0}, "kp"),
        ({"gamma": 0.0}, "gamma"),
        ({"sigma": -1.0}, "sigma"),
        ({"n_terms": 0}, "n_terms"),
        ({"mapping": "pinv"}, "mapping"),
        ({"kp": "8000"}, "kp must be a real number"),  # (the env's rule: real numbers, no strings or bools)
        ({"kp": True}, "kp must be a real number"),
        ({"kp": 1e300}, r"kp must be a real number in \(0, 1e\+12\]"),
        ({"kd": np.inf}, "kd"),
        ({"gamma": 1e-300}, r"gamma must be a real number in \[1e-12, 1e\+12\]"),
        ({"sigma": 1e10}, r"sigma must be a real number in \[0, 0.01\]"),  # (decay 1 - dt sigma / gamma below 0)
        ({"n_terms": True}, "n_terms must be an integer"),
        ({"feedforward": "no"}, "feedforward must be True or False"),
        ({"corrective": 0}, "corrective must be True or False"),
    ):
        with pytest.raises(ValueError, match=message):
            FourierSeriesImpedanceController(env, **kwargs)
    for q in ("abc", [[1, 0], [0, np.inf]], [[1, 0], [0]], [[1, 2], [3, 4]], [[True, False], [False, True]]):
        with pytest.raises(ValueError, match="lyapunov_q must be a symmetric positive definite"):
            FourierSeriesImpedanceController(env, lyapunov_q=q)
    for kwargs in ({"damping": 0.0}, {"damping": 1e-300}, {"damping": "1"}, {"stiffness": -1.0}, {"stiffness": [1.0] * 5}):
        with pytest.raises(ValueError, match="damping|stiffness"):
            VoltageImpedanceController(env, **kwargs)
    with pytest.raises(ValueError, match=r"unknown controller argument\(s\) \['bogus'\]"):
        make_controller("fs", env, bogus=1)
    controller = FourierSeriesImpedanceController(env)
    with pytest.raises(ValueError, match="observation"):
        controller.predict(np.zeros(10))
    with pytest.raises(ValueError, match="NaN"):
        controller.predict(np.full(67, np.nan))


def test_controllers_see_only_the_nominal_model():
    env = gym.make("PumaImpedance-v0", randomization=True)
    env.reset(seed=0)
    controller = VoltageImpedanceController(env)
    assert controller.motor == env.unwrapped.motor
    assert not np.array_equal(env.unwrapped.plant_parameters.motor.R, controller.motor.R)


# --- one period of the FS law against an independent derivation ---------------------------------
def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _closed_loop(name: str, steps: int = 400, **kwargs):
    """A controller and the observation (float64) after ``steps`` closed-loop periods (in contact)."""
    env = gym.make("PumaImpedance-v0")
    controller = make_controller(name, env, **kwargs)
    obs, _ = env.reset(seed=0)
    for _ in range(steps):
        obs, *_ = env.step(controller.predict(obs)[0])
    assert obs[31] > 0  # in contact: the target impedance is deflected
    return env, controller, obs.astype(np.float64)


def _expected_period(controller, env, obs: np.ndarray, state: dict) -> dict[str, np.ndarray]:
    """(17), (20), (22), (28), (29), (31) over one period from the definitions, with other tools.

    Kinematics from ``PumaArm`` (analytical Jacobian), ``P`` of (34) for ``Q = I`` in closed
    form, the target impedance and the reference model integrated by ``solve_ivp``.
    """
    kp, kd, dt, gamma = controller.kp, controller.kd, controller.dt, controller.estimator.gamma
    arm = PumaArm()
    t, q, dq, f = obs[0], obs[1:7], obs[7:13], obs[31:37]
    x_d, dx_d = obs[37:43], obs[43:49]
    e, de = state["impedance"][0, :6], state["impedance"][0, 6:]
    xr, dxr, W = state["reference_position"][0], state["reference_velocity"][0], state["weights"][0]
    x, J = arm.pose(q), arm.jacobian(q)
    dx = J @ dq
    x_t, dx_t = x_d + e, dx_d + de
    w = np.pi
    Z = np.array([1.0, np.cos(w * t), np.sin(w * t), np.cos(2 * w * t), np.sin(2 * w * t)])
    err = x_t - x
    err[3:] = _wrap(err[3:])
    feedforward = kd * dx_t if controller.feedforward else 0.0
    v_task = kp * err - kd * dx + feedforward - W @ Z
    h1 = x - xr
    h1[3:] = _wrap(h1[3:])
    p12 = 1.0 / (2.0 * kp)  # A^T P + P A = -I, A = [[0, 1], [-Kp, -Kd]]
    p22 = (1.0 + 2.0 * p12) / (2.0 * kd)
    increment = dt / gamma * np.outer(p12 * h1 + p22 * (dx - dxr), Z)
    imp = controller.target_impedance
    e_next, de_next = np.zeros(6), np.zeros(6)
    for i in range(6):
        m, b, k = imp.mass[i], imp.damping[i], imp.stiffness[i]
        sol = solve_ivp(lambda s, y: [y[1], -(b * y[1] + k * y[0] + f[i]) / m], (0, dt), [e[i], de[i]], rtol=1e-12, atol=1e-15)
        e_next[i], de_next[i] = sol.y[:, -1]
    desired_next = env.unwrapped.trajectory.evaluate(t + dt)
    gain = kd / kp if controller.feedforward else 0.0
    w_now = x_t + gain * dx_t  # wp^d at t and at t + dt, linear in between
    w_next = desired_next[0] + e_next + gain * (desired_next[1] + de_next)
    xr_next, dxr_next = np.zeros(6), np.zeros(6)
    for i in range(6):
        u = lambda s: w_now[i] + (w_next[i] - w_now[i]) * s / dt  # noqa: E731
        sol = solve_ivp(lambda s, y: [y[1], kp * u(s) - kd * y[1] - kp * y[0]], (0, dt), [xr[i], dxr[i]], rtol=1e-12, atol=1e-15)
        xr_next[i], dxr_next[i] = sol.y[:, -1]
    return {"voltage": np.linalg.solve(J, v_task), "increment": increment, "impedance": np.concatenate([e_next, de_next]),
            "reference_position": xr_next, "reference_velocity": dxr_next, "h1": h1}  # fmt: skip


@pytest.mark.parametrize("batched", [False, True])
@pytest.mark.parametrize("feedforward", [False, True])
def test_fs_period_matches_an_independent_derivation(feedforward, batched):
    env, controller, obs = _closed_loop("fs", feedforward=feedforward)
    state = controller.get_state()
    expected = _expected_period(controller, env, obs, state)
    if batched:  # the same row twice: the batched path
        controller.set_state({**state, "batch": 2, **{k: np.concatenate([v, v]) for k, v in state.items() if k not in _META}})
        voltage = controller.command(np.stack([obs, obs]))[1]
    else:
        voltage = controller.command(obs)
    after = controller.get_state()
    np.testing.assert_allclose(voltage, expected["voltage"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(after["weights"][-1] - state["weights"][0], expected["increment"], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(after["impedance"][-1], expected["impedance"], rtol=0, atol=1e-11)
    np.testing.assert_allclose(after["reference_position"][-1], expected["reference_position"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(after["reference_velocity"][-1], expected["reference_velocity"], rtol=0, atol=1e-6)


def test_adaptation_is_driven_by_the_position_part_of_h():
    """With ``x' = xr'`` (``h = [x - xr, 0]``) the increment of (31) is ``dt/Gamma Z P12 (x - xr)``, not zero."""
    env, controller, obs = _closed_loop("fs")
    state = controller.get_state()
    arm = PumaArm()
    state["reference_velocity"][0] = arm.jacobian(obs[1:7]) @ obs[7:13]  # h2 = 0
    controller.set_state(state)
    expected = _expected_period(controller, env, obs, state)
    assert np.abs(expected["h1"][:3]).max() > 5e-4  # the arm is off its reference by a fraction of a mm or more
    controller.command(obs)
    increment = controller.get_state()["weights"][0] - state["weights"][0]
    np.testing.assert_allclose(increment, expected["increment"], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(increment[:, 0], 1e-3 / 1e-5 / (2 * 8000.0) * expected["h1"], rtol=1e-6, atol=1e-12)


def test_faster_adaptation_pulls_the_arm_onto_its_reference():
    """(31) with the right sign: Gamma = 1e-6 halves ||x - xr|| against the law without the FS term (a flipped sign diverges)."""
    env = gym.make("PumaImpedance-v0")
    adapted = episode_metrics(run_episode(env, FourierSeriesImpedanceController(env, gamma=1e-6), seed=0))
    plain = episode_metrics(run_episode(env, FourierSeriesImpedanceController(env, corrective=False), seed=0))
    assert adapted["termination_reason"] == "" and max(adapted["saturation_percent"]) == 0.0
    assert adapted["rms_error_reference"] < 0.5 * plain["rms_error_reference"]
    assert adapted["rms_orientation_error"] < 0.5 * plain["rms_orientation_error"]


@pytest.mark.parametrize("batched", [False, True])
def test_voltage_law_matches_an_independent_derivation(batched):
    """Eq. (9) at observations in contact, from the definitions with other tools: the pose and the analytical Jacobian
    of ``PumaArm``, the motor's R, L, Kb and gear ratio r from the env's config, the armature rate by a backward
    difference over the period; with sensor noise on, so the measured currents (and their first difference) are not
    zero, also at the first period after a reset (whose rate term is zero: the controller starts from the measured
    current)."""
    env = gym.make("PumaImpedance-v0", sensor_noise=True)
    controller = VoltageImpedanceController(env)
    arm, motor, dt = PumaArm(), env.unwrapped.config.motor, env.unwrapped.dt
    obs, _ = env.reset(seed=3)
    index = OBS_INDEX
    previous = obs[index["current"]].astype(np.float64)  # (the first period: no rate of the current yet)
    checked = 0
    for k in range(400):
        o = obs.astype(np.float64)
        q, dq, current, f = (o[index[k]] for k in ("q", "dq", "current", "f_ext"))
        x_d, dx_d = o[index["x_d"]], o[index["dx_d"]]
        err = x_d - arm.pose(q)
        err[3:] = _wrap(err[3:])
        task_rate = dx_d + (controller.stiffness * err - f) / controller.damping
        expected = (motor.R * current + motor.L * (current - previous) / dt
                    + motor.Kb / motor.r * np.linalg.solve(arm.jacobian(q), task_rate))  # fmt: skip
        got = controller.command(o[None])[0] if batched else controller.command(o)
        if k == 0 or f[0] > 0:
            np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
            checked += 1
        previous = current
        obs, *_ = env.step(got)
    assert checked > 50  # (the arm reaches the wall)


# --- the basis at any length, each wrap alone, per-row restarts, the registered variants -------------
@pytest.mark.parametrize("n_terms", [1, 2, 3, 4, 5, 6, 1000])
def test_fourier_basis_of_any_length_single_and_batched(n_terms):
    """``Z = [1, cos wt, sin wt, cos 2wt, sin 2wt, ...]`` truncated to ``n_terms`` (odd and even, up to the documented 1000),
    written out term by term, from the batched and the one-row path alike; 1001 terms are refused."""
    w = 1.3
    est = FourierSeriesEstimator(n_terms, w, 1e-5, 0.0, np.eye(2), 1e-3)
    times = np.array([0.0, 0.37, 2.9])
    expected = np.zeros((3, n_terms))
    for row, t in enumerate(times):
        terms = [1.0]
        k = 1
        while len(terms) < n_terms:
            terms += [np.cos(k * w * t), np.sin(k * w * t)]
            k += 1
        expected[row] = terms[:n_terms]
    np.testing.assert_allclose(est.basis(times), expected, rtol=0, atol=1e-12)
    for row, t in enumerate(times):
        np.testing.assert_allclose(est.basis_one(float(t)), expected[row], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="n_terms"):
        FourierSeriesEstimator(1001, w, 1e-5, 0.0, np.eye(2), 1e-3)


def test_lyapunov_solution_is_exactly_symmetric():
    """``P`` of (34) is symmetric: the increment of (31) reads ``P21``, the closed form of ``P`` gives ``P12``."""
    for kp, kd, Q in ((8000.0, 80.0, None), (100.0, 5.0, [[2.0, 0.3], [0.3, 1.0]]), (4000.0, 50.0, None), (3.0, 0.7, None)):
        P = lyapunov_solution(kp, kd, Q)
        np.testing.assert_array_equal(P, P.T)


@pytest.mark.parametrize("batched", [False, True])
def test_fs_command_wraps_each_angle_difference_alone_each_way(batched):
    """From one closed-loop state, x_d's angle j shifted by +-2 pi alone (only ``x_t - x`` leaves [-pi, pi]) or the reference
    model's angle j shifted alone (only ``x - xr`` leaves it) changes neither the voltage nor the adaptation increment."""
    env, controller, obs = _closed_loop("fs")
    state = controller.get_state()

    def period(o, s):
        rows = 2 if batched else 1
        controller.set_state({**s, "batch": rows, **{k: np.concatenate([v] * rows) for k, v in s.items() if k not in _META}})
        voltage = controller.command(np.stack([o, o]))[1] if batched else controller.command(o)
        return voltage, controller.get_state()["weights"][-1] - s["weights"][0]

    voltage, increment = period(obs, state)
    assert np.abs(increment).max() > 0
    for j in (3, 4, 5):
        for sign in (1.0, -1.0):
            shifted_obs = obs.copy()
            shifted_obs[OBS_INDEX["x_d"].start + j] += sign * 2 * np.pi
            shifted_state = {k: (v if k in _META else np.array(v, copy=True)) for k, v in state.items()}
            shifted_state["reference_position"][0, j] += sign * 2 * np.pi
            for o, s in ((shifted_obs, state), (obs, shifted_state)):
                v, inc = period(o, s)
                np.testing.assert_allclose(v, voltage, rtol=0, atol=1e-8)
                np.testing.assert_allclose(inc, increment, rtol=1e-9, atol=1e-12)


def test_batched_rows_restart_alone_on_time_zero_or_episode_start():
    """One row of a batch restarts (at an observed time 0, or when ``episode_start`` says so) while the other continues:
    the batch equals a fresh controller on the restarted row and a continuing one on the other; likewise one observation
    with ``episode_start=[True]`` at a time past 0 equals a fresh controller's command."""
    envs = [gym.make("PumaImpedance-v0", wall_position=0.5 + 0.04 * k) for k in range(2)]
    batched = FourierSeriesImpedanceController(envs[0])
    singles = [FourierSeriesImpedanceController(e) for e in envs]
    obs = [e.reset(seed=k)[0] for k, e in enumerate(envs)]

    def advance(episode_start=None, restart=()):
        for k in restart:
            singles[k] = FourierSeriesImpedanceController(envs[k])  # a fresh controller: its first call restarts
        v = batched.command(np.stack(obs), episode_start)
        for k in range(2):
            np.testing.assert_allclose(v[k], singles[k].command(obs[k]), rtol=0, atol=1e-9)
            obs[k] = envs[k].step(v[k].astype(np.float32))[0]

    for _ in range(300):
        advance()
    obs[0] = envs[0].reset(seed=7)[0]  # row 0 at time 0, row 1 at 0.3 s
    advance(restart=[0])
    for _ in range(100):
        advance()
    assert obs[0][0] > 0 and obs[1][0] > 0
    advance(episode_start=np.array([False, True]), restart=[1])
    for _ in range(100):
        advance()
    # one observation: episode_start honoured at a time past 0
    single, fresh = singles[0], FourierSeriesImpedanceController(envs[0])
    continuing = single.command(obs[0])
    restarted = single.command(obs[0], np.array([True]))
    np.testing.assert_allclose(restarted, fresh.command(obs[0]), rtol=0, atol=1e-12)
    assert np.abs(restarted - continuing).max() > 1e-3


#: registered FS variant -> (feedforward, mapping, corrective) its name promises
FS_VARIANTS = {
    "fs": (False, "inverse", True),
    "fs_no_corrective": (False, "inverse", False),
    "fs_transpose": (False, "transpose", True),
    "fs_ff": (True, "inverse", True),
}


#: each variant as registered, and two with an override of the argument their name fixes (the override wins)
VARIANT_CASES = [(name, {}, promised) for name, promised in FS_VARIANTS.items()] + [
    ("fs_no_corrective", {"corrective": True}, (False, "inverse", True)),
    ("fs_transpose", {"mapping": "inverse"}, (False, "inverse", True)),
]


@pytest.mark.parametrize("name, overrides, promised", VARIANT_CASES)
def test_registered_fs_variants_run_the_law_their_name_promises(name, overrides, promised):
    """A closed-loop period of each registered FS variant (and of one with an override of its fixed argument, which wins)
    against the independent derivation: ``J^-1`` or ``J^T`` of the task command, the FS weights adapted or left at 0."""
    feedforward, mapping, corrective = promised
    env, controller, obs = _closed_loop(name, **overrides)
    state = controller.get_state()
    assert controller.feedforward == feedforward  # (_expected_period reads it)
    expected = _expected_period(controller, env, obs, state)
    J = PumaArm().jacobian(obs[1:7])
    v_task = J @ expected["voltage"]
    voltage = controller.command(obs)
    increment = controller.get_state()["weights"][0] - state["weights"][0]
    if mapping == "inverse":
        np.testing.assert_allclose(voltage, expected["voltage"], rtol=0, atol=1e-8)
    else:
        np.testing.assert_allclose(voltage, J.T @ v_task, rtol=1e-9, atol=1e-9)
    if corrective:
        np.testing.assert_allclose(increment, expected["increment"], rtol=1e-9, atol=1e-15)
    else:
        assert not state["weights"].any() and not increment.any()


def test_registry_tracks_say_what_each_controller_follows():
    """``tracks="target"`` exactly for the controllers that follow ``x_t`` itself: the FS variants whose reference model
    (22) stays within a millimetre of ``x_t`` in closed loop (fs_ff: ``|x_t''|/Kp``) and the voltage law (9), which has no
    reference model; the others' reference lags ``x_t`` by about ``(Kd/Kp)`` times the speed (6 mm)."""
    assert CONTROLLERS["voltage"].tracks == "target"
    assert set(CONTROLLERS) == {"voltage", *FS_VARIANTS}
    for name in FS_VARIANTS:
        env, controller, obs = _closed_loop(name)
        state = controller.get_state()  # (the reference model advanced to t + dt)
        x_d_next = env.unwrapped.trajectory.evaluate(obs[0] + controller.dt)[0]
        x_t_next = x_d_next + state["impedance"][0, :6]
        lag = np.linalg.norm((state["reference_position"][0] - x_t_next)[:3])
        assert CONTROLLERS[name].tracks == ("target" if lag < 1e-3 else "reference"), (name, lag)
        assert lag < 1e-3 or lag > 3e-3
