"""What a training run takes from its hyperparameter file, its config and its overrides.

The SB3 models built from the shipped RL Zoo files (their hyperparameters read back from the
model, against the YAML read independently), the Zoo's value forms (``[n, "step"]`` /
``[n, "episode"]``, ``lin_`` schedules, text numbers, ``dict(...)`` monitor keywords), the
ranges of the checked hyperparameters and of ``TrainConfig``, the refused ``--set`` keys, and
the ``run.json``/``TrainResult`` of a few tiny runs (the evaluation seeds, the per-condition
episode count, the status of a failed run).
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

from agents.envs import condition_kwargs
from agents.hyperparams import HYPERPARAMS_DIR, ZooHyperparams, check_hyperparameters, load_hyperparams
from agents.residual import MAX_ACTION_REPEAT, ResidualWrapper
from agents.training import TrainConfig, _plan, algorithm_class, check_overrides, train
from puma_impedance_env.registration import ENV_ID

EVAL_SEED = 900_000  # the EvalCallback's first seed (agents/README.md)


@pytest.fixture(autouse=True)
def _one_thread():
    import torch

    torch.set_num_threads(1)
    yield
    torch.set_num_threads(1)


def _entry(algo: str) -> dict:
    return yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text())["PumaImpedance-v0"]


def _write_file(path: Path, algo: str, **changes) -> Path:
    entry = _entry(algo)
    entry.update(changes)
    path.write_text(yaml.safe_dump({"PumaImpedance-v0": entry}))
    return path


def _model(algo: str, tmp_path: Path, **overrides):
    plan = _plan(TrainConfig(out=tmp_path / "unused", algo=algo, overrides=overrides))
    env = ResidualWrapper(gym.make(ENV_ID), **plan.wrapper_kwargs)
    return algorithm_class(algo)(plan.hp.policy, env, seed=0, device="cpu", **plan.algo_kwargs)


# --- the SB3 models the shipped files build --------------------------------------------------------------------------


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_the_built_model_has_the_shipped_files_hyperparameters(tmp_path, algo: str) -> None:
    from stable_baselines3.common.type_aliases import TrainFrequencyUnit

    from agents import policies

    entry = _entry(algo)
    overrides = {"buffer_size": 1000} if algo != "ppo" else {}
    model = _model(algo, tmp_path, **overrides)
    # (the same file with its integers written as floats, as YAML reads 2.56e2, builds the same model)
    floats = _model(algo, tmp_path, **overrides, batch_size=float(entry["batch_size"]))
    assert type(floats.batch_size) is int and floats.batch_size == entry["batch_size"]
    assert type(model.policy).__name__ == entry["policy"].rpartition(".")[2]
    assert load_hyperparams(algo).policy is getattr(policies, entry["policy"].rpartition(".")[2])
    assert model.gamma == pytest.approx(entry["gamma"])
    assert isinstance(model.batch_size, int) and model.batch_size == entry["batch_size"]
    for progress in (1.0, 0.5, 0.0):  # a number is a constant learning rate
        assert model.lr_schedule(progress) == pytest.approx(float(entry["learning_rate"]))
    if algo == "ppo":
        assert model.n_steps == entry["n_steps"] and model.n_epochs == entry["n_epochs"]
        assert model.gae_lambda == pytest.approx(entry["gae_lambda"])
        assert model.clip_range(0.3) == pytest.approx(entry["clip_range"])
        assert model.max_grad_norm == pytest.approx(entry["max_grad_norm"])
    else:
        assert model.tau == pytest.approx(entry["tau"]) and model.learning_starts == entry["learning_starts"]
        assert model.train_freq.frequency == entry["train_freq"] and model.train_freq.unit == TrainFrequencyUnit.STEP
        assert model.gradient_steps == entry["gradient_steps"] and model.buffer_size == 1000
        assert (model.action_noise is not None) == ("noise_type" in entry)


def test_train_freq_in_episodes_and_steps_reaches_the_model(tmp_path) -> None:
    from stable_baselines3.common.type_aliases import TrainFrequencyUnit

    episodes = _model("sac", tmp_path, buffer_size=1000, train_freq=[3.0, "episode"])
    assert type(episodes.train_freq.frequency) is int and episodes.train_freq.frequency == 3 and episodes.train_freq.unit == TrainFrequencyUnit.EPISODE
    steps = _model("td3", tmp_path, buffer_size=1000, train_freq=[4, "step"])
    assert steps.train_freq.frequency == 4 and steps.train_freq.unit == TrainFrequencyUnit.STEP


def test_a_learning_rate_written_as_text_stays_a_constant(tmp_path) -> None:
    """``--set learning_rate=1e-3`` (the train help's own example: YAML reads ``1e-3`` as the string "1e-3") and a file's
    ``learning_rate: 1e-3`` give the constant 1e-3 at every progress, not a schedule decaying to 0 (that is ``lin_``)."""
    from agents.cli._common import parse_overrides

    overrides = parse_overrides(["learning_rate=1e-3", "clip_range=2e-1"])
    assert overrides == {"learning_rate": "1e-3", "clip_range": "2e-1"}  # (PyYAML's reading, the case at hand)
    model = _model("ppo", tmp_path, n_steps=64, batch_size=32, **overrides)
    for progress in (1.0, 0.5, 0.0):
        assert model.lr_schedule(progress) == pytest.approx(1e-3, rel=1e-12)
        assert model.clip_range(progress) == pytest.approx(0.2, rel=1e-12)
    path = tmp_path / "sac.yml"
    path.write_text((HYPERPARAMS_DIR / "sac.yml").read_text().replace("learning_rate: 3.0e-4", "learning_rate: 3e-4"))
    assert _entry("sac")["learning_rate"] == 3.0e-4 and yaml.safe_load(path.read_text())["PumaImpedance-v0"]["learning_rate"] == "3e-4"
    hp = load_hyperparams("sac", path)
    assert hp.algo_kwargs["learning_rate"] == 3e-4


def test_lin_schedules_reach_the_model_and_decay_to_zero(tmp_path) -> None:
    model = _model("ppo", tmp_path, learning_rate="lin_1e-3", clip_range="lin_0.4", n_steps=64, batch_size=32)
    assert [model.lr_schedule(p) for p in (1.0, 0.5, 0.0)] == pytest.approx([1e-3, 5e-4, 0.0])
    assert [model.clip_range(p) for p in (1.0, 0.25)] == pytest.approx([0.4, 0.1])


# --- the Zoo's value forms and the checked ranges --------------------------------------------------------------------


def test_integer_hyperparameters_written_as_floats_become_ints() -> None:
    parsed = check_hyperparameters({"batch_size": 64.0, "n_steps": 2.0e3, "buffer_size": 1e5, "learning_starts": 0.0})
    assert parsed == {"batch_size": 64, "n_steps": 2000, "buffer_size": 100000, "learning_starts": 0}
    assert all(type(v) is int for v in parsed.values())
    assert type(check_hyperparameters({"train_freq": [2.0, "step"]})["train_freq"][0]) is int
    assert type(check_hyperparameters({"gamma": 1})["gamma"]) is float


@pytest.mark.parametrize("key, value", [
    ("batch_size", True), ("gamma", True), ("learning_rate", True), ("learning_rate", 0), ("learning_rate", "lin_0"),
    ("clip_range", 0.0), ("clip_range", "lin_-0.2"), ("gradient_steps", -1.0), ("n_epochs", 10**4 + 1),
    ("policy_delay", 0), ("train_freq", [1, "week"]), ("train_freq", True), ("ent_coef", "auto_0"),
    ("action_noise", 0.1), ("clip_range_vf", 0), ("use_sde", 1),
])  # fmt: skip
def test_out_of_range_or_mistyped_hyperparameters_are_refused_by_name(key: str, value) -> None:
    with pytest.raises(ValueError, match=key):
        check_hyperparameters({key: value})


def test_range_ends_that_are_taken() -> None:
    taken = check_hyperparameters({"n_epochs": 10**4, "policy_delay": 1, "target_policy_noise": 0.0, "target_noise_clip": 0,
                                   "gradient_steps": 10**4, "sde_sample_freq": 10**7, "clip_range_vf": None,
                                   "ent_coef": "auto", "train_freq": [1, "episode"]})  # fmt: skip
    assert taken == {"n_epochs": 10**4, "policy_delay": 1, "target_policy_noise": 0.0, "target_noise_clip": 0.0,
                     "gradient_steps": 10**4, "sde_sample_freq": 10**7, "clip_range_vf": None, "ent_coef": "auto",
                     "train_freq": (1, "episode")}  # fmt: skip
    with pytest.raises(ValueError, match=r"n_epochs must be an integer in \[1, 10000\]"):
        check_hyperparameters({"n_epochs": 0})


def test_zoo_text_forms_of_a_file_parse() -> None:
    raw = {"n_timesteps": "2e4", "policy": "agents.policies.ResidualSACPolicy",
           "monitor_kwargs": "dict(info_keywords=('episode_mean_position_error',))",
           "env_wrapper": ["some.OtherWrapper", {"agents.ResidualWrapper": {"base": "voltage", "scale": 5.0}}]}  # fmt: skip
    hp = ZooHyperparams.from_dict("sac", raw)
    assert hp.n_timesteps == 20000 and type(hp.n_timesteps) is int
    assert hp.monitor_kwargs == {"info_keywords": ("episode_mean_position_error",)}
    assert hp.wrapper_kwargs == {"base": "voltage", "scale": 5.0}
    assert hp.policy.__name__ == "ResidualSACPolicy"


# --- the plan of a run: config over file, the refused settings ------------------------------------------------------


def test_action_repeat_range_of_a_run(tmp_path) -> None:
    assert MAX_ACTION_REPEAT == 20
    assert _plan(TrainConfig(out=tmp_path, action_repeat=MAX_ACTION_REPEAT)).wrapper_kwargs["action_repeat"] == 20
    assert _plan(TrainConfig(out=tmp_path, action_repeat=1)).wrapper_kwargs["action_repeat"] == 1
    with pytest.raises(ValueError, match="action_repeat"):
        TrainConfig(out=tmp_path, action_repeat=21)
    for bad in (0, 21, 2.0, True):
        file = tmp_path / "bad.yml"
        _write_file(file, "sac", env_wrapper=[{"agents.ResidualWrapper": {"base": "fs", "action_repeat": bad}}])
        with pytest.raises(ValueError, match=r"action_repeat must be an integer in \[1, 20\]"):
            _plan(TrainConfig(out=tmp_path, hyperparams=file))
    _write_file(file, "sac", env_wrapper=[{"agents.ResidualWrapper": {"base": "fs", "action_repeat": 20}}])
    assert _plan(TrainConfig(out=tmp_path, hyperparams=file)).wrapper_kwargs["action_repeat"] == 20


def test_one_env_runs_dummy_and_several_run_batched_by_default(tmp_path) -> None:
    assert _plan(TrainConfig(out=tmp_path)).vec_env == "dummy"
    assert _plan(TrainConfig(out=tmp_path, n_envs=2)).vec_env == "batched"
    assert _plan(TrainConfig(out=tmp_path, n_envs=2, vec_env="dummy")).vec_env == "dummy"


def test_episode_train_freq_needs_a_single_env(tmp_path) -> None:
    assert _plan(TrainConfig(out=tmp_path, overrides={"train_freq": [2, "episode"]})).algo_kwargs["train_freq"] == (2, "episode")
    assert _plan(TrainConfig(out=tmp_path, n_envs=2, overrides={"train_freq": [2, "step"]})).n_envs == 2
    with pytest.raises(ValueError, match=r"train_freq \[2, 'episode'\].*n_envs 2"):
        _plan(TrainConfig(out=tmp_path, n_envs=2, overrides={"train_freq": [2, "episode"]}))


@pytest.mark.parametrize("key", ["seed", "env", "verbose", "device", "tensorboard_log", "policy", "not_a_key"])
def test_set_refuses_the_keys_train_fixes(tmp_path, key: str) -> None:
    with pytest.raises(ValueError, match=f"--set {key}: not a hyperparameter of SAC"):
        _plan(TrainConfig(out=tmp_path / "run", overrides={key: 1}))
    assert not (tmp_path / "run").exists()


def test_set_values_are_range_checked_on_their_own() -> None:
    check_overrides("ppo", {"gamma": 0.5, "n_epochs": 3})
    with pytest.raises(ValueError, match=r"hyperparameter gamma must be a number in \(0, 1\]"):
        check_overrides("ppo", {"gamma": 2})
    with pytest.raises(ValueError, match="learning_rate"):
        check_overrides("sac", {"learning_rate": "lin_-1"})


def test_train_config_ranges(tmp_path) -> None:
    assert TrainConfig(out=tmp_path, seed=99_999).seed == 99_999
    assert TrainConfig(out=tmp_path, eval_episodes=100_000).eval_episodes == 100_000
    for name, value in (("seed", 100_000), ("seed", True), ("seed", -1), ("eval_episodes", 100_001), ("eval_episodes", 0),
                        ("n_envs", True), ("torch_threads", 0), ("verbose", 3), ("eval_freq", 0)):  # fmt: skip
        with pytest.raises(ValueError, match=f"{name} must be an integer"):
            TrainConfig(out=tmp_path, **{name: value})
    with pytest.raises(ValueError, match="overrides"):
        TrainConfig(out=tmp_path, overrides={1: 0.5})


# --- tiny runs: run.json, the evaluation seeds and episodes, a failed run --------------------------------------------


def _fs_returns(env_kwargs: dict, seeds: list[int]) -> list[float]:
    from controllers import FourierSeriesImpedanceController
    from puma_impedance_env.evaluation import run_episode

    env = gym.make(ENV_ID, **env_kwargs)
    return [float(run_episode(env, FourierSeriesImpedanceController(env), seed=s).reward.sum()) for s in seeds]


def test_a_run_records_the_files_settings_and_evaluates_nominal_once(tmp_path) -> None:
    """The budget, scale, action repeat and monitor columns of the file (given in the Zoo's text forms), the config's
    seed and threads; on the nominal condition one evaluation episode, whatever ``eval_episodes``."""
    file = _write_file(tmp_path / "sac.yml", "sac", n_timesteps=6, buffer_size=1000,
                       env_wrapper=[{"agents.ResidualWrapper": {"base": "fs", "scale": 12.5, "action_repeat": 20}}],
                       monitor_kwargs="dict(info_keywords=('episode_mean_position_error',))")  # fmt: skip
    out = tmp_path / "run"
    result = train(TrainConfig(out=out, algo="sac", seed=4, hyperparams=file, eval_freq=10**6, eval_episodes=3,
                               checkpoint_freq=0, progress_bar=False, torch_threads=2))  # fmt: skip
    record = json.loads((out / "run.json").read_text())
    assert {k: record[k] for k in ("algo", "base", "scale", "action_repeat", "env_kwargs", "seed", "timesteps", "n_envs",
                                   "status", "budget", "torch_threads")} == {
        "algo": "sac", "base": "fs", "scale": 12.5, "action_repeat": 20, "env_kwargs": {}, "seed": 4, "timesteps": 6,
        "n_envs": 1, "status": "complete", "budget": 6, "torch_threads": 2}  # fmt: skip
    assert record["wall_clock"] > 0.0 and result.info.wall_clock == record["wall_clock"]
    assert result.model.num_timesteps == 6 and result.model_path == out / "model.zip"
    assert sorted(p.name for p in (out / "monitor").iterdir()) == ["0.monitor.csv"]
    header = (out / "monitor" / "0.monitor.csv").read_text().splitlines()[1].split(",")
    assert header == ["r", "l", "t", "episode_mean_position_error"]
    log = np.load(out / "eval" / "evaluations.npz")
    assert log["results"].shape == (1, 1)  # (only the evaluation at step 0; the nominal env is deterministic)
    np.testing.assert_array_equal(result.eval_timesteps, [0])
    assert result.eval_returns[0] == pytest.approx(_fs_returns({}, [0])[0], rel=1e-9)


def test_randomized_runs_evaluate_on_the_fixed_held_out_seeds(tmp_path) -> None:
    """Under --randomize the EvalCallback's episodes reset with 900,000 + j whatever the training seed: the untrained
    agent's evaluation is the FS controller's mean return over those plants; run.json records the batched envs."""
    out = tmp_path / "run"
    result = train(TrainConfig(out=out, algo="sac", base="fs", timesteps=8, seed=7, n_envs=2, randomize=True,
                               eval_episodes=2, eval_freq=10**6, checkpoint_freq=0, progress_bar=False,
                               overrides={"buffer_size": 1000}))  # fmt: skip
    record = json.loads((out / "run.json").read_text())
    assert record["n_envs"] == 2 and record["env_kwargs"] == condition_kwargs("randomized") and record["seed"] == 7
    assert record["status"] == "complete" and record["timesteps"] == 8 and record["scale"] == 15.0
    log = np.load(out / "eval" / "evaluations.npz")
    assert log["results"].shape == (1, 2)
    expected = _fs_returns(condition_kwargs("randomized"), [EVAL_SEED, EVAL_SEED + 1])
    np.testing.assert_allclose(log["results"][0], expected, rtol=1e-9)
    assert result.eval_returns[0] == pytest.approx(np.mean(expected), rel=1e-9)


def test_a_run_that_fails_in_training_is_recorded_as_failed(tmp_path, monkeypatch) -> None:
    from stable_baselines3 import SAC

    def failing_learn(self, *args, **kwargs):
        self.num_timesteps = 5
        raise RuntimeError("boom in training")

    monkeypatch.setattr(SAC, "learn", failing_learn)
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="boom in training"):
        train(TrainConfig(out=out, algo="sac", timesteps=10, checkpoint_freq=0, progress_bar=False,
                          overrides={"buffer_size": 1000}))  # fmt: skip
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "failed" and record["timesteps"] == 5 and record["budget"] == 10
    assert not (out / "model.zip").exists()



def test_a_second_ctrl_c_stops_at_once_and_still_saves_the_model(tmp_path, monkeypatch) -> None:
    """Two SIGINTs during the evaluation before the first step: the second stops the run there (no evaluation logged,
    no step taken), and the untrained model is still saved with the status ``interrupted``."""
    import signal

    import agents.training as training

    class CtrlCTwiceAtFirstReset(training.SeedCycle):
        def reset(self, **kwargs):
            if self._next == 0:
                signal.raise_signal(signal.SIGINT)
                signal.raise_signal(signal.SIGINT)
            return super().reset(**kwargs)

    monkeypatch.setattr(training, "SeedCycle", CtrlCTwiceAtFirstReset)
    out = tmp_path / "run"
    result = train(TrainConfig(out=out, algo="sac", timesteps=50, eval_freq=10**6, checkpoint_freq=0, progress_bar=False,
                               overrides={"buffer_size": 1000}))  # fmt: skip
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "interrupted" and record["timesteps"] == 0 and result.model.num_timesteps == 0
    assert result.eval_timesteps.size == 0 and (out / "model.zip").is_file()
