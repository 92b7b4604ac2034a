"""The batched residual VecEnv against SB3's DummyVecEnv of residual wrappers; its interface; short SB3 runs."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

from agents.residual import ResidualWrapper
from agents.residual_vec import WRAPPER_INFO_KEYS, ResidualVecEnv
from puma_impedance_env import ENV_ID, OBS_SIZE

#: infos: the plants match to 1e-12 (the batched kinematics sum in another order); the force is k_e times it
TOL = 1e-9
#: episode ends at different inner steps of an agent step in different envs (mid-repeat terminations) and
#: short episodes (truncations): a joint speed bound that the FS base reaches when the random residual of
#: envs 0 and 1 helps it (env 2 gets none), a wall close to the start and a penetration bound
SPEED = dict(max_joint_velocity=2.6)
WALL = dict(wall_position=0.42, max_penetration=0.02)
RANDOMIZED = dict(randomization=True, sensor_noise=True)
ACTION_SCALE = np.array([1.0, 1.0, 0.0])[:, None]


def _pair(n: int, seed: int, base: Any, max_episode_steps: int, repeat: int, **kwargs: Any):  # noqa: ANN202
    ours = ResidualVecEnv(n, base=base, action_repeat=repeat, seed=seed, max_episode_steps=max_episode_steps, **kwargs)
    dummy = DummyVecEnv(
        [
            lambda: ResidualWrapper(gym.make(ENV_ID, max_episode_steps=max_episode_steps, **kwargs), base, action_repeat=repeat)
            for _ in range(n)
        ]
    )
    dummy.seed(seed)
    return ours, dummy


def _assert_same_observation(a: np.ndarray, b: np.ndarray, where: str) -> None:
    """float32 observations: the float32 roundings of signals that agree to about 1e-12 (batched against single
    kinematics), so equal but for a rare flip of the last bits (a few float32 ulps; absolutely near zero)."""
    np.testing.assert_allclose(a, b, rtol=3e-7, atol=1e-9, err_msg=where)


def _deviation(a: dict[str, Any], b: dict[str, Any], where: str) -> float:
    """Same keys, same types, equal values (floats to TOL, relative or absolute); returns the largest deviation."""
    assert set(a) == set(b), f"{where}: {sorted(set(a) ^ set(b))}"
    worst = 0.0
    for key, y in b.items():
        x = a[key]
        if isinstance(y, dict):
            worst = max(worst, _deviation(x, y, f"{where}/{key}"))
        elif isinstance(y, np.ndarray) and y.dtype == np.float32:  # terminal agent observations
            assert type(x) is type(y) and x.dtype == y.dtype, f"{where}: {key}: {type(x)} vs {type(y)}"
            _assert_same_observation(x, y, f"{where}: {key}")
        elif isinstance(y, (str, bool, int, np.bool_)) or (isinstance(y, np.ndarray) and y.dtype == np.bool_):
            # flags, counts, reasons exactly
            assert type(x) is type(y), f"{where}: {key}: {type(x)} vs {type(y)}"
            np.testing.assert_array_equal(x, y, err_msg=f"{where}: {key}")
        else:
            assert np.shape(x) == np.shape(y) and np.asarray(x).dtype == np.asarray(y).dtype, f"{where}: {key}"
            scale = np.maximum(1.0, np.abs(y))
            dev = float(np.max(np.abs(np.asarray(x) - np.asarray(y)) / scale)) if np.size(y) else 0.0
            tol = 2e4 * TOL if key.startswith("f_ext") else TOL
            assert dev <= tol, f"{where}: {key}: {x} vs {y}"
            worst = max(worst, dev)
    return worst


@pytest.mark.parametrize(
    "base, max_episode_steps, repeat, kwargs",
    [
        ("fs", 200, 10, SPEED),
        ("fs", 205, 10, {**WALL, **RANDOMIZED}),
        ("voltage", 97, 7, {**WALL, **RANDOMIZED}),
        (None, 60, 10, {}),
    ],
    ids=["fs-nominal-200", "fs-randomized-205", "voltage-randomized-97/7", "none-nominal-60"],
)
def test_matches_dummy_vec_env_of_residual_wrappers(base: Any, max_episode_steps: int, repeat: int, kwargs: dict) -> None:
    n = 3
    ours, dummy = _pair(n, 7, base, max_episode_steps, repeat, **kwargs)
    obs_a, obs_b = ours.reset(), dummy.reset()
    _assert_same_observation(obs_a, obs_b, "reset")
    for i in range(n):
        _deviation(ours.reset_infos[i], dummy.reset_infos[i], f"reset {i}")
    rng = np.random.default_rng(0)
    counts = {"terminated": 0, "truncated": 0}
    inner_steps = set()  # at which env step of the agent step episodes terminated
    worst = 0.0
    agent_steps = 2 * -(-max_episode_steps // repeat) + 5  # more than two episodes of every env
    for t in range(agent_steps):
        actions = (ACTION_SCALE * rng.uniform(-1, 1, (n, 6))).astype(np.float32)
        obs_a, rew_a, done_a, infos_a = ours.step(actions)
        obs_b, rew_b, done_b, infos_b = dummy.step(actions)
        where = f"agent step {t}"
        _assert_same_observation(obs_a, obs_b, where)
        assert obs_a.dtype == obs_b.dtype and rew_a.dtype == rew_b.dtype and done_a.dtype == done_b.dtype
        np.testing.assert_array_max_ulp(rew_a, rew_b, maxulp=1)  # float32 of float64 sums equal to ~1e-12
        np.testing.assert_array_equal(done_a, done_b, err_msg=where)
        for i in range(n):
            worst = max(worst, _deviation(infos_a[i], infos_b[i], f"{where}, env {i}"))
            if done_b[i]:
                worst = max(worst, _deviation(ours.reset_infos[i], dummy.reset_infos[i], f"{where}, reset {i}"))
                late = infos_b[i]["TimeLimit.truncated"]
                counts["truncated" if late else "terminated"] += 1
                if not late:
                    inner_steps.add(infos_b[i]["env_steps"])
    assert worst < TOL
    # truncations, and terminations at different inner steps of agent steps (the others envs held meanwhile)
    assert counts["truncated"] >= 2, counts
    if base is not None:
        assert len(inner_steps) >= 2 and min(inner_steps) < repeat, (counts, inner_steps)
    assert set(WRAPPER_INFO_KEYS) <= set(infos_a[0])


def test_interface_and_errors() -> None:
    from stable_baselines3.common.monitor import Monitor

    env = ResidualVecEnv(2, base="fs", seed=3, max_episode_steps=50, info_keys=("episode_reward_position",))
    assert env.num_envs == 2 and env.observation_space.shape == (42,) and env.action_space.shape == (6,)
    assert env.get_attr("action_repeat") == [10, 10] and env.get_attr("base_name", indices=[1]) == ["fs"]
    assert env.get_attr("observation_space")[0] == env.observation_space
    assert env.get_attr("dt") == [1e-3, 1e-3] and env.get_attr("render_mode") == [None, None]
    assert env.env_method("get_wrapper_attr", "scale", indices=0)[0].tolist() == [15.0] * 6
    assert env.env_is_wrapped(ResidualWrapper) == [True, True]
    assert env.env_is_wrapped(gym.wrappers.TimeLimit) == [True, True]
    assert env.env_is_wrapped(Monitor) == [False, False]
    assert env.seed(5) == [5, 6]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((2, 6), np.float32))
    env.reset()
    assert env.get_attr("np_random_seed") == [5, 6]
    _, _, _, infos = env.step(np.zeros((2, 6), np.float32))
    assert set(infos[0]) == {"episode_reward_position", "TimeLimit.truncated"}
    env.set_attr("reward_weights", {"position": 1.0, "orientation": 0.0, "voltage": 0.0})
    assert env.get_attr("reward_weights")[0].voltage == 0.0
    with pytest.raises(ValueError, match="share"):
        env.set_attr("reward_weights", {"position": 1.0}, indices=[0])
    with pytest.raises(AttributeError):
        env.env_method("reset")
    with pytest.raises(ValueError, match="6 entries"):
        env.step(np.zeros((2, 5), np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full((2, 6), np.nan, np.float32))
    env.close()
    with pytest.raises(ValueError, match="autoreset_mode"):
        ResidualVecEnv(2, autoreset_mode="Disabled")
    with pytest.raises(ValueError, match="track_energy"):
        ResidualVecEnv(2, track_energy=True)
    with pytest.raises(ValueError, match="base must be"):
        ResidualVecEnv(2, base="pid")


def test_it_answers_as_a_dummy_vec_env_of_wrappers_or_refuses() -> None:
    """Shapes, metadata, reward weights and per-env snapshots: the same answers as a DummyVecEnv of ResidualWrappers,
    or a clear refusal where the batch cannot give one (never a silently different result)."""
    ours, dummy = _pair(2, 0, "fs", 300, 10)
    ours.reset(), dummy.reset()
    a = np.full((2, 6), 0.5, np.float32)
    for bad in (a.T, a.reshape(12), a.reshape(3, 4), a[..., None]):  # (a transposed batch would mix the envs' actions)
        for env in (ours, dummy):
            with pytest.raises(ValueError):
                env.step(bad)
    assert ours.get_attr("metadata")[0]["render_fps"] == dummy.get_attr("metadata")[0]["render_fps"] == 100
    for env in (ours, dummy):  # the smoothness term, switched on at run time, weighs the next step's reward alike
        env.set_attr("reward_weights", {"voltage_rate": 4.0})
    got = [env.step(a)[3][0]["reward_voltage_rate"] for env in (ours, dummy)]
    assert got[0] < 0 and got[0] == pytest.approx(got[1], rel=1e-9)
    with pytest.raises(ValueError, match="get_state"):
        ours.env_method("get_state")
    with pytest.raises(ValueError, match="set_state"):
        ours.env_method("set_state", None, indices=0)
    ours.close(), dummy.close()


def test_short_ppo_and_sac_runs() -> None:
    import torch
    from stable_baselines3 import PPO, SAC

    torch.set_num_threads(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = VecMonitor(ResidualVecEnv(4, base="fs", seed=0, max_episode_steps=300), info_keywords=("episode_reward_position",))
        ppo = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu").learn(128)
        assert ppo.num_timesteps >= 128
        ended = [info for info in ppo.ep_info_buffer]
        assert ended and "episode_reward_position" in ended[0]  # episodes of 30 agent steps, logged by VecMonitor
        sac = SAC("MlpPolicy", ResidualVecEnv(2, base="voltage", seed=1, max_episode_steps=200), learning_starts=20,
                  batch_size=32, seed=0, device="cpu").learn(60)
        assert sac.num_timesteps >= 60 and sac.replay_buffer.size() > 0


def test_a_termination_on_the_time_limit_step_is_not_a_truncation() -> None:
    """An episode that terminates on its last allowed env step: ``TimeLimit.truncated`` is False (SB3 must not
    bootstrap from a failed state), as a DummyVecEnv of ResidualWrappers reports it."""
    def actions(t: int) -> np.ndarray:
        return np.random.default_rng(t).uniform(-1, 1, (1, 6)).astype(np.float32)

    probe, _ = _pair(1, 7, "fs", 4000, 10, **SPEED)
    probe.reset()
    steps = 0
    for t in range(400):
        _, _, done, infos = probe.step(actions(t))
        steps += int(infos[0]["env_steps"])
        if done[0]:
            break
    assert done[0] and not infos[0]["TimeLimit.truncated"] and steps < 4000  # (a termination, found at env step `steps`)
    ours, dummy = _pair(1, 7, "fs", steps, 10, **SPEED)  # the time limit falls on the terminating step
    ours.reset(), dummy.reset()
    for t in range(400):
        _, _, done_a, infos_a = ours.step(actions(t))
        _, _, done_b, infos_b = dummy.step(actions(t))
        _deviation(infos_a[0], infos_b[0], f"agent step {t}")
        if done_b[0]:
            break
    assert done_a[0] and done_b[0] and infos_b[0]["TimeLimit.truncated"] is False and infos_a[0]["TimeLimit.truncated"] is False


class _CountingBatchBase:
    """A batch-capable base commanding a constant voltage; counts its calls and the rows it restarts."""

    def __init__(self, n: int) -> None:
        self.n, self.calls, self.starts = n, 0, []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        assert np.shape(observation) == (self.n, OBS_SIZE)
        self.calls += 1
        self.starts.append(np.asarray(episode_start, dtype=bool).copy())
        return np.full((self.n, 6), 2.0, np.float32), state


def test_the_base_is_called_once_per_env_step_and_never_after_every_env_ended() -> None:
    """The module contract (one base call per env step, none otherwise): every env ends at env step 4 of an agent
    step of 10, so the batch's base is called 4 times in it (not 10), then restarts every row after the reset."""
    base = _CountingBatchBase(2)
    env = ResidualVecEnv(2, base=base, action_repeat=10, seed=0, max_episode_steps=4)
    env.reset()
    _, _, done, infos = env.step(np.zeros((2, 6), np.float32))
    assert done.tolist() == [True, True] and [i["env_steps"] for i in infos] == [4, 4]
    assert base.calls == 4
    assert [s.tolist() for s in base.starts] == [[True, True]] + [[False, False]] * 3
    env.step(np.zeros((2, 6), np.float32))
    assert base.calls == 8 and base.starts[4].tolist() == [True, True]
