"""Mutation-driven checks of the residual layer against independent, hand-driven computations.

Each test drives the raw ``PumaImpedance-v0`` env itself with a separately made base controller and
hand-computed voltages ``clip(base + scale * clip(a, -1, 1), -v_max, v_max)`` for ``action_repeat`` env
steps, adds the rewards up itself and compares with the transition of :class:`agents.ResidualWrapper` or
:class:`agents.residual_vec.ResidualVecEnv`; the agent observation is computed from the raw 67-value
observation by the module docstring of :mod:`agents.observation` (its scales written out here, not read
from the code).  The scenarios include terminations and truncations in the middle of a held action
(a low joint-speed bound ends an episode after 7 or 8 env steps).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from agents import AgentObservation, ResidualWrapper
from agents.residual_vec import ResidualVecEnv
from controllers.registry import make_controller
from puma_impedance_env import OBS_INDEX

ENV_ID = "PumaImpedance-v0"
TERMS = ("reward_position", "reward_orientation", "reward_voltage", "reward_voltage_rate")
V_MAX = 60.0
#: the docstring's table of scales (base_voltage: v_max)
SCALES = {"position_error": 0.01, "orientation_error": 0.01, "position_error_rate": 0.1, "orientation_error_rate": 1.0,
          "velocity": 1.0, "joint_velocity": 5.0, "force": 50.0, "current": 10.0, "base_voltage": V_MAX,
          "previous_action": 1.0, "phase": 1.0}  # fmt: skip
ORDER = ("position_error", "orientation_error", "position_error_rate", "orientation_error_rate", "velocity",
         "joint_velocity", "force", "current", "base_voltage", "previous_action", "phase")  # fmt: skip
#: a joint-speed bound the FS base plus a full residual of +15 V on every motor crosses at env step 7
#: (alternating signs: at step 8)
SPEED = dict(max_joint_velocity=1.0)
PUSH = np.ones(6)
ALTERNATE = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])


def expected_observation(obs: np.ndarray, base_voltage: np.ndarray, previous: np.ndarray, period: float) -> np.ndarray:
    """The 42 features of the docstring, by hand from the raw observation (float64, clipped to +-10)."""
    obs = np.asarray(obs, np.float64)
    x, dx, x_t, dx_t = (obs[OBS_INDEX[k]] for k in ("x", "dx", "x_t", "dx_t"))
    angle = np.angle(np.exp(1j * (x_t[3:] - x[3:])))  # (wrapped into (-pi, pi] another way)
    t = obs[OBS_INDEX["time"]][0]
    blocks = {
        "position_error": x_t[:3] - x[:3],
        "orientation_error": angle,
        "position_error_rate": dx_t[:3] - dx[:3],
        "orientation_error_rate": dx_t[3:] - dx[3:],
        "velocity": dx[:3],
        "joint_velocity": obs[OBS_INDEX["dq"]],
        "force": obs[OBS_INDEX["f_ext"]][:1],
        "current": obs[OBS_INDEX["current"]],
        "base_voltage": np.asarray(base_voltage, np.float64),
        "previous_action": np.asarray(previous, np.float64),
        "phase": np.array([np.sin(2 * np.pi * t / period), np.cos(2 * np.pi * t / period)]),
    }
    return np.clip(np.concatenate([blocks[k] / SCALES[k] for k in ORDER]), -10.0, 10.0)


class Hand:
    """The raw env with its own FS controller, driven by hand for the residual rule."""

    def __init__(self, seed: int, scale: float, repeat: int, max_episode_steps: int, **kwargs) -> None:
        self.env = gym.make(ENV_ID, max_episode_steps=max_episode_steps, **kwargs)
        self.base = make_controller("fs", self.env)
        self.obs, _ = self.env.reset(seed=seed)
        self.scale, self.repeat, self.first = scale, repeat, True
        self.period = self.env.unwrapped.config.trajectory.period
        self.episode = dict.fromkeys(TERMS, 0.0)
        self.error_sum, self.steps = 0.0, 0

    def agent_step(self, a: np.ndarray) -> dict:
        """One agent step: up to ``repeat`` env steps of the held action, stopping at an episode's end."""
        a = np.clip(np.asarray(a, np.float64), -1.0, 1.0)
        total, sums, k, term, trunc, info, base = 0.0, dict.fromkeys(TERMS, 0.0), 0, False, False, {}, None
        while k < self.repeat and not (term or trunc):
            base, _ = self.base.predict(self.obs, episode_start=np.array([self.first]), deterministic=True)
            self.first = False
            base = np.asarray(base, np.float64)
            raw = base + self.scale * a
            u = np.clip(raw, -V_MAX, V_MAX).astype(np.float32)
            self.obs, r, term, trunc, info = self.env.step(u)
            total += float(r)
            for key in TERMS:
                sums[key] += info[key]
                self.episode[key] += info[key]
            self.error_sum += info["position_error"]
            self.steps += 1
            k += 1
        seen = expected_observation(self.obs, base, a, self.period)
        return dict(reward=total, sums=sums, k=k, terminated=term, truncated=trunc, info=info, base=base, raw=raw,
                    obs=self.obs, seen=seen, a=a)  # fmt: skip


def assert_transition(step: tuple, hand: dict, h: Hand, scale: float) -> None:
    """The wrapper's transition against the hand-driven one."""
    seen, reward, terminated, truncated, info = step
    assert reward == pytest.approx(hand["reward"], rel=1e-12, abs=1e-12)
    assert (terminated, truncated) == (hand["terminated"], hand["truncated"])
    assert info["env_steps"] == hand["k"]
    np.testing.assert_array_equal(info["env_observation"], hand["obs"])
    np.testing.assert_array_equal(info["x"], hand["info"]["x"])  # the last env step's info
    assert info["time"] == hand["info"]["time"]
    for key in TERMS:
        assert info[key] == pytest.approx(hand["sums"][key], rel=1e-12, abs=1e-15), key
        assert info[f"episode_{key}"] == pytest.approx(h.episode[key], rel=1e-12, abs=1e-15), key
    assert info["episode_mean_position_error"] == pytest.approx(h.error_sum / h.steps, rel=1e-12)
    np.testing.assert_allclose(info["base_voltage"], hand["base"], rtol=1e-12)
    np.testing.assert_allclose(info["residual"], scale * hand["a"], rtol=1e-12)
    np.testing.assert_array_equal(info["saturated"], np.abs(hand["raw"]) > V_MAX)
    np.testing.assert_allclose(seen, hand["seen"], rtol=2e-6, atol=1e-6)


# --- the wrapper ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("repeat, actions, ends", [(4, [PUSH * 1.7, PUSH], [4, 3]), (10, [ALTERNATE], [8])])
def test_a_termination_inside_a_held_action_ends_the_agent_step_with_the_summed_rewards(repeat, actions, ends) -> None:
    """A speed termination after 7 (8) env steps ends the agent step there: its rewards summed, terminated set."""
    scale = 15.0
    env = ResidualWrapper(gym.make(ENV_ID, max_episode_steps=400, **SPEED), "fs", scale=scale, action_repeat=repeat)
    env.reset(seed=0)
    h = Hand(0, scale, repeat, 400, **SPEED)
    counts = []
    for a in actions:
        a = np.asarray(a, np.float32)
        step = env.step(a)
        hand = h.agent_step(a)
        assert_transition(step, hand, h, scale)
        counts.append(hand["k"])
    assert counts == ends and hand["terminated"] and not hand["truncated"]


def test_a_truncation_inside_a_held_action_is_reported_as_such() -> None:
    """Time limit 11 with 4 env steps per agent step: steps 4, 4, 3, the last truncated, each as by hand."""
    scale = np.array([5.0, 10.0, 15.0, 20.0, 25.0, 30.0])
    env = ResidualWrapper(gym.make(ENV_ID, max_episode_steps=11), "fs", scale=scale, action_repeat=4)
    seen, reset_info = env.reset(seed=3)
    h = Hand(3, scale, 4, 11)
    np.testing.assert_array_equal(reset_info["base_voltage"], np.zeros(6))
    np.testing.assert_array_equal(reset_info["env_observation"], h.obs)
    np.testing.assert_allclose(seen, expected_observation(h.obs, np.zeros(6), np.zeros(6), h.period), rtol=2e-6, atol=1e-6)
    rng = np.random.default_rng(7)
    counts, flags = [], []
    for _ in range(3):
        a = rng.uniform(-1.5, 1.5, 6).astype(np.float32)
        step = env.step(a)
        hand = h.agent_step(a)
        assert_transition(step, hand, h, scale)
        counts.append(hand["k"])
        flags.append((step[2], step[3]))
    assert counts == [4, 4, 3] and flags == [(False, False), (False, False), (False, True)]


def test_pure_rl_executes_the_clipped_scaled_action_and_sees_a_zero_base_block() -> None:
    """Without a base: u = clip(scale * clip(a)) (scale 100 V: 0.5 saturates), the base block of the observation 0."""
    env = ResidualWrapper(gym.make(ENV_ID, max_episode_steps=50), None, scale=100.0, action_repeat=5)
    bare = gym.make(ENV_ID, max_episode_steps=50)
    env.reset(seed=2)
    obs, _ = bare.reset(seed=2)
    period = bare.unwrapped.config.trajectory.period
    a = np.array([0.5, -2.0, 0.7, -0.3, 0.0, 0.55], np.float32)
    seen, reward, *_, info = env.step(a)
    clipped = np.clip(a.astype(np.float64), -1, 1)
    u = np.clip(100.0 * clipped, -V_MAX, V_MAX).astype(np.float32)
    total = 0.0
    for _ in range(5):
        obs, r, *_ = bare.step(u)
        total += float(r)
    assert reward == pytest.approx(total, rel=1e-12)
    np.testing.assert_array_equal(info["saturated"], [False, True, True, False, False, False])
    np.testing.assert_array_equal(info["voltage"], u)  # (what the env executed)
    np.testing.assert_allclose(info["residual"], 100.0 * clipped)
    np.testing.assert_allclose(seen, expected_observation(obs, np.zeros(6), clipped, period), rtol=2e-6, atol=1e-6)


# --- the observation --------------------------------------------------------------------------------------
def test_the_agent_observation_of_a_running_env_is_the_documented_features() -> None:
    """Raw observations along a run (every field moving), with base commands and actions: the docstring's features."""
    env = gym.make(ENV_ID, max_episode_steps=300)
    observer = AgentObservation(env)
    period = env.unwrapped.config.trajectory.period
    fs = make_controller("fs", env)
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(3)
    for k in range(120):
        base, _ = fs.predict(obs, episode_start=np.array([k == 0]), deterministic=True)
        obs, *_ = env.step(np.clip(np.asarray(base) + rng.normal(0, 10, 6), -60, 60).astype(np.float32))
        if k % 20 == 19:
            previous = rng.uniform(-1, 1, 6)
            built = observer.build(obs, np.asarray(base, np.float64), previous)
            np.testing.assert_allclose(built, expected_observation(obs, base, previous, period), rtol=2e-6, atol=1e-6)


def test_every_block_saturates_at_plus_and_minus_ten_and_not_before() -> None:
    """Each raw field set to 1.5 times (and 0.9 times) the value that scales to 10, both signs: exactly +-10 (9)."""
    observer = AgentObservation(gym.make(ENV_ID))
    raw_fields = [("x_t", slice(0, 3), "position_error"), ("x_t", slice(3, 6), "orientation_error"),
                  ("dx_t", slice(0, 3), "position_error_rate"), ("dx_t", slice(3, 6), "orientation_error_rate"),
                  ("dq", slice(0, 6), "joint_velocity"), ("f_ext", slice(0, 1), "force"),
                  ("current", slice(0, 6), "current")]  # fmt: skip
    for sign in (1.0, -1.0):
        for factor, value in ((1.5, 10.0), (0.9, 9.0)):
            obs = np.zeros(67)
            for field, part, block in raw_fields:
                where = OBS_INDEX[field]
                obs[where.start + part.start : where.start + part.stop] = sign * factor * 10 * SCALES[block]
            obs[OBS_INDEX["x_t"].start + 3 : OBS_INDEX["x_t"].stop] = sign * factor * 0.1  # (small: no wrap)
            built = observer.build(obs, np.full(6, sign * factor * 10 * V_MAX), np.full(6, sign * factor * 10))
            for _, _, block in raw_fields:
                np.testing.assert_allclose(built[observer.index[block]], sign * value, rtol=1e-6, err_msg=block)
            for block in ("base_voltage", "previous_action"):
                np.testing.assert_allclose(built[observer.index[block]], sign * value, rtol=1e-6, err_msg=block)


def test_orientation_errors_across_the_pi_seam_are_wrapped() -> None:
    """Target and pose angles 2 pi - d apart (either way round) give an orientation error of -+d, not 2 pi - d."""
    observer = AgentObservation(gym.make(ENV_ID))
    obs = np.zeros(67)
    x, x_t = OBS_INDEX["x"], OBS_INDEX["x_t"]
    obs[x.start + 3 : x.stop] = [3.1, -3.1, 3.12]
    obs[x_t.start + 3 : x_t.stop] = [-3.1, 3.1, -3.13]
    built = observer.build(obs, np.zeros(6), np.zeros(6)).astype(np.float64)
    d = 2 * np.pi - 6.2
    np.testing.assert_allclose(built[observer.index["orientation_error"]] * 0.01, [d, -d, 2 * np.pi - 6.25], rtol=1e-5)


# --- the batched env ----------------------------------------------------------------------------------------
def test_the_batched_env_matches_hand_driven_envs_through_mid_repeat_terminations() -> None:
    """Three envs, 4 env steps per agent step, joint-speed bound 1.5 rad/s: env 0 ends at its 11th env step, env 2
    at its 12th (an agent step's last), env 1 runs on (the others held) and ends at its 13th; rewards summed per
    env, done, the terminal observation, the TimeLimit flag and the last step's info as by hand; then the reset."""
    scale, repeat, speed = 15.0, 4, dict(max_joint_velocity=1.5)
    venv = ResidualVecEnv(3, base="fs", scale=scale, action_repeat=repeat, seed=10, max_episode_steps=400, **speed)
    first = venv.reset()
    hands = [Hand(10 + i, scale, repeat, 400, **speed) for i in range(3)]
    for i, h in enumerate(hands):
        np.testing.assert_allclose(first[i], expected_observation(h.obs, np.zeros(6), np.zeros(6), h.period), rtol=2e-6, atol=1e-6)
    actions = np.stack([PUSH, -PUSH, np.zeros(6)]).astype(np.float32)
    live = [True, True, True]
    history = []
    for step in range(4):
        seen, rewards, dones, infos = venv.step(actions)
        history.append(([info["env_steps"] for info in infos], dones.tolist()))
        for i, h in enumerate(hands):
            if not live[i]:
                continue
            hand = h.agent_step(actions[i])
            info = infos[i]
            assert rewards[i] == pytest.approx(hand["reward"], rel=1e-6, abs=1e-7), (step, i)
            assert dones[i] == (hand["terminated"] or hand["truncated"]), (step, i)
            assert info["env_steps"] == hand["k"] and info["TimeLimit.truncated"] is False
            for key, value in hand["info"].items():  # the env's info of this env's last env step
                if key in TERMS or key == "saturated":
                    continue
                if isinstance(value, str):
                    assert info[key] == value, key
                else:
                    np.testing.assert_allclose(info[key], value, rtol=1e-6, atol=1e-6, err_msg=key)
            for key in TERMS:
                assert info[key] == pytest.approx(hand["sums"][key], rel=1e-9, abs=1e-12), key
                assert info[f"episode_{key}"] == pytest.approx(h.episode[key], rel=1e-9, abs=1e-12), key
            assert info["episode_mean_position_error"] == pytest.approx(h.error_sum / h.steps, rel=1e-9)
            np.testing.assert_allclose(info["base_voltage"], hand["base"], rtol=1e-9, atol=1e-9)
            np.testing.assert_array_equal(info["saturated"], np.abs(hand["raw"]) > V_MAX)
            np.testing.assert_allclose(info["env_observation"], hand["obs"], rtol=1e-6, atol=1e-7)
            observed = info["terminal_observation"] if dones[i] else seen[i]
            np.testing.assert_allclose(observed, hand["seen"], rtol=2e-5, atol=1e-5)
            if dones[i]:
                assert hand["terminated"]
                live[i] = False
                reset = venv.reset_infos[i]["env_observation"]
                assert reset[0] == 0.0  # (a new episode: time 0)
                np.testing.assert_allclose(seen[i], expected_observation(reset, np.zeros(6), np.zeros(6), h.period), rtol=2e-6, atol=1e-6)
    assert history == [([4, 4, 4], [False] * 3), ([4, 4, 4], [False] * 3), ([3, 4, 4], [True, False, True]),
                       ([4, 1, 4], [False, True, False])]  # fmt: skip


def test_a_truncation_inside_a_held_batched_action_is_a_time_limit_truncation() -> None:
    """Time limit 7 with 5 env steps per agent step: the second agent step takes 2, done with TimeLimit.truncated."""
    venv = ResidualVecEnv(2, base="fs", scale=15.0, action_repeat=5, seed=0, max_episode_steps=7)
    venv.reset()
    hands = [Hand(i, 15.0, 5, 7) for i in range(2)]
    actions = np.array([[0.3] * 6, [-0.4] * 6], np.float32)
    for step in range(2):
        _, rewards, dones, infos = venv.step(actions)
        for i, h in enumerate(hands):
            hand = h.agent_step(actions[i])
            assert rewards[i] == pytest.approx(hand["reward"], rel=1e-6, abs=1e-7)
            assert dones[i] == hand["truncated"] == (step == 1)
            assert infos[i]["TimeLimit.truncated"] == (step == 1) and infos[i]["env_steps"] == hand["k"]
            if dones[i]:
                np.testing.assert_allclose(infos[i]["terminal_observation"], hand["seen"], rtol=2e-5, atol=1e-5)


def test_a_termination_on_the_time_limit_step_is_not_a_time_limit_truncation() -> None:
    """Speed bound crossed at env step 11, the time limit 11: done, but ``TimeLimit.truncated`` is False (SB3)."""
    speed = dict(max_joint_velocity=1.5)
    venv = ResidualVecEnv(2, base="fs", scale=15.0, action_repeat=4, seed=10, max_episode_steps=11, **speed)
    venv.reset()
    hands = [Hand(10 + i, 15.0, 4, 11, **speed) for i in range(2)]
    actions = np.stack([PUSH, np.zeros(6)]).astype(np.float32)
    for step in range(3):
        _, rewards, dones, infos = venv.step(actions)
        last = [h.agent_step(actions[i]) for i, h in enumerate(hands)]
        for i, hand in enumerate(last):
            assert rewards[i] == pytest.approx(hand["reward"], rel=1e-6, abs=1e-7)
            assert dones[i] == (step == 2) and infos[i]["env_steps"] == hand["k"]
    assert [(hand["terminated"], hand["truncated"]) for hand in last] == [(True, True), (False, True)]
    assert infos[0]["TimeLimit.truncated"] is False  # terminated on the time-limit step
    assert infos[1]["TimeLimit.truncated"] is True  # (env 1 ends only by the time limit)


def test_a_reset_clears_the_rules_saturation_flags_and_held_action() -> None:
    """After a saturating agent step (scale 100 V, a = 1), a reset leaves the rule's state (get_state) at zero/False."""
    env = ResidualWrapper(gym.make(ENV_ID, max_episode_steps=20), None, scale=100.0, action_repeat=2)
    env.reset(seed=0)
    *_, info = env.step(np.ones(6, np.float32))
    assert info["saturated"].all()
    env.reset(seed=1)
    state = env.rule.get_state()
    assert not state["saturated"].any()
    np.testing.assert_array_equal(state["action"], 0.0)
    np.testing.assert_array_equal(state["applied"], 0.0)
    assert state["starts"].all() and state["episode_steps"].tolist() == [0]
