"""The residual-RL study beyond its headline numbers, on synthetic results (no training).

The study's settings at their bounds, the jobs of the grid and their names, the code fingerprint that guards the stored
results of an interrupted run, every paired difference and its interval (pairing by seed whatever the arrival order,
against the policy's own base), where a learning curve flattens on hand-built curves, the verdicts at their documented
thresholds, the table order and the written study (what ``results.json``, ``timings/`` and ``runs/`` hold).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from agents import compare
from agents.compare import CompareConfig, summarize_results, verdicts
from agents.envs import CONDITIONS, HELD_OUT_CONDITIONS, MAX_TRAINING_SEED
from agents.evaluation import scalar_metrics
from controllers.experiments import jobs
from puma_impedance_env.reporting import Estimate

STEPS = np.arange(0, 11) * 1000


# --- synthetic results ----------------------------------------------------------------------------
def _episode(rms: float, du: float = 0.05, freq: float = 2.0, sat: float = 0.0, ret: float = -500.0) -> dict:
    e = {"return": ret, "rms_error_target": rms, "rms_error_reference": rms / 2, "saturation_percent": [sat] * 6,
         "dominant_frequency": [freq] * 6, "mean_voltage_step": du}  # fmt: skip
    e.update(scalar_metrics(e))
    return e


def _run(policy: str, seed: int, rms: float | dict[str, list[float]], **fields) -> dict:
    """A job's result: ``rms`` one value (one episode on every condition) or per condition a list (one per episode);
    ``fields`` (du, freq, sat, ret) a value, or per condition a value."""
    per_condition = rms if isinstance(rms, dict) else {c: [rms] for c in CONDITIONS}
    episodes = {
        c: [_episode(v, **{k: (f[c] if isinstance(f, dict) else f) for k, f in fields.items()}) for v in per_condition[c]]
        for c in CONDITIONS
    }
    kind = "base" if policy.startswith("base:") else "residual"
    return {"policy": policy, "job": {"seed": seed, "kind": kind}, "episodes": episodes, "name": f"{policy}_{seed}"}


def _t_half_width(values: list[float]) -> float:
    n = len(values)
    return float(stats.t.ppf(0.975, n - 1) * np.std(values, ddof=1) / math.sqrt(n))


# --- the settings ---------------------------------------------------------------------------------
def test_repeated_algorithms_bases_or_smooth_bases_are_refused(tmp_path):
    for kwargs, name in (({"algos": ("sac", "sac")}, "algos"), ({"bases": ("fs", "fs")}, "bases"),
                         ({"trainings": ("nominal", "nominal")}, "trainings"),
                         ({"smooth_bases": ("voltage", "voltage")}, "smooth_bases")):  # fmt: skip
        with pytest.raises(ValueError, match=f"^{name} must be distinct"):
            CompareConfig(out=tmp_path, **kwargs)


def test_a_grid_of_smooth_variants_only_needs_no_training_condition(tmp_path):
    config = CompareConfig(out=tmp_path, algos=("sac",), bases=(), trainings=(), seeds=(0, 1), smooth_bases=("voltage",))
    assert [j.name for j in config.jobs()] == ["sac_voltage_nominal_smooth_s0", "sac_voltage_nominal_smooth_s1",
                                               "voltage_alone", "fs_alone", "fs_ff_alone"]  # fmt: skip
    with pytest.raises(ValueError, match="one base"):
        CompareConfig(out=tmp_path, bases=(), smooth_bases=())
    with pytest.raises(ValueError, match="training condition"):
        CompareConfig(out=tmp_path, bases=("fs",), trainings=())


def test_training_seeds_span_zero_to_the_maximum_inclusive(tmp_path):
    assert CompareConfig(out=tmp_path, seeds=(0, MAX_TRAINING_SEED)).seeds == (0, MAX_TRAINING_SEED)
    for seeds in ((MAX_TRAINING_SEED + 1,), (-1,)):
        with pytest.raises(ValueError, match=r"seeds.*99,999"):
            CompareConfig(out=tmp_path, seeds=seeds)


def test_budgets_are_integers_of_at_least_one(tmp_path):
    assert CompareConfig(out=tmp_path, timesteps=1, eval_freq=1).eval_freq == {"sac": 1, "td3": 1, "ppo": 1}
    for kwargs, match in (({"timesteps": 0}, r"timesteps\['sac'\]"), ({"eval_freq": {"sac": 1, "td3": 0, "ppo": 1}},
                          r"eval_freq\['td3'\]"), ({"timesteps": True}, "timesteps"), ({"timesteps": 2.5}, "timesteps")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            CompareConfig(out=tmp_path, **kwargs)


def test_a_ray_address_goes_without_num_cpus_and_num_cpus_is_at_least_one(tmp_path):
    assert CompareConfig(out=tmp_path, address="auto").address == "auto"
    assert CompareConfig(out=tmp_path, num_cpus=1).num_cpus == 1
    for kwargs in ({"address": "auto", "num_cpus": 2}, {"address": "auto", "executor": "serial"}):
        with pytest.raises(ValueError, match="address"):
            CompareConfig(out=tmp_path, **kwargs)
    with pytest.raises(ValueError, match="num_cpus must be"):
        CompareConfig(out=tmp_path, num_cpus=0)


def test_overrides_of_an_algorithm_must_be_a_mapping(tmp_path):
    with pytest.raises(ValueError, match=r"overrides\['sac'\] must map hyperparameters"):
        CompareConfig(out=tmp_path, overrides={"sac": 3})


# --- the jobs -------------------------------------------------------------------------------------
def test_jobs_have_distinct_names_and_the_classical_ones_come_last_with_the_study_s_episodes(tmp_path):
    config = CompareConfig(out=tmp_path, algos=("sac", "ppo"), bases=("voltage", "none"), seeds=(0, 1), episodes=7,
                           smooth_bases=("voltage",))  # fmt: skip
    jobs = config.jobs()
    names = [j.name for j in jobs]
    assert len(set(names)) == len(names)  # (a run folder and a stored result per job)
    assert "sac_voltage_nominal_s0" in names and "sac_voltage_nominal_smooth_s0" in names
    assert [j.kind for j in jobs[-3:]] == ["base"] * 3 and all(j.kind == "residual" for j in jobs[:-3])
    assert all(j.episodes == 7 for j in jobs)
    assert len(jobs) == 2 * 2 * 2 * 2 + 2 * 2 + 3 and len({j.policy for j in jobs}) == 8 + 2 + 3


def test_a_smooth_variant_keeps_a_discount_set_by_the_user(tmp_path):
    config = CompareConfig(out=tmp_path, algos=("sac",), bases=(), trainings=(), seeds=(0,), overrides={"sac": {"gamma": 0.9}})
    smooth = [j for j in config.jobs() if j.variant == "smooth"]
    assert [j.overrides["gamma"] for j in smooth] == [0.9]


# --- the stored results' guard --------------------------------------------------------------------
def _fake_project(root) -> None:
    for package in ("puma_impedance_env", "controllers", "agents"):
        (root / package).mkdir(parents=True)
        (root / package / "module.py").write_text(f"X = '{package}'\n")


def test_the_code_fingerprint_follows_the_sources_and_the_library_versions(tmp_path, monkeypatch):
    import importlib.metadata

    _fake_project(tmp_path)
    monkeypatch.setattr(jobs, "__file__", str(tmp_path / "controllers" / "experiments" / "jobs.py"))
    first = jobs.code_fingerprint()
    assert jobs.code_fingerprint() == first
    source = tmp_path / "controllers" / "module.py"
    source.write_text("X = 'changed'\n")  # same files, another content
    assert jobs.code_fingerprint() != first
    source.write_text("X = 'controllers'\n")
    assert jobs.code_fingerprint() == first
    real = importlib.metadata.version
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "0.0.1" if name == "numpy" else real(name))
    assert jobs.code_fingerprint() != first  # another numpy


# --- statistics -----------------------------------------------------------------------------------
def test_every_paired_metric_is_the_policy_minus_its_own_base():
    """Against FS alone for a residual on FS, against FS with feedforward for ``difference_to_fs_ff``; every metric of
    the paired differences, seed by seed: the mean of (run - base) and its Student-t interval over the seeds."""
    fs = _run("base:fs", 0, 2.0e-3, du=0.25, freq=4.0, sat=1.0, ret=-600.0)
    fs_ff = _run("base:fs_ff", 0, 1.5e-3, du=0.125, freq=8.0, sat=0.5, ret=-550.0)
    offsets = [0.0, 0.25, 1.0]
    runs = [_run("residual:fs:sac:nominal", s, 1.0e-3 + 1e-4 * o, du=0.5 + o, freq=2.0 + o, sat=0.25 * o, ret=-400.0 + o)
            for s, o in enumerate(offsets)]  # fmt: skip
    entry = summarize_results([fs, fs_ff, *runs])["residual:fs:sac:nominal"]["soft_wall"]
    policy = {"return": [-400.0 + o for o in offsets], "rms_error_target": [1.0e-3 + 1e-4 * o for o in offsets],
              "rms_error_reference": [(1.0e-3 + 1e-4 * o) / 2 for o in offsets],
              "saturation_percent_mean": [0.25 * o for o in offsets], "dominant_frequency_max": [2.0 + o for o in offsets],
              "mean_voltage_step": [0.5 + o for o in offsets]}  # fmt: skip
    bases = {"difference_to_base": {"return": -600.0, "rms_error_target": 2.0e-3, "rms_error_reference": 1.0e-3,
                                    "saturation_percent_mean": 1.0, "dominant_frequency_max": 4.0, "mean_voltage_step": 0.25},
             "difference_to_fs_ff": {"return": -550.0, "rms_error_target": 1.5e-3, "rms_error_reference": 0.75e-3,
                                     "saturation_percent_mean": 0.5, "dominant_frequency_max": 8.0,
                                     "mean_voltage_step": 0.125}}  # fmt: skip
    for key, base in bases.items():
        assert set(entry[key]) == set(policy)
        for metric, values in policy.items():
            d = [v - base[metric] for v in values]
            assert entry[key][metric].mean == pytest.approx(np.mean(d), rel=1e-12, abs=1e-15), (key, metric)
            assert entry[key][metric].half_width == pytest.approx(_t_half_width(d), rel=1e-9), (key, metric)
            assert entry[key][metric].n == 3
    assert "difference_to_nominal_training" not in entry  # (trained nominal: no twin)


def test_a_smooth_randomized_variant_is_paired_with_the_smooth_nominal_one():
    runs = [_run("residual:voltage:sac:nominal", s, 5.0e-3) for s in range(2)]
    runs += [_run("residual:voltage:sac:nominal:smooth", s, 2.0e-3) for s in range(2)]
    runs += [_run("residual:voltage:sac:randomized:smooth", s, 1.5e-3) for s in range(2)]
    summary = summarize_results(runs)
    diff = summary["residual:voltage:sac:randomized:smooth"]["stiff_wall"]["difference_to_nominal_training"]
    assert diff["rms_error_target"].mean == pytest.approx(-0.5e-3, rel=1e-9)


def test_results_json_intervals_are_low_high_and_absent_for_one_sample():
    runs = [_run("residual:fs:sac:nominal", s, v) for s, v in enumerate((1.0e-3, 2.0e-3, 4.0e-3))]
    single = _run("residual:fs:ppo:nominal", 0, 1.0e-3)
    out = compare._summary_json(summarize_results([*runs, single]))
    e = out["residual:fs:sac:nominal"]["nominal"]["summary"]["rms_error_target"]
    half = _t_half_width([1.0e-3, 2.0e-3, 4.0e-3])
    mean = 7.0e-3 / 3
    assert e["mean"] == pytest.approx(mean) and e["ci95"] == pytest.approx(half)
    assert e["ci"] == pytest.approx([mean - half, mean + half])
    assert e["n"] == 3 and e["std"] == pytest.approx(np.std([1.0e-3, 2.0e-3, 4.0e-3], ddof=1))
    one = out["residual:fs:ppo:nominal"]["nominal"]["summary"]["rms_error_target"]
    assert one["ci"] is None and one["ci95"] is None and one["n"] == 1 and one["mean"] == pytest.approx(1.0e-3)
    assert out["residual:fs:sac:nominal"]["nominal"]["unit"] == "training seeds"


def test_a_difference_with_its_upper_bound_at_zero_or_a_single_non_negative_value_is_not_below_zero():
    def below(e: Estimate) -> bool:
        return compare._below_zero({"p": {"nominal": {"d": {"m": e}}}}, "p", "nominal", "d", "m")

    assert not below(Estimate(-1.0, 1.0, 3, 0.5))  # interval [-2, 0]: 0 is in it
    assert below(Estimate(-1.0, 0.75, 3, 0.5))
    assert not below(Estimate(0.5, float("nan"), 1, float("nan")))
    assert not below(Estimate(0.0, float("nan"), 1, float("nan")))
    assert not compare._below_zero({"p": {"nominal": {}}}, "p", "nominal", "d", "m")


# --- learning curves ------------------------------------------------------------------------------
def test_a_three_point_curve_is_long_enough():
    assert compare._plateau(STEPS[:3], np.array([0.0, 9.5, 10.0])) == (1000, "flattened")


def test_a_curve_with_a_non_finite_point_is_not_judged():
    curve = np.linspace(0.0, 10.0, 11)
    curve[4] = np.nan
    assert compare._plateau(STEPS, curve) == (None, "too short")


def test_a_last_third_gaining_exactly_the_tolerance_has_flattened():
    # total gain 10 (tolerance 1.0), the last 3 intervals gain exactly 1.0: not more than the tolerance
    curve = np.array([0.0, 2.0, 4.0, 6.0, 8.0, 9.0, 9.0, 9.0, 9.0, 9.5, 10.0])
    assert compare._plateau(STEPS, curve) == (5000, "flattened")


def test_the_plateau_is_where_the_curve_stays_within_the_tolerance_not_where_it_first_enters_it():
    curve = np.array([0.0, 9.5, 5.0, 8.0, 9.5] + [10.0] * 6)  # within at 1000, out at 2000 and 3000, within from 4000
    assert compare._plateau(STEPS, curve) == (4000, "flattened")


def test_an_overshoot_above_the_end_value_is_outside_the_tolerance():
    curve = np.array([0.0, 5.0, 12.0, 12.0] + [10.0] * 7)  # 2 above the end: not within 1
    assert compare._plateau(STEPS, curve) == (4000, "flattened")


def test_the_tolerance_is_a_tenth_of_the_gain_from_start_to_end_not_to_the_peak():
    # gain 10 (tolerance 1): 8.8 is outside; to the peak (20) the tolerance would be 2 and 8.8 inside
    curve = np.array([0.0, 20.0, 3.0, 5.0, 8.8] + [10.0] * 6)
    assert compare._plateau(STEPS, curve) == (5000, "flattened")


def test_learning_curve_plateau_is_the_mean_curve_s_and_a_single_seed_has_no_interval():
    seed0 = [0.0] + [10.0] * 10  # flat from 1000
    seed1 = [0.0, 0.0] + [10.0] * 9  # flat from 2000
    results = [{"policy": "residual:fs:sac:nominal", "job": {"seed": s}, "name": f"s{s}",
                "learning_curve": {"timesteps": STEPS.tolist(), "returns": r}} for s, r in enumerate((seed0, seed1))]
    results.append({"policy": "pure:none:td3:nominal", "job": {"seed": 0}, "name": "td3",
                    "learning_curve": {"timesteps": STEPS.tolist(), "returns": seed1}})  # fmt: skip
    curves = compare.learning_curves(results)
    curve = curves["residual:fs:sac:nominal"]
    assert curve["mean"][:3] == [0.0, 5.0, 10.0]  # the mean reaches its end at 2000
    assert (curve["plateau"], curve["status"]) == (2000, "flattened")
    assert curve["ci95"][1] == pytest.approx(_t_half_width([10.0, 0.0]))
    single = curves["pure:none:td3:nominal"]
    assert single["ci95"] == [None] * 11 and single["seeds"] == 1 and single["plateau"] == 2000


# --- verdicts -------------------------------------------------------------------------------------
def _beating(policy: str, rms: float = 1.0e-3, **fields) -> list[dict]:
    """Three seeds clearly below FS with feedforward alone's 1.5 mm on every condition."""
    return [_run(policy, s, rms + 1e-5 * s, **fields) for s in range(3)]


def test_a_smooth_variant_does_not_count_as_beating_the_strongest_classical_base():
    fs_ff = _run("base:fs_ff", 0, 1.5e-3)
    voltage = _run("base:voltage", 0, 9.0e-3)
    rl = verdicts(summarize_results([fs_ff, voltage, *_beating("residual:voltage:sac:nominal:smooth")]), {})
    rl = rl["rl_beats_strongest_classical"]
    assert all(rl["evidence"]["beat_fs_ff_per_condition"][c] == [] for c in ("nominal", *HELD_OUT_CONDITIONS))
    assert rl["answer"].startswith("no:")


def test_more_than_twice_as_rough_as_the_base_is_only_a_partial_yes():
    fs_ff = _run("base:fs_ff", 0, 1.5e-3, du=0.1)
    rough = _beating("residual:fs_ff:td3:nominal", du=0.25)  # 2.5x
    rl = verdicts(summarize_results([fs_ff, *rough]), {})["rl_beats_strongest_classical"]
    assert rl["evidence"]["goal_met_by"] == []
    assert rl["evidence"]["roughness_to_base"]["residual:fs_ff:td3:nominal"]["nominal"] == pytest.approx(2.5)
    assert rl["answer"].startswith("partly: residual:fs_ff:td3:nominal beat") and "2.50x on nominal" in rl["answer"]


def test_beating_nominal_but_not_every_held_out_plant_is_nominal_only():
    fs_ff = _run("base:fs_ff", 0, 1.5e-3)
    runs = [_run("residual:fs_ff:sac:nominal", s, {**{c: [1.0e-3 + 1e-5 * s] for c in CONDITIONS}, "soft_wall": [2.0e-3]})
            for s in range(3)]  # fmt: skip
    rl = verdicts(summarize_results([fs_ff, *runs]), {})["rl_beats_strongest_classical"]
    assert rl["evidence"]["beat_fs_ff_per_condition"]["stiff_wall"] == ["residual:fs_ff:sac:nominal"]
    assert rl["evidence"]["roughness_to_base"] == {} and rl["answer"].startswith("nominal only: 1 configuration(s)")


def test_the_best_nominal_policy_is_the_one_with_the_lowest_error_in_millimetres():
    fs_ff = _run("base:fs_ff", 0, 1.5e-3)
    runs = _beating("residual:fs_ff:sac:nominal", 1.0e-3) + _beating("residual:fs:td3:nominal", 0.5e-3)
    runs += [_run("pure:none:ppo:nominal", s, 8.0e-3) for s in range(3)]
    evidence = verdicts(summarize_results([fs_ff, *runs]), {})["rl_beats_strongest_classical"]["evidence"]
    assert evidence["best_nominal"] == "residual:fs:td3:nominal"
    assert evidence["best_nominal_rms_error_target_mm"] == pytest.approx(0.51)
    assert evidence["fs_ff_rms_error_target_mm"] == {c: pytest.approx(1.5) for c in ("nominal", *HELD_OUT_CONDITIONS)}


def test_chattering_bounds_are_inclusive_in_frequency_and_allow_no_saturation_at_all():
    at_bound = [_run("residual:voltage:sac:nominal:smooth", s, 4e-3, freq=5.0, sat=0.0) for s in range(2)]
    saturating = [_run("residual:voltage:td3:nominal:smooth", s, 4e-3, freq=1.0, sat=0.5) for s in range(2)]
    other_base = [_run("residual:fs:sac:nominal:smooth", s, 4e-3, freq=1.0) for s in range(2)]
    default = [_run("residual:voltage:sac:nominal", s, 4e-3, freq=40.0, sat=3.0, du=0.75) for s in range(2)]
    smooth = verdicts(summarize_results([*at_bound, *saturating, *other_base, *default]), {})["smoothness_removes_chattering"]
    rows = smooth["evidence"]
    assert rows["residual:voltage:sac:nominal:smooth"]["removes_chattering"] is True
    assert rows["residual:voltage:td3:nominal:smooth"]["removes_chattering"] is False
    assert rows["residual:voltage:td3:nominal:smooth"]["saturation_percent"] == pytest.approx(0.5)
    assert "residual:fs:sac:nominal:smooth" not in rows  # (the question is the voltage law's chattering)
    assert rows["residual:voltage:sac:nominal"] == {"dominant_frequency_hz": 40.0, "saturation_percent": 3.0,
                                                    "mean_voltage_step_v": 0.75}  # fmt: skip
    assert smooth["answer"] == "yes for residual:voltage:sac:nominal:smooth: dominant frequency <= 5 Hz and no saturation"


def test_randomization_evidence_is_the_paired_difference_in_millimetres_on_each_held_out_plant():
    nominal = [_run("residual:fs:sac:nominal", s, 2.0e-3 + 1e-5 * s) for s in range(3)]
    randomized = [_run("residual:fs:sac:randomized", s, 1.5e-3 + 1e-5 * s) for s in range(3)]
    dr = verdicts(summarize_results([*nominal, *randomized]), {})["randomization_buys_robustness"]
    rows = dr["evidence"]["residual:fs:sac:randomized"]
    assert set(rows) == set(HELD_OUT_CONDITIONS)
    assert all(r["better"] is True and r["difference_rms_error_target_mm"] == pytest.approx(-0.5) for r in rows.values())
    assert all(f"{c}: 1 of 1" in dr["answer"] for c in HELD_OUT_CONDITIONS)


def test_what_pure_rl_needs_names_the_best_one_and_those_still_improving():
    fs_ff = _run("base:fs_ff", 0, 1.5e-3)
    sac = [_run("pure:none:sac:nominal", s, 6.0e-3) for s in range(2)]
    ppo = [_run("pure:none:ppo:nominal", s, 9.0e-3, ret=-900.0) for s in range(2)]
    curves = {"pure:none:sac:nominal": {"timesteps": [0, 500, 1000], "plateau": 500, "status": "flattened"},
              "pure:none:ppo:nominal": {"timesteps": [0, 400, 800], "plateau": None, "status": "still improving"}}
    pure = verdicts(summarize_results([fs_ff, *sac, *ppo]), curves)["what_pure_rl_needs"]
    assert pure["answer"] == ("best pure RL: pure:none:sac:nominal at 6.0 mm RMS ||x - x_t|| nominal (FS with feedforward: "
                              "1.50 mm); still improving at the end of its budget: pure:none:ppo:nominal")  # fmt: skip
    assert pure["evidence"]["pure:none:ppo:nominal"] == {"rms_error_target_mm": pytest.approx(9.0), "return_nominal": -900.0,
                                                         "plateau": None, "budget": 800}  # fmt: skip
    assert pure["evidence"]["pure:none:sac:nominal"]["budget"] == 1000


# --- tables and the written study -----------------------------------------------------------------
def test_tables_order_classical_alone_then_base_algorithm_training_variant():
    expected = ["base:voltage", "base:fs", "base:fs_ff", "pure:none:sac:nominal", "pure:none:ppo:randomized",
                "residual:voltage:sac:nominal", "residual:voltage:sac:nominal:smooth", "residual:voltage:sac:randomized",
                "residual:voltage:td3:nominal", "residual:fs:ppo:nominal", "residual:fs_ff:sac:randomized"]  # fmt: skip
    shuffled = [expected[i] for i in (7, 2, 10, 4, 0, 8, 5, 1, 9, 6, 3)]
    assert compare._order(shuffled) == expected


def test_policy_labels_name_the_smooth_variant():
    assert compare.policy_label("residual:voltage:sac:nominal:smooth") == "SAC on voltage law (nominal, smooth 500 Hz)"
    assert compare.policy_label("pure:none:ppo:randomized") == "pure PPO (randomized)"


def _study_results() -> list[dict]:
    results = []
    for s in range(2):
        r = _run("residual:fs_ff:sac:nominal", s, 1.0e-3 + 1e-5 * s)
        r["learning_curve"] = {"timesteps": [0, 100, 200, 300], "returns": [-900.0, -300.0, -290.0, -289.0]}
        r["timings"] = {"train_seconds": 1.0, "eval_seconds": 0.5, "curve_train_seconds": [0.0, 0.2, 0.4, 0.6]}
        r["job"] = {**r["job"], "base": "fs_ff", "algo": "sac"}
        r["files"] = {"run.json": b"{}\n", "eval/evaluations.npz": b"npz"}
        r["name"] = f"sac_fs_ff_nominal_s{s}"
        results.append(r)
    base = _run("base:fs_ff", 0, 1.5e-3)
    base["timings"] = {"train_seconds": 0.0, "eval_seconds": 0.25}
    base["name"] = "fs_ff_alone"
    return [*results, base]


def test_tables_show_only_the_differences_they_have_and_where_each_curve_flattens(tmp_path):
    config = CompareConfig(out=tmp_path, algos=("sac",), bases=("fs_ff",), trainings=("nominal",), seeds=(0, 1),
                           smooth_bases=())  # fmt: skip
    results = _study_results()
    base_without_frequency = _run("base:voltage", 0, 5.0e-3)
    for rows in base_without_frequency["episodes"].values():
        for e in rows:
            for key in ("dominant_frequency", "dominant_frequency_mean", "dominant_frequency_max"):
                e.pop(key)
    results.append(base_without_frequency)
    summary = summarize_results(results)
    curves = compare.learning_curves(results)
    table, details = compare._tables(config, summary, curves, verdicts(summary, curves))
    assert "## Paired difference to FS with feedforward alone" in table
    assert "Randomized minus nominal training" not in table  # (nothing trained randomized)
    flatten = [line for line in table.splitlines() if line.startswith("| SAC on FS with feedforward (nominal)") and "300" in line]
    assert len(flatten) == 1 and flatten[0].replace(" ", "").endswith("|300|100|")  # budget 300, flat from 100
    frequency = table.split("## dominant voltage frequency")[1].split("##")[0]
    row = next(line for line in frequency.splitlines() if line.startswith("| voltage law alone"))
    assert row.replace(" ", "").count("|–") == len(CONDITIONS)
    assert details.count("paired difference to the base alone") == len(CONDITIONS)
    section = details.split("### nominal: paired difference to the base alone")[1].split("##")[0]
    assert "SAC on FS with feedforward (nominal) − its base" in section


def test_the_written_study_records_no_executor_and_keeps_wall_clock_in_timings_only(tmp_path, monkeypatch):
    monkeypatch.setattr(compare, "_plot_curves", lambda config, results, path, wall_clock: path.write_bytes(b""))  # (no figure)
    reports = []
    for folder, executor, cpus, duration in (("a", "serial", None, 12.0), ("b", "ray", 2, 34.0)):
        config = CompareConfig(out=tmp_path / folder, algos=("sac",), bases=("fs_ff",), trainings=("nominal",),
                               seeds=(0, 1), smooth_bases=(), executor=executor, num_cpus=cpus)  # fmt: skip
        config.out.mkdir()
        reports.append(compare.write_study(config, _study_results(), duration, log=lambda _: None))
    a, b = tmp_path / "a", tmp_path / "b"
    assert set(reports[0]["config"]).isdisjoint({"out", "executor", "address", "num_cpus"})
    for name in ("results.json", "table.md", "details.md"):
        assert (a / name).read_text() == (b / name).read_text(), name
    timings = json.loads((b / "timings" / "timings.json").read_text())
    assert timings["duration_seconds"] == 34.0
    assert timings["jobs"]["fs_ff_alone"] == {"train_seconds": 0.0, "eval_seconds": 0.25}
    assert timings["jobs"]["sac_fs_ff_nominal_s1"]["curve_train_seconds"] == [0.0, 0.2, 0.4, 0.6]
    run = a / "runs" / "sac_fs_ff_nominal_s1"
    assert (run / "eval" / "evaluations.npz").read_bytes() == b"npz" and (run / "run.json").read_bytes() == b"{}\n"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["soft_wall"][0]["rms_error_target"] == pytest.approx(1.01e-3)
    assert json.loads((a / "runs" / "fs_ff_alone" / "metrics.json").read_text())["nominal"][0]["rms_error_target"] == 1.5e-3
    assert [j["seed"] for j in reports[0]["jobs"]] == [0, 1, 0]
