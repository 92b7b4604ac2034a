"""The residual-RL study's grid, statistics and verdicts, on synthetic results (no training)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from agents import compare
from agents.compare import DEFAULT, QUICK, CompareConfig, policy_label, policy_name, summarize_results, verdicts
from agents.envs import CONDITIONS, HELD_OUT_CONDITIONS, condition_kwargs
from agents.hyperparams import ALGORITHMS
from controllers.experiments.jobs import JobStore, code_fingerprint


def _episode(rms: float, du: float = 0.05, freq: float = 2.0, sat: float = 0.0, ret: float = -500.0) -> dict:
    return {
        "return": ret, "rms_error_target": rms, "rms_error_reference": rms / 2, "saturation_percent": [sat] * 6,
        "dominant_frequency": [freq] * 6, "mean_voltage_step": du,
    }  # fmt: skip


def _result(policy: str, seed: int, rms: dict[str, list[float]], **kw) -> dict:
    kind = "base" if policy.startswith("base:") else "residual"
    episodes = {}
    for c in CONDITIONS:
        rows = []
        for value in rms[c]:
            e = _episode(value, **{k: (v[c] if isinstance(v, dict) else v) for k, v in kw.items()})
            e.update(compare.scalar_metrics(e))
            rows.append(e)
        episodes[c] = rows
    return {"policy": policy, "job": {"seed": seed, "kind": kind}, "episodes": episodes, "name": f"{policy}_{seed}"}


def _same(values: list[float]) -> dict[str, list[float]]:
    return {c: list(values) for c in CONDITIONS}


def test_the_default_grid_is_the_issue_s():
    config = CompareConfig(out="x")
    jobs = config.jobs()
    trained = [j for j in jobs if j.kind == "residual" and j.variant == "default"]
    assert len(trained) == len(ALGORITHMS) * 4 * 2 * 3  # algorithms x bases x trainings x seeds
    assert {j.algo for j in trained} == {"sac", "td3", "ppo"}
    assert {j.base for j in trained} == {"none", "voltage", "fs", "fs_ff"}
    assert {j.training for j in trained} == {"nominal", "randomized"} and {j.seed for j in trained} == {0, 1, 2}
    smooth = [j for j in jobs if j.variant == "smooth"]
    assert {(j.base, j.training) for j in smooth} == {("voltage", "nominal")} and len(smooth) == 3 * 3
    assert all(j.overrides["gamma"] == pytest.approx(0.98**0.2, abs=1e-6) for j in smooth)
    assert [j.policy for j in jobs if j.kind == "base"] == ["base:voltage", "base:fs", "base:fs_ff"]
    assert config.timesteps == DEFAULT["timesteps"] and config.n_envs == 8
    assert set(QUICK["overrides"]) <= set(ALGORITHMS)


def test_config_errors_name_the_setting(tmp_path):
    for kwargs, match in (
        ({"algos": ("dqn",)}, "algos"), ({"bases": ("pid",)}, "bases"), ({"trainings": ("windy",)}, "trainings"),
        ({"seeds": (0, 0)}, "distinct"), ({"executor": "dask"}, "executor"), ({"timesteps": {"sac": 10}}, "timesteps"),
        ({"episodes": 0}, "episodes"), ({"overrides": {"dqn": {}}}, "overrides"),
    ):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            CompareConfig(out=tmp_path, **kwargs)
    assert CompareConfig(out=tmp_path, timesteps=500, eval_freq=100).timesteps == {a: 500 for a in ALGORITHMS}



def test_counts_and_seeds_are_integers_within_their_bounds(tmp_path):
    """A fractional seed or budget is refused, never truncated; every count has an upper bound in its message."""
    from agents.envs import MAX_TRAINING_SEED
    from controllers.experiments.options import MAX_COUNT

    for kwargs, match in (
        ({"seeds": (0.5, 1)}, r"seeds must be an integer in \[0, 99,999\]; got 0.5"),
        ({"seeds": (MAX_TRAINING_SEED + 1,)}, r"seeds must be an integer in \[0, 99,999\]"),
        ({"seeds": ("1",)}, "seeds"), ({"seeds": (True,)}, "seeds"),
        ({"timesteps": {"sac": 10**11, "td3": 1, "ppo": 1}}, r"timesteps\['sac'\] must be an integer in \[1, 10,000,000,000\]"),
        ({"eval_freq": 2.5}, r"eval_freq\['sac'\] must be an integer"), ({"timesteps": 0}, "timesteps"),
        ({"num_cpus": 1.5}, r"num_cpus must be an integer in \[1, "), ({"num_cpus": 0}, "num_cpus"),
    ):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            CompareConfig(out=tmp_path, **kwargs)
    config = CompareConfig(out=tmp_path, seeds=(np.int64(MAX_TRAINING_SEED), 0), timesteps=MAX_COUNT, num_cpus=np.int64(2))
    assert config.seeds == (MAX_TRAINING_SEED, 0) and all(type(s) is int for s in config.seeds)
    assert config.timesteps == {a: MAX_COUNT for a in ALGORITHMS} and type(config.num_cpus) is int

def test_policy_names_carry_kind_base_algorithm_training():
    assert policy_name("base", "fs_ff") == "base:fs_ff"
    assert policy_name("residual", "fs_ff", "td3", "nominal") == "residual:fs_ff:td3:nominal"
    assert policy_name("residual", "none", "ppo", "randomized") == "pure:none:ppo:randomized"
    assert policy_name("residual", "voltage", "sac", "nominal", "smooth") == "residual:voltage:sac:nominal:smooth"
    assert policy_label("residual:fs_ff:td3:randomized") == "TD3 on FS with feedforward (randomized)"
    assert policy_label("base:fs") == "FS alone"
    assert policy_label("pure:none:sac:nominal") == "pure SAC (nominal)"


def test_held_out_conditions_are_the_issue_s_plants():
    assert HELD_OUT_CONDITIONS == ("stiff_wall", "soft_wall", "beyond_ranges")
    assert condition_kwargs("stiff_wall") == {"wall_stiffness": 2.0e4, "wall_position": 0.53}
    assert condition_kwargs("soft_wall") == {"wall_stiffness": 2.0e3, "wall_position": 0.56}
    import gymnasium as gym

    env = gym.make("PumaImpedance-v0", **condition_kwargs("beyond_ranges"))
    env.reset(seed=3)
    nominal = env.unwrapped.config.nominal_plant
    plant = env.unwrapped.plant_parameters
    np.testing.assert_allclose(plant.motor.R / nominal.motor.R, 1.4)
    np.testing.assert_allclose(plant.motor.Km / nominal.motor.Km, 1.4)
    np.testing.assert_allclose(plant.motor.Kb / nominal.motor.Kb, 1.4)
    np.testing.assert_allclose(plant.motor.L, nominal.motor.L)
    np.testing.assert_allclose(plant.link_mass_scale, 1.3)
    assert plant.wall == nominal.wall


def test_paired_differences_and_intervals_against_a_hand_computation():
    base = _result("base:fs_ff", 0, {**_same([1.0e-3]), "randomized": [1.0e-3, 2.0e-3, 3.0e-3]})
    # per seed s, per episode: rms = base + delta_s (+ 1e-4 * j on randomized)
    deltas = [-2e-4, -1e-4, -3e-4]
    runs = []
    for s, d in enumerate(deltas):
        rms = {**_same([1.0e-3 + d]), "randomized": [1.0e-3 + d, 2.0e-3 + d + 1e-4, 3.0e-3 + d + 2e-4]}
        runs.append(_result("residual:fs_ff:sac:nominal", s, rms))
    twins = [_result("residual:fs_ff:sac:randomized", s, _same([1.0e-3 + d + 5e-5])) for s, d in enumerate(deltas)]
    summary = summarize_results([base, *runs, *twins])
    entry = summary["residual:fs_ff:sac:nominal"]["randomized"]
    per_seed = [np.mean([1e-4 * j + d for j in range(3)]) for d in deltas]  # paired mean per seed
    diff = entry["difference_to_fs_ff"]["rms_error_target"]
    half = stats.t.ppf(0.975, 2) * np.std(per_seed, ddof=1) / math.sqrt(3)
    assert diff.mean == pytest.approx(np.mean(per_seed), abs=1e-15) and diff.half_width == pytest.approx(half, rel=1e-12)
    assert entry["difference_to_base"]["rms_error_target"].mean == pytest.approx(np.mean(per_seed), abs=1e-15)
    assert entry["unit"] == "training seeds" and entry["summary"]["rms_error_target"].n == 3
    # randomized minus nominal training, seed by seed, on the held-out plants: every seed +5e-5 (randomized row: 1 episode)
    twin = summary["residual:fs_ff:sac:randomized"]["stiff_wall"]["difference_to_nominal_training"]["rms_error_target"]
    assert twin.mean == pytest.approx(5e-5, abs=1e-15) and twin.half_width == pytest.approx(0.0, abs=1e-15)
    assert summary["base:fs_ff"]["randomized"]["unit"] == "episodes"
    assert summary["base:fs_ff"]["randomized"]["summary"]["rms_error_target"].mean == pytest.approx(2e-3)


def test_verdicts_follow_the_intervals():
    base = _result("base:fs_ff", 0, _same([1.5e-3]), du=0.06)
    better = [_result("residual:fs_ff:td3:nominal", s, _same([1.0e-3 + 1e-5 * s]), du=0.1) for s in range(3)]
    rough = [_result("residual:fs_ff:sac:nominal", s, _same([1.0e-3 + 1e-5 * s]), du=0.5) for s in range(3)]
    mixed = [_result("residual:fs_ff:ppo:nominal", s, {**_same([1.0e-3]), "stiff_wall": [2e-3 + 1e-4 * s]}) for s in range(3)]
    chatter = [_result("residual:voltage:sac:nominal:smooth", s, _same([4e-3]), freq=3.0, sat=0.0) for s in range(3)]
    still = [_result("residual:voltage:td3:nominal:smooth", s, _same([4e-3]), freq=45.0, sat=0.0) for s in range(3)]
    # smooth enough nominal (1.7x FS with feedforward's |du|: its base is not in the study), 3.3x on the stiff wall
    rough_held_out = [_result("residual:fs:td3:nominal", s, _same([1.0e-3 + 1e-5 * s]),
                              du={**dict.fromkeys(CONDITIONS, 0.1), "stiff_wall": 0.2}) for s in range(3)]  # fmt: skip
    summary = summarize_results([base, *better, *rough, *mixed, *chatter, *still, *rough_held_out])
    answers = verdicts(summary, {})
    rl = answers["rl_beats_strongest_classical"]
    assert rl["evidence"]["goal_met_by"] == ["residual:fs_ff:td3:nominal"]  # rough: > 2x the base's |du|
    assert rl["evidence"]["roughness_to_base"]["residual:fs:td3:nominal"]["stiff_wall"] == pytest.approx(0.2 / 0.06)
    assert rl["evidence"]["roughness_to_base"]["residual:fs:td3:nominal"]["nominal"] == pytest.approx(0.1 / 0.06)
    assert "residual:fs_ff:ppo:nominal" in rl["evidence"]["beat_fs_ff_per_condition"]["nominal"]
    assert "residual:fs_ff:ppo:nominal" not in rl["evidence"]["beat_fs_ff_per_condition"]["stiff_wall"]
    assert rl["answer"].startswith("yes")
    smooth = answers["smoothness_removes_chattering"]["evidence"]
    assert smooth["residual:voltage:sac:nominal:smooth"]["removes_chattering"] is True
    assert smooth["residual:voltage:td3:nominal:smooth"]["removes_chattering"] is False


def test_beating_needs_the_paired_interval_and_randomization_is_judged_on_held_out_conditions_only():
    """A lower mean whose paired interval crosses 0 does not beat the base; randomized training that helps on the
    training conditions only buys no held-out robustness: the verdict counts the held-out conditions, 0 of 1."""
    base = _result("base:fs_ff", 0, _same([1.5e-3]))
    wide = [_result("residual:fs_ff:ppo:nominal", s, _same([e])) for s, e in enumerate((0.5e-3, 2.0e-3, 1.0e-3))]
    nominal = [_result("residual:fs_ff:sac:nominal", s, _same([1.0e-3 + 1e-5 * s])) for s in range(3)]
    randomized = [_result("residual:fs_ff:sac:randomized", s,
                          {c: [(0.8e-3 if c in ("nominal", "randomized") else 1.0e-3) + 1e-5 * s] for c in CONDITIONS})
                  for s in range(3)]  # fmt: skip
    summary = summarize_results([base, *wide, *nominal, *randomized])
    answers = verdicts(summary, {})
    assert np.mean([0.5e-3, 2.0e-3, 1.0e-3]) < 1.5e-3  # (a lower mean ...)
    beat = answers["rl_beats_strongest_classical"]["evidence"]["beat_fs_ff_per_condition"]
    assert "residual:fs_ff:ppo:nominal" not in beat["nominal"] and "residual:fs_ff:sac:nominal" in beat["nominal"]
    dr = answers["randomization_buys_robustness"]
    assert set(dr["evidence"]["residual:fs_ff:sac:randomized"]) == set(HELD_OUT_CONDITIONS)
    assert all(f"{c}: 0 of 1" in dr["answer"] for c in HELD_OUT_CONDITIONS) and "nominal:" not in dr["answer"]
    training = summary["residual:fs_ff:sac:randomized"]["nominal"]["difference_to_nominal_training"]["rms_error_target"]
    assert training.mean == pytest.approx(-0.2e-3)  # (it does help on the training plant, which does not count)


def test_paired_differences_are_means_by_seed_whatever_the_order_and_twins_need_the_same_seeds():
    """Per seed the mean (not the median) of the per-episode differences; the same whatever order the runs arrive in;
    a randomized-training twin compared only when its seeds are the nominal runs' own."""
    base = _result("base:fs_ff", 0, {**_same([1.0e-3]), "randomized": [1.0e-3, 1.0e-3, 1.0e-3]})
    deltas = {0: [0.0, 0.0, 3e-4], 1: [1e-4, 1e-4, 1e-4], 2: [-2e-4, 0.0, 5e-4]}
    runs = [_result("residual:fs_ff:sac:nominal", s, {**_same([1.0e-3 + d[0]]), "randomized": [1.0e-3 + x for x in d]})
            for s, d in deltas.items()]  # fmt: skip
    twins = [_result("residual:fs_ff:sac:randomized", s, _same([1.0e-3])) for s in (0, 1, 5)]  # (seed 5: no pair)
    shuffled = [runs[2], twins[1], base, runs[0], twins[0], runs[1], twins[2]]
    summary = summarize_results(shuffled)
    diff = summary["residual:fs_ff:sac:nominal"]["randomized"]["difference_to_fs_ff"]["rms_error_target"]
    per_seed = [np.mean(d) for d in deltas.values()]  # 1e-4, 1e-4, 1e-4 (the medians: 0, 1e-4, 0)
    assert diff.mean == pytest.approx(np.mean(per_seed), abs=1e-15) and diff.half_width == pytest.approx(0.0, abs=1e-15)
    assert summary == summarize_results([base, *runs, *twins])
    assert "difference_to_nominal_training" not in summary["residual:fs_ff:sac:randomized"]["stiff_wall"]


def test_a_difference_is_below_zero_only_when_its_whole_interval_is():
    from puma_impedance_env.reporting import Estimate

    def summary_with(e: Estimate) -> dict:
        return {"p": {"nominal": {"d": {"m": e}}}}

    assert compare._below_zero(summary_with(Estimate(-1.0, 0.5, 3, 0.3)), "p", "nominal", "d", "m")
    assert not compare._below_zero(summary_with(Estimate(-1.0, 2.0, 3, 1.2)), "p", "nominal", "d", "m")
    assert not compare._below_zero(summary_with(Estimate(1.0, 0.5, 3, 0.3)), "p", "nominal", "d", "m")
    assert compare._below_zero(summary_with(Estimate(-1.0, float("nan"), 1, float("nan"))), "p", "nominal", "d", "m")


def test_plateau_of_a_learning_curve():
    steps = np.arange(0, 11) * 1000
    assert compare._plateau(steps, -100 * np.exp(-steps / 1000.0)) == (3000, "flattened")  # within 10 % of the gain
    assert compare._plateau(steps, steps / 1000.0) == (None, "still improving")
    assert compare._plateau(steps, -steps / 1000.0) == (None, "no gain")
    assert compare._plateau(steps[:2], steps[:2] * 1.0) == (None, "too short")
    # 11 points, the last third their last 3 gains: 0.09 of the total gain over them flattens (over 4 it would be 0.2)
    curve = np.concatenate([np.linspace(0.0, 0.80, 7), [0.91, 0.94, 0.97, 1.0]])
    assert compare._plateau(steps, curve) == (7000, "flattened")
    # the last third's gain counts from the point before it: 0.12 over the last 3 intervals (0.08 over the last 2)
    curve = np.concatenate([np.linspace(0.0, 0.88, 8), [0.92, 0.96, 1.0]])
    assert compare._plateau(steps, curve) == (None, "still improving")
    # a point exactly at the tolerance (10 % of the gain of 10 below the end) is within it
    curve = np.array([0.0, 5.0, 8.0, 9.0, 9.5] + [10.0] * 6)
    assert compare._plateau(steps, curve) == (3000, "flattened")


def test_an_interrupted_study_reuses_its_finished_jobs(tmp_path, monkeypatch):
    config = CompareConfig(out=tmp_path / "study", executor="serial", **{k: v for k, v in QUICK.items() if k != "overrides"})
    jobs = config.jobs()[:3]
    ran: list[str] = []

    def run_job(job):
        ran.append(job.name)
        if len(ran) == 3 and job.name == jobs[2].name and ran.count(job.name) == 1:
            raise KeyboardInterrupt  # the run is cut during its third job
        return {"name": job.name, "value": len(ran)}

    monkeypatch.setattr(compare, "run_job", run_job)
    with pytest.raises(KeyboardInterrupt):
        compare._dispatch(config, jobs, log=lambda _: None)
    assert ran == [j.name for j in jobs]
    results = compare._dispatch(config, jobs, log=lambda _: None)  # the rerun runs only the cut job
    assert ran == [j.name for j in jobs] + [jobs[2].name]
    assert [r["value"] for r in results] == [1, 2, 4]
    changed = [compare.Job(**{**compare.asdict(jobs[0]), "timesteps": jobs[0].timesteps + 1}), *jobs[1:]]
    compare._dispatch(config, changed, log=lambda _: None)  # a different job is not answered by a stored result
    assert ran[-1] == jobs[0].name and len(ran) == 5


def test_stored_results_of_an_interrupted_run_are_reused_only_by_the_same_job_and_code(tmp_path) -> None:
    """``.partial``: a result stored by other code (or for another job) is run again, never mixed in."""
    job = compare.Job(kind="base", base="fs", algo=None, seed=0, training="nominal", variant="default", timesteps=0,
                      eval_freq=1, episodes=1, n_envs=1, eval_episodes=1, overrides={})  # fmt: skip
    store = JobStore(tmp_path)
    assert store.load(job) is None
    store.save(job, {"answer": 1})
    assert JobStore(tmp_path).load(job) == {"answer": 1}  # same job, same code: reused
    other_job = compare.Job(**{**job.__dict__, "seed": 1})
    (tmp_path / f"{other_job.name}.pkl").write_bytes((tmp_path / f"{job.name}.pkl").read_bytes())
    assert store.load(other_job) is None  # a stored result answers its own job only
    changed = JobStore(tmp_path)
    changed.fingerprint = "another version of the code"
    assert changed.load(job) is None
    assert code_fingerprint() == store.fingerprint  # (deterministic)
    (tmp_path / f"{job.name}.pkl").write_bytes(b"cut short")
    assert store.load(job) is None


# --- the roughness and smoothness verdicts, flat curves, curves point by point ----------------------
def test_roughness_is_against_the_policy_s_own_base_and_twice_as_rough_is_still_smooth_enough():
    """A residual agent on FS is judged against FS alone (not FS with feedforward) and "at most 2x as rough" includes
    exactly 2x: mean |du| 0.125 V against FS's 0.0625 V (4x FS with feedforward's 0.03125 V; powers of two: exact)."""
    strongest = _result("base:fs_ff", 0, _same([1.5e-3]), du=0.03125)
    fs = _result("base:fs", 0, _same([3.0e-3]), du=0.0625)
    runs = [_result("residual:fs:td3:nominal", s, _same([1.0e-3 + 1e-5 * s]), du=0.125) for s in range(3)]
    rl = verdicts(summarize_results([strongest, fs, *runs]), {})["rl_beats_strongest_classical"]
    assert rl["evidence"]["roughness_to_base"]["residual:fs:td3:nominal"] == {c: 2.0 for c in ("nominal", *HELD_OUT_CONDITIONS)}
    assert rl["evidence"]["goal_met_by"] == ["residual:fs:td3:nominal"] and rl["answer"].startswith("yes")


def test_a_smooth_variant_that_saturates_does_not_remove_the_chattering():
    runs = [_result("residual:voltage:sac:nominal:smooth", s, _same([4e-3]), freq=3.0, sat=2.0) for s in range(3)]
    smooth = verdicts(summarize_results(runs), {})["smoothness_removes_chattering"]
    assert smooth["evidence"]["residual:voltage:sac:nominal:smooth"]["dominant_frequency_hz"] == 3.0
    assert smooth["evidence"]["residual:voltage:sac:nominal:smooth"]["removes_chattering"] is False
    assert smooth["answer"].startswith("no")


def test_a_flat_learning_curve_has_no_gain():
    steps = np.arange(0, 11) * 1000
    assert compare._plateau(steps, np.full(11, -250.0)) == (None, "no gain")


def test_learning_curves_mean_and_interval_over_seeds_point_by_point():
    """Per evaluation point, the mean and Student-t half-width over the training seeds (SciPy's t), the curves cut
    to the shortest seed's."""
    returns = {0: [-900.0, -400.0, -300.0, -290.0], 1: [-800.0, -500.0, -250.0, -260.0], 2: [-950.0, -300.0, -320.0]}
    results = [{"policy": "residual:fs:sac:nominal", "job": {"seed": s}, "name": f"s{s}",
                "learning_curve": {"timesteps": [0, 100, 200, 300][: len(r)], "returns": r}} for s, r in returns.items()]  # fmt: skip
    results.append({"policy": "base:fs", "job": {"seed": 0}, "name": "fs"})  # (no curve: not in the output)
    curves = compare.learning_curves(results)
    assert list(curves) == ["residual:fs:sac:nominal"]
    curve = curves["residual:fs:sac:nominal"]
    assert curve["timesteps"] == [0, 100, 200] and curve["seeds"] == 3
    for i in range(3):
        x = [returns[s][i] for s in returns]
        assert curve["mean"][i] == pytest.approx(np.mean(x), rel=1e-12)
        half = stats.t.ppf(0.975, 2) * np.std(x, ddof=1) / math.sqrt(3)
        assert curve["ci95"][i] == pytest.approx(half, rel=1e-12)
