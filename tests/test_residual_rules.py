"""The residual rule against independent computations.

``u = clip(base(s) + scale * clip(a, -1, 1), -v_max, v_max)`` held for ``action_repeat`` env steps, the rewards
and reward terms summed (the smoothness term by the formula of ``agents/README.md``), the rail and default scale
taken from the env, the restarts of batched ``ResidualPolicy`` rows (one row alone, the others untouched; or all
rows by a single flag), the agent observation's ``v_max`` and task period taken from the env, the conditions'
env parameters against the documented numbers, and the zero-initialized output layer of the residual policies.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from agents import AgentObservation, ResidualPolicy, ResidualWrapper
from agents.envs import condition_kwargs, make_residual_env
from controllers.registry import make_controller

ENV_ID = "PumaImpedance-v0"
TERMS = ("reward_position", "reward_orientation", "reward_voltage", "reward_voltage_rate")


class Recorder(gym.Wrapper):
    """Records every voltage the env receives."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.actions: list[np.ndarray] = []

    def step(self, action):
        self.actions.append(np.array(action, copy=True))
        return self.env.step(action)


# --- the executed voltages, the held action, the sums ----------------------------------------------
def test_wrapper_voltages_are_a_separate_fs_command_plus_scale_times_the_clipped_action_held_over_the_repeat() -> None:
    """Per motor scales, actions beyond [-1, 1], 4 env steps per agent step and an episode of 42 steps (the last
    agent step has 2): the env receives ``clip(fs(obs) + scale * clip(a), -60, 60)`` of a separately run FS
    controller, and the reward, the reward terms, the episode sums and the mean position error are the bare env's
    per-step values added up."""
    scale = np.array([5.0, 10.0, 15.0, 20.0, 25.0, 30.0])
    wrapper_env = Recorder(gym.make(ENV_ID, max_episode_steps=42))
    env = ResidualWrapper(wrapper_env, "fs", scale=scale, action_repeat=4)
    bare = gym.make(ENV_ID, max_episode_steps=42)
    fs = make_controller("fs", bare)
    env.reset(seed=0)
    obs, _ = bare.reset(seed=0)
    rng = np.random.default_rng(1)
    episode = dict.fromkeys(TERMS, 0.0)
    error_sum, steps, counts, done, first = 0.0, 0, [], False, True
    while not done:
        a = rng.uniform(-1.6, 1.6, 6).astype(np.float32)
        n_before = len(wrapper_env.actions)
        _, reward, terminated, truncated, info = env.step(a)
        total, sums, k = 0.0, dict.fromkeys(TERMS, 0.0), 0
        while k < 4 and not done:
            base, _ = fs.predict(obs, episode_start=np.array([first]), deterministic=True)
            first = False
            raw = np.asarray(base, np.float64) + scale * np.clip(a.astype(np.float64), -1.0, 1.0)
            u = np.clip(raw, -60.0, 60.0).astype(np.float32)
            np.testing.assert_array_equal(wrapper_env.actions[n_before + k], u)
            obs, r, term, trunc, bare_info = bare.step(u)
            total += float(r)
            for key in TERMS:
                sums[key] += bare_info[key]
            error_sum += bare_info["position_error"]
            steps += 1
            k += 1
            done = term or trunc
        counts.append(k)
        assert len(wrapper_env.actions) == n_before + k and info["env_steps"] == k
        assert reward == total and (terminated, truncated) == (term, trunc)
        for key in TERMS:
            episode[key] += sums[key]
            assert info[key] == sums[key] and info[f"episode_{key}"] == episode[key], key
        np.testing.assert_array_equal(info["base_voltage"], np.asarray(base, np.float64))
        np.testing.assert_array_equal(info["residual"], scale * np.clip(a.astype(np.float64), -1.0, 1.0))
        np.testing.assert_array_equal(info["saturated"], np.abs(raw) > 60.0)
        assert info["episode_mean_position_error"] == pytest.approx(error_sum / steps, rel=1e-12)
        np.testing.assert_array_equal(info["env_observation"], obs)
    assert counts == [4] * 10 + [2] and truncated and not terminated


def test_pure_rl_executes_scale_times_the_action_for_a_given_scale_and_defaults_to_the_envs_rail() -> None:
    """Without a base the env receives ``clip(scale * a)`` with the given scale (not the rail's); the default scale
    is the env's ``v_max`` (here 30 V), with a base 15 V."""
    env_30 = gym.make(ENV_ID, motor={"v_max": 30.0})
    assert ResidualWrapper(env_30, None).scale.tolist() == [30.0] * 6
    assert ResidualWrapper(env_30, "fs").scale.tolist() == [15.0] * 6
    a = np.array([1.0, -1.0, 0.5, -0.25, 0.1, 0.0], np.float32)
    cases = ((25.0, [25.0, -25.0, 12.5, -6.25, 2.5, 0.0]), (100.0, [60.0, -60.0, 50.0, -25.0, 10.0, 0.0]))
    for scale, expected in cases:
        recorder = Recorder(gym.make(ENV_ID))
        env = ResidualWrapper(recorder, None, scale=scale, action_repeat=3)
        env.reset(seed=0)
        *_, info = env.step(a)
        assert len(recorder.actions) == 3
        for u in recorder.actions:
            np.testing.assert_array_equal(u, np.array(expected, np.float32))
        np.testing.assert_array_equal(info["saturated"], [scale > 60.0, scale > 60.0, False, False, False, False])
        np.testing.assert_array_equal(info["base_voltage"], 0.0)
    # the rail is the env's: 50 V requested on a 30 V amplifier executes 30 V, flagged
    recorder = Recorder(gym.make(ENV_ID, motor={"v_max": 30.0}))
    env = ResidualWrapper(recorder, None, scale=50.0, action_repeat=1)
    env.reset(seed=0)
    *_, info = env.step(a)
    np.testing.assert_array_equal(recorder.actions[-1], np.array([30.0, -30.0, 25.0, -12.5, 5.0, 0.0], np.float32))
    np.testing.assert_array_equal(info["saturated"], [True, True, False, False, False, False])


def test_voltage_rate_term_follows_the_readme_formula_summed_over_the_agent_step_and_the_episode() -> None:
    """``-w mean_j |u_j(k) - u_j(k-1)| / v_max`` (``u(-1) = 0``) of the executed voltages, every env step, summed over
    the agent step (in ``info`` and in the reward) and the episode (``episode_reward_voltage_rate``)."""
    w = 5.0
    recorder = Recorder(gym.make(ENV_ID, max_episode_steps=23, reward_weights={"voltage_rate": w}))
    env = ResidualWrapper(recorder, "voltage", action_repeat=5)
    rng = np.random.default_rng(2)
    for seed in (0, 1):  # (the second episode starts again from u(-1) = 0)
        env.reset(seed=seed)
        previous, n_before, episode, done = np.zeros(6), len(recorder.actions), 0.0, False
        while not done:
            start = len(recorder.actions)
            _, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            done = terminated or truncated
            rate = 0.0
            for u in recorder.actions[start:]:
                u = u.astype(np.float64)
                rate += -w * np.mean(np.abs(u - previous)) / 60.0
                previous = u
            episode += rate
            assert rate < 0.0
            assert info["reward_voltage_rate"] == pytest.approx(rate, rel=1e-9)
            assert info["episode_reward_voltage_rate"] == pytest.approx(episode, rel=1e-9)
            assert reward == pytest.approx(sum(info[k] for k in TERMS), rel=1e-12)
        assert len(recorder.actions) - n_before == 23


# --- batched ResidualPolicy rows ---------------------------------------------------------------------
def test_a_batched_residual_policy_leaves_the_other_rows_episode_alone_when_one_row_restarts() -> None:
    """Two rows, 3 calls per agent step: row 1 restarts at a call where row 0 is between decisions; row 0 goes on
    exactly as a single policy that never saw row 1 (its held residual, its phase, its base)."""
    from gymnasium.vector import AutoresetMode

    from puma_impedance_env import PumaImpedanceVectorEnv

    class Agent:
        def __init__(self) -> None:
            self.W = np.random.default_rng(3).normal(0, 0.3, (6, 42))

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.tanh(np.asarray(observation) @ self.W.T).astype(np.float32), state

    venv = PumaImpedanceVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED, max_episode_steps=50)
    policy = ResidualPolicy(venv, Agent(), "fs", action_repeat=3)
    single_env = gym.make(ENV_ID, max_episode_steps=50)
    single = ResidualPolicy(single_env, Agent(), "fs", action_repeat=3)
    obs, _ = venv.reset(seed=[4, 5])
    s_obs, _ = single_env.reset(seed=4)
    for k in range(20):
        if k == 10:  # (10 % 3 = 1: row 0 holds its residual at this call)
            venv.reset(options={"reset_mask": np.array([False, True])}, seed=[None, 9])
            obs = venv.simulator.signals.astype(np.float32)
        action, _ = policy.predict(obs, episode_start=np.array([k == 0, k in (0, 10)]))
        s_action, _ = single.predict(s_obs, episode_start=np.array([k == 0]))
        np.testing.assert_allclose(action[0], s_action, rtol=0, atol=1e-9, err_msg=f"call {k}")
        obs, *_ = venv.step(action)
        s_obs, *_ = single_env.step(s_action)


def test_a_single_episode_start_flag_restarts_every_row_of_a_batched_residual_policy() -> None:
    """``episode_start`` given as one flag for N rows (``np.array([True])``) restarts all of them: after 5 calls
    and a reset of every env, the policy acts as a fresh one on the new episodes."""
    from gymnasium.vector import AutoresetMode

    from puma_impedance_env import PumaImpedanceVectorEnv

    W = np.random.default_rng(5).normal(0, 0.3, (6, 42))

    class Agent:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.tanh(np.asarray(observation) @ W.T).astype(np.float32), state

    def make() -> tuple:
        venv = PumaImpedanceVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED, max_episode_steps=50)
        return venv, ResidualPolicy(venv, Agent(), "fs", action_repeat=4)

    (venv, policy), (fresh_venv, fresh) = make(), make()
    obs, _ = venv.reset(seed=[1, 2])
    for k in range(5):
        obs, *_ = venv.step(policy.predict(obs, episode_start=np.array([k == 0]))[0])
    obs, _ = venv.reset(seed=[3, 4])
    fresh_obs, _ = fresh_venv.reset(seed=[3, 4])
    for k in range(6):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        expected, _ = fresh.predict(fresh_obs, episode_start=np.array([k == 0, k == 0]))
        np.testing.assert_array_equal(action, expected, err_msg=f"call {k}")
        obs, *_ = venv.step(action)
        fresh_obs, *_ = fresh_venv.step(expected)


# --- the agent observation's constants ----------------------------------------------------------------
def test_agent_observation_divides_by_the_envs_v_max_and_phases_with_its_period() -> None:
    """An env with a 30 V rail and a 3 s lap: ``base_voltage / 30`` and ``sin, cos(2 pi t / 3)``."""
    env = gym.make(ENV_ID, motor={"v_max": 30.0}, trajectory={"period": 3.0})
    observer = AgentObservation(env)
    obs, _ = env.reset(seed=0)
    obs = obs.copy()
    obs[0] = 0.7
    built = observer.build(obs, np.array([-30.0, -15.0, 0.0, 6.0, 15.0, 30.0]), np.zeros(6))
    np.testing.assert_allclose(built[observer.index["base_voltage"]], [-1.0, -0.5, 0.0, 0.2, 0.5, 1.0], rtol=1e-7)
    phase = 2 * np.pi * 0.7 / 3.0
    np.testing.assert_allclose(built[observer.index["phase"]], [np.sin(phase), np.cos(phase)], rtol=1e-6, atol=1e-7)


# --- conditions ------------------------------------------------------------------------------------------
def test_conditions_build_the_documented_plants_walls_and_noise() -> None:
    """agents/README.md: nominal 5 kN/m at 0.55 m without noise; randomized with sensor noise and randomization;
    stiff wall 20 kN/m at 0.53 m; soft wall 2 kN/m at 0.56 m; beyond ranges R and Km = Kb x1.4, link masses x1.3 on
    the nominal wall without noise; ``make_residual_env`` builds its env with the condition's arguments."""
    walls = {"nominal": (5.0e3, 0.55), "stiff_wall": (2.0e4, 0.53), "soft_wall": (2.0e3, 0.56),
             "beyond_ranges": (5.0e3, 0.55)}
    for condition, (stiffness, position) in walls.items():
        env = make_residual_env({"base": "fs"}, condition_kwargs(condition))
        assert isinstance(env, ResidualWrapper)
        _, info = env.reset(seed=7)
        wall = info["plant_parameters"]["wall"]
        assert (wall["stiffness"], wall["position"]) == (stiffness, position), condition
        assert env.unwrapped.config.sensor_noise is None, condition
    randomized = make_residual_env({"base": "fs"}, condition_kwargs("randomized"))
    assert randomized.unwrapped.config.sensor_noise is not None
    walls = {randomized.reset(seed=s)[1]["plant_parameters"]["wall"]["stiffness"] for s in range(3)}
    assert len(walls) == 3 and all(2.0e3 <= k <= 2.0e4 for k in walls)
    beyond = make_residual_env({"base": "fs"}, condition_kwargs("beyond_ranges")).unwrapped
    beyond.reset(seed=0)
    nominal, plant = beyond.config.nominal_plant, beyond.plant_parameters
    for name, factor in (("R", 1.4), ("Km", 1.4), ("Kb", 1.4), ("L", 1.0)):
        expected = factor * getattr(nominal.motor, name)
        np.testing.assert_allclose(getattr(plant.motor, name), expected, rtol=1e-12, err_msg=name)
    np.testing.assert_allclose(plant.link_mass_scale, 1.3, rtol=1e-12)


# --- the zero output layer ---------------------------------------------------------------------------------
def test_zero_last_linear_zeroes_only_the_last_linear_layer_and_refuses_a_module_without_one() -> None:
    import torch
    from torch import nn

    from agents.policies import zero_last_linear

    torch.manual_seed(0)
    module = nn.Sequential(nn.Linear(4, 5), nn.ReLU(), nn.Linear(5, 3))
    first = module[0].weight.detach().clone()
    last = zero_last_linear(module, bias=-1.5)
    assert last is module[2]
    assert torch.all(module[2].weight == 0.0) and torch.all(module[2].bias == -1.5)
    assert torch.equal(module[0].weight, first) and torch.any(first != 0.0)
    with pytest.raises(ValueError, match="no nn.Linear"):
        zero_last_linear(nn.Sequential(nn.ReLU()))
