"""Edges of the agents' layer no other test reaches: the residual rule's refusals (leaving every state as it was),
the RL Zoo file reader's forms and refusals, training's refusals of settings and foreign models, ``evaluate``'s
``--conditions``/``--randomize`` handling, and the controller registry's refusals.

Each refusal is held to its message.
"""

from __future__ import annotations

import json
import math
import re

import gymnasium as gym
import numpy as np
import pytest

import puma_impedance_env as pe
from agents import ResidualPolicy, ResidualState, ResidualVecEnv, ResidualWrapper
from agents.hyperparams import ZooHyperparams, check_hyperparameters, import_by_name, load_hyperparams
from agents.residual import ResidualRule, make_base
from agents.training import TrainConfig, algorithm_class, load_run, make_training_env
from controllers import registry
from controllers.registry import CONTROLLERS, ControllerEntry, controller_names, make_controller, register_controller
from puma_impedance_env import ENV_ID, EnvConfig, PumaImpedanceVectorEnv

BASE = {"n_timesteps": 100, "policy": "MlpPolicy"}


class LinearAgent:
    """A deterministic stand-in for an SB3 model: ``tanh(W obs)``, for one observation (42,) or a batch (N, 42)."""

    def __init__(self) -> None:
        self.W = np.random.default_rng(11).normal(0.0, 0.3, (6, 42))

    def predict(self, observation, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        return np.tanh(np.asarray(observation) @ self.W.T).astype(np.float32), state


class OneObservationAgent(LinearAgent):
    """:class:`LinearAgent` that takes one observation (42,) only, as an agent of one env is asked."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        assert np.shape(observation) == (42,), np.shape(observation)
        return super().predict(observation, state, episode_start, deterministic)


class ConstantBase:
    """A base policy object commanding fixed voltages."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        return np.full(6, 3.0, np.float32), state


def _rule_arrays(state: dict) -> dict:
    return {k: np.array(v, copy=True) for k, v in state.items() if k not in ("base", "arguments")}


def _assert_same_arrays(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def _assert_same_wrapper_state(a: ResidualState, b: ResidualState) -> None:
    _assert_same_arrays(_rule_arrays(a.rule), _rule_arrays(b.rule))
    np.testing.assert_array_equal(a.env.plant, b.env.plant)
    assert a.env.steps == b.env.steps
    np.testing.assert_array_equal(a.observation, b.observation)


# --- agents/residual.py: base_kwargs, non-real actions, the rule's and the wrapper's snapshots ---------------------
@pytest.mark.parametrize("base", [None, "none", "NONE"])
def test_base_kwargs_without_a_base_are_refused_by_name(base) -> None:
    """``base_kwargs`` with no base (pure RL) are refused naming the keys; empty ones are fine."""
    config = EnvConfig.from_kwargs()
    with pytest.raises(ValueError, match=r"base_kwargs given without a base: \['kd', 'kp'\]"):
        make_base(config, base, kp=1.0, kd=2.0)
    with pytest.raises(ValueError, match=r"base_kwargs given without a base: \['kp'\]"):
        ResidualWrapper(gym.make(ENV_ID), base, base_kwargs={"kp": 1.0})
    assert make_base(config, base) is None
    assert ResidualWrapper(gym.make(ENV_ID), base, base_kwargs={}).base is None


def test_base_kwargs_with_a_base_object_are_refused() -> None:
    """``base_kwargs`` apply only to a base given by name: with a policy object they are refused, without they are fine."""
    base = ConstantBase()
    with pytest.raises(ValueError, match="base_kwargs only apply to a base given by name"):
        make_base(EnvConfig.from_kwargs(), base, kp=1.0)
    with pytest.raises(ValueError, match="base_kwargs only apply to a base given by name"):
        ResidualWrapper(gym.make(ENV_ID), base, base_kwargs={"kp": 1.0})
    assert make_base(EnvConfig.from_kwargs(), base) is base


@pytest.mark.parametrize(
    "action",
    [np.array(["0.5"] * 6), ["a", "b", "c", "d", "e", "f"], np.full(6, 0.5 + 0.5j), np.array([0.1] * 5 + [None], dtype=object)],
    ids=["numeric-strings", "strings", "complex", "object"],
)
def test_a_residual_action_of_non_real_numbers_is_refused_and_changes_nothing(action) -> None:
    """A step with an action of strings (even numeric ones), complex numbers or objects is refused before the
    rule or the env moves: the snapshot after the refusal is the one before it."""
    wrapper = ResidualWrapper(gym.make(ENV_ID), "fs", action_repeat=3)
    wrapper.reset(seed=2)
    wrapper.step(np.full(6, 0.3, np.float32))
    before = wrapper.get_state()
    with pytest.raises(ValueError, match=r"residual action must be real numbers, got .*\(dtype"):
        wrapper.step(action)
    _assert_same_wrapper_state(wrapper.get_state(), before)
    assert wrapper.rule.steps[0] == 3  # (the last agent step's count, not restarted)


def _rule_after_a_step() -> ResidualRule:
    rule = ResidualRule(gym.make(ENV_ID), "voltage", action_repeat=3)
    rule.decide(np.full(6, 0.5))
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=0)
    rule.command(obs[None])
    return rule


@pytest.mark.parametrize(
    "foreign",
    [None, {}, [1, 2], "state", {"action": np.zeros((1, 6))}],
    ids=["none", "empty", "list", "str", "one-key"],
)
def test_rule_set_state_refuses_what_is_not_a_rule_state(foreign) -> None:
    """``ResidualRule.set_state`` of something not from ``get_state`` is refused as such, the rule unchanged."""
    rule = _rule_after_a_step()
    before = _rule_arrays(rule.get_state())
    with pytest.raises(ValueError, match=r"set_state: not a state of the residual rule \(from get_state\(\)\)"):
        rule.set_state(foreign)
    _assert_same_arrays(_rule_arrays(rule.get_state()), before)


def test_rule_set_state_refuses_a_state_with_an_extra_or_a_missing_key() -> None:
    """A rule state with one key more or one key fewer than the rule's layout is refused as foreign."""
    rule = _rule_after_a_step()
    state = rule.get_state()
    with pytest.raises(ValueError, match="not a state of the residual rule"):
        rule.set_state({**state, "extra": np.zeros(1)})
    missing = dict(state)
    del missing["steps"]
    with pytest.raises(ValueError, match="not a state of the residual rule"):
        rule.set_state(missing)


@pytest.mark.parametrize("key, shape", [("episode_steps", (2,)), ("saturated", (6,)), ("sum:reward_voltage", (1, 1))])
def test_rule_set_state_refuses_wrong_shapes_naming_the_array_and_writes_nothing(key: str, shape: tuple) -> None:
    """A state of the right layout and arguments with one array of another shape is refused naming it and both
    shapes, before any array is written (its ``action``, which comes first, is not taken either)."""
    rule = _rule_after_a_step()
    state = rule.get_state()
    before = _rule_arrays(state)
    bad = dict(state, action=np.full((1, 6), -0.9))
    bad[key] = np.zeros(shape, dtype=np.asarray(state[key]).dtype)
    expected = f"set_state: the rule's {key} has shape {shape}, this rule's {np.shape(state[key])}"
    with pytest.raises(ValueError, match=re.escape(expected)):
        rule.set_state(bad)
    _assert_same_arrays(_rule_arrays(rule.get_state()), before)
    np.testing.assert_array_equal(rule.action, 0.5)
    rule.set_state(dict(state, action=np.full((1, 6), -0.9)))  # (the right shapes are taken)
    np.testing.assert_array_equal(rule.action, -0.9)


def test_the_wrappers_reward_weights_are_the_envs() -> None:
    """``ResidualWrapper.reward_weights`` reads the env's weights and setting it sets the env's (the reward follows)."""
    wrapper = ResidualWrapper(gym.make(ENV_ID, reward_weights={"voltage_rate": 2.0, "position": 50.0}), "fs")
    weights = wrapper.reward_weights
    assert weights is wrapper.env.unwrapped.reward_weights
    assert (weights.position, weights.orientation, weights.voltage, weights.voltage_rate) == (50.0, 10.0, 0.1, 2.0)
    wrapper.reward_weights = {"position": 0.0, "orientation": 0.0, "voltage": 0.0, "voltage_rate": 0.0}
    assert wrapper.env.unwrapped.reward_weights.position == 0.0 and wrapper.reward_weights.voltage_rate == 0.0
    wrapper.reset(seed=0)
    _, reward, *_ = wrapper.step(np.full(6, 0.5, np.float32))
    assert reward == 0.0


def test_wrapper_get_state_before_reset_is_refused() -> None:
    """``ResidualWrapper.get_state`` before the first reset raises ``RuntimeError``; after a reset it answers."""
    wrapper = ResidualWrapper(gym.make(ENV_ID), "fs")
    with pytest.raises(RuntimeError, match=r"get_state\(\) before reset\(\): there is no episode"):
        wrapper.get_state()
    with pytest.raises(RuntimeError, match="ResidualWrapper.get_state"):
        pe.get_state(wrapper)  # (the env's snapshot route through the wrapper: the same refusal)
    obs, _ = wrapper.reset(seed=0)
    np.testing.assert_array_equal(wrapper.get_state().observation, wrapper.env.unwrapped.get_state().observation)


def test_wrapper_set_state_refuses_an_incompatible_snapshot_and_changes_nothing() -> None:
    """``ResidualWrapper.set_state`` takes only a one-env ``ResidualState``: an ``EnvState``, a rule dict or a
    residual vec env's snapshot (observations (1, 67)) is refused naming what it got, the wrapper as it was."""
    wrapper = ResidualWrapper(gym.make(ENV_ID), "fs", action_repeat=5)
    wrapper.reset(seed=3)
    for _ in range(2):
        wrapper.step(np.full(6, -0.4, np.float32))
    before = wrapper.get_state()
    venv = ResidualVecEnv(1, "fs", action_repeat=5, seed=0)
    venv.reset()
    vec_snapshot = venv.get_state()
    assert np.ndim(vec_snapshot.observation) == 2
    for snapshot, named in ((vec_snapshot, "ResidualState"), (wrapper.env.unwrapped.get_state(), "EnvState"),
                            (before.rule, "dict"), (None, "NoneType")):  # fmt: skip
        with pytest.raises(ValueError, match=f"ResidualWrapper.set_state takes a ResidualState of one env .*got {named}$"):
            wrapper.set_state(snapshot)
        _assert_same_wrapper_state(wrapper.get_state(), before)
    venv.close()


def test_residual_policy_refuses_a_wrong_observation_shape_and_stays_as_it_was() -> None:
    """``ResidualPolicy.predict`` refuses observations of another shape (naming the accepted ones) without
    advancing: afterwards it answers as a policy that never saw the refused calls."""
    env, twin_env = gym.make(ENV_ID), gym.make(ENV_ID)
    policy = ResidualPolicy(env, LinearAgent(), "fs", action_repeat=3)
    twin = ResidualPolicy(twin_env, LinearAgent(), "fs", action_repeat=3)
    obs, _ = env.reset(seed=4)
    twin_env.reset(seed=4)
    for step in range(8):
        if step in (0, 4):
            for shape in ((66,), (2, 67), (1, 66), (67, 1), (1, 1, 67)):
                with pytest.raises(ValueError, match=re.escape(f"takes one observation (67,) or (1, 67), got shape {shape}")):
                    policy.predict(np.zeros(shape, np.float32))
        action, _ = policy.predict(obs)
        expected, _ = twin.predict(obs)
        np.testing.assert_array_equal(action, expected)
        obs, *_ = env.step(action)


def test_batched_residual_policy_refuses_one_observation_and_a_wrong_episode_start() -> None:
    """With two envs ``predict`` takes (2, 67) only, and ``episode_start`` of one entry per env (or one for all)."""
    venv = PumaImpedanceVectorEnv(2)
    policy = ResidualPolicy(venv, LinearAgent(), "fs", action_repeat=3)
    obs, _ = venv.reset(seed=[1, 2])
    for shape in ((67,), (1, 67), (3, 67)):
        with pytest.raises(ValueError, match=re.escape(f"ResidualPolicy takes 2 observations (one per env), shape (2, 67), got shape {shape}")):
            policy.predict(np.zeros(shape, np.float32))
    with pytest.raises(ValueError, match=r"episode_start must have one entry per env \(2\), got shape \(3,\)"):
        policy.predict(obs, episode_start=np.ones(3, bool))
    action, _ = policy.predict(obs, episode_start=True)  # (one flag for all rows)
    assert action.shape == (2, 6)
    venv.close()


def test_residual_policy_single_and_batched_observations_give_the_same_actions() -> None:
    """For one env, ``predict`` on (67,) and on (1, 67) give the same voltages step for step, in the input's shape;
    either way the agent is asked on one agent observation (42,)."""
    env, other_env = gym.make(ENV_ID, randomization=True), gym.make(ENV_ID, randomization=True)
    single = ResidualPolicy(env, OneObservationAgent(), "fs", action_repeat=3)
    batched = ResidualPolicy(other_env, OneObservationAgent(), "fs", action_repeat=3)
    obs, _ = env.reset(seed=6)
    other_obs, _ = other_env.reset(seed=6)
    np.testing.assert_array_equal(obs, other_obs)
    seen = []
    for _ in range(10):
        a, _ = single.predict(obs)
        b, _ = batched.predict(other_obs[None])
        assert a.shape == (6,) and b.shape == (1, 6) and a.dtype == b.dtype == np.float32
        np.testing.assert_array_equal(a, b[0])
        seen.append(a)
        obs, *_ = env.step(a)
        other_obs, *_ = other_env.step(b[0])
    assert np.ptp(np.array(seen), axis=0).max() > 0.0  # (the residual and the base moved: a real comparison)


# --- agents/hyperparams.py: the RL Zoo reader ----------------------------------------------------------------------
def test_import_by_name_needs_a_dotted_path() -> None:
    """A dotted path names its object; a bare name (or a leading dot, no module) is refused, in a file too."""
    from stable_baselines3.sac.policies import MlpPolicy

    assert import_by_name("stable_baselines3.sac.policies.MlpPolicy") is MlpPolicy
    for name in ("MlpPolicy", ".MlpPolicy"):
        with pytest.raises(ValueError, match=rf"expected a dotted path module.Name, got '{name}'"):
            import_by_name(name)
    with pytest.raises(ValueError, match=r"expected a dotted path module.Name, got '.MlpPolicy'"):
        ZooHyperparams.from_dict("sac", {**BASE, "policy": ".MlpPolicy"})
    assert ZooHyperparams.from_dict("sac", {**BASE, "policy": "stable_baselines3.sac.policies.MlpPolicy"}).policy is MlpPolicy


def test_python_expression_values_parse_dict_literals_and_refuse_broken_text() -> None:
    """``policy_kwargs``/``monitor_kwargs`` text: ``{...}`` literals (nested, with tuples and negatives) parse as
    ``dict(...)`` does; text that is not a Python expression is refused naming the key and the text."""
    parsed = check_hyperparameters({"policy_kwargs": "{'net_arch': {'pi': [16], 'qf': [8, 8]}, 'log_std_init': -2.0, 3: (1, 'a')}"})
    assert parsed["policy_kwargs"] == {"net_arch": {"pi": [16], "qf": [8, 8]}, "log_std_init": -2.0, 3: (1, "a")}
    assert check_hyperparameters({"policy_kwargs": "{}"})["policy_kwargs"] == {}
    hp = ZooHyperparams.from_dict("sac", {**BASE, "monitor_kwargs": "{'info_keywords': ('episode_reward_position',)}"})
    assert hp.monitor_kwargs == {"info_keywords": ("episode_reward_position",)}
    with pytest.raises(ValueError, match=r"policy_kwargs: not a Python expression: 'dict\(net_arch=\[64, 64\]'"):
        check_hyperparameters({"policy_kwargs": "dict(net_arch=[64, 64]"})
    with pytest.raises(ValueError, match=r"monitor_kwargs: not a Python expression: '\{info_keywords: \('"):
        ZooHyperparams.from_dict("sac", {**BASE, "monitor_kwargs": "{info_keywords: ("})


def test_schedules_given_as_callables_and_valid_flags_pass_through_unchanged() -> None:
    """A callable ``learning_rate``/``clip_range`` is kept as given; a true or false flag is kept as that bool."""

    def schedule(progress: float) -> float:
        return 1e-3 * progress

    parsed = check_hyperparameters({"learning_rate": schedule, "clip_range": schedule, "use_sde": True,
                                    "normalize_advantage": False, "optimize_memory_usage": True})  # fmt: skip
    assert parsed["learning_rate"] is schedule and parsed["clip_range"] is schedule
    assert parsed["use_sde"] is True and parsed["normalize_advantage"] is False and parsed["optimize_memory_usage"] is True


@pytest.mark.parametrize("algo", ["dqn", "SAC", "", None])
def test_an_entry_for_an_unsupported_algo_is_refused(algo) -> None:
    """``ZooHyperparams.from_dict`` refuses an algorithm other than sac, td3, ppo, naming the allowed ones."""
    with pytest.raises(ValueError, match=rf"algo must be one of \('sac', 'td3', 'ppo'\), got {algo!r}"):
        ZooHyperparams.from_dict(algo, dict(BASE))


@pytest.mark.parametrize("raw", [None, [["n_timesteps", 100]], "n_timesteps: 100", 5])
def test_an_entry_that_is_not_a_mapping_is_refused(raw) -> None:
    """An env's entry that is not a mapping (nothing under the key, a list, a string) is refused showing it."""
    with pytest.raises(ValueError, match=r"the hyperparameters of an env must be a mapping, got "):
        ZooHyperparams.from_dict("sac", raw)


@pytest.mark.parametrize("missing", ["n_timesteps", "policy"])
def test_an_entry_without_n_timesteps_or_policy_is_refused(missing: str) -> None:
    """``n_timesteps`` and ``policy`` are required."""
    raw = {k: v for k, v in BASE.items() if k != missing}
    with pytest.raises(ValueError, match="hyperparameters must give n_timesteps and policy"):
        ZooHyperparams.from_dict("ppo", raw)


@pytest.mark.parametrize("text", ["lots", "1e4 steps", ""])
def test_n_timesteps_text_that_is_not_a_number_is_refused_by_the_range_check(text: str) -> None:
    """``n_timesteps`` as text that is no number is refused by name (not by ``float``'s own message)."""
    with pytest.raises(ValueError, match=rf"hyperparameter n_timesteps must be an integer in \[1, 1e\+10\], got '{text}'"):
        ZooHyperparams.from_dict("sac", {**BASE, "n_timesteps": text})


@pytest.mark.parametrize("noise_type", ["gaussian", "Normal", "ou"])
def test_an_unknown_noise_type_is_refused_naming_the_known_ones(noise_type: str) -> None:
    """Only ``normal`` and ``ornstein-uhlenbeck`` action noise is known."""
    with pytest.raises(ValueError, match=rf"noise_type must be one of \['normal', 'ornstein-uhlenbeck'\], got '{noise_type}'"):
        ZooHyperparams.from_dict("td3", {**BASE, "noise_type": noise_type, "noise_std": 0.2})


def test_a_folder_given_as_the_hyperparameter_file_is_refused(tmp_path) -> None:
    """A folder is named as such, not as a missing file."""
    folder = tmp_path / "sac.yml"
    folder.mkdir()
    with pytest.raises(ValueError, match=r"hyperparameter file .*sac\.yml is a folder, not a YAML file"):
        load_hyperparams("sac", folder)


@pytest.mark.parametrize("text, kind", [("- 1\n- 2\n", "list"), ("just text\n", "str"), ("42\n", "int")])
def test_a_file_not_holding_a_mapping_is_refused_naming_what_it_holds(tmp_path, text: str, kind: str) -> None:
    """A YAML file holding a list, a string or a number is refused naming the type."""
    file = tmp_path / "hp.yml"
    file.write_text(text)
    with pytest.raises(ValueError, match=rf"hp\.yml must hold a mapping of env ids to hyperparameters, got a {kind}$"):
        load_hyperparams("sac", file)


def test_a_file_without_the_env_id_is_refused_listing_its_keys(tmp_path) -> None:
    """The env id read must be a key of the file; the message lists the keys; another ``env_id`` reads its own."""
    file = tmp_path / "hp.yml"
    file.write_text("Pendulum-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\nAnt-v4:\n  n_timesteps: 5\n  policy: MlpPolicy\n")
    with pytest.raises(ValueError, match=r"hp\.yml has no entry for 'PumaImpedance-v0' \(keys: \['Ant-v4', 'Pendulum-v1'\]\)"):
        load_hyperparams("sac", file)
    assert load_hyperparams("sac", file, env_id="Ant-v4").n_timesteps == 5
    with pytest.raises(ValueError, match=r"has no entry for 'Other-v0' \(keys: \['PumaImpedance-v0'\]\)"):
        load_hyperparams("ppo", env_id="Other-v0")


@pytest.mark.parametrize("policy", ["agents.policies.ResidualSacPolicy", "no_such_module_xyz.Policy"])
def test_a_misspelled_dotted_policy_is_a_value_error_naming_it(policy: str) -> None:
    """A dotted policy path that names nothing is refused as a bad hyperparameter (ValueError naming the path)."""
    with pytest.raises(ValueError, match=policy):
        ZooHyperparams.from_dict("sac", {**BASE, "policy": policy})


def test_a_file_with_keys_of_mixed_types_and_no_entry_is_a_value_error(tmp_path) -> None:
    """A file whose keys are not all strings and lack the env id is refused as one without the entry."""
    file = tmp_path / "hp.yml"
    file.write_text("1: {}\nother: {}\n")
    with pytest.raises(ValueError, match="has no entry for 'PumaImpedance-v0'"):
        load_hyperparams("sac", file)


@pytest.mark.parametrize("text", ["[]\n", "0\n", "false\n"])
def test_a_file_holding_an_empty_list_or_a_false_value_is_refused_as_no_mapping(tmp_path, text: str) -> None:
    """A file holding ``[]``, ``0`` or ``false`` is refused as not holding a mapping, as any other non-mapping."""
    file = tmp_path / "hp.yml"
    file.write_text(text)
    with pytest.raises(ValueError, match="must hold a mapping of env ids to hyperparameters"):
        load_hyperparams("sac", file)


@pytest.mark.parametrize("text", ["{**{'net_arch': [8]}}", "dict(**{'net_arch': [8]})"])
def test_unpacking_in_policy_kwargs_text_is_refused(text: str) -> None:
    """``**`` unpacking is none of the supported forms (dict(...) keywords, literals): refused with ValueError."""
    with pytest.raises(ValueError, match="only dict"):
        check_hyperparameters({"policy_kwargs": text})


# --- agents/training.py: settings and foreign models -------------------------------------------------------------
def test_algorithm_class_knows_only_the_three_algorithms() -> None:
    """``algorithm_class`` maps sac/td3/ppo to SB3's classes and refuses any other name."""
    from stable_baselines3 import PPO, SAC, TD3

    assert (algorithm_class("sac"), algorithm_class("td3"), algorithm_class("ppo")) == (SAC, TD3, PPO)
    for algo in ("dqn", "SAC", "a2c"):
        with pytest.raises(ValueError, match=rf"algo must be one of \('sac', 'td3', 'ppo'\), got '{algo}'"):
            algorithm_class(algo)


@pytest.mark.parametrize("rate", [-0.5, -1, math.inf, -math.inf, math.nan, True, False, "0.5", None, np.bool_(True), [0.5]],
                         ids=lambda r: repr(r))  # fmt: skip
def test_voltage_rate_must_be_a_finite_number_at_least_zero(tmp_path, rate) -> None:
    """``TrainConfig.voltage_rate`` refuses negatives, infinities, NaN, bools, strings and other types."""
    with pytest.raises(ValueError, match=r"voltage_rate must be a finite number >= 0 \(reward weight\), got "):
        TrainConfig(out=tmp_path, voltage_rate=rate)


@pytest.mark.parametrize("rate, expected", [(0, 0.0), (2, 2.0), (np.float32(0.25), 0.25), (np.int64(3), 3.0), (1e6, 1e6)])
def test_voltage_rate_accepts_finite_non_negative_numbers_as_floats(tmp_path, rate, expected: float) -> None:
    """Python and NumPy numbers >= 0 are taken, stored as a float."""
    config = TrainConfig(out=tmp_path, voltage_rate=rate)
    assert type(config.voltage_rate) is float and config.voltage_rate == expected


@pytest.mark.parametrize("vec_env", ["threads", "Dummy", ""])
def test_make_training_env_refuses_an_unknown_vec_env_before_making_anything(tmp_path, vec_env: str) -> None:
    """An unknown ``vec_env`` is refused naming the known ones; no monitor folder is made."""
    monitor = tmp_path / "monitor"
    with pytest.raises(ValueError, match=rf"vec_env must be one of \('batched', 'dummy', 'subproc'\), got '{vec_env}'"):
        make_training_env(vec_env, 1, 0, {"base": "fs", "action_repeat": 10}, {}, monitor, {})
    assert not monitor.exists()


def test_loading_a_model_of_another_env_is_refused_naming_both_spaces(tmp_path) -> None:
    """A model of another env (SB3's SAC on Pendulum-v1) in a run directory (run.json beside it) is refused by
    ``load_run`` and by the evaluation, naming its spaces and the residual interface's; nothing is written."""
    from stable_baselines3 import SAC

    from agents.evaluation import evaluate_to_files

    model = tmp_path / "model.zip"
    SAC("MlpPolicy", "Pendulum-v1", buffer_size=10, learning_starts=0, policy_kwargs={"net_arch": [8]}, device="cpu").save(model)
    (tmp_path / "run.json").write_text(json.dumps({"algo": "sac", "base": "fs", "scale": None, "action_repeat": 10,
                                                   "env_kwargs": {}, "seed": 0, "timesteps": 0}))  # fmt: skip
    message = (r"model\.zip is a model of another env: it takes observations \(3,\) and gives actions \(1,\), "
               r"the residual interface's are \(42,\) and \(6,\)$")  # fmt: skip
    with pytest.raises(ValueError, match=message):
        load_run(model)
    out = tmp_path / "evaluation"
    with pytest.raises(ValueError, match=message):
        evaluate_to_files(str(model), 1, 0, ["nominal"], out)
    assert not out.exists()


# --- agents/cli/evaluate.py: --conditions and --randomize --------------------------------------------------------
@pytest.mark.parametrize("text", ["nominal,bogus", ",", "", "Nominal", "stiff-wall"])
def test_evaluate_refuses_unknown_or_empty_conditions_as_a_usage_error(capsys, text: str) -> None:
    """``--conditions`` with an unknown name, or none, is one usage line (status 2) naming the known conditions."""
    from agents.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["evaluate", "--policy", "voltage", "--episodes", "1", "--conditions", text])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("puma-impedance evaluate: error: argument --conditions: conditions must be among nominal, "
                          f"randomized, stiff_wall, soft_wall, beyond_ranges, got {text!r}")  # fmt: skip


@pytest.mark.parametrize(
    "options, conditions",
    [
        (["--conditions", " stiff_wall , beyond_ranges "], ["stiff_wall", "beyond_ranges"]),
        (["--conditions", "stiff_wall", "--randomize"], ["stiff_wall", "randomized"]),
        (["--conditions", "randomized,soft_wall", "--randomize"], ["randomized", "soft_wall"]),
        (["--only-randomized"], ["randomized"]),
        (["--randomize"], ["nominal", "randomized"]),
    ],
    ids=["conditions", "conditions+randomize", "randomized-already-listed", "only-randomized", "randomize"],
)
def test_evaluate_runs_the_conditions_asked_for_in_order(tmp_path, monkeypatch, capsys, options, conditions) -> None:
    """``evaluate`` evaluates (and writes, in JSON and Markdown) exactly the conditions of ``--conditions`` in their
    order, ``--randomize`` adding ``randomized`` once at the end unless listed, ``--only-randomized`` it alone; each
    condition's episode is that condition's (as ``evaluate_episodes`` runs it; in these 40 steps, shortened from
    the episode's 4000, the arm reaches no wall, so only the plant conditions tell theirs apart)."""
    from agents import evaluation
    from agents.cli import main

    monkeypatch.setattr(evaluation, "EPISODE_STEPS", 40)
    out = tmp_path / "eval"
    assert main(["evaluate", "--policy", "voltage", "--episodes", "1", "--seed", "3", *options, "--out", str(out)]) == 0
    capsys.readouterr()
    report = json.loads((out / "evaluation.json").read_text())
    assert list(report["conditions"]) == conditions
    rows = [line.split("|")[2].strip() for line in (out / "evaluation.md").read_text().splitlines() if line.startswith("| voltage |")]
    assert rows == conditions
    for condition in conditions:
        episode = report["conditions"][condition]["episodes"]
        direct = evaluation.evaluate_episodes(lambda env: make_controller("voltage", env), 1, 3, condition)
        assert len(episode) == 1 and episode[0]["steps"] == 40
        assert episode[0]["return"] == pytest.approx(direct[0]["return"], rel=1e-12)
        assert episode[0]["seed"] == direct[0]["seed"]


# --- controllers/registry.py: refusals ---------------------------------------------------------------------------
@pytest.fixture
def private_registry(monkeypatch):
    """The registry as shipped, in a copy that the test may change."""
    monkeypatch.setattr(registry, "CONTROLLERS", dict(CONTROLLERS))
    return registry.CONTROLLERS


def test_the_registered_names_are_the_reports_in_order() -> None:
    """``controller_names`` lists the registry's names in its order."""
    assert controller_names() == ("voltage", "fs", "fs_no_corrective", "fs_transpose", "fs_ff") == tuple(CONTROLLERS)


def test_a_name_cannot_be_registered_twice(private_registry) -> None:
    """Registering a taken name is refused and the registered entry stays."""
    from controllers import VoltageImpedanceController

    entry = private_registry["fs"]
    with pytest.raises(ValueError, match="a controller is already registered as 'fs'"):
        register_controller("fs", VoltageImpedanceController, label="impostor")
    assert private_registry["fs"] is entry and len(private_registry) == 5


def test_tracks_must_be_reference_or_target(private_registry) -> None:
    """An entry's ``tracks`` is ``"reference"`` or ``"target"``: another value is refused and nothing is registered."""
    from controllers import VoltageImpedanceController

    for tracks in ("targets", "Reference", ""):
        with pytest.raises(ValueError, match=rf"tracks must be one of \('reference', 'target'\), got '{tracks}'"):
            ControllerEntry(VoltageImpedanceController, tracks=tracks)
        with pytest.raises(ValueError, match="tracks must be one of"):
            register_controller("edge", VoltageImpedanceController, tracks=tracks)
        assert "edge" not in private_registry
    register_controller("edge", VoltageImpedanceController, tracks="target")
    assert private_registry["edge"].tracks == "target" and private_registry["edge"].label == "edge"
    assert controller_names()[-1] == "edge"


@pytest.mark.parametrize("name", ["pid", "FS", "none", ""])
def test_make_controller_refuses_an_unknown_name_listing_the_known(name: str) -> None:
    """``make_controller`` of an unregistered name is refused with the registered names."""
    with pytest.raises(ValueError, match=rf"controller must be one of \['voltage', 'fs', 'fs_no_corrective', 'fs_transpose', "
                                         rf"'fs_ff'\], got '{name}'"):  # fmt: skip
        make_controller(name, EnvConfig.from_kwargs())
