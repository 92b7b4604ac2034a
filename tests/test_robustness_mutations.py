"""The robustness study's columns, tables and record, and the reproduction's written metrics, against independent
references: single-env episodes of the same seeds, SciPy's exact binomial intervals and Spearman correlations,
NumPy's percentiles, hand-computed equilibrium forces, and the same study cut into other chunks.

The episodes are short (the study's vector env is given a horizon of a few hundred steps) so the file runs in
seconds.
"""

from __future__ import annotations

import csv
import functools
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from controllers import make_controller
from puma_impedance_env import PumaImpedanceVectorEnv
from puma_impedance_env.evaluation import episode_metrics, run_episode
from puma_impedance_env.reporting import format_value

HORIZON = 200
#: the randomized ranges of the studies here (wall stiffness and offset, resistance; nominal link masses)
RANGES = {"wall_stiffness": (0.5, 2.0), "resistance": (0.7, 1.3), "wall_position": (-0.01, 0.02), "link_mass": (1.0, 1.0)}
SEED = 20
EPISODES = 3
CONTROLLERS = ("fs", "voltage")
COLUMNS = ["fs|noise off", "voltage|noise off", "fs|noise on", "voltage|noise on"]


def _short_vector_env(mp: pytest.MonkeyPatch, horizon: int = HORIZON) -> None:
    import puma_impedance_env

    mp.setattr(puma_impedance_env, "PumaImpedanceVectorEnv",
               functools.partial(PumaImpedanceVectorEnv, max_episode_steps=horizon))  # fmt: skip


def _study(folder: Path, chunk_size: int, range_bins: int = 5) -> dict:
    from controllers.experiments import robustness

    with pytest.MonkeyPatch.context() as mp:
        _short_vector_env(mp)
        for plot in ("_boxplots", "_parameter_plots"):  # (the figures are not what these tests are about)
            mp.setattr(robustness, plot, lambda *args: None)
        return robustness.run_robustness(folder, episodes=EPISODES, seed=SEED, noise="both", randomization=RANGES,
                                         controllers=CONTROLLERS, chunk_size=chunk_size, range_bins=range_bins)  # fmt: skip


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> tuple[Path, dict, list[dict[str, str]]]:
    folder = tmp_path_factory.mktemp("study")
    payload = _study(folder, chunk_size=2)
    with open(folder / "episodes.csv") as fh:
        rows = list(csv.DictReader(fh))
    return folder, payload, rows


def _section(md: str, heading: str) -> str:
    start = md.index(heading)
    end = md.find("\n## ", start + len(heading))
    return md[start : end if end >= 0 else len(md)]


def _cells(section: str, label: str) -> list[str]:
    (line,) = [ln for ln in section.splitlines() if ln.startswith(f"| {label} |")]
    return [c.strip() for c in line.strip().strip("|").split(" | ")]


# --- which columns and rows the study writes ------------------------------------------------------------------------
def test_the_columns_are_the_noise_off_then_the_noise_on_setting_each_in_the_controllers_order(study):
    """``--noise both`` runs the sensor noise off and then on; within a setting the controllers come in the order
    asked. The summary, the CSV (seed + k for k = 0 ... episodes - 1 in each column) and the tables follow it."""
    folder, payload, rows = study
    assert list(payload["summary"]) == COLUMNS
    expected = [(c.split("|")[0], c.split("|")[1], str(SEED + k)) for c in COLUMNS for k in range(EPISODES)]
    assert [(r["controller"], r["setting"], r["seed"]) for r in rows] == expected
    header = _section((folder / "robustness.md").read_text(), "## Mean").splitlines()[2]
    assert header.index("FS controller") < header.index("noise on")
    assert header.index("noise off") < header.index("noise on")


def test_the_recorded_number_of_groups_is_capped_at_the_episodes(study):
    """Five groups asked of three episodes: three groups of one, and the record and the table say three."""
    folder, payload, _ = study
    assert payload["range_bins"] == EPISODES
    for summary in payload["summary"].values():
        assert [g["n"] for g in summary["failure_by_range"]["resistance"]] == [1] * EPISODES
    assert f"cut into {EPISODES} groups" in (folder / "robustness.md").read_text()


def test_the_rows_of_the_noisy_columns_are_single_env_episodes_of_the_same_seeds_and_plants(study):
    """Each noise-on row against its seed run alone in one env with the same ranges and the noise on."""
    _, _, rows = study
    nominal = gym.make("PumaImpedance-v0").unwrapped.config.nominal_plant
    for r in rows:
        if r["setting"] != "noise on":
            continue
        env = gym.make("PumaImpedance-v0", randomization=RANGES, sensor_noise=True, max_episode_steps=HORIZON)
        m = episode_metrics(run_episode(env, make_controller(r["controller"], env), seed=int(r["seed"])), timing=False)
        plant = env.unwrapped.plant_parameters
        tracked = m["rms_error_reference"] if r["controller"] == "fs" else m["rms_error_target"]
        assert float(r["tracking_error"]) == pytest.approx(tracked, rel=1e-5)
        assert float(r["peak_force"]) == pytest.approx(m["peak_force"], rel=1e-5, abs=1e-9)
        assert float(r["max_saturation_percent"]) == pytest.approx(max(m["saturation_percent"]), abs=1e-6)
        assert float(r["wall_stiffness"]) == pytest.approx(plant.wall.stiffness, rel=1e-5)
        assert float(r["resistance"]) == pytest.approx(np.mean(plant.motor.R / nominal.motor.R), rel=1e-5)
        assert float(r["wall_offset"]) == pytest.approx(plant.wall.position - nominal.wall.position, rel=1e-5, abs=1e-12)
        assert int(r["steps"]) == m["steps"]
        env.close()


def test_the_study_does_not_depend_on_the_chunk_size(study, tmp_path):
    """Chunks of one and of three episodes (odd widths, so lone and padded batches) give the study of chunks of two."""
    folder, _, _ = study
    for size in (1, 3):
        _study(tmp_path / str(size), chunk_size=size)
        for name in ("episodes.csv", "robustness.json", "robustness.md"):
            mine = (tmp_path / str(size) / name).read_text().replace(f'"chunk_size": {size}', "")
            theirs = (folder / name).read_text().replace('"chunk_size": 2', "")
            assert mine == theirs, (size, name)


def test_an_episode_is_the_same_alone_in_its_chunk_as_inside_an_even_one():
    """Bit for bit (a lone batch row rounds differently from a pair's: over 1,000 steps the FS errors show it)."""
    from controllers.experiments.robustness import Chunk, run_chunk

    ranges = tuple(sorted(RANGES.items()))
    with pytest.MonkeyPatch.context() as mp:
        _short_vector_env(mp, horizon=1000)
        alone = run_chunk(Chunk("fs", True, (31,), ranges))
        pair = run_chunk(Chunk("fs", True, (30, 31), ranges))
    assert alone[0] == pair[1]


# --- the statistics and their tables --------------------------------------------------------------------------------
def test_the_tails_table_is_median_5th_95th_99th_percentile_and_worst_of_the_episodes(study):
    from controllers.experiments.robustness import SUMMARY_METRICS

    folder, payload, rows = study
    tails = _section((folder / "robustness.md").read_text(), "## Tails")
    for key, label, scale, _, worst_high in SUMMARY_METRICS:
        if key not in ("tracking_error", "peak_force", "return"):
            continue
        cells = _cells(tails, label)[2:]
        for column, cell in zip(COLUMNS, cells):
            entry = payload["summary"][column]["metrics"][key]
            name, setting = column.split("|")
            values = np.array([float(r[key]) for r in rows if r["controller"] == name and r["setting"] == setting])
            p5, p50, p95, p99 = np.percentile(values, [5, 50, 95, 99])
            for q, v in (("p5", p5), ("p50", p50), ("p95", p95), ("p99", p99)):
                assert entry[q] == pytest.approx(v, rel=1e-5), (column, key, q)
            assert entry["worst"] == pytest.approx(values.max() if worst_high else values.min(), rel=1e-5)
            f = functools.partial(format_value, scale=scale)
            assert cell == f"{f(entry['p50'])} [{f(entry['p5'])}, {f(entry['p95'])}]; {f(entry['p99'])}; {f(entry['worst'])}"
            if key == "tracking_error":
                assert entry["p5"] < entry["p95"]  # (three distinct episodes: the order of the cell is visible)


def test_the_failure_table_gives_each_probability_with_its_exact_interval_low_then_high(study):
    from scipy.stats import binomtest

    from controllers.experiments.robustness import FAILURES

    folder, payload, rows = study
    table = _section((folder / "robustness.md").read_text(), "## Failure probability")
    events = {
        "terminated": lambda r: bool(r["termination_reason"]),
        "saturating": lambda r: float(r["max_saturation_percent"]) > 5.0,
        "force_above": lambda r: float(r["peak_force"]) > 150.0,
        "error_above": lambda r: float(r["tracking_error"]) > 5e-3,
    }
    for key, label in FAILURES:
        for column, cell in zip(COLUMNS, _cells(table, label)[1:]):
            name, setting = column.split("|")
            mine = [r for r in rows if r["controller"] == name and r["setting"] == setting]
            k = sum(events[key](r) for r in mine)
            ci = binomtest(k, len(mine)).proportion_ci(confidence_level=0.95, method="exact")
            f = payload["summary"][column]["failures"][key]
            assert f["k"] == k and f["n"] == EPISODES
            assert f["ci_low"] == pytest.approx(ci.low, abs=1e-12) and f["ci_high"] == pytest.approx(ci.high, rel=1e-9)
            assert cell == f"{100 * k / len(mine):.1f} [{100 * ci.low:.1f}, {100 * ci.high:.1f}]"


def test_the_rank_correlations_are_spearmans_of_each_recorded_parameter_with_the_tracking_error(study):
    from scipy.stats import spearmanr

    from controllers.experiments.robustness import PARAMETERS

    _, payload, rows = study
    for column in COLUMNS:
        name, setting = column.split("|")
        mine = [r for r in rows if r["controller"] == name and r["setting"] == setting]
        error = [float(r["tracking_error"]) for r in mine]
        for key, _ in PARAMETERS:
            x = [float(r[key]) for r in mine]
            got = payload["summary"][column]["rank_correlation"][key]
            if len(set(x)) == 1:
                assert math.isnan(got["rho"])  # (a parameter held constant: undefined)
            else:
                assert got["rho"] == pytest.approx(spearmanr(x, error).statistic, abs=1e-12), (column, key)


# --- the reproduction's written metrics ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def reproduction(tmp_path_factory) -> tuple[Path, dict]:
    from controllers.experiments.reproduce import VERDICT_RUNS, run_reproduction

    folder = tmp_path_factory.mktemp("reproduction")
    return folder, run_reproduction(folder, runs=VERDICT_RUNS, max_steps=150)


def _floats(value):
    if isinstance(value, float):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from _floats(v)
    elif isinstance(value, list):
        for v in value:
            yield from _floats(v)


def test_metrics_json_holds_ten_significant_digits_and_no_timings(reproduction):
    folder, payload = reproduction
    written = json.loads((folder / "metrics.json").read_text())
    assert all(float(f"{v:.10g}") == v for v in _floats(written))
    fs = payload["runs"]["fs"]["rms_error_reference"]
    assert float(f"{fs:.10g}") != fs  # (the value has more digits than are written)
    assert written["runs"]["fs"]["rms_error_reference"] == float(f"{fs:.10g}")
    for name, run in written["runs"].items():
        assert not any("wall" in key and "clock" in key for key in run), name


def test_the_metrics_table_gives_per_joint_values_to_two_digits_and_errors_in_mm_to_three(reproduction):
    folder, payload = reproduction
    md = (folder / "metrics.md").read_text()
    runs = list(payload["runs"])
    for label, key, scale, digits in (("max \\|v\\| per joint", "max_voltage", 1.0, 2),
                                      ("time saturated per motor", "saturation_percent", 1.0, 2),
                                      ("peak \\|Ia\\| per motor", "peak_current", 1.0, 2),
                                      ("RMS \\|x - xr\\|, t > 1 s", "rms_error_reference", 1e3, 3)):  # fmt: skip
        cells = _cells(md, label)[2:]
        for name, cell in zip(runs, cells):
            value = payload["runs"][name][key]
            parts = value if isinstance(value, list) else [value]
            expected = " / ".join(format_value(v, scale, digits) for v in parts)
            assert cell == expected, (label, name)
    peak = payload["runs"]["voltage"]["peak_current"]
    assert any(format_value(v, 1.0, 2) != format_value(v, 1.0, 3) for v in peak)  # (the digits are visible)


def test_the_equilibrium_force_is_at_the_deepest_desired_point_of_the_circle(reproduction):
    """``k_e K_R (x_d - x_e) / (K_R + k_e)`` with ``x_d`` the largest x of the desired circle over a lap."""
    _, payload = reproduction
    env = gym.make("PumaImpedance-v0").unwrapped
    trajectory = env.trajectory
    x, _, _ = trajectory.evaluate_many(np.linspace(0.0, 2 * math.pi / trajectory.angular_frequency, 20001))
    deepest = float(np.max(x[..., 0]))
    k, k_e, x_e = float(env.target_impedance.stiffness[0]), env.wall.stiffness, env.wall.position
    assert deepest > x_e
    assert payload["context"]["equilibrium_force"] == pytest.approx(k_e * k * (deepest - x_e) / (k + k_e), rel=1e-6)


def test_the_gamma_sensitivity_rows_keep_each_runs_termination_reason(monkeypatch):
    """With a wall that ends the episodes early, each row names why, as the same run by hand does."""
    from controllers.experiments.reproduce import GAMMAS, _gamma_sensitivity

    make = gym.make
    monkeypatch.setattr(gym, "make", lambda name, **kw: make(name, **{"max_penetration": 0.002, **kw}))
    rows = _gamma_sensitivity(0, max_steps=400)
    assert [r["gamma"] for r in rows] == list(GAMMAS)
    for row in (rows[0], rows[-1]):
        env = make("PumaImpedance-v0", max_penetration=0.002)
        record = run_episode(env, make_controller("fs", env, gamma=row["gamma"]), seed=0, max_steps=400)
        assert record.termination_reason.startswith("wall penetration")
        assert row["termination_reason"] == record.termination_reason
