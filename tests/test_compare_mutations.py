"""Mutation-hardening of the study's statistics, outputs and run-directory handling.

Each test pins a behaviour that a small plausible change of ``agents/compare.py``, ``agents/evaluation.py`` or
``agents/training.py`` would break without the rest of the suite noticing: the expected values are computed here by
hand (or by SciPy) on small synthetic inputs; the few trainings are a handful of SAC steps.
"""

from __future__ import annotations

import json
import math
import signal

import numpy as np
import pytest
from scipy import stats

from agents import compare
from agents.compare import CompareConfig, summarize_results, verdicts
from agents.envs import CONDITIONS, HELD_OUT_CONDITIONS, STOCHASTIC_CONDITIONS
from agents.evaluation import jsonable, markdown_table, summarize
from puma_impedance_env.reporting import Estimate
from test_compare_study import _run


# --- synthetic results: `_run` is the study tests' job result (one per policy and seed) ---------------------------


def _t_half_width(values) -> float:
    x = np.asarray(values, dtype=float)
    return float(stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))


def _below(e: Estimate) -> bool:
    return compare._below_zero({"p": {"nominal": {"d": {"m": e}}}}, "p", "nominal", "d", "m")


# --- compare: statistics --------------------------------------------------------------------------
def test_two_seeds_whose_interval_crosses_zero_are_not_below_zero():
    """n = 2 already has an interval: a negative mean whose interval reaches above 0 is not a win."""
    assert not _below(Estimate(-1.0, 2.0, 2, 0.2))
    assert _below(Estimate(-1.0, 0.5, 2, 0.05))


def test_a_classical_controller_is_summarized_over_its_episodes():
    """A controller alone: n = its episodes of ``randomized``, Student-t over them (not one averaged value)."""
    values = [1.0e-3, 2.0e-3, 4.0e-3]
    base = _run("base:fs", 0, {**{c: [3.0e-3] for c in CONDITIONS}, "randomized": values})
    e = summarize_results([base])["base:fs"]["randomized"]["summary"]["rms_error_target"]
    assert e.n == 3 and e.mean == pytest.approx(np.mean(values), rel=1e-12)
    assert e.half_width == pytest.approx(_t_half_width(values), rel=1e-9)
    assert e.std == pytest.approx(np.std(values, ddof=1), rel=1e-12)


def test_a_learned_policy_is_summarized_over_its_seeds_after_averaging_each_seed_s_episodes():
    per_seed = {0: [1.0e-3, 3.0e-3], 1: [2.0e-3, 2.0e-3], 2: [5.0e-3, 1.0e-3]}
    runs = [_run("residual:fs:sac:nominal", s, {**{c: [1.0e-3] for c in CONDITIONS}, "randomized": v})
            for s, v in per_seed.items()]  # fmt: skip
    e = summarize_results(runs)["residual:fs:sac:nominal"]["randomized"]["summary"]["rms_error_target"]
    means = [np.mean(v) for v in per_seed.values()]  # 2e-3, 2e-3, 3e-3
    assert e.n == 3 and e.mean == pytest.approx(np.mean(means), rel=1e-12)
    assert e.half_width == pytest.approx(_t_half_width(means), rel=1e-9)


def test_a_randomized_policy_without_a_nominal_twin_has_no_randomization_evidence():
    runs = [_run("residual:fs:sac:randomized", s, 1.0e-3 + 1e-5 * s) for s in range(2)]
    dr = verdicts(summarize_results(runs), {})["randomization_buys_robustness"]
    assert dr["evidence"] == {"residual:fs:sac:randomized": {}}


def test_the_randomization_verdict_counts_only_configurations_it_could_compare():
    """A randomized configuration without a nominal-trained twin on the same seeds is neither a win nor a loss: alone,
    the answer says there is nothing to compare; beside a compared one, it leaves the denominators."""
    strongest = _run("base:fs_ff", 0, 1.5e-3)
    alone = [_run("residual:fs:sac:randomized", s, 1.0e-3 + 1e-5 * s) for s in range(2)]
    dr = verdicts(summarize_results([strongest, *alone]), {})["randomization_buys_robustness"]
    assert dr["evidence"] == {"residual:fs:sac:randomized": {}}
    assert dr["answer"].startswith("nothing to compare"), dr["answer"]
    # a TD3 pair whose randomized training is better on every held-out condition (paired over seeds 0-2)
    twin = [_run("residual:fs:td3:nominal", s, 4.0e-3 + 1e-4 * s) for s in range(3)]
    randomized = [_run("residual:fs:td3:randomized", s, 1.0e-3 + 2e-4 * s) for s in range(3)]
    dr = verdicts(summarize_results([strongest, *alone, *twin, *randomized]), {})["randomization_buys_robustness"]
    assert set(dr["evidence"]["residual:fs:td3:randomized"]) == set(HELD_OUT_CONDITIONS)
    for c in HELD_OUT_CONDITIONS:
        assert f"{c}: 1 of 1" in dr["answer"], dr["answer"]


def test_what_pure_rl_needs_reads_the_nominal_plant_the_end_of_the_budget_and_only_still_improving_curves():
    strongest = _run("base:fs_ff", 0, 1.5e-3)
    nominal_rms = {c: [(2.0e-3 if c == "nominal" else 9.0e-3)] for c in CONDITIONS}
    sac = [_run("pure:none:sac:nominal", s, nominal_rms, ret=-700.0) for s in range(2)]
    ppo = [_run("pure:none:ppo:nominal", s, {c: [3.0e-3] for c in CONDITIONS}) for s in range(2)]
    curves = {
        "pure:none:sac:nominal": {"timesteps": [0, 100, 200], "plateau": None, "status": "no gain"},
        "pure:none:ppo:nominal": {"timesteps": [0, 500, 1000], "plateau": None, "status": "too short"},
    }
    pure = verdicts(summarize_results([strongest, *sac, *ppo]), curves)["what_pure_rl_needs"]
    row = pure["evidence"]["pure:none:sac:nominal"]
    assert row["rms_error_target_mm"] == pytest.approx(2.0) and row["return_nominal"] == -700.0
    assert row["budget"] == 200 and pure["evidence"]["pure:none:ppo:nominal"]["budget"] == 1000
    assert pure["answer"].startswith("best pure RL: pure:none:sac:nominal at 2.0 mm")
    assert pure["answer"].endswith("no pure-RL curve is still improving at the end of its budget")


def test_each_condition_is_evaluated_with_the_study_s_episodes_only_where_it_is_random(monkeypatch):
    calls = []
    monkeypatch.setattr(compare, "evaluate_episodes",
                        lambda factory, episodes, seed, condition: calls.append((condition, episodes, seed)) or [])  # fmt: skip
    compare._evaluate(lambda env: None, 7)
    assert calls == [(c, 7 if c in STOCHASTIC_CONDITIONS else 1, 0) for c in CONDITIONS]
    assert STOCHASTIC_CONDITIONS == ("randomized",)


# --- evaluation helpers ---------------------------------------------------------------------------
def test_summarize_skips_the_episode_seed_and_metrics_missing_from_some_rows():
    rows = [{"seed": 1000, "return": -1.0, "extra": 5.0}, {"seed": 1001, "return": -3.0}]
    out = summarize(rows)
    assert set(out) == {"return"}
    assert out["return"].mean == -2.0 and out["return"].n == 2
    assert out["return"].half_width == pytest.approx(_t_half_width([-1.0, -3.0]), rel=1e-12)


def test_markdown_table_n_is_the_largest_sample_of_the_row():
    summary = {"return": Estimate(-1.0, 0.5, 5, 0.4), "rms_error_target": Estimate(1e-3, math.nan, 1, math.nan)}
    table = markdown_table([("p", "nominal", summary)])
    row = [c.strip() for c in table.splitlines()[-1].strip("|").split("|")]
    assert row[:3] == ["p", "nominal", "5"]


def test_jsonable_drops_infinities_as_well_as_nans_even_in_tuples():
    assert jsonable({"a": float("inf"), "b": (float("-inf"), 1.5), "c": [float("nan")], "d": 2}) == {
        "a": None, "b": [None, 1.5], "c": [None], "d": 2}  # fmt: skip
    json.dumps(jsonable({"x": float("inf")}), allow_nan=False)


def test_evaluate_to_files_refuses_an_unknown_condition_before_building_the_policy(monkeypatch):
    import agents.evaluation as evaluation

    monkeypatch.setattr(evaluation, "policy_factory", lambda *a, **k: pytest.fail("the policy was built"))
    with pytest.raises(ValueError, match="condition must be one of"):
        evaluation.evaluate_to_files("fs", 1, 0, ["nominal", "windy"])


# --- compare: run_compare's folder handling -------------------------------------------------------
def _fake_job(job):
    """A job's result without training or simulation (every job: one episode per condition)."""
    rms = 1.5e-3 if job.kind == "base" else 1.0e-3 + 1e-5 * job.seed
    r = _run(job.policy, job.seed, rms)
    r["job"] = compare.asdict(job)
    r["name"] = job.name
    r["timings"] = {"train_seconds": 0.0, "eval_seconds": 0.0}
    if job.kind != "base":
        r["learning_curve"] = {"timesteps": [0, 100, 200], "returns": [-900.0, -500.0, -480.0]}
        r["timings"]["curve_train_seconds"] = [0.0, 0.1, 0.2]
        r["files"] = {"run.json": b"{}\n"}
    return r


@pytest.fixture
def fake_study(monkeypatch, tmp_path):
    ran = []

    def run_job(job):
        ran.append(job.name)
        return _fake_job(job)

    monkeypatch.setattr(compare, "run_job", run_job)
    monkeypatch.setattr(compare, "_plot_curves", lambda config, results, path, wall_clock: path.write_bytes(b"png"))
    config = CompareConfig(out=tmp_path / "study", algos=("sac",), bases=("fs_ff",), trainings=("nominal",),
                           seeds=(0, 1), smooth_bases=(), executor="serial")  # fmt: skip
    return config, ran


@pytest.mark.parametrize("previous", ["results.json", "table.md", "details.md", "learning_curves.png", "timings", "runs"])
def test_a_folder_holding_any_output_of_a_study_is_refused_before_any_job_runs(fake_study, previous):
    config, ran = fake_study
    config.out.mkdir()
    target = config.out / previous
    if "." in previous:
        target.write_text("mine")
    else:
        target.mkdir()
    with pytest.raises(ValueError, match="already holds a study"):
        compare.run_compare(config, log=lambda _: None)
    assert ran == [] and sorted(p.name for p in config.out.iterdir()) == [previous]


def test_a_study_writes_its_files_and_leaves_no_partial_store(fake_study):
    config, ran = fake_study
    report = compare.run_compare(config, log=lambda _: None)
    assert ran == ["sac_fs_ff_nominal_s0", "sac_fs_ff_nominal_s1", "voltage_alone", "fs_alone", "fs_ff_alone"]
    assert sorted(p.name for p in config.out.iterdir()) == sorted(
        ["results.json", "table.md", "details.md", "learning_curves.png", "timings", "runs"])  # fmt: skip
    assert sorted(p.name for p in (config.out / "runs").iterdir()) == sorted(ran)
    stored = json.loads((config.out / "results.json").read_text())
    assert stored == json.loads(json.dumps(jsonable(report)))
    e = stored["summary"]["residual:fs_ff:sac:nominal"]["nominal"]["difference_to_fs_ff"]["rms_error_target"]
    d = [1.0e-3 - 1.5e-3, 1.01e-3 - 1.5e-3]
    assert e["mean"] == pytest.approx(np.mean(d), rel=1e-9) and e["n"] == 2
    assert e["ci"] == pytest.approx([np.mean(d) - _t_half_width(d), np.mean(d) + _t_half_width(d)], rel=1e-9)
    assert set(stored["summary"]["residual:fs_ff:sac:nominal"]["nominal"]) == {
        "unit", "summary", "difference_to_base", "difference_to_fs_ff"}  # fmt: skip


def test_overwrite_leaves_nothing_of_the_previous_study(fake_study):
    config, ran = fake_study
    config.out.mkdir()
    (config.out / "runs" / "td3_fs_ff_nominal_s7").mkdir(parents=True)
    (config.out / "runs" / "td3_fs_ff_nominal_s7" / "model.zip").write_bytes(b"old")
    (config.out / "timings").mkdir()
    (config.out / "timings" / "old.json").write_text("{}")
    (config.out / "table.md").write_text("old table")
    (config.out / "notes.txt").write_text("mine")  # (not an output: kept)
    compare.run_compare(config, log=lambda _: None, overwrite=True)
    assert len(ran) == 5
    assert not (config.out / "runs" / "td3_fs_ff_nominal_s7").exists()
    assert not (config.out / "timings" / "old.json").exists()
    assert (config.out / "table.md").read_text() != "old table" and (config.out / "notes.txt").read_text() == "mine"
    assert not (config.out / compare.PARTIAL).exists()


# --- training: run directories and Ctrl-C ---------------------------------------------------------
def _sac(out, **kw):
    from agents.training import TrainConfig

    return TrainConfig(out=out, algo="sac", timesteps=kw.pop("timesteps", 20), eval_freq=10**6, checkpoint_freq=0,
                       progress_bar=False, overrides={"buffer_size": 1000}, **kw)  # fmt: skip


def _files(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _previous_run(out):
    out.mkdir(parents=True)
    (out / "run.json").write_text(json.dumps({"base": "voltage", "note": "previous"}))
    (out / "model.zip").write_bytes(b"the old model")
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / "model_10_steps.zip").write_bytes(b"old checkpoint")
    return _files(out)


def test_a_non_empty_run_directory_is_refused_without_overwrite_and_touched_not(tmp_path):
    from agents.training import train

    out = tmp_path / "run"
    before = _previous_run(out)
    with pytest.raises(ValueError, match="is not empty"):
        train(_sac(out))
    assert _files(out) == before and sorted(p.name for p in out.iterdir()) == ["checkpoints", "model.zip", "run.json"]


def test_overwrite_refuses_a_folder_that_holds_no_previous_run(tmp_path):
    from agents.training import train

    out = tmp_path / "run"
    out.mkdir()
    (out / "model.zip").write_bytes(b"not a run of mine")
    with pytest.raises(ValueError, match="holds no run.json"):
        train(_sac(out, overwrite=True))
    assert _files(out) == {"model.zip": b"not a run of mine"}


def test_a_file_as_run_directory_is_refused(tmp_path):
    from agents.training import train

    out = tmp_path / "run"
    out.write_text("a file")
    with pytest.raises(ValueError, match="is a file, not a run directory"):
        train(_sac(out, overwrite=True))
    assert out.read_text() == "a file"


def test_a_second_ctrl_c_while_an_overwriting_run_is_set_up_puts_the_previous_run_back(tmp_path, monkeypatch):
    import agents.training as training

    out = tmp_path / "run"
    before = _previous_run(out)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(training, "make_training_env", interrupted)
    with pytest.raises(KeyboardInterrupt):
        training.train(_sac(out, overwrite=True))
    assert _files(out) == before and sorted(p.name for p in out.iterdir()) == ["checkpoints", "model.zip", "run.json"]


def test_a_first_ctrl_c_while_an_overwriting_run_is_set_up_puts_the_previous_run_back(tmp_path, monkeypatch):
    import agents.training as training

    out = tmp_path / "run"
    before = _previous_run(out)
    enter = training._Interrupt.__enter__

    def requested_at_once(self):
        interrupt = enter(self)
        interrupt.requested = True
        return interrupt

    monkeypatch.setattr(training._Interrupt, "__enter__", requested_at_once)
    with pytest.raises(KeyboardInterrupt):
        training.train(_sac(out, overwrite=True))
    assert _files(out) == before and sorted(p.name for p in out.iterdir()) == ["checkpoints", "model.zip", "run.json"]


def test_one_ctrl_c_stops_after_the_current_step_saves_the_model_and_restores_the_handler(tmp_path, monkeypatch):
    """A single SIGINT during the evaluation before the first step: the run takes one agent step and stops there,
    records ``interrupted`` with that step, saves the model (loadable as a checkpoint too), and puts back the
    SIGINT handler that was there before."""
    import agents.training as training

    class CtrlCOnceAtFirstReset(training.SeedCycle):
        def reset(self, **kwargs):
            if self._next == 0:
                signal.raise_signal(signal.SIGINT)
            return super().reset(**kwargs)

    monkeypatch.setattr(training, "SeedCycle", CtrlCOnceAtFirstReset)

    def mine(signum, frame):
        raise AssertionError("the test's handler was called")

    previous = signal.signal(signal.SIGINT, mine)
    try:
        out = tmp_path / "run"
        result = training.train(_sac(out, timesteps=50))
        assert signal.getsignal(signal.SIGINT) is mine
    finally:
        signal.signal(signal.SIGINT, previous)
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "interrupted" and record["timesteps"] == 1 and record["budget"] == 50
    assert result.info.status == "interrupted" and result.model.num_timesteps == 1
    np.testing.assert_array_equal(result.eval_timesteps, [0])  # (the evaluation before the first step)
    assert (out / "model.zip").is_file() and result.model_path == out / "model.zip"
    # a checkpoint (a model one folder below the run) finds the run's record in the parent folder
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / "model_1_steps.zip").write_bytes((out / "model.zip").read_bytes())
    _, info = training.load_run(out / "checkpoints" / "model_1_steps.zip")
    assert info.status == "interrupted" and info.timesteps == 1 and info.base == "fs"
