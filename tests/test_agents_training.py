"""Residual RL end to end: short SB3 runs (train, save, load, evaluate), the evaluate and compare commands."""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np
import pytest

from agents.evaluation import evaluate_episodes, evaluate_to_files, policy_factory
from agents.hyperparams import ALGORITHMS
from agents.residual import ResidualPolicy
from agents.training import TrainConfig, load_run, train
from controllers import FourierSeriesImpedanceController
from agents.cli import compare as compare_cli
from agents.cli import evaluate as evaluate_cli
from agents.cli import train as train_cli
from agents.cli import COMMANDS
from puma_impedance_env.evaluation import run_episode

#: a few hundred steps: enough for gradient updates, short enough for the suite
SHORT = {
    "sac": {"learning_starts": 100},
    "td3": {"learning_starts": 100},
    "ppo": {"n_steps": 100, "batch_size": 50, "n_epochs": 2},
}


def main(argv: list[str]) -> int:
    """The project's command line restricted to this package's commands (independent of the other commands)."""
    parser = argparse.ArgumentParser(prog="puma-impedance")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in (train_cli, evaluate_cli, compare_cli):
        module.add_parser(sub)
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


def test_commands_are_registered() -> None:
    assert COMMANDS["train"] == "agents.cli.train"
    assert COMMANDS["evaluate"] == "agents.cli.evaluate"
    assert COMMANDS["compare"] == "agents.cli.compare"


@pytest.fixture(scope="module")
def fs_return() -> float:
    env = gym.make("PumaImpedance-v0")
    return float(run_episode(env, FourierSeriesImpedanceController(env), seed=0).reward.sum())


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_short_training_saves_loads_and_evaluates_the_same(tmp_path, algo: str, fs_return: float) -> None:
    out = tmp_path / algo
    result = train(
        TrainConfig(
            out=out, algo=algo, base="fs", timesteps=300, seed=0, eval_freq=300, checkpoint_freq=200,
            progress_bar=False, overrides=SHORT[algo],
        )
    )
    assert result.model_path.is_file() and (out / "run.json").is_file()
    assert json.loads((out / "run.json").read_text())["torch_threads"] == 1  # (another count changes the weights)
    assert (out / "checkpoints" / "model_200_steps.zip").is_file()
    assert (out / "best" / "best_model.zip").is_file()
    monitor = next((out / "monitor").glob("*.monitor.csv")).read_text().splitlines()
    assert "episode_reward_position" in monitor[1] and "episode_mean_position_error" in monitor[1]
    np.testing.assert_array_equal(result.eval_timesteps, [0, 300])
    # the untrained agent (zero output layer) is the FS controller: same return (float32 rewards in the VecEnv)
    assert result.eval_returns[0] == pytest.approx(fs_return, rel=1e-5)
    assert result.info.timesteps == 300 and result.info.algo == algo

    model, info = load_run(result.model_path)
    assert info == result.info
    kwargs = info.wrapper_kwargs()
    trained = evaluate_episodes(lambda env: ResidualPolicy(env, result.model, **kwargs), 1, 0, "nominal")
    loaded = evaluate_episodes(lambda env: ResidualPolicy(env, model, **kwargs), 1, 0, "nominal")
    assert loaded[0]["return"] == trained[0]["return"]
    assert loaded[0]["rms_error_target"] == trained[0]["rms_error_target"]
    # a checkpoint loads through the run directory too; a model without run.json (RL Zoo) with its algorithm
    load_run(out / "checkpoints" / "model_200_steps.zip")
    elsewhere = tmp_path / "zoo" / "PumaImpedance-v0.zip"
    elsewhere.parent.mkdir()
    elsewhere.write_bytes(result.model_path.read_bytes())
    _, zoo_info = load_run(elsewhere, algo=algo)
    assert zoo_info.base == "fs" and zoo_info.action_repeat == 10
    with pytest.raises(ValueError, match="run.json"):  # (a model without its record, and no algorithm given)
        load_run(elsewhere)
    assert result.info.status == "complete" and result.info.budget == 300


def test_training_is_deterministic_under_a_seed(tmp_path) -> None:
    runs = [
        train(TrainConfig(out=tmp_path / f"r{i}", algo="td3", base="voltage", timesteps=150, seed=4, eval_freq=1000,
                          checkpoint_freq=0, progress_bar=False, overrides={"learning_starts": 50}))
        for i in range(2)
    ]
    obs = np.random.default_rng(1).uniform(-2, 2, (8, runs[0].model.observation_space.shape[0])).astype(np.float32)
    a0, _ = runs[0].model.predict(obs, deterministic=True)
    a1, _ = runs[1].model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a0, a1)
    assert np.any(a0 != 0.0)


def test_train_config_and_policy_errors(tmp_path) -> None:
    with pytest.raises(ValueError, match="algo"):
        TrainConfig(out=tmp_path, algo="dqn")
    with pytest.raises(ValueError, match="base"):
        TrainConfig(out=tmp_path, base="pid")
    with pytest.raises(ValueError, match="timesteps"):
        TrainConfig(out=tmp_path, timesteps=0)
    with pytest.raises(ValueError, match="policy"):
        policy_factory("pid")
    with pytest.raises(ValueError, match="not found"):
        load_run(tmp_path / "missing.zip")
    (tmp_path / "empty.zip").write_bytes(b"")
    with pytest.raises(ValueError, match="not a Stable-Baselines3 model"):
        load_run(tmp_path / "empty.zip")


def test_evaluate_command_writes_json_and_markdown(tmp_path, capsys) -> None:
    assert main(["evaluate", "--policy", "voltage", "--episodes", "2", "--randomize", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "evaluation.json").read_text())
    assert set(report["conditions"]) == {"nominal", "randomized"}
    nominal = report["conditions"]["nominal"]["summary"]
    assert nominal["return"]["n"] == 2 and nominal["return"]["ci95"] == 0.0  # deterministic nominal env
    assert 11.0 < nominal["saturation_percent_mean"]["mean"] < 32.0  # the voltage controller chatters
    randomized = report["conditions"]["randomized"]["episodes"]
    assert randomized[0]["seed"] == 1_000_000 and randomized[1]["seed"] == 1_000_001
    assert randomized[0]["return"] != randomized[1]["return"]
    assert "| voltage | randomized | 2 |" in (tmp_path / "evaluation.md").read_text()
    assert "RMS" in capsys.readouterr().out


def test_evaluate_rejects_base_for_a_controller() -> None:
    with pytest.raises(ValueError, match="--base"):
        evaluate_to_files("fs", 1, 0, ["nominal"], base="voltage")
    with pytest.raises(ValueError, match="condition"):
        evaluate_to_files("fs", 1, 0, ["windy"])


def test_compare_through_ray_equals_serial_and_regenerates_identically(tmp_path, monkeypatch) -> None:
    """The study through Ray; a job run in process gives the result its Ray worker gave (a learned one and a classical
    one, each evaluated on every condition), and the study written again from the results has the same bytes."""
    pytest.importorskip("ray")
    import copy
    import dataclasses

    from agents import compare

    written = []
    real_write_study = compare.write_study

    def write_study(config, results, *args, **kwargs):
        written.append((config, copy.deepcopy(list(results))))
        return real_write_study(config, results, *args, **kwargs)

    monkeypatch.setattr(compare, "write_study", write_study)
    common = [
        "compare", "--quick", "--algos", "sac", "--bases", "fs_ff", "--trainings", "nominal", "--smooth-bases", "",
        "--timesteps", "200", "--seeds", "0,1", "--episodes", "1", "--eval-freq", "100", "--n-envs", "2",
        "--set", "sac:learning_starts=100",
    ]  # fmt: skip
    assert main([*common, "--out", str(tmp_path / "ray"), "--num-cpus", "2"]) == 0
    (config, results), = written
    jobs = config.jobs()
    for name in ("sac_fs_ff_nominal_s0", "fs_ff_alone"):  # in process, as the serial executor runs them
        i = [j.name for j in jobs].index(name)
        here = compare.run_job(jobs[i])
        for key in ("episodes", "learning_curve"):
            assert here.get(key) == results[i].get(key), (name, key)
        assert here["files"].get("run.json") == results[i]["files"].get("run.json"), name
        results[i] = here
    real_write_study(dataclasses.replace(config, out=tmp_path / "serial"), results, 0.0, log=lambda _: None)
    out = tmp_path / "ray"
    table = (out / "table.md").read_text()
    for label in ("FS with feedforward alone", "SAC on FS with feedforward (nominal)", "Verdicts",
                  "Paired difference to FS with feedforward alone"):  # fmt: skip
        assert label in table
    report = json.loads((out / "results.json").read_text())
    assert {j["name"] for j in report["jobs"]} == {
        "sac_fs_ff_nominal_s0", "sac_fs_ff_nominal_s1", "voltage_alone", "fs_alone", "fs_ff_alone",
    }  # fmt: skip
    entry = report["summary"]["residual:fs_ff:sac:nominal"]["stiff_wall"]
    assert entry["unit"] == "training seeds"
    ret = entry["summary"]["return"]
    assert ret["n"] == 2 and ret["ci95"] is not None and ret["ci"] == [ret["mean"] - ret["ci95"], ret["mean"] + ret["ci95"]]
    assert {"difference_to_base", "difference_to_fs_ff"} <= set(entry)
    assert (out / "learning_curves.png").stat().st_size > 10_000
    assert (out / "timings" / "learning_curves_wall_clock.png").is_file()
    assert "duration_seconds" in json.loads((out / "timings" / "timings.json").read_text())
    # no wall clock outside timings/, and the result does not depend on where the jobs ran
    for name in ("results.json", "table.md", "details.md"):
        assert (out / name).read_bytes() == (tmp_path / "serial" / name).read_bytes(), name
    record = json.loads((out / "runs" / "sac_fs_ff_nominal_s0" / "run.json").read_text())
    assert record["wall_clock"] is None and record["status"] == "complete" and record["torch_threads"] == 1
    for path in (out / "results.json", *(out / "runs").glob("*/metrics.json")):
        assert b"wall_clock" not in path.read_bytes(), path
    assert "seed" not in entry["summary"]  # (an episode's identifier, not a metric)
    # a model written by compare evaluates through the evaluate command's loader
    label, _ = policy_factory(str(out / "runs" / "sac_fs_ff_nominal_s0" / "model.zip"))
    assert label.startswith("sac on fs_ff")
    # a second run into the same folder is refused before any job runs, unless --overwrite (a grid of one tiny job:
    # were the refusal broken, the test would train 100 steps, not the default grid's hours)
    from agents.compare import CompareConfig, run_compare

    tiny = CompareConfig(out=out, executor="serial", algos=("sac",), bases=("fs_ff",), trainings=("nominal",),
                         seeds=(0,), smooth_bases=(), timesteps={"sac": 100}, episodes=1)  # fmt: skip
    with pytest.raises(ValueError, match="already holds a study"):
        run_compare(tiny)


def test_parallel_training_envs(tmp_path) -> None:
    result = train(
        TrainConfig(out=tmp_path, algo="ppo", base="fs", timesteps=200, n_envs=2, vec_env="subproc", eval_freq=1000,
                    checkpoint_freq=0, progress_bar=False, overrides={"n_steps": 50, "batch_size": 50, "n_epochs": 1})
    )
    assert result.info.n_envs == 2 and result.info.timesteps == 200
    assert len(list((tmp_path / "monitor").glob("*.monitor.csv"))) == 2


def test_batched_training_envs_through_the_command(tmp_path, capsys) -> None:
    """``train --n-envs 2`` runs batched by default: it trains, logs, saves, loads and evaluates; the same
    seed with ``--vec-env dummy`` trains on the same transitions, so to the same model."""
    common = ["train", "--algo", "ppo", "--base", "fs", "--timesteps", "300", "--seed", "2", "--n-envs", "2",
              "--eval-freq", "1000", "--checkpoint-freq", "0", "--no-progress-bar",
              "--set", "n_steps=50", "--set", "batch_size=50", "--set", "n_epochs=1"]
    assert main(common + ["--out", str(tmp_path / "batched"), "--vec-env", "batched"]) == 0
    assert "300 agent steps" in capsys.readouterr().out
    monitor = (tmp_path / "batched" / "monitor" / "batched.monitor.csv").read_text().splitlines()
    assert "episode_reward_position" in monitor[1] and "episode_mean_position_error" in monitor[1]
    model, info = load_run(tmp_path / "batched" / "model.zip")
    assert info.n_envs == 2 and info.timesteps == 300
    episode = evaluate_episodes(lambda env: ResidualPolicy(env, model, **info.wrapper_kwargs()), 1, 0, "nominal")[0]
    assert np.isfinite(episode["return"]) and episode["rms_error_target"] > 0
    assert main(common + ["--out", str(tmp_path / "dummy"), "--vec-env", "dummy"]) == 0
    dummy, _ = load_run(tmp_path / "dummy" / "model.zip")
    obs = np.random.default_rng(0).uniform(-2, 2, (16, model.observation_space.shape[0])).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], dummy.predict(obs, deterministic=True)[0])
    assert np.any(model.predict(obs, deterministic=True)[0] != 0.0)  # (it learned something)
    assert len(list((tmp_path / "dummy" / "monitor").glob("*.monitor.csv"))) == 2
    with pytest.raises(ValueError, match="vec_env"):
        TrainConfig(out=tmp_path, vec_env="threads")


# --- what a run takes from its hyperparameter file and config (against the YAML read
# --- by hand), the per-env division of the evaluation and checkpoint periods, an overwritten run's leftovers -------


def _yaml_entry(algo: str) -> dict:
    import yaml

    from agents.hyperparams import HYPERPARAMS_DIR

    return yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text())["PumaImpedance-v0"]


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_a_run_takes_its_own_algorithms_hyperparameters(tmp_path, algo: str) -> None:
    """The plan of a run: the shipped file of its algorithm (not another's), the budget, wrapper and constructor keys
    as the YAML gives them; ``--set`` replaces a key of the file; nothing is written."""
    from agents.training import _plan

    entry = _yaml_entry(algo)
    wrapper = entry["env_wrapper"][0]["agents.ResidualWrapper"]
    plan = _plan(TrainConfig(out=tmp_path / "run", algo=algo))
    assert plan.timesteps == entry["n_timesteps"] and plan.n_envs == entry.get("n_envs", 1)
    assert plan.wrapper_kwargs == {"base": "fs", "scale": wrapper["scale"], "action_repeat": wrapper["action_repeat"]}
    for key in ("gamma", "batch_size", "learning_rate", "tau", "n_steps", "n_epochs", "gae_lambda", "max_grad_norm"):
        if key in entry:
            assert plan.algo_kwargs[key] == pytest.approx(entry[key]), key
        else:
            assert key not in plan.algo_kwargs, key
    assert ("action_noise" in plan.algo_kwargs) == ("noise_type" in entry)
    if "noise_std" in entry:
        np.testing.assert_allclose(plan.algo_kwargs["action_noise"]._sigma, entry["noise_std"] * np.ones(6))
    overridden = _plan(TrainConfig(out=tmp_path / "run", algo=algo, overrides={"gamma": 0.9}, timesteps=77))
    assert overridden.algo_kwargs["gamma"] == 0.9 and overridden.timesteps == 77
    assert not (tmp_path / "run").exists()


def test_a_runs_plan_follows_its_config(tmp_path) -> None:
    """Pure RL takes the whole voltage range (no file scale), an explicit scale and action repeat win, the smoothness
    weight reaches the reward (and 0 leaves it alone), randomize trains on the randomized condition, and a file
    without an action repeat gets the documented 10."""
    from agents.envs import condition_kwargs
    from agents.training import _plan

    assert "scale" not in _plan(TrainConfig(out=tmp_path, base="none")).wrapper_kwargs
    plan = _plan(TrainConfig(out=tmp_path, base="none", scale=7.5, action_repeat=4, voltage_rate=0.5))
    assert plan.wrapper_kwargs == {"base": "none", "scale": 7.5, "action_repeat": 4}
    assert plan.env_kwargs == {"reward_weights": {"voltage_rate": 0.5}}
    assert _plan(TrainConfig(out=tmp_path)).env_kwargs == condition_kwargs("nominal") == {}
    assert _plan(TrainConfig(out=tmp_path, randomize=True)).env_kwargs == {"randomization": True, "sensor_noise": True}
    bare = tmp_path / "bare.yml"
    bare.write_text("PumaImpedance-v0:\n  n_timesteps: 100\n  policy: MlpPolicy\n  gamma: 0.9\n")
    plan = _plan(TrainConfig(out=tmp_path, hyperparams=bare))
    assert plan.wrapper_kwargs == {"base": "fs", "action_repeat": 10} and plan.timesteps == 100
    assert plan.algo_kwargs == {"gamma": 0.9}


def test_periods_count_agent_steps_over_all_envs_and_overwrite_leaves_only_the_new_run(tmp_path) -> None:
    """With two training envs, --eval-freq and --checkpoint-freq still count agent steps (both envs'): evaluations at
    0, 20, 40 and checkpoints at 20 and 40 steps; an overwritten previous run leaves nothing behind (not even the
    folder it was set aside in)."""
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "model_999_steps.zip").write_bytes(b"old")
    (out / "run.json").write_text(json.dumps({"base": "voltage"}))
    (out / "model.zip").write_bytes(b"the old model")
    result = train(TrainConfig(out=out, algo="sac", timesteps=40, n_envs=2, eval_freq=20, checkpoint_freq=20,
                               progress_bar=False, overwrite=True,
                               overrides={"learning_starts": 10, "buffer_size": 1000, "batch_size": 16}))  # fmt: skip
    np.testing.assert_array_equal(result.eval_timesteps, [0, 20, 40])
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["model_20_steps.zip", "model_40_steps.zip"]
    assert sorted(p.name for p in out.iterdir()) == ["best", "checkpoints", "eval", "model.zip", "monitor", "run.json"]
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "complete" and record["timesteps"] == 40 and record["n_envs"] == 2
    assert (out / "model.zip").read_bytes() != b"the old model"


def test_hyperparameter_ranges_at_their_ends_and_the_zoo_forms() -> None:
    """Each range's ends as its message states them ("(0, 1]" refuses 0 and takes 1), -1 gradient steps (SB3's "as
    many as steps"), a ``lin_`` schedule linear over the whole training, the RL Zoo's noise types and default std."""
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    from agents.hyperparams import ZooHyperparams, check_hyperparameters

    taken = check_hyperparameters({"gamma": 1, "tau": 1.0, "gae_lambda": 0.0, "learning_starts": 0, "gradient_steps": -1,
                                   "buffer_size": 10**9, "vf_coef": 0, "batch_size": 1, "sde_sample_freq": -1})  # fmt: skip
    assert taken == {"gamma": 1.0, "tau": 1.0, "gae_lambda": 0.0, "learning_starts": 0, "gradient_steps": -1,
                     "buffer_size": 10**9, "vf_coef": 0.0, "batch_size": 1, "sde_sample_freq": -1}  # fmt: skip
    for key, value, allowed in (("gamma", 0.0, "(0, 1]"), ("tau", 0, "(0, 1]"), ("gamma", 1.0001, "(0, 1]"),
                                ("buffer_size", 10**9 + 1, "[1, 1e+09]"), ("gradient_steps", -2, "[1, 10000] or one of [-1]"),
                                ("batch_size", 0, "[1, 1e+07]"), ("max_grad_norm", 0.0, "(0, 1e+12]"),
                                ("gradient_steps", 1.5, "an integer")):  # fmt: skip
        with pytest.raises(ValueError, match=f"hyperparameter {key} must be .*{allowed}".replace("[", r"\[").replace("(", r"\(")
                           .replace("+", r"\+")):  # fmt: skip
            check_hyperparameters({key: value})
    schedule = check_hyperparameters({"learning_rate": "lin_4e-3"})["learning_rate"]
    assert [schedule(p) for p in (1.0, 0.25, 0.0)] == pytest.approx([4e-3, 1e-3, 0.0])
    base = {"n_timesteps": 100, "policy": "MlpPolicy"}
    normal = ZooHyperparams.from_dict("td3", {**base, "noise_type": "normal"}).algo_kwargs["action_noise"]
    assert type(normal) is NormalActionNoise
    np.testing.assert_array_equal(normal._sigma, np.full(6, 0.1))
    np.testing.assert_array_equal(normal._mu, np.zeros(6))
    ou = ZooHyperparams.from_dict("td3", {**base, "noise_type": "ornstein-uhlenbeck", "noise_std": 0.3}).algo_kwargs
    assert type(ou["action_noise"]) is OrnsteinUhlenbeckActionNoise
    np.testing.assert_array_equal(ou["action_noise"]._sigma, np.full(6, 0.3))
    assert ZooHyperparams.from_dict("sac", {**base, "n_envs": 4096}).n_envs == 4096
    with pytest.raises(ValueError, match="n_envs"):
        ZooHyperparams.from_dict("sac", {**base, "n_envs": 4097})
