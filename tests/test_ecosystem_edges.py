"""Gymnasium / Stable-Baselines3 ecosystem edges checked as a user would (no defect found: plain passing tests).

Kept tiny: a few hundred env steps, SB3 learns of at most 128 timesteps.
"""

from __future__ import annotations

import copy
import os
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.wrappers import vector as vector_wrappers

from agents import ResidualVecEnv, ResidualWrapper
from controllers import FourierSeriesImpedanceController, VoltageImpedanceController, make_controller
from puma_impedance_env.sb3_vec_env import PumaSB3VecEnv

torch.set_num_threads(1)

ENV_ID = "PumaImpedance-v0"
NOISY = dict(randomization=True, sensor_noise=True)


def _batched(n: int = 2, **kw):
    return gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)


# --- checkers ------------------------------------------------------------------------------------
def test_checkers_pass_with_randomization_and_noise() -> None:
    """Both checkers (their reset/step determinism checks included) on the randomized, noisy env and its residual face."""
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(gym.make(ENV_ID, **NOISY).unwrapped)
        sb3_check_env(gym.make(ENV_ID, **NOISY), warn=False)
        check_env(ResidualWrapper(gym.make(ENV_ID, **NOISY), "fs"), skip_render_check=True)
        sb3_check_env(ResidualWrapper(gym.make(ENV_ID, **NOISY), "voltage", action_repeat=1), warn=False)


# --- Gymnasium wrappers on the single env ---------------------------------------------------------
@pytest.mark.parametrize(
    "wrap",
    [
        lambda e: gym.wrappers.StickyAction(e, repeat_action_probability=0.1),
        lambda e: gym.wrappers.TimeAwareObservation(e),
        lambda e: gym.wrappers.NormalizeObservation(e),
        lambda e: gym.wrappers.FrameStackObservation(e, 3),
    ],
    ids=["StickyAction", "TimeAwareObservation", "NormalizeObservation", "FrameStackObservation"],
)
def test_falsifying_single_wrappers_are_refused_naming_them(wrap) -> None:
    env = wrap(gym.make(ENV_ID))
    name = type(env).__name__
    for make in (FourierSeriesImpedanceController, VoltageImpedanceController, ResidualWrapper):
        with pytest.raises(ValueError, match=name):
            make(env)


@pytest.mark.parametrize(
    "wrap",
    [
        lambda e: gym.wrappers.NormalizeReward(e),
        lambda e: gym.wrappers.ClipReward(e, -1.0, 1.0),
        lambda e: gym.wrappers.RecordEpisodeStatistics(e),
    ],
    ids=["NormalizeReward", "ClipReward", "RecordEpisodeStatistics"],
)
def test_reward_side_wrappers_are_accepted_and_leave_the_observations(wrap) -> None:
    """Wrappers of the reward only do not touch what a controller reads: accepted, same observations as the bare env."""
    wrapped, bare = wrap(gym.make(ENV_ID)), gym.make(ENV_ID)
    policies = [make_controller("fs", wrapped), make_controller("fs", bare)]
    obs = [wrapped.reset(seed=0)[0], bare.reset(seed=0)[0]]
    for _ in range(20):
        obs = [e.step(p.predict(o)[0])[0] for e, p, o in zip((wrapped, bare), policies, obs)]
        np.testing.assert_array_equal(obs[0], obs[1])
    ResidualWrapper(wrap(gym.make(ENV_ID)))  # accepted too


def test_time_limit_and_episode_statistics_under_the_residual_wrapper() -> None:
    env = ResidualWrapper(gym.wrappers.RecordEpisodeStatistics(gym.make(ENV_ID, max_episode_steps=25)))
    env.reset(seed=0)
    total, ends = 0.0, []
    for _ in range(3):
        _, reward, terminated, truncated, info = env.step(np.zeros(6, np.float32))
        total += reward
        ends.append((terminated, truncated))
    assert ends == [(False, False), (False, False), (False, True)]  # 10 + 10 + 5 env steps
    assert info["episode"]["l"] == 25
    assert info["episode"]["r"] == pytest.approx(total, rel=1e-12)


def test_residual_wrapper_spec_remakes_the_same_env() -> None:
    env = ResidualWrapper(gym.make(ENV_ID, wall_stiffness=1e4), base="voltage", scale=5.0, action_repeat=5)
    remade = gym.make(env.spec)
    assert isinstance(remade, ResidualWrapper) and remade.action_repeat == 5
    np.testing.assert_array_equal(env.reset(seed=0)[0], remade.reset(seed=0)[0])
    for _ in range(3):
        a, b = env.step(np.full(6, 0.2, np.float32)), remade.step(np.full(6, 0.2, np.float32))
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]


@pytest.mark.parametrize("copier", [copy.deepcopy, lambda e: pickle.loads(pickle.dumps(e))], ids=["deepcopy", "pickle"])
@pytest.mark.parametrize(
    "make",
    [
        lambda: gym.wrappers.NormalizeObservation(gym.make(ENV_ID, **NOISY)),
        lambda: gym.wrappers.NormalizeReward(gym.make(ENV_ID, **NOISY)),
        lambda: gym.wrappers.FrameStackObservation(gym.make(ENV_ID, **NOISY), 3),
    ],
    ids=["NormalizeObservation", "NormalizeReward", "FrameStackObservation"],
)
def test_copies_under_stateful_gymnasium_wrappers_continue_bit_for_bit(make, copier) -> None:
    env = make()
    env.reset(seed=3)
    action = np.full(6, 3.0, np.float32)
    for _ in range(5):
        env.step(action)
    twin = copier(env)
    for _ in range(5):
        a, b = env.step(action), twin.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]


# --- Gymnasium vector wrappers on the batched env --------------------------------------------------
def test_vector_episode_statistics_as_on_sync_vector_env() -> None:
    batched = vector_wrappers.RecordEpisodeStatistics(_batched(max_episode_steps=5, **NOISY))
    sync = vector_wrappers.RecordEpisodeStatistics(
        gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", max_episode_steps=5, **NOISY)
    )
    batched.reset(seed=0)
    sync.reset(seed=0)
    seen = 0
    for k in range(12):
        actions = np.random.default_rng(k).uniform(-60, 60, (2, 6)).astype(np.float32)
        a, b = batched.step(actions)[4], sync.step(actions)[4]
        assert ("episode" in a) == ("episode" in b)
        if "episode" in a:
            seen += 1
            np.testing.assert_array_equal(a["_episode"], b["_episode"])
            np.testing.assert_array_equal(a["episode"]["l"], b["episode"]["l"])
            np.testing.assert_allclose(a["episode"]["r"], b["episode"]["r"], rtol=1e-9)
    assert seen == 2


def test_vector_wrappers_refused_or_accepted_by_the_controllers() -> None:
    with pytest.raises(ValueError, match="NormalizeObservation"):
        make_controller("fs", vector_wrappers.NormalizeObservation(_batched()))
    for wrapper in (vector_wrappers.ClipAction, vector_wrappers.NormalizeReward):
        env = wrapper(_batched())
        policy = make_controller("fs", env)
        obs, _ = env.reset(seed=0)
        for _ in range(5):
            obs = env.step(policy.predict(obs)[0])[0]
        assert obs.shape == (2, 67) and obs.dtype == np.float32 and np.isfinite(obs).all()


# --- SB3 wrappers and learners ------------------------------------------------------------------
def test_sb3_wrappers_over_the_adaptors() -> None:
    from stable_baselines3.common.vec_env import VecFrameStack, VecMonitor, VecNormalize

    with pytest.raises(ValueError, match="VecNormalize"):
        make_controller("fs", VecNormalize(PumaSB3VecEnv(2, seed=0)))
    with pytest.raises(ValueError, match="VecFrameStack"):
        make_controller("fs", VecFrameStack(PumaSB3VecEnv(2, seed=0), 3))
    make_controller("fs", VecNormalize(PumaSB3VecEnv(2, seed=0), norm_obs=False))
    stacked = VecFrameStack(VecMonitor(ResidualVecEnv(2, seed=0, max_episode_steps=30)), 3)
    obs = stacked.reset()
    assert obs.shape == (2, 3 * 42) and obs.dtype == np.float32
    for _ in range(3):
        obs, reward, done, infos = stacked.step(np.zeros((2, 6), np.float32))
    assert done.all() and reward.dtype == np.float32
    assert infos[0]["episode"]["l"] == 3 and infos[0]["TimeLimit.truncated"]
    assert infos[0]["terminal_observation"].shape == (3 * 42,)


def test_ppo_and_sac_learn_with_callbacks_save_load_evaluate(tmp_path) -> None:
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.policies import ResidualActorCriticPolicy, ResidualSACPolicy

    env = VecMonitor(ResidualVecEnv(2, seed=0, max_episode_steps=100))
    evaluation = VecMonitor(ResidualVecEnv(1, seed=100, max_episode_steps=100))
    model = PPO(ResidualActorCriticPolicy, env, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(
        64,
        callback=[
            EvalCallback(evaluation, eval_freq=16, n_eval_episodes=1, best_model_save_path=str(tmp_path), verbose=0),
            CheckpointCallback(16, str(tmp_path)),
        ],
    )
    assert {"best_model.zip", "rl_model_32_steps.zip", "rl_model_64_steps.zip"} <= set(os.listdir(tmp_path))
    model.save(tmp_path / "ppo")
    loaded = PPO.load(tmp_path / "ppo", device="cpu")
    obs = env.reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    mean, std = evaluate_policy(loaded, evaluation, n_eval_episodes=1)
    assert np.isfinite(mean) and std == 0.0

    single = Monitor(ResidualWrapper(gym.make(ENV_ID, max_episode_steps=100)))
    sac = SAC(ResidualSACPolicy, single, learning_starts=10, batch_size=8, buffer_size=100, seed=0, device="cpu")
    sac.learn(20, callback=[EvalCallback(Monitor(ResidualWrapper(gym.make(ENV_ID, max_episode_steps=100))), eval_freq=10,
                                         n_eval_episodes=1, verbose=0),
                            CheckpointCallback(10, str(tmp_path), name_prefix="sac")])  # fmt: skip
    sac.save(tmp_path / "sac")
    mean, _ = evaluate_policy(SAC.load(tmp_path / "sac", device="cpu"), single, n_eval_episodes=1)
    assert np.isfinite(mean)


def test_controller_evaluate_policy_batched_equals_single() -> None:
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import VecMonitor

    batched = VecMonitor(PumaSB3VecEnv(2, seed=0, max_episode_steps=50))
    single = Monitor(gym.make(ENV_ID, max_episode_steps=50))
    rb, _ = evaluate_policy(make_controller("fs", batched), batched, n_eval_episodes=2, return_episode_rewards=True)
    rs, _ = evaluate_policy(make_controller("fs", single), single, n_eval_episodes=2, return_episode_rewards=True)
    np.testing.assert_allclose(rb, rs, rtol=1e-5)
    assert rs[0] == rs[1]  # the controller starts each episode afresh


# --- seeding, closing, rendering ------------------------------------------------------------------
def test_same_seeds_same_observations_on_every_face() -> None:
    def runs():
        single = gym.make(ENV_ID, **NOISY)
        out = [single.reset(seed=4)[0]] + [single.step(np.full(6, 5.0, np.float32))[0] for _ in range(5)]
        out.append(single.reset()[0])  # the next episode, unseeded, continues the generator
        sb3 = PumaSB3VecEnv(2, seed=4, max_episode_steps=3, **NOISY)
        out.append(sb3.reset())
        out += [sb3.step(np.full((2, 6), 5.0, np.float32))[0] for _ in range(5)]
        residual = ResidualVecEnv(2, seed=4, max_episode_steps=30, **NOISY)
        out.append(residual.reset())
        out += [residual.step(np.full((2, 6), 0.1, np.float32))[0] for _ in range(4)]
        return out

    for a, b in zip(runs(), runs()):
        np.testing.assert_array_equal(a, b)


def test_close_twice_and_render_without_mode_on_every_face() -> None:
    faces = [
        gym.make(ENV_ID),
        _batched(),
        PumaSB3VecEnv(2, seed=0),
        ResidualVecEnv(2, seed=0),
        ResidualWrapper(gym.make(ENV_ID)),
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for face in faces:
            if isinstance(face, gym.Env):
                face.reset(seed=0)
            else:
                face.reset() if not isinstance(face, gym.vector.VectorEnv) else face.reset(seed=0)
            assert face.render() is None
            face.close()
            face.close()


def test_frame_stacking_is_refused_as_a_change_of_the_observations() -> None:
    env = gym.wrappers.FrameStackObservation(gym.make("PumaImpedance-v0"), 2)
    with pytest.raises(ValueError, match="FrameStackObservation changes the observations the controller reads"):
        FourierSeriesImpedanceController(env)


def test_a_non_finite_residual_action_is_shown_as_given() -> None:
    env = ResidualWrapper(gym.make("PumaImpedance-v0"), base="fs")
    env.reset(seed=0)
    action = np.array([np.nan, 0.0, 0.0, 0.0, 0.0, 0.0], dtype=np.float32)
    with pytest.raises(ValueError, match=r"residual action must be finite, got \[nan, 0\.0, 0\.0, 0\.0, 0\.0, 0\.0\]"):
        env.step(action)
