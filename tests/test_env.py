"""The env's interface: registration, spaces, info, checkers, determinism, errors, wall, termination, rendering."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import puma_impedance_env
from puma_impedance_env import MotorParameters, OBS_INDEX
from puma_impedance_env.core import OBS_SIZE

SIGNALS = ["time", "q", "dq", "current", "x", "dx", "f_ext", "x_d", "dx_d", "ddx_d", "x_t", "dx_t"]


def test_make_works_in_a_fresh_process_without_importing_the_package():
    code = (
        "import sys, gymnasium as gym\n"
        "env = gym.make('PumaImpedance-v0')\n"
        "assert 'puma_impedance_env' not in sys.argv\n"
        "print(env.spec.max_episode_steps, type(env.unwrapped).__name__)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["4000", "PumaImpedanceEnv"]


def test_make_after_import_and_spec():
    env = gym.make("PumaImpedance-v0")
    assert isinstance(env.unwrapped, puma_impedance_env.PumaImpedanceEnv)
    assert env.spec.max_episode_steps == 4000
    assert env.unwrapped.dt == 1e-3


def test_spaces_and_layout():
    env = gym.make("PumaImpedance-v0")
    a = env.action_space
    assert a.shape == (6,) and a.dtype == np.float32
    np.testing.assert_array_equal(a.low, -60.0)
    np.testing.assert_array_equal(a.high, 60.0)
    o = env.observation_space
    assert o.shape == (OBS_SIZE,) == (67,) and o.dtype == np.float32
    index = env.unwrapped.obs_index
    assert list(index) == SIGNALS
    covered = np.concatenate([np.arange(OBS_SIZE)[s] for s in index.values()])
    np.testing.assert_array_equal(covered, np.arange(OBS_SIZE))


def test_info_carries_the_signals_in_float64():
    env = gym.make("PumaImpedance-v0")
    obs, info = env.reset(seed=0)
    for name in SIGNALS:
        assert name in info
    obs, reward, terminated, truncated, info = env.step(np.full(6, 3.0, dtype=np.float32))
    for name in SIGNALS[1:]:
        assert info[name].dtype == np.float64 and info[name].shape == (6,)
        np.testing.assert_array_equal(obs[OBS_INDEX[name]], info[name].astype(np.float32))
    assert info["time"] == pytest.approx(1e-3)
    np.testing.assert_array_equal(info["voltage"], 3.0)
    assert reward == pytest.approx(info["reward_position"] + info["reward_orientation"] + info["reward_voltage"])
    assert info["termination_reason"] == ""
    # info arrays are copies: a later step does not change them
    kept = info["q"].copy()
    env.step(np.zeros(6))
    np.testing.assert_array_equal(info["q"], kept)


def test_initial_state_is_the_papers():
    env = gym.make("PumaImpedance-v0")
    _, info = env.reset(seed=0)
    np.testing.assert_allclose(info["x"], [0.4, -0.2, 0.4, np.pi / 2, np.pi / 4, 0.0], atol=1e-4)
    np.testing.assert_array_equal(info["dq"], 0.0)
    np.testing.assert_array_equal(info["current"], 0.0)
    np.testing.assert_array_equal(info["x_t"], info["x_d"])


def test_gymnasium_and_sb3_checkers_pass():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # volts are the physical (non-normalized) action interface
        check_env(gym.make("PumaImpedance-v0").unwrapped)
        sb3_check_env(gym.make("PumaImpedance-v0"), warn=False)


def _rollout(env: gym.Env, seed: int, steps: int = 300) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(7)
    out = [obs]
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-30, 30, 6).astype(np.float32))
        out.append(obs)
    return np.array(out)


def test_same_seed_same_trajectory_bit_for_bit():
    kwargs = dict(randomization=True, sensor_noise=True)
    a = _rollout(gym.make("PumaImpedance-v0", **kwargs), seed=11)
    b = _rollout(gym.make("PumaImpedance-v0", **kwargs), seed=11)
    np.testing.assert_array_equal(a, b)
    c = _rollout(gym.make("PumaImpedance-v0", **kwargs), seed=12)
    assert not np.array_equal(a, c)
    env = gym.make("PumaImpedance-v0")
    np.testing.assert_array_equal(_rollout(env, seed=1), _rollout(env, seed=2))  # nothing random without randomization


@pytest.mark.parametrize(
    "action, message",
    [
        (np.array([0, 0, np.nan, 0, 0, 0.0]), "finite"),
        (np.array([0, 0, 0, 0, 0, np.inf]), "finite"),
        (np.zeros(5), "shape"),
        (np.zeros((2, 6)), "shape"),
    ],
)
def test_bad_actions_raise_and_leave_the_state_untouched(action, message):
    env = gym.make("PumaImpedance-v0")
    env.reset(seed=0)
    env.step(np.full(6, 10.0))
    state = env.unwrapped.plant.state.copy()
    steps = env.unwrapped.simulator.steps
    with pytest.raises(ValueError, match=message):
        env.step(action)
    np.testing.assert_array_equal(env.unwrapped.plant.state, state)
    assert env.unwrapped.simulator.steps == steps
    ref = gym.make("PumaImpedance-v0")
    ref.reset(seed=0)
    ref.step(np.full(6, 10.0))
    np.testing.assert_array_equal(env.step(np.ones(6))[0], ref.step(np.ones(6))[0])


def test_saturation_per_motor():
    env = gym.make("PumaImpedance-v0", motor={"v_max": 40.0})
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([100.0, -100.0, 39.0, -39.0, 40.0, 41.0]))
    np.testing.assert_array_equal(info["voltage"], [40.0, -40.0, 39.0, -39.0, 40.0, 40.0])
    np.testing.assert_array_equal(info["saturated"], [True, True, False, False, False, True])
    assert env.action_space.high[0] == 40.0


def test_wall_force_law():
    # the initial tip is at x = 0.4 m: a wall at 0.37 m is penetrated by 0.03 m
    env = gym.make("PumaImpedance-v0", wall_position=0.37, wall_stiffness=2000.0)
    _, info = env.reset(seed=0)
    pen = info["x"][0] - 0.37
    assert pen > 0
    assert info["f_ext"][0] == pytest.approx(2000.0 * pen, rel=1e-12)
    np.testing.assert_array_equal(info["f_ext"][1:], 0.0)
    free = gym.make("PumaImpedance-v0", wall_position=0.45)
    _, info = free.reset(seed=0)
    assert info["f_ext"][0] == 0.0
    # damping acts only in contact and never pulls
    damped = gym.make("PumaImpedance-v0", wall_position=0.37, wall_stiffness=2000.0, wall_damping=500.0)
    damped.reset(seed=0)
    _, _, _, _, info = damped.step(np.zeros(6))
    plant = damped.unwrapped.plant
    jx = plant.tip_jacobian()[0]
    expected = max(0.0, 2000.0 * (info["x"][0] - 0.37) + 500.0 * float(jx @ plant.dq))
    assert info["f_ext"][0] == pytest.approx(expected, rel=1e-12)


def test_contact_force_enters_the_dynamics_as_jacobian_transpose():
    env = gym.make("PumaImpedance-v0", wall_position=0.37)
    env.reset(seed=0)
    plant = env.unwrapped.plant
    jx = env.unwrapped.arm.geometric_jacobian(plant.q)[0]
    np.testing.assert_allclose(plant.contact_torque, plant.force * jx, atol=1e-12)
    np.testing.assert_allclose(plant.generalized_contact_force(plant.q, plant.dq), plant.contact_torque, atol=1e-12)


def test_target_equals_desired_before_contact():
    env = gym.make("PumaImpedance-v0")
    env.reset(seed=0)
    for _ in range(100):
        _, _, _, _, info = env.step(np.zeros(6))
        assert info["f_ext"][0] == 0.0
        np.testing.assert_allclose(info["x_t"], info["x_d"], atol=1e-15)
        np.testing.assert_allclose(info["dx_t"], info["dx_d"], atol=1e-15)


def test_divergence_terminates_with_a_reason_and_no_nan():
    env = gym.make("PumaImpedance-v0")
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(6))
    plant = env.unwrapped.plant

    def diverge(u):
        plant.state[3] = np.nan

    plant.integrator.step = diverge
    obs2, _, terminated, truncated, info = env.step(np.zeros(6))
    assert terminated and not truncated
    assert "non-finite" in info["termination_reason"]
    assert np.all(np.isfinite(obs2))
    np.testing.assert_array_equal(obs2[OBS_INDEX["q"]], obs[OBS_INDEX["q"]])


@pytest.mark.parametrize("joint", range(6))
def test_speed_bound_counts_every_joint(joint):
    """The speed termination is on ``||q'||`` over all six joints: spinning any one motor alone trips it.

    The norm is taken here with NumPy from the observed joint speeds; the env must end the episode
    at the first step where it exceeds the bound, and not before.
    """
    env = gym.make("PumaImpedance-v0", max_joint_velocity=2.0)
    env.reset(seed=0)
    action = np.zeros(6)
    action[joint] = 60.0
    for _ in range(100):
        _, _, terminated, _, info = env.step(action)
        speed = float(np.linalg.norm(info["dq"]))
        assert terminated == (speed > 2.0), (speed, info["termination_reason"])
        if terminated:
            break
    assert terminated and "speed" in info["termination_reason"]
    others = np.delete(info["dq"], joint)
    assert np.linalg.norm(others) < 1.0  # the spun joint carries the speed


@pytest.mark.parametrize("vector", [False, True])
def test_the_observed_desired_trajectory_is_the_circle_at_the_observed_time(vector):
    """x_d and x_d' of every observation are the trajectory's at that observation's time (not a step early or late),
    from the reset on."""
    from puma_impedance_env import PumaImpedanceVectorEnv

    env = PumaImpedanceVectorEnv(2) if vector else gym.make("PumaImpedance-v0")
    obs, _ = env.reset(seed=0)
    trajectory = env.unwrapped.config.trajectory if not vector else env.config.trajectory
    for k in range(60):
        for row in np.atleast_2d(obs).astype(np.float64):
            expected = trajectory.evaluate(row[0])
            np.testing.assert_allclose(row[OBS_INDEX["x_d"]], expected[0], rtol=0, atol=1e-6, err_msg=f"step {k}")
            np.testing.assert_allclose(row[OBS_INDEX["dx_d"]], expected[1], rtol=0, atol=1e-6, err_msg=f"step {k}")
        obs = env.step(np.full((2, 6) if vector else 6, 5.0))[0]


def test_time_limit_truncates():
    env = gym.make("PumaImpedance-v0", max_episode_steps=5)
    env.reset(seed=0)
    flags = [env.step(np.zeros(6))[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]


def test_parameters_are_overridable_and_readable():
    env = gym.make(
        "PumaImpedance-v0",
        motor={"R": 3.0, "L": 1e-3},
        wall_position=0.5,
        wall_stiffness=8000.0,
        trajectory={"radius": 0.1},
        target_impedance={"stiffness": 1000.0},
        control_period=2e-3,
    )
    u = env.unwrapped
    assert u.motor == MotorParameters(R=3.0, L=1e-3)
    np.testing.assert_array_equal(u.motor.R, 3.0)
    assert u.wall.position == 0.5 and u.wall.stiffness == 8000.0
    assert u.trajectory.radius == 0.1
    np.testing.assert_array_equal(u.target_impedance.stiffness, 1000.0)
    assert u.dt == 2e-3
    assert u.arm.pose(u.initial_joint_positions).shape == (6,)
    assert u.arm.jacobian(u.initial_joint_positions).shape == (6, 6)
    assert u.arm.model.nq == 6


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"wall_stiffness": -1.0}, "wall_stiffness"),
        ({"wall_damping": -1.0}, "wall_damping"),
        ({"control_period": 0.0}, "control_period"),
        ({"motor": {"L": -1e-3}}, r"motor\.L"),
        ({"motor": {"R": [1.0, 2.0]}}, r"motor\.R"),
        ({"motor": {"v_max": 0.0}}, "v_max"),
        ({"motor": {"resistance": 1.0}}, "unknown"),
        ({"trajectory": {"period": -1.0}}, "period"),
        ({"substeps": 0}, "substeps"),
        ({"max_penetration": 0.0}, "max_penetration"),
        ({"randomization": {"link_mass": (1.2, 0.8)}}, "link_mass"),
        ({"sensor_noise": {"force_std": -1.0}}, "force_std"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"initial_joint_positions": [0.0] * 5}, "initial_joint_positions"),
    ],
)
def test_invalid_parameters_fail_at_construction_with_their_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("PumaImpedance-v0", **kwargs)


def test_randomization_changes_the_plant_not_the_nominal_model():
    env = gym.make("PumaImpedance-v0", randomization=True)
    _, info = env.reset(seed=3)
    u = env.unwrapped
    actual = u.plant_parameters
    assert u.motor == MotorParameters()  # nominal, what controllers see
    ratio = actual.motor.R / u.motor.R
    assert np.all((ratio >= 0.7) & (ratio <= 1.3)) and not np.allclose(ratio, 1.0)
    np.testing.assert_allclose(actual.motor.Km / u.motor.Km, actual.motor.Kb / u.motor.Kb)
    assert 2000.0 <= actual.wall.stiffness <= 20000.0
    assert abs(actual.wall.position - 0.55) <= 0.02
    assert np.all((actual.link_mass_scale >= 0.8) & (actual.link_mass_scale <= 1.2))
    assert info["plant_parameters"]["wall"]["stiffness"] == actual.wall.stiffness
    env.reset(seed=4)
    assert env.unwrapped.plant_parameters.wall.stiffness != actual.wall.stiffness


def test_randomization_draws_cover_the_documented_ranges():
    """Over 60 seeded resets every randomized parameter stays in, and spans, the range the docs give.

    Motor ``R``, ``L`` and ``Km = Kb`` +-30 %, link masses +-20 %, wall 2,000-20,000 N/m and
    0.55 +- 0.02 m (``docs/robustness/robustness.md``): each drawn factor is read off the
    episode's plant against the nominal one.
    """
    env = gym.make("PumaImpedance-v0", randomization=True)
    nominal = MotorParameters()
    draws: dict[str, list] = {"R": [], "L": [], "Km": [], "Kb": [], "link_mass": [], "wall_stiffness": [], "wall_position": []}
    for seed in range(60):
        env.reset(seed=seed)
        plant = env.unwrapped.plant_parameters
        for name in ("R", "L", "Km", "Kb"):
            draws[name].extend(getattr(plant.motor, name) / getattr(nominal, name))
        draws["link_mass"].extend(plant.link_mass_scale)
        draws["wall_stiffness"].append(plant.wall.stiffness)
        draws["wall_position"].append(plant.wall.position)
    ranges = {"R": (0.7, 1.3), "L": (0.7, 1.3), "Km": (0.7, 1.3), "Kb": (0.7, 1.3), "link_mass": (0.8, 1.2),
              "wall_stiffness": (2000.0, 20000.0), "wall_position": (0.53, 0.57)}  # fmt: skip
    for name, (low, high) in ranges.items():
        values = np.asarray(draws[name])
        margin = 0.1 * (high - low)
        assert low - 1e-12 <= values.min() <= low + margin, (name, values.min())
        assert high - margin <= values.max() <= high + 1e-12, (name, values.max())
    np.testing.assert_array_equal(draws["Km"], draws["Kb"])  # one magnet: the same factor


def test_default_sensor_noise_levels_are_the_documented_ones():
    """``sensor_noise=True``: zero-mean noise of 0.02 A on the currents and 1 N on the force (docs/physics.md)."""
    env = gym.make("PumaImpedance-v0", sensor_noise=True)
    env.reset(seed=0)
    current, force = [], []
    for _ in range(500):
        _, _, _, _, info = env.step(np.full(6, 5.0))
        current.append(info["current"] - info["current_true"])
        force.append(info["f_ext"] - info["f_ext_true"])
    assert np.std(current) == pytest.approx(0.02, rel=0.05)
    assert np.std(force) == pytest.approx(1.0, rel=0.05)
    assert abs(np.mean(current)) < 0.002 and abs(np.mean(force)) < 0.1


def test_link_mass_randomization_changes_the_dynamics():
    env = gym.make("PumaImpedance-v0", randomization={"link_mass": (1.5, 1.5), "wall_stiffness": None})
    env.reset(seed=0)
    plant = env.unwrapped.plant
    nominal = gym.make("PumaImpedance-v0").unwrapped
    nominal.reset(seed=0)
    q = plant.q.copy()
    g_scaled = plant.derivative(np.concatenate([q, np.zeros(12)]), np.zeros(6))[6:12]
    g_nominal = nominal.plant.derivative(np.concatenate([q, np.zeros(12)]), np.zeros(6))[6:12]
    assert not np.allclose(g_scaled, g_nominal)


def test_sensor_noise_only_on_measurements():
    env = gym.make("PumaImpedance-v0", sensor_noise={"current_std": 0.5, "force_std": 2.0})
    env.reset(seed=0)
    diffs = []
    for _ in range(300):
        _, _, _, _, info = env.step(np.full(6, 5.0))
        diffs.append(info["current"] - info["current_true"])
        assert info["f_ext_true"][1] == 0.0
    assert 0.4 < np.std(diffs) < 0.6


@pytest.mark.parametrize("vector", [False, True])
def test_sensor_noise_leaves_the_physics_the_target_impedance_and_the_reward_alone(vector, recorded_voltages):
    """Noise is on the measurements only: under the same voltages (the recorded FS run's, open loop, through the
    touch-down), the plant, the env's target impedance x_t (integrated from the true contact force), x_d and the
    reward are bit for bit those without noise, while the observed force and currents differ."""
    from puma_impedance_env import PumaImpedanceVectorEnv

    def run(noise):
        kwargs = dict(sensor_noise={"current_std": 0.5, "force_std": 20.0} if noise else None)
        env = PumaImpedanceVectorEnv(2, **kwargs) if vector else gym.make("PumaImpedance-v0", **kwargs)
        env.reset(seed=0)
        out = []
        for u in recorded_voltages[:600]:
            _, reward, _, _, info = env.step(np.stack([u, u]) if vector else u)
            out.append((np.copy(info["x_t"]), np.copy(info["dx_t"]), np.copy(info["x_d"]), np.copy(info["q"]),
                        np.copy(reward), np.copy(info["f_ext"]), np.copy(info["current"])))  # fmt: skip
        return out

    clean, noisy = run(False), run(True)
    assert np.all(clean[-1][5][..., 0] > 10.0)  # (the arm is at the wall: x_t feels the force)
    for k, (c, n) in enumerate(zip(clean, noisy)):
        for a, b in zip(c[:5], n[:5]):
            np.testing.assert_array_equal(a, b, err_msg=f"step {k}")
    assert not np.array_equal(clean[-1][5], noisy[-1][5]) and not np.array_equal(clean[-1][6], noisy[-1][6])


def test_rgb_array_rendering():
    env = gym.make("PumaImpedance-v0", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    for _ in range(300):
        env.step(np.full(6, 20.0))
    second = env.render()
    assert second.shape == first.shape and not np.array_equal(first, second)
    env.close()


def test_human_rendering_runs_headless(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    env = gym.make("PumaImpedance-v0", render_mode="human")
    env.reset(seed=0)
    env.step(np.zeros(6))
    env.close()


# --- termination reasons, a snapshot's ended flag and generator, reward weights changed at run time -
def test_termination_reasons_name_the_bound_and_its_value():
    """The penetration and speed reasons name the argument that bounds them and the value the env was made with."""
    from puma_impedance_env import PumaImpedanceVectorEnv

    for env in (gym.make("PumaImpedance-v0", wall_position=0.25, max_penetration=0.07),
                PumaImpedanceVectorEnv(2, wall_position=0.25, max_penetration=0.07)):  # fmt: skip
        env.reset(seed=0)
        _, _, terminated, _, info = env.step(np.zeros(np.shape(env.action_space.sample())))
        reason = np.atleast_1d(info["termination_reason"])[0]
        assert np.all(terminated) and "penetration" in reason
        assert "max_penetration" in reason and "0.07" in reason, reason
    env = gym.make("PumaImpedance-v0", max_joint_velocity=0.05)
    env.reset(seed=0)
    for _ in range(200):
        _, _, terminated, _, info = env.step(np.full(6, 60.0))
        if terminated:
            break
    reason = info["termination_reason"]
    assert terminated and "speed" in reason and "max_joint_velocity" in reason and "0.05" in reason, reason


def test_a_snapshots_ended_flag_is_the_steps_terminated_flag_and_a_reset_clears_it():
    """EnvState.ended: the episode ended (terminated) at the step that led to the snapshot, whatever the kind of
    termination (a non-finite state too), and not after the next reset; a vector sub-env set from the snapshot after
    that reset steps on instead of being reset."""
    from puma_impedance_env import PumaImpedanceVectorEnv

    env = gym.make("PumaImpedance-v0")
    env.reset(seed=0)
    env.step(np.zeros(6))
    assert not env.unwrapped.get_state().ended
    plant = env.unwrapped.plant
    step = plant.integrator.step

    def diverge(u):
        plant.state[3] = np.nan

    plant.integrator.step = diverge
    *_, terminated, _, info = env.step(np.zeros(6))
    plant.integrator.step = step
    assert terminated and info["termination_reason"].startswith("non-finite state")
    assert env.unwrapped.get_state().ended
    env.reset(seed=0)
    assert not env.unwrapped.get_state().ended
    wall = gym.make("PumaImpedance-v0", wall_position=0.25)  # a penetration beyond max_penetration at once
    wall.reset(seed=0)
    assert wall.step(np.zeros(6))[2] and wall.unwrapped.get_state().ended
    wall.reset(seed=0)
    snapshot = wall.unwrapped.get_state()
    assert not snapshot.ended
    for mode in ("NextStep", "SameStep", "Disabled"):
        venv = PumaImpedanceVectorEnv(2, wall_position=0.25, autoreset_mode=mode)
        venv.reset(seed=5)
        venv.set_state(snapshot, 0)  # (refused under SameStep, and never stepped under Disabled, if ended)
        obs, reward, terminated, _, _ = venv.step(np.zeros((2, 6)))
        assert terminated[0] and reward[0] != 0.0, mode  # stepped (into the wall), not reset


def test_a_restored_generator_is_the_originals_even_after_draws_from_outside_the_env():
    """set_state puts np_random at the snapshot's state, also when code outside the env drew from the env's generator
    (the measurement-noise stream, which set_state restores from the same generator, must not stand in for it)."""
    from puma_impedance_env import PumaImpedanceVectorEnv

    env = gym.make("PumaImpedance-v0", sensor_noise=True)
    env.reset(seed=3)
    for _ in range(3):
        env.step(np.full(6, 5.0))
    env.unwrapped.np_random.standard_normal(5)  # e.g. an exploration scheme sharing the env's generator
    snapshot = puma_impedance_env.get_state(env)
    expected = env.unwrapped.np_random.random(4)
    fresh = gym.make("PumaImpedance-v0", sensor_noise=True)
    puma_impedance_env.set_state(fresh, snapshot)
    np.testing.assert_array_equal(fresh.unwrapped.np_random.random(4), expected)
    venv = PumaImpedanceVectorEnv(2, sensor_noise=True)
    venv.reset(seed=0)
    venv.set_state(snapshot, 1)
    np.testing.assert_array_equal(venv.np_random[1].random(4), expected)


def test_a_snapshot_of_unknown_seed_restores_np_random_seed_minus_one_and_keeps_the_generator():
    """Gymnasium's np_random_seed is -1 for a generator whose seed is unknown; reading it must not replace the
    restored generator (Gymnasium draws a new one when the seed is None)."""
    from dataclasses import replace

    env = gym.make("PumaImpedance-v0", sensor_noise=True)
    env.reset(seed=4)
    env.step(np.full(6, 5.0))
    snapshot = replace(env.unwrapped.get_state(), rng_seed=None)
    fresh = puma_impedance_env.PumaImpedanceEnv(sensor_noise=True)
    fresh.set_state(snapshot)
    assert fresh.np_random_seed == -1
    for _ in range(5):
        a, b = fresh.step(np.full(6, 7.0)), env.step(np.full(6, 7.0))
        np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(fresh.np_random.random(3), env.unwrapped.np_random.random(3))


def test_reward_weights_given_as_overrides_keep_the_other_current_weights():
    """Two dicts of overrides in a row: the second keeps what the first set; the reward is then -w_p ||p - p_t|| alone
    (the module doc's formula with w_o = w_v = 0)."""
    from puma_impedance_env import PumaImpedanceVectorEnv, RewardWeights

    env = gym.make("PumaImpedance-v0")
    env.reset(seed=0)
    env.unwrapped.reward_weights = {"orientation": 0.0}
    env.unwrapped.reward_weights = {"voltage": 0.0}
    assert env.unwrapped.reward_weights == RewardWeights(orientation=0.0, voltage=0.0)
    for _ in range(20):
        _, reward, _, _, info = env.step(np.full(6, 30.0))
    assert info["orientation_error"] > 1e-4 and info["voltage"].any()
    assert reward == pytest.approx(-100.0 * info["position_error"], rel=1e-12)
    venv = PumaImpedanceVectorEnv(2)
    venv.set_attr("reward_weights", {"orientation": 0.0})
    venv.set_attr("reward_weights", {"voltage": 0.0})
    assert venv.reward_weights == RewardWeights(orientation=0.0, voltage=0.0)
