"""Residual RL: wrapper semantics, zero-initialized policies, hyperparameters, statistics."""

from __future__ import annotations

import functools
import math
import operator
import warnings

import gymnasium as gym
import numpy as np
import pytest

from agents import AgentObservation, ResidualPolicy, ResidualVecEnv, ResidualWrapper
from agents.envs import SeedCycle, condition_kwargs
from agents.hyperparams import ALGORITHMS, ZooHyperparams, load_hyperparams
from agents.observation import AGENT_OBSERVATION_LAYOUT, OBSERVATION_CLIP
from puma_impedance_env.reporting import mean_ci
from controllers import FourierSeriesImpedanceController, VoltageImpedanceController
from puma_impedance_env.evaluation import run_episode

ENV_ID = "PumaImpedance-v0"


class Recorder(gym.Wrapper):
    """Records every action the env receives."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.actions: list[np.ndarray] = []

    def step(self, action):  # noqa: ANN001, ANN201
        self.actions.append(np.array(action, copy=True))
        return self.env.step(action)


class ConstantBase:
    """A base policy that always commands the same voltages (and records its calls)."""

    def __init__(self, voltage: np.ndarray) -> None:
        self.voltage = np.asarray(voltage, dtype=np.float32)
        self.calls = 0
        self.resets = 0
        self.starts: list[bool] = []
        self.times: list[float] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        self.calls += 1
        self.starts.append(bool(np.asarray(episode_start).reshape(-1)[0]))
        self.times.append(float(observation[0]))
        return self.voltage.copy(), state

    def reset(self) -> None:
        self.resets += 1


def _wrapped(base="fs", max_episode_steps=None, **kwargs):  # noqa: ANN001, ANN003, ANN202
    make_kwargs = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    recorder = Recorder(gym.make(ENV_ID, **make_kwargs, **kwargs.pop("env_kwargs", {})))
    return ResidualWrapper(recorder, base, **kwargs), recorder


# --- spaces and mapping -------------------------------------------------------------------------
def test_spaces_and_observation_layout() -> None:
    env, _ = _wrapped("fs")
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
    size = sum(n for _, n in AGENT_OBSERVATION_LAYOUT)
    assert env.observation_space.shape == (size,) and env.observation_space.dtype == np.float32
    assert env.observation_space.high[0] == OBSERVATION_CLIP
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    index = env.observer.index
    # at the reset the end effector sits on the target (up to float32 rounding of the pose), phase (sin, cos) = (0, 1)
    np.testing.assert_allclose(obs[index["position_error"]], 0.0, atol=0.01)
    np.testing.assert_allclose(obs[index["phase"]], [0.0, 1.0], atol=1e-7)
    np.testing.assert_array_equal(info["base_voltage"], 0.0)  # no base command applied yet
    np.testing.assert_array_equal(obs[index["base_voltage"]], 0.0)
    np.testing.assert_array_equal(obs[index["previous_action"]], 0.0)
    obs, *_, info = env.step(np.full(6, 0.5, np.float32))
    np.testing.assert_array_equal(obs[index["previous_action"]], 0.5)
    assert np.any(info["base_voltage"] != 0.0)
    np.testing.assert_allclose(obs[index["base_voltage"]], info["base_voltage"] / 60.0, rtol=1e-6)
    assert env.observation_space.contains(obs)


def test_action_mapping_clipping_and_saturation_flags() -> None:
    base = ConstantBase(np.array([50.0, -50.0, 0.0, 10.0, -10.0, 59.0]))
    env, rec = _wrapped(base, scale=15.0, action_repeat=1)
    env.reset(seed=0)
    a = np.array([1.0, -1.0, 0.5, -0.2, 3.0, 7.0], np.float32)  # beyond [-1, 1] is clipped
    _, _, _, _, info = env.step(a)
    expected = np.clip(base.voltage.astype(float) + 15.0 * np.clip(a.astype(float), -1, 1), -60, 60).astype(np.float32)
    np.testing.assert_array_equal(rec.actions[-1], expected)
    np.testing.assert_array_equal(info["voltage"], expected)
    np.testing.assert_array_equal(info["saturated"], [True, True, False, False, False, True])
    np.testing.assert_allclose(info["residual"], 15.0 * np.clip(a, -1, 1))
    # per-motor scale
    env2, rec2 = _wrapped(base, scale=[1, 2, 3, 4, 5, 6], action_repeat=1)
    env2.reset(seed=0)
    env2.step(np.full(6, -0.5, np.float32))
    np.testing.assert_allclose(rec2.actions[-1], base.voltage - 0.5 * np.arange(1, 7), rtol=1e-6)
    # pure RL: the whole rail
    env3, rec3 = _wrapped(None, action_repeat=1)
    env3.reset(seed=0)
    env3.step(np.array([1, -1, 0.5, 0, 0, 0], np.float32))
    np.testing.assert_array_equal(rec3.actions[-1], [60, -60, 30, 0, 0, 0])
    np.testing.assert_array_equal(env3.scale, 60.0)


def test_bad_parameters_and_actions_raise() -> None:
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="base must be"):
        ResidualWrapper(env, "pid")
    with pytest.raises(ValueError, match="scale"):
        ResidualWrapper(env, "fs", scale=0.0)
    with pytest.raises(ValueError, match="scale"):
        ResidualWrapper(env, "fs", scale=[1.0, 2.0])
    with pytest.raises(ValueError, match="action_repeat"):
        ResidualWrapper(env, "fs", action_repeat=0)
    with pytest.raises(ValueError, match="action_repeat"):
        ResidualWrapper(env, "fs", action_repeat=2.5)
    for repeat in (21, 10**12):  # (the interface's range, 50 Hz to 1 kHz, named in the message)
        with pytest.raises(ValueError, match=r"action_repeat \(env steps per agent step\) must be an integer in \[1, 20\]"):
            ResidualWrapper(env, "fs", action_repeat=repeat)
    assert ResidualWrapper(env, "fs", action_repeat=np.int64(20)).action_repeat == 20
    with pytest.raises(ValueError, match="base"):
        ResidualWrapper(env, object())
    for scale in ("15", True, 1e300, np.nan):  # (the env's rule: real numbers, each in its range)
        with pytest.raises(ValueError, match=r"scale must be .* in \(0, 120\] V"):
            ResidualWrapper(env, "fs", scale=scale)
    with pytest.raises(ValueError, match=r"unknown controller argument\(s\) \['bogus'\]"):
        ResidualWrapper(env, "fs", base_kwargs={"bogus": 1})
    for seed in ("1", 1.5, -1, True):
        with pytest.raises(ValueError, match="seed must be an integer >= 0"):
            ResidualVecEnv(2, "fs", seed=seed)
    for kwargs in ([1], "kp=1", {1: 2}):
        with pytest.raises(ValueError, match="base_kwargs must be a mapping"):
            ResidualWrapper(env, "fs", base_kwargs=kwargs)
    wrapped = ResidualWrapper(env, "fs")
    with pytest.raises(RuntimeError, match="reset"):
        wrapped.step(np.zeros(6))
    wrapped.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        wrapped.step(np.array([0, 0, np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match="6 entries"):
        wrapped.step(np.zeros(5))


def test_action_repeat_reward_sum_and_truncation() -> None:
    env, rec = _wrapped("voltage", action_repeat=10, max_episode_steps=23)
    bare = gym.make(ENV_ID, max_episode_steps=23)
    env.reset(seed=1)
    bare.reset(seed=1)
    rng = np.random.default_rng(0)
    steps, truncated, episode_position = [], False, 0.0
    while not truncated:
        n_before = len(rec.actions)
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        assert not terminated
        commands = rec.actions[n_before:]
        assert info["env_steps"] == len(commands)
        steps.append(len(commands))
        total, terms = 0.0, {"reward_position": 0.0, "reward_orientation": 0.0, "reward_voltage": 0.0}
        for u in commands:  # replay the same voltages on a bare env: rewards and terms add up
            _, r, _, _, bare_info = bare.step(u)
            total += r
            for k in terms:
                terms[k] += bare_info[k]
        assert reward == total
        for k, v in terms.items():
            assert info[k] == v
        np.testing.assert_array_equal(info["x"], bare_info["x"])
        episode_position += info["reward_position"]
        assert info["episode_reward_position"] == pytest.approx(episode_position, rel=1e-12)
    assert steps == [10, 10, 3]
    assert info["episode_mean_position_error"] > 0


def test_base_runs_once_at_the_start_of_every_env_step_and_resets() -> None:
    base = ConstantBase(np.full(6, 3.0))
    env, rec = _wrapped(base, action_repeat=4, max_episode_steps=10)
    obs, info = env.reset(seed=0)
    assert base.resets == 1 and base.calls == 0  # no call at a reset: the block is zero
    np.testing.assert_array_equal(info["base_voltage"], 0.0)
    np.testing.assert_array_equal(obs[env.observer.index["base_voltage"]], 0.0)
    obs, *_, info = env.step(np.zeros(6, np.float32))
    assert len(rec.actions) == 4 and base.calls == 4  # one call per env step, on the observation it is for
    np.testing.assert_array_equal(info["base_voltage"], 3.0)  # the command applied at the last env step
    np.testing.assert_allclose(obs[env.observer.index["base_voltage"]], 3.0 / 60.0, rtol=1e-7)
    done = False
    while not done:
        *_, terminated, truncated, _ = env.step(np.zeros(6, np.float32))
        done = terminated or truncated
    assert len(rec.actions) == 10 and base.calls == 10  # none at the end of an agent step or episode
    assert base.starts == [True] + [False] * 9
    assert base.times == [float(np.float32(k * 1e-3)) for k in range(10)]  # (float32 observations)
    env.reset(seed=0)
    assert base.resets == 2
    env.step(np.zeros(6, np.float32))
    assert base.starts[10:] == [True, False, False, False]


@pytest.mark.parametrize("name,cls", [("fs", FourierSeriesImpedanceController), ("voltage", VoltageImpedanceController)])
def test_zero_residual_is_bit_for_bit_the_base_controller(name: str, cls: type) -> None:
    """A full 4 s episode: the wrapped run with a = 0 executes exactly the bare controller's voltages."""
    bare_env = gym.make(ENV_ID)
    record = run_episode(bare_env, cls(bare_env), seed=0)
    env, rec = _wrapped(name)
    env.reset(seed=0)
    rewards, done = [], False
    while not done:
        _, r, terminated, truncated, info = env.step(np.zeros(6, np.float32))
        rewards.append(r)
        done = terminated or truncated
    commands = np.array(rec.actions)
    assert commands.shape == (4000, 6) and truncated and not terminated
    np.testing.assert_array_equal(commands.astype(np.float64), record.voltage)
    np.testing.assert_array_equal(info["x"], record.x[-1])
    np.testing.assert_array_equal(info["saturated"], record.saturated[-1])
    # the episode's mean ||p - p_t|| over all 4,000 env steps (not over its agent steps)
    per_step = np.linalg.norm(record.x[:, :3] - record.x_t[:, :3], axis=1)
    assert info["episode_mean_position_error"] == pytest.approx(per_step.mean(), rel=1e-9)
    # left-to-right float additions, as the wrapper accumulates them (Python >= 3.12's sum() compensates rounding)
    per_agent_step = [functools.reduce(operator.add, (float(r) for r in chunk), 0.0) for chunk in record.reward.reshape(400, 10)]
    assert rewards == per_agent_step
    # the deployment view with no agent is the bare controller too
    policy_env = gym.make(ENV_ID)
    replay = run_episode(policy_env, ResidualPolicy(policy_env, None, name), seed=0)
    np.testing.assert_array_equal(replay.voltage, record.voltage)
    np.testing.assert_array_equal(replay.x, record.x)
    # the env's amplifier flags the saturation of the requested voltages, as for the bare controller
    np.testing.assert_array_equal(replay.saturated, record.saturated)
    assert name == "fs" or record.saturated.mean() > 0.05  # (the voltage law saturates: the flags are exercised)


class ScriptedAgent:
    """A deterministic 'agent': a fixed linear map of the agent observation."""

    def __init__(self, size: int) -> None:
        self.W = np.random.default_rng(3).normal(0, 0.3, (6, size))

    def predict(self, observation, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        return np.tanh(self.W @ observation).astype(np.float32), state


def test_residual_policy_replays_the_wrapped_rollout() -> None:
    env, rec = _wrapped("fs", action_repeat=7, max_episode_steps=300, env_kwargs=condition_kwargs("randomized"))
    agent = ScriptedAgent(env.observation_space.shape[0])
    obs, _ = env.reset(seed=5)
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(agent.predict(obs)[0])
        done = terminated or truncated
    policy_env = gym.make(ENV_ID, max_episode_steps=300, **condition_kwargs("randomized"))
    replay = run_episode(policy_env, ResidualPolicy(policy_env, agent, "fs", action_repeat=7), seed=5)
    np.testing.assert_array_equal(np.array(rec.actions, dtype=np.float64), replay.action)


def test_residual_policy_takes_deterministic_per_call_and_checks_num_envs() -> None:
    class Recorder(ScriptedAgent):
        def predict(self, observation, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
            self.asked = deterministic
            return super().predict(observation, state, episode_start, deterministic)

    env = gym.make(ENV_ID)
    agent = Recorder(42)
    policy = ResidualPolicy(env, agent, "fs")
    obs, _ = env.reset(seed=0)
    policy.predict(obs)
    assert agent.asked is True  # (the constructor's default)
    policy.reset()
    policy.predict(obs, deterministic=False)  # (evaluate_policy(..., deterministic=False) asks this way)
    assert agent.asked is False
    for bad in (2.5, True, 0):
        with pytest.raises(ValueError, match="num_envs"):
            ResidualPolicy(env, agent, "fs", num_envs=bad)


def test_seeding_and_determinism_under_randomization() -> None:
    def rollout(seed: int) -> np.ndarray:
        env, _ = _wrapped("fs", max_episode_steps=200, env_kwargs=condition_kwargs("randomized"))
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(5):
            obs, *_ = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            out.append(obs)
        return np.array(out)

    np.testing.assert_array_equal(rollout(11), rollout(11))
    assert not np.array_equal(rollout(11), rollout(12))


def test_seed_cycle_covers_the_same_held_out_set() -> None:
    env = SeedCycle(gym.make(ENV_ID, randomization=True), [7, 8])
    walls = [env.reset()[1]["plant_parameters"]["wall"]["position"] for _ in range(4)]
    assert walls[0] == walls[2] and walls[1] == walls[3] and walls[0] != walls[1]
    with pytest.raises(ValueError):
        SeedCycle(env, [])


def test_check_env_gymnasium_and_sb3() -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(ResidualWrapper(gym.make(ENV_ID), "fs"), skip_render_check=True)
        sb3_check_env(ResidualWrapper(gym.make(ENV_ID), "voltage"), warn=False)
        sb3_check_env(ResidualWrapper(gym.make(ENV_ID), None), warn=False)


def test_agent_observation_is_scaled_and_clipped() -> None:
    env = gym.make(ENV_ID)
    observer = AgentObservation(env)
    obs, _ = env.reset(seed=0)
    reference = observer.build(obs, np.full(6, 30.0), np.zeros(6))
    obs = obs.copy()
    obs[env.unwrapped.obs_index["x_t"]][0] += 0.005  # 5 mm ahead
    obs[env.unwrapped.obs_index["f_ext"]][0] = 1e6
    built = observer.build(obs, np.full(6, 30.0), np.zeros(6))
    shift = built[observer.index["position_error"]][0] - reference[observer.index["position_error"]][0]
    assert shift == pytest.approx(0.5, rel=1e-4)
    assert built[observer.index["force"]][0] == OBSERVATION_CLIP
    np.testing.assert_allclose(built[observer.index["base_voltage"]], 0.5)


def test_agent_observation_blocks_from_a_hand_made_observation() -> None:
    """Every block of the agent observation from an env observation with distinct values in every field, against
    the module docstring's definitions written out by hand (errors to x_t with the angles wrapped, their rates
    x_t' - x', the tip's linear velocity, q', the normal force, the currents, sin/cos of the task phase)."""
    from puma_impedance_env import OBS_INDEX

    # the scales of the module docstring's table, written out (not read from the code)
    scales = {"position_error": 0.01, "orientation_error": 0.01, "position_error_rate": 0.1, "orientation_error_rate": 1.0,
              "velocity": 1.0, "joint_velocity": 5.0, "force": 50.0, "current": 10.0}  # fmt: skip

    env = gym.make(ENV_ID)
    observer = AgentObservation(env)
    obs = np.zeros(67)
    for name, where in OBS_INDEX.items():  # (each field its own values, none equal to another field's)
        obs[where] = 0.001 * (where.start + np.arange(where.stop - where.start)) + 0.0001 * len(name)
    obs[OBS_INDEX["time"]] = 0.3
    x = obs[OBS_INDEX["x"]]
    x[3:] = [3.1, -3.1, 0.2]
    obs[OBS_INDEX["x_t"].start + 3 : OBS_INDEX["x_t"].stop] = [-3.1, 3.1, 0.25]  # 2 pi - 0.2 apart: wrapped to -0.083
    base_v, previous = np.linspace(-30, 30, 6), np.linspace(-0.5, 0.5, 6)
    built = observer.build(obs, base_v, previous).astype(np.float64)
    x_t, dx, dx_t = obs[OBS_INDEX["x_t"]], obs[OBS_INDEX["dx"]], obs[OBS_INDEX["dx_t"]]
    angle = (x_t[3:] - x[3:] + np.pi) % (2 * np.pi) - np.pi
    phase = 2 * np.pi * 0.3 / env.unwrapped.config.trajectory.period
    expected = {
        "position_error": (x_t[:3] - x[:3]) / scales["position_error"],
        "orientation_error": angle / scales["orientation_error"],
        "position_error_rate": (dx_t[:3] - dx[:3]) / scales["position_error_rate"],
        "orientation_error_rate": (dx_t[3:] - dx[3:]) / scales["orientation_error_rate"],
        "velocity": dx[:3] / scales["velocity"],
        "joint_velocity": obs[OBS_INDEX["dq"]] / scales["joint_velocity"],
        "force": obs[OBS_INDEX["f_ext"]][:1] / scales["force"],
        "current": obs[OBS_INDEX["current"]] / scales["current"],
        "base_voltage": base_v / 60.0,
        "previous_action": previous,
        "phase": [np.sin(phase), np.cos(phase)],
    }
    assert sorted(expected) == sorted(observer.index)
    for name, value in expected.items():
        np.testing.assert_allclose(built[observer.index[name]], value, rtol=1e-6, atol=1e-7, err_msg=name)
    assert abs(built[observer.index["orientation_error"]][0] * 0.01 - (2 * np.pi - 6.2)) < 1e-6


def test_agent_observation_batch_is_the_single_build_row_by_row() -> None:
    env = gym.make(ENV_ID)
    observer = AgentObservation(env)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(5)
    batch = (obs[None, :] * (1.0 + rng.normal(0.0, 0.3, (9, obs.size)))).astype(np.float32)
    batch[:, 0] = rng.uniform(0.0, 4.0, 9)  # times: phases all around the circle
    base_v, previous = rng.uniform(-70, 70, (9, 6)), rng.uniform(-1, 1, (9, 6))
    built = observer.build_batch(batch, base_v, previous)
    assert built.shape == (9, observer.size) and built.dtype == np.float32
    for i in range(9):
        np.testing.assert_array_equal(built[i], observer.build(batch[i], base_v[i], previous[i]))


# --- policies with a zero output layer -------------------------------------------------------------
@pytest.mark.parametrize("algo", ALGORITHMS)
def test_untrained_residual_policies_act_exactly_zero(algo: str) -> None:
    import torch

    from agents.training import algorithm_class

    torch.set_num_threads(1)
    hp = load_hyperparams(algo)
    env = ResidualWrapper(gym.make(ENV_ID), "fs")
    kwargs = {k: v for k, v in hp.algo_kwargs.items() if k in ("policy_kwargs",)}
    model = algorithm_class(algo)(hp.policy, env, seed=0, device="cpu", **kwargs)
    obs = np.random.default_rng(0).uniform(-3, 3, (16, env.observation_space.shape[0])).astype(np.float32)
    action, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(action, 0.0)
    if algo != "td3":  # TD3's actor is deterministic (exploration noise is added by the algorithm)
        stochastic, _ = model.predict(obs, deterministic=False)
        assert np.all(np.abs(stochastic) <= 1.0) and np.any(stochastic != 0.0)
    if algo == "sac":
        assert torch.all(model.actor.log_std.bias == -1.0)
    if algo == "td3":
        for p, q in zip(model.actor.parameters(), model.actor_target.parameters()):
            assert torch.equal(p, q)


# --- hyperparameters and statistics ---------------------------------------------------------------
@pytest.mark.parametrize("algo", ALGORITHMS)
def test_shipped_hyperparameter_files(algo: str) -> None:
    hp = load_hyperparams(algo)
    assert hp.n_timesteps > 0 and hp.wrapper_kwargs["base"] == "fs"
    assert hp.wrapper_kwargs["action_repeat"] == 10
    assert isinstance(hp.algo_kwargs["policy_kwargs"], dict)
    if algo == "td3":
        assert hp.algo_kwargs["action_noise"] is not None


def test_hyperparameter_values_are_checked_and_parsed() -> None:
    """The values SB3 takes unchecked (or checks only mid-training) are refused by name; the Zoo's text forms parse."""
    from agents.hyperparams import check_hyperparameters

    for key, value in (("gamma", 2), ("batch_size", -1), ("train_freq", 0), ("train_freq", [2, "week"]),
                       ("use_sde", "maybe"), ("sde_sample_freq", "abc"), ("stats_window_size", 0),
                       ("ent_coef", -1), ("ent_coef", "auto_-1"), ("learning_rate", "abc"), ("learning_rate", "lin_-1"),
                       ("target_kl", 0), ("policy_kwargs", 5)):  # fmt: skip
        with pytest.raises(ValueError, match=key):
            check_hyperparameters({key: value})
    parsed = check_hyperparameters({"policy_kwargs": "dict(net_arch=[32, 32])", "learning_rate": "lin_1e-3",
                                    "train_freq": [1, "episode"], "ent_coef": "auto_0.1", "target_kl": None})  # fmt: skip
    assert parsed["policy_kwargs"] == {"net_arch": [32, 32]} and parsed["train_freq"] == (1, "episode")
    assert parsed["learning_rate"](0.5) == pytest.approx(5e-4) and parsed["ent_coef"] == "auto_0.1"


def test_hyperparameter_errors() -> None:
    with pytest.raises(ValueError, match="algo"):
        load_hyperparams("dqn")
    with pytest.raises(ValueError, match="not supported"):
        ZooHyperparams.from_dict("sac", {"n_timesteps": 10, "policy": "MlpPolicy", "normalize": True})
    with pytest.raises(ValueError, match="ResidualWrapper"):
        ZooHyperparams.from_dict("sac", {"n_timesteps": 10, "policy": "MlpPolicy", "env_wrapper": "x.Y"})
    with pytest.raises(ValueError, match="only dict"):
        ZooHyperparams.from_dict("sac", {"n_timesteps": 10, "policy": "MlpPolicy", "policy_kwargs": "__import__('os')"})
    hp = ZooHyperparams.from_dict("ppo", {"n_timesteps": "1e4", "policy": "MlpPolicy", "learning_rate": "lin_1e-3"})
    assert hp.n_timesteps == 10000 and hp.algo_kwargs["learning_rate"](0.5) == pytest.approx(5e-4)


def test_mean_ci() -> None:
    est = mean_ci([1.0, 2.0, 3.0])
    assert est.mean == 2.0 and est.n == 3
    assert est.half_width == pytest.approx(4.302652729911275 * 1.0 / math.sqrt(3))
    assert math.isnan(mean_ci([1.0]).half_width)
    assert mean_ci([]).n == 0
    with pytest.raises(ValueError):
        mean_ci([1.0, float("nan")])
    with pytest.raises(ValueError):
        mean_ci([1.0], confidence=1.5)


class BatchScriptedAgent(ScriptedAgent):
    """:class:`ScriptedAgent` answering one observation (42,) or a batch (N, 42) row by row."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        return np.tanh(np.asarray(observation) @ self.W.T).astype(np.float32), state


def test_batched_residual_evaluation_equals_episode_by_episode():
    from agents.evaluation import evaluate_episodes

    agent = BatchScriptedAgent(42)
    factory = lambda env: ResidualPolicy(env, agent, "fs", action_repeat=7)  # noqa: E731
    batched = evaluate_episodes(factory, 3, 0, "randomized", batched=True)
    single = evaluate_episodes(factory, 3, 0, "randomized", batched=False)
    assert [e["seed"] for e in batched] == [e["seed"] for e in single]
    for b, s in zip(batched, single):
        for key in ("return", "rms_error_target", "rms_error_reference", "peak_force", "mean_voltage_step"):
            assert b[key] == pytest.approx(s[key], rel=1e-6, abs=1e-12), key
    # the residual is really applied (not the base alone)
    base = evaluate_episodes(lambda env: ResidualPolicy(env, None, "fs", action_repeat=7), 1, 0, "randomized")
    assert abs(base[0]["return"] - batched[0]["return"]) > 1.0


def test_batched_residual_policy_restarts_rows_on_their_own():
    from gymnasium.vector import AutoresetMode

    from puma_impedance_env import PumaImpedanceVectorEnv

    venv = PumaImpedanceVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED, max_episode_steps=50)
    policy = ResidualPolicy(venv, BatchScriptedAgent(42), "fs", action_repeat=3)
    single_env = gym.make(ENV_ID, max_episode_steps=50)
    single = ResidualPolicy(single_env, BatchScriptedAgent(42), "fs", action_repeat=3)
    obs, _ = venv.reset(seed=[4, 5])
    start = np.ones(2, bool)
    for _ in range(10):
        action, _ = policy.predict(obs, episode_start=start)
        start[:] = False
        obs, *_ = venv.step(action)
    venv.reset(options={"reset_mask": np.array([False, True])}, seed=[None, 9])
    obs = venv.simulator.signals.astype(np.float32)
    s_obs, _ = single_env.reset(seed=9)
    for k in range(7):  # row 1 restarts its agent-step phase and base; it matches a fresh single policy
        action, _ = policy.predict(obs, episode_start=np.array([False, k == 0]))
        s_action, _ = single.predict(s_obs, episode_start=np.array([k == 0]))
        np.testing.assert_allclose(action[1], s_action, rtol=0, atol=1e-9)
        obs, *_ = venv.step(action)
        s_obs, *_ = single_env.step(s_action)


# --- the rail, the clip, restarts without episode_start, gSDE, metric summaries, held-out seeds -----
def test_a_command_exactly_at_the_rail_is_not_saturated_and_actions_below_minus_one_are_clipped() -> None:
    """The wrapper flags saturation as the bare env's amplifier does (only a request beyond the rail): a
    base + scale * a landing exactly on +-v_max executes unchanged and is not flagged; an action below -1
    counts as -1 (the residual is bounded on both sides)."""
    base = ConstantBase(np.array([45.0, -45.0, 0.0, 0.0, 10.0, 0.0]))
    env, rec = _wrapped(base, scale=15.0, action_repeat=1)
    env.reset(seed=0)
    a = np.array([1.0, -1.0, -3.0, -1.0, -7.0, 0.0], np.float32)
    _, _, _, _, info = env.step(a)
    expected = np.array([60.0, -60.0, -15.0, -15.0, -5.0, 0.0])  # by hand: 45 + 15, -45 - 15, 0 - 15, ..., 10 - 15
    np.testing.assert_array_equal(rec.actions[-1], expected.astype(np.float32))
    bare = gym.make(ENV_ID)
    bare.reset(seed=0)
    *_, bare_info = bare.step(expected.astype(np.float32))  # the amplifier's own verdict on the same request
    np.testing.assert_array_equal(bare_info["saturated"], False)
    np.testing.assert_array_equal(info["saturated"], bare_info["saturated"])
    np.testing.assert_allclose(info["residual"], [15.0, -15.0, -15.0, -15.0, -15.0, 0.0])


def test_residual_policy_without_episode_start_restarts_at_time_zero() -> None:
    """Called without ``episode_start`` (as a plain 1 kHz controller), the policy starts a new episode when the
    observation's time is 0: after a reset mid agent step it acts as a fresh policy does on the new episode."""
    agent = ScriptedAgent(42)
    env = gym.make(ENV_ID)
    policy = ResidualPolicy(env, agent, "fs", action_repeat=3)
    obs, _ = env.reset(seed=1)
    for _ in range(5):  # (5 calls: mid agent step, the FS base's reference model moved)
        obs, *_ = env.step(policy.predict(obs)[0])
    fresh_env = gym.make(ENV_ID)
    fresh = ResidualPolicy(fresh_env, agent, "fs", action_repeat=3)
    obs, _ = env.reset(seed=2)
    fresh_obs, _ = fresh_env.reset(seed=2)
    for _ in range(7):
        action, _ = policy.predict(obs)
        expected, _ = fresh.predict(fresh_obs, episode_start=np.array([fresh_obs[0] == 0.0]))
        np.testing.assert_array_equal(action, expected)
        obs, *_ = env.step(action)
        fresh_obs, *_ = fresh_env.step(expected)


def test_agent_observation_clips_large_negative_entries() -> None:
    env = gym.make(ENV_ID)
    observer = AgentObservation(env)
    obs, _ = env.reset(seed=0)
    obs = obs.copy()
    obs[env.unwrapped.obs_index["x_t"]][0] -= 1.0  # 1 m behind: -100 scaled
    built = observer.build(obs, np.full(6, -600.0), np.zeros(6))  # base -10 v_max
    assert built[observer.index["position_error"]][0] == -OBSERVATION_CLIP
    np.testing.assert_array_equal(built[observer.index["base_voltage"]], -OBSERVATION_CLIP)


def test_residual_sac_policy_passes_log_std_init_on_with_gsde() -> None:
    import torch
    from stable_baselines3 import SAC

    from agents.policies import ResidualSACPolicy

    torch.set_num_threads(1)
    env = ResidualWrapper(gym.make(ENV_ID), "fs")
    model = SAC(ResidualSACPolicy, env, seed=0, device="cpu", use_sde=True,
                policy_kwargs={"log_std_init": -2.0, "net_arch": [16]})  # fmt: skip
    assert torch.all(model.actor.log_std == -2.0)  # (SB3's own default would be -3)
    action, _ = model.predict(np.zeros((3, 42), np.float32), deterministic=True)
    np.testing.assert_array_equal(action, 0.0)


def test_scalar_metrics_summarize_per_motor_lists_by_their_mean_and_max() -> None:
    from agents.evaluation import scalar_metrics

    out = scalar_metrics({"saturation_percent": [0.0, 50.0, 10.0, 0.0, 0.0, 6.0], "return": -3, "steps": 4000,
                          "termination_reason": "", "first_contact_time": None, "flag": True})  # fmt: skip
    assert out == {"saturation_percent_mean": 11.0, "saturation_percent_max": 50.0, "return": -3.0, "steps": 4000.0}


def test_evaluation_episodes_run_on_the_held_out_seeds() -> None:
    """Episode j of ``evaluate_episodes(..., seed=s)`` is the single-env episode reset with HELD_OUT_SEED + s + j."""
    from agents.envs import HELD_OUT_SEED, make_env
    from agents.evaluation import evaluate_episodes
    from controllers.registry import make_controller

    rows = evaluate_episodes(lambda env: make_controller("voltage", env), 2, 3, "randomized")
    assert [r["seed"] for r in rows] == [HELD_OUT_SEED + 3, HELD_OUT_SEED + 4]
    env = make_env(condition_kwargs("randomized"))
    record = run_episode(env, make_controller("voltage", env), seed=HELD_OUT_SEED + 4)
    assert rows[1]["return"] == pytest.approx(float(record.reward.sum()), rel=1e-6)
    assert rows[0]["return"] != pytest.approx(rows[1]["return"], rel=1e-3)  # (the plants differ)
