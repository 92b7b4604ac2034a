"""The command line: demo, reproduce and robustness write what they promise."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.cli import main
from controllers.experiments.reproduce import run_reproduction
from controllers.experiments.robustness import STUDY, run_robustness


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _png_has_no_timestamp_or_software(data: bytes) -> bool:
    """PNG chunks: no tIME and no text chunk naming the software (they would change between runs or versions)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, kinds = 8, []
    while pos < len(data):
        length = int.from_bytes(data[pos : pos + 4], "big")
        kind = data[pos + 4 : pos + 8]
        kinds.append(kind)
        if kind in (b"tEXt", b"iTXt", b"zTXt") and data[pos + 8 : pos + 8 + length].startswith(b"Software"):
            return False
        pos += 12 + length
    return b"tIME" not in kinds and kinds[-1] == b"IEND"


def test_demo_writes_a_plot(tmp_path):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "demo.png").stat().st_size > 10_000


def test_reproduce_writes_figures_and_tables(tmp_path):
    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    for name in ("paths", "force", "errors", "voltages", "voltages_zoom", "currents"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    payload = json.loads((tmp_path / "metrics.json").read_text())
    assert set(payload["runs"]) == {"voltage", "fs", "fs_no_corrective", "fs_transpose", "fs_ff"}
    fs = payload["runs"]["fs"]
    for key in ("first_contact_time", "peak_force", "mean_force", "rms_error_reference", "max_error_target",
                "rms_error_desired", "rms_orientation_error", "max_voltage", "saturation_percent",
                "peak_current", "dominant_frequency"):  # fmt: skip
        assert key in fs
    assert "wall_clock" not in fs  # (no timings in committed results)
    table = (tmp_path / "metrics.md").read_text()
    assert "FS controller" in table and "voltage law (9)" in table
    assert "1e-05" in (tmp_path / "sensitivity.md").read_text()
    assert "## Verdicts" in table and [v["claim"] for v in payload["verdicts"]] == ["a", "b", "c", "ff"]


def test_robustness_runs_paired_randomized_episodes(tmp_path):
    args = ["robustness", "--episodes", "4", "--chunk-size", "3", "--noise", "on", "--no-progress", "--out", str(tmp_path),
            "--wall-stiffness", "0.5", "2"]  # fmt: skip
    assert main(args) == 0
    payload = json.loads((tmp_path / "robustness.json").read_text())
    assert payload["randomization"]["wall_stiffness"] == [0.5, 2.0]
    with open(tmp_path / "episodes.csv") as fh:
        detail = list(csv.DictReader(fh))
    assert len(detail) == 4 * len(STUDY)
    # paired: the same seeds give the same plants for every controller
    plants: dict[str, set] = {}
    for d in detail:
        plants.setdefault(d["seed"], set()).add((d["wall_stiffness"], d["resistance"], d["motor_constant"]))
    assert len(plants) == 4 and all(len(v) == 1 for v in plants.values())
    assert all(2500.0 <= float(d["wall_stiffness"]) <= 10000.0 for d in detail)
    summary = payload["summary"]["fs|noise on"]
    assert set(summary["metrics"]["rms_error_reference"]) >= {"mean", "ci95", "p5", "p50", "p95", "p99", "worst"}
    assert summary["failures"]["terminated"]["n"] == 4
    assert (tmp_path / "robustness.png").stat().st_size > 10_000 and (tmp_path / "parameters.png").stat().st_size > 10_000
    assert "noise on" in (tmp_path / "robustness.md").read_text()
    # a second run with other settings would change the results: refused, nothing written, unless --overwrite
    before = (tmp_path / "robustness.json").read_bytes()
    assert main([*args[:2], "3", *args[3:]]) == 2
    assert (tmp_path / "robustness.json").read_bytes() == before
    # (the same settings rewrite the same bytes: test_robustness_twice_writes_the_same_bytes)
    assert main([*args[:2], "3", *args[3:], "--controllers", "fs", "--overwrite"]) == 0
    replaced = json.loads((tmp_path / "robustness.json").read_text())
    assert replaced["episodes"] == 3 and set(replaced["summary"]) == {"fs|noise on"}


def test_robustness_refuses_a_folder_of_another_study_before_any_episode(tmp_path, monkeypatch, capsys):
    """A folder holding a study with other settings is refused before the study runs (not after hours), naming
    each setting that differs; the same settings regenerate the same bytes."""
    import controllers.experiments.robustness as robustness

    out = tmp_path / "study"
    base = ["robustness", "--episodes", "2", "--chunk-size", "2", "--noise", "off", "--controllers", "fs",
            "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(base) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    ran = []
    real_run_chunk = robustness.run_chunk
    monkeypatch.setattr(robustness, "run_chunk", lambda chunk: ran.append(1) or real_run_chunk(chunk))
    capsys.readouterr()
    for extra, named in ((["--episodes", "3"], "episodes 2 -> 3"), (["--noise", "both"], "noise off -> noise off and noise on"),
                         (["--controllers", "fs,voltage"], "controllers ['fs'] -> ['fs', 'voltage']"),
                         (["--force-bound", "90"], "force_bound 150.0 -> 90.0"), (["--error-bound", "3"], "error_bound 0.005 -> 0.003"),
                         (["--seed", "7"], "seed 1000 -> 7"), (["--wall-stiffness", "1", "2"], "'wall_stiffness': [1.0, 2.0]")):  # fmt: skip
        assert main([*base, *extra]) == 2, extra
        err = capsys.readouterr().err
        assert "holds a study with other settings" in err and named in err and "nothing run" in err, (extra, err)
    assert not ran  # (no episode ran for any of them)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before and sorted(p.name for p in tmp_path.iterdir()) == ["study"]
    assert main(base) == 0 and ran  # the same settings: run, and the same bytes rewritten
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # (--overwrite replaces a study of other settings: test_robustness_runs_paired_randomized_episodes)


def test_an_interrupted_robustness_study_reruns_only_its_unfinished_chunks(tmp_path, monkeypatch, capsys):
    """Ctrl-C during a study keeps its finished chunks in OUT/.partial; the same command then runs only the others and
    writes the bytes of an uninterrupted run; the store is gone once the study is written."""
    import controllers.experiments.robustness as robustness

    args = ["robustness", "--episodes", "4", "--chunk-size", "2", "--noise", "off", "--controllers", "fs",
            "--no-progress"]  # fmt: skip
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0  # 2 chunks of 2 seeds
    real_run_chunk = robustness.run_chunk
    ran: list[str] = []

    def run_chunk(chunk):
        ran.append(chunk.name)
        if len(ran) == 2:
            raise KeyboardInterrupt  # cut during the second chunk
        return real_run_chunk(chunk)

    monkeypatch.setattr(robustness, "run_chunk", run_chunk)
    out = tmp_path / "cut"
    assert main([*args, "--out", str(out)]) == 130
    assert sorted(p.name for p in (out / ".partial").iterdir()) == [f"{ran[0]}.pkl"]
    assert not (out / "robustness.json").exists()
    capsys.readouterr()
    assert main([*args, "--out", str(out)]) == 0
    chunks = ["fs_noise-off_seeds-1000-1001", "fs_noise-off_seeds-1002-1003"]
    assert ran == chunks + chunks[1:]  # the rerun ran the cut chunk only
    assert "reusing 1 finished job(s)" in capsys.readouterr().out
    for name in ("robustness.json", "episodes.csv", "robustness.md", "robustness.png", "parameters.png"):
        assert (out / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name
    assert not (out / ".partial").exists()


def test_robustness_does_not_depend_on_how_the_chunks_are_spread(tmp_path):
    """The same study in process and through Ray (two workers): byte-identical statistics and episodes."""
    from controllers.experiments.robustness import run_robustness

    common = dict(episodes=4, noise="off", controllers=("fs",), chunk_size=2, randomization={"wall_stiffness": (0.5, 2)})
    run_robustness(tmp_path / "serial", **common)
    run_robustness(tmp_path / "ray", executor="ray", workers=2, **common)
    for name in ("robustness.json", "episodes.csv", "robustness.md"):
        assert (tmp_path / "serial" / name).read_bytes() == (tmp_path / "ray" / name).read_bytes(), name


def test_an_episodes_result_does_not_depend_on_the_width_of_its_chunk():
    """Seed 1002 alone in its chunk (a study whose episode count leaves one over), last of an odd chunk, and
    inside an even one: the same row, bit for bit (the kernels round a lone or a last odd row differently)."""
    from controllers.experiments.robustness import Chunk, run_chunk

    ranges = tuple(sorted({"wall_stiffness": (0.5, 2.0), "resistance": (0.8, 1.2)}.items()))
    alone = run_chunk(Chunk("fs", True, (1002,), ranges))
    odd = run_chunk(Chunk("fs", True, (1000, 1001, 1002), ranges))
    even = run_chunk(Chunk("fs", True, (1000, 1001, 1002, 1003), ranges))
    assert len(alone) == 1 and alone[0]["seed"] == 1002 and len(odd) == 3 and len(even) == 4
    assert alone[0] == odd[2] == even[2]
    assert odd == even[:3]


def test_batched_episodes_equal_single_env_episodes():
    import gymnasium as gym
    import numpy as np
    from gymnasium.vector import AutoresetMode

    from controllers import make_controller
    from puma_impedance_env import PumaImpedanceVectorEnv
    from puma_impedance_env.evaluation import episode_metrics, run_batched_episodes, run_episode

    kwargs = dict(randomization=True, sensor_noise=True, wall_position=0.45, max_penetration=0.03)
    venv = PumaImpedanceVectorEnv(3, max_episode_steps=600, autoreset_mode=AutoresetMode.DISABLED, **kwargs)
    records = run_batched_episodes(venv, make_controller("voltage", venv), [5, 6, 7])
    lengths = []
    for seed, record in zip([5, 6, 7], records):
        env = gym.make("PumaImpedance-v0", max_episode_steps=600, **kwargs)
        single = run_episode(env, make_controller("voltage", env), seed=seed)
        assert single.steps == record.steps and single.termination_reason == record.termination_reason
        np.testing.assert_allclose(record.x, single.x, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(record.voltage, single.voltage, rtol=1e-6, atol=1e-5)
        a, b = episode_metrics(record), episode_metrics(single)
        assert abs(a["rms_error_reference"] - b["rms_error_reference"]) < 1e-9
        lengths.append(record.steps)
    assert min(lengths) < 600  # one episode ended early (held while the others went on)


def test_console_script_help():
    out = subprocess.run([sys.executable, "-m", "agents.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for command in ("demo", "reproduce", "robustness"):
        assert command in out.stdout


def test_bad_command_line_arguments_exit_with_an_error():
    with pytest.raises(SystemExit):
        main(["robustness", "--noise", "sometimes"])


def test_demo_voltage_plot_has_a_legend_per_joint():
    import numpy as np

    from controllers.experiments.demo import episode_figure

    t = np.linspace(0.0, 1.0, 11)
    data = {k: np.zeros((11, 6)) for k in ("x", "x_d", "x_t", "f_ext", "voltage")}
    data["time"] = t
    data["voltage"] = np.outer(t, np.arange(1, 7))
    fig = episode_figure(data, 0.55)
    voltages = fig.axes[2]
    assert voltages.get_title() == "motor voltages"
    legend = voltages.get_legend()
    assert [text.get_text() for text in legend.get_texts()] == [f"joint {j}" for j in range(1, 7)]
    for j, line in enumerate(voltages.get_lines()):
        assert np.allclose(line.get_ydata(), data["voltage"][:, j])


def test_reproduce_twice_writes_the_same_bytes(tmp_path):
    """The committed reproduction depends on the code only: regenerating it leaves ``git status`` clean."""
    run_reproduction(tmp_path, runs=("voltage", "fs"), max_steps=300)
    first = _files(tmp_path)
    run_reproduction(tmp_path, runs=("voltage", "fs"), max_steps=300)
    assert _files(tmp_path) == first
    assert set(first) >= {"metrics.json", "metrics.md", "sensitivity.md", "paths.png", "force.png"}
    for name, data in first.items():
        assert b"wall_clock" not in data and b"wall-clock" not in data, name
        if name.endswith(".png"):
            assert _png_has_no_timestamp_or_software(data), name


def test_robustness_twice_writes_the_same_bytes(tmp_path):
    run_robustness(tmp_path, episodes=1, noise="on", controllers=("fs", "voltage"))
    first = _files(tmp_path)
    run_robustness(tmp_path, episodes=1, noise="on", controllers=("fs", "voltage"))
    assert _files(tmp_path) == first
    assert b"elapsed" not in first["robustness.json"] and b"wall_clock" not in first["robustness.json"]
    assert _png_has_no_timestamp_or_software(first["robustness.png"])


def test_failure_by_range_against_a_direct_count():
    from scipy.stats import binomtest

    from controllers.experiments.robustness import PARAMETERS, failure_by_range

    rng = np.random.default_rng(0)
    rows = [{key: float(rng.uniform(0, 10)) for key, _ in PARAMETERS} for _ in range(23)]
    failed = [r["resistance"] > 7.0 for r in rows]
    groups = failure_by_range(rows, failed, bins=5)["resistance"]
    ordered = sorted(rows, key=lambda r: r["resistance"])
    sizes = [5, 5, 5, 4, 4]  # (23 episodes in 5 groups of equal count, the larger first)
    start = 0
    for g, size in zip(groups, sizes):
        part = ordered[start : start + size]
        start += size
        assert g["low"] == part[0]["resistance"] and g["high"] == part[-1]["resistance"]
        k = sum(r["resistance"] > 7.0 for r in part)
        exact = binomtest(k, size).proportion_ci(confidence_level=0.95, method="exact")
        assert g["p"] == k / size and g["k"] == k and g["n"] == size
        assert g["ci_low"] == pytest.approx(exact.low, abs=1e-9) and g["ci_high"] == pytest.approx(exact.high, abs=1e-9)


def test_a_constant_parameter_is_one_group_and_a_non_finite_metric_a_failure():
    """A parameter the study holds constant is not cut into groups by seed; an episode whose tracking error or
    peak force is not finite counts as beyond the bound, and the rank correlations use the finite episodes."""
    from scipy.stats import spearmanr

    from controllers.experiments.robustness import PARAMETERS, summarize

    rng = np.random.default_rng(1)
    rows = []
    for i in range(12):
        row = {key: float(rng.uniform(0.5, 2.0)) for key, _ in PARAMETERS}
        row.update(link_mass=1.0, termination_reason="", max_saturation_percent=0.0, peak_force=50.0,
                   tracking_error=1e-3 * (1 + row["resistance"]))  # fmt: skip
        rows.append(row)
    rows[3]["tracking_error"] = float("nan")
    rows[7]["peak_force"] = float("inf")
    rows[9]["peak_force"] = float("nan")  # (NaN compares false with every bound: it must still count as beyond)
    out = summarize(rows, force_bound=150.0, error_bound=5e-3, bins=4)
    assert [g["n"] for g in out["failure_by_range"]["link_mass"]] == [12]
    assert len(out["failure_by_range"]["resistance"]) == 4
    assert out["failures"]["error_above"]["k"] == 1 and out["failures"]["force_above"]["k"] == 2
    assert out["metrics"]["tracking_error"]["n"] == 11
    finite = [r for i, r in enumerate(rows) if i != 3]
    expected = spearmanr([r["wall_stiffness"] for r in finite], [r["tracking_error"] for r in finite]).statistic
    assert out["rank_correlation"]["wall_stiffness"]["n"] == 11
    assert out["rank_correlation"]["wall_stiffness"]["rho"] == pytest.approx(expected, rel=1e-12)
    assert out["rank_correlation"]["resistance"]["rho"] == pytest.approx(1.0)


def test_the_failure_events_worst_cases_and_correlations_of_a_summary():
    """Synthetic episodes straddling each bound: what counts as a failure, the worst case of each metric, and which
    metric the rank correlations use (the tracking error, not another error column)."""
    from controllers.experiments.robustness import summarize

    def row(i: int, **kw) -> dict:
        r = {"resistance": 1.0 + 0.01 * i, "inductance": 1.0 + 0.02 * i, "motor_constant": 1.0 - 0.01 * i,
             "link_mass": 1.0 + 0.03 * (i % 3), "wall_stiffness": 5e3 + 10.0 * i, "wall_offset": 1e-4 * i,
             "termination_reason": "", "max_saturation_percent": 0.0, "peak_force": 50.0,
             "tracking_error": 1e-3 * (1 + 0.1 * i), "rms_error_target": 1e-2 * (1 - 0.01 * i), "return": -100.0 - i}  # fmt: skip
        r.update(kw)
        return r

    rows = [row(i) for i in range(10)]
    rows[1].update(max_saturation_percent=5.0)  # at the limit: not a failure
    rows[2].update(max_saturation_percent=5.01)  # beyond: a failure
    rows[3].update(peak_force=150.0)  # at the bound: not a failure
    rows[4].update(peak_force=150.1)
    rows[5].update(tracking_error=5e-3)  # (the error bound: not a failure)
    rows[6].update(termination_reason="penetration")
    out = summarize(rows, force_bound=150.0, error_bound=5e-3, bins=2)
    k = {key: v["k"] for key, v in out["failures"].items()}
    assert k == {"terminated": 1, "saturating": 1, "force_above": 1, "error_above": 0}
    assert out["metrics"]["tracking_error"]["worst"] == max(r["tracking_error"] for r in rows)
    assert out["metrics"]["return"]["worst"] == -109.0  # (the smallest return is the worst)
    assert out["metrics"]["peak_force"]["worst"] == 150.1
    # the error rises with the resistance and falls with the motor constant (5's tracking error is off the trend)
    assert out["rank_correlation"]["resistance"]["rho"] > 0.8 and out["rank_correlation"]["motor_constant"]["rho"] < -0.8
    # any one event fails an episode: the groups by resistance count rows 2, 4 (first half) and 6 (second half)
    assert [g["k"] for g in out["failure_by_range"]["resistance"]] == [2, 1]


def test_the_statistics_refuse_what_they_cannot_answer():
    from puma_impedance_env.reporting import clopper_pearson, percentiles, rank_correlation

    for k, n in ((2.5, 5), (True, 5), (3, 10.0), (6, 5), (0, 0)):
        with pytest.raises(ValueError, match="integers 0 <= k <= n"):
            clopper_pearson(k, n)
    assert clopper_pearson(np.int64(3), 10).k == 3
    with pytest.raises(ValueError, match="confidence must be in"):
        clopper_pearson(3, 10, confidence=1.5)
    with pytest.raises(ValueError, match="NaN or inf"):
        percentiles([1.0, float("nan")])
    with pytest.raises(ValueError, match="NaN or inf"):
        rank_correlation([1.0, 2.0, 3.0, float("nan")], [1.0, 2.0, 3.0, 4.0])
    with pytest.raises(ValueError, match="one length"):
        rank_correlation([1.0, 2.0, 3.0], [1.0, 2.0])


def test_each_controller_is_held_to_what_it_is_designed_to_follow():
    from controllers.experiments.robustness import Chunk, run_chunk
    from controllers.registry import CONTROLLERS

    assert CONTROLLERS["fs"].tracks == "reference" and CONTROLLERS["fs_no_corrective"].tracks == "reference"
    assert CONTROLLERS["fs_ff"].tracks == "target" and CONTROLLERS["voltage"].tracks == "target"
    for name, key in (("fs", "rms_error_reference"), ("fs_ff", "rms_error_target")):
        row = run_chunk(Chunk(name, False, (1000,), (("wall_stiffness", (0.5, 2.0)),)))[0]
        assert row["tracking_error"] == row[key]


def _run_metrics(**kw) -> dict:
    """A run's metrics for the reproduction verdicts: an FS-like run, with ``kw`` changed."""
    base = {"saturation_percent": [0.0] * 6, "dominant_frequency": [1.0] * 6, "peak_current": [10.0] * 6,
            "rms_error_target": 7e-3, "rms_error_reference": 1.5e-3, "max_error_reference": 2e-3,
            "mean_voltage_step": 0.06, "peak_force": 60.0}  # fmt: skip
    base.update(kw)
    return base


def test_reproduction_verdicts_follow_the_metrics():
    from controllers.experiments.reproduce import verdicts

    sensitivity = [{"gamma": 1e-5, "rms_error_reference": 1.5e-3}]
    m = {"voltage": _run_metrics(saturation_percent=[30.0] * 6, dominant_frequency=[45.0] * 6), "fs": _run_metrics(),
         "fs_no_corrective": _run_metrics(rms_error_reference=1.7e-3), "fs_ff": _run_metrics(rms_error_target=1.5e-3)}  # fmt: skip
    got = {v["claim"]: v["verdict"] for v in verdicts(m, sensitivity)}
    assert got == {"a": "reproduced", "b": "reproduced", "c": "reproduced in part", "ff": "holds"}
    m["voltage"] = _run_metrics(saturation_percent=[1.0] * 6, dominant_frequency=[45.0] * 6)  # no saturation: no failure shown
    m["fs"] = _run_metrics(rms_error_reference=4e-3)  # twice the paper's error
    m["fs_no_corrective"] = _run_metrics(rms_error_reference=8e-3)  # a marked rise
    m["fs_ff"] = _run_metrics(rms_error_target=6e-3)  # no better than FS
    got = {v["claim"]: v["verdict"] for v in verdicts(m, sensitivity)}
    assert got == {"a": "not reproduced", "b": "not reproduced", "c": "reproduced", "ff": "does not hold"}


def test_each_criterion_of_each_reproduction_verdict_decides_on_its_own():
    """From metrics that reproduce every claim, one criterion at a time moved past (or onto) its threshold: the
    verdicts of :data:`CLAIMS` change exactly where the thresholds say (10 Hz, 5 %, 0 % saturation, 0.5 V,
    2.5 mm, a 50 % rise, half the error at most twice as rough)."""
    from controllers.experiments.reproduce import verdicts

    def got(**runs):
        m = {"voltage": _run_metrics(saturation_percent=[30.0] * 6, dominant_frequency=[45.0] * 6), "fs": _run_metrics(),
             "fs_no_corrective": _run_metrics(rms_error_reference=3e-3), "fs_ff": _run_metrics(rms_error_target=1.5e-3)}  # fmt: skip
        m.update(runs)
        return {v["claim"]: v["verdict"] for v in verdicts(m, [{"gamma": 1e-5, "rms_error_reference": 1.5e-3}])}

    assert got() == {"a": "reproduced", "b": "reproduced", "c": "reproduced", "ff": "holds"}
    # (a): saturating but not chattering (5 Hz), chattering but not saturating, at each threshold
    assert got(voltage=_run_metrics(saturation_percent=[30.0] * 6, dominant_frequency=[5.0] * 6))["a"] == "not reproduced"
    assert got(voltage=_run_metrics(saturation_percent=[30.0] * 6, dominant_frequency=[10.0] * 6))["a"] == "not reproduced"
    assert got(voltage=_run_metrics(saturation_percent=[5.0] * 6, dominant_frequency=[45.0] * 6))["a"] == "not reproduced"
    # (b): each of its three conditions alone
    assert got(fs=_run_metrics(saturation_percent=[1.0] + [0.0] * 5))["b"] == "not reproduced"  # any saturation
    assert got(fs=_run_metrics(mean_voltage_step=0.6))["b"] == "not reproduced"
    assert got(fs=_run_metrics(rms_error_reference=2.6e-3), fs_no_corrective=_run_metrics(rms_error_reference=5.2e-3))["b"] == "not reproduced"
    # (c): a rise of exactly 50 % is marked; a smaller one is in part; none or a fall is not reproduced
    exact = 2.0**-9  # (powers of two: a rise of exactly 0.5 in floating point)
    assert got(fs=_run_metrics(rms_error_reference=exact), fs_no_corrective=_run_metrics(rms_error_reference=1.5 * exact))["c"] == "reproduced"
    assert got(fs_no_corrective=_run_metrics(rms_error_reference=2.0e-3))["c"] == "reproduced in part"
    assert got(fs_no_corrective=_run_metrics(rms_error_reference=1.5e-3))["c"] == "not reproduced"
    assert got(fs_no_corrective=_run_metrics(rms_error_reference=1.2e-3))["c"] == "not reproduced"
    # (ff): half the error but three times as rough does not hold; exactly twice as rough does
    assert got(fs_ff=_run_metrics(rms_error_target=1.5e-3, mean_voltage_step=0.18))["ff"] == "does not hold"
    assert got(fs_ff=_run_metrics(rms_error_target=1.5e-3, mean_voltage_step=0.12))["ff"] == "holds"
    assert got(fs_ff=_run_metrics(rms_error_target=3.5e-3))["ff"] == "does not hold"  # (exactly half: not below it)


def test_failure_onset_brackets_a_threshold():
    from controllers.experiments.robustness import PARAMETERS, failure_onset

    values = [0.5, 1.0, 1.5, 2.0, 2.5]
    rows = [{key: v for key, _ in PARAMETERS} for v in values]
    onset = failure_onset(rows, [v >= 1.5 for v in values])["motor_constant"]
    assert onset == {"failed_min": 1.5, "failed_max": 2.5, "passed_min": 0.5, "passed_max": 1.0}
    assert failure_onset(rows, [False] * 5)["resistance"]["failed_min"] is None


# --- reproduction verdicts on the worst motor, the Gamma sensitivity, the robustness
# --- episodes against single-env runs of the same seeds, the chunk plan ---------------------------------------


def test_reproduction_verdict_a_is_judged_on_the_worst_motor_and_joint():
    """Claim (a) holds when any one motor saturates beyond 5 % and any one joint chatters beyond 10 Hz (the evidence
    says "up to"); the others quiet do not hide it."""
    from controllers.experiments.reproduce import verdicts

    quiet = [0.0] * 6
    one_saturating, one_chattering = list(quiet), [1.0] * 6
    one_saturating[2], one_chattering[4] = 30.0, 45.0
    m = {"voltage": _run_metrics(saturation_percent=one_saturating, dominant_frequency=one_chattering), "fs": _run_metrics(),
         "fs_no_corrective": _run_metrics(rms_error_reference=3e-3), "fs_ff": _run_metrics(rms_error_target=1.5e-3)}  # fmt: skip
    (a,) = [v for v in verdicts(m, [{"gamma": 1e-5, "rms_error_reference": 1.5e-3}]) if v["claim"] == "a"]
    assert a["verdict"] == "reproduced"
    assert "up to 45 Hz" in a["evidence"] and "up to 30 %" in a["evidence"]


def test_reproduction_verdict_c_names_the_best_gamma_of_the_sensitivity_table():
    from controllers.experiments.reproduce import verdicts

    m = {"voltage": _run_metrics(saturation_percent=[30.0] * 6, dominant_frequency=[45.0] * 6), "fs": _run_metrics(),
         "fs_no_corrective": _run_metrics(rms_error_reference=3e-3), "fs_ff": _run_metrics(rms_error_target=1.5e-3)}  # fmt: skip
    sensitivity = [{"gamma": 1e-4, "rms_error_reference": 3e-3}, {"gamma": 1e-6, "rms_error_reference": 1e-3},
                   {"gamma": 1e-7, "rms_error_reference": 4e-3}]  # fmt: skip
    (c,) = [v for v in verdicts(m, sensitivity) if v["claim"] == "c"]
    assert "best Gamma of the sensitivity table: 1e-06, 1.00 mm" in c["evidence"]


def test_gamma_sensitivity_rows_are_the_fs_controller_run_with_each_gamma():
    """Each row of the sensitivity table equals the FS controller with that Gamma run by hand in a single env."""
    import gymnasium as gym

    from controllers import make_controller
    from controllers.experiments.reproduce import GAMMAS, _gamma_sensitivity
    from puma_impedance_env.evaluation import episode_metrics, run_episode

    rows = _gamma_sensitivity(0, max_steps=1200)
    assert [r["gamma"] for r in rows] == list(GAMMAS)
    assert len({r["rms_error_reference"] for r in rows}) == len(GAMMAS)  # (Gamma changes the adaptation)
    for row in (rows[0], rows[-1]):
        env = gym.make("PumaImpedance-v0")
        m = episode_metrics(run_episode(env, make_controller("fs", env, gamma=row["gamma"]), seed=0, max_steps=1200),
                            timing=False)  # fmt: skip
        for key in ("rms_error_reference", "rms_error_target", "mean_voltage_step"):
            assert row[key] == pytest.approx(m[key], rel=1e-12), key
        assert row["saturation_percent"] == pytest.approx(m["saturation_percent"])


def test_robustness_episodes_are_the_single_env_episodes_of_their_seeds(tmp_path):
    """A noise-off study's rows: each episode equals the same seed run by hand in one env with the same randomization
    and no sensor noise (metrics and the plant's factors against the nominal plant)."""
    import gymnasium as gym

    from controllers import make_controller
    from puma_impedance_env.evaluation import episode_metrics, run_episode

    ranges = {"wall_stiffness": (0.5, 2.0), "resistance": (0.7, 1.3), "wall_position": (-0.01, 0.02),
              "link_mass": (1.0, 1.0)}  # (nominal link masses: the batched kernel is faster with one model)
    payload = run_robustness(tmp_path, episodes=1, seed=1001, noise="off", controllers=("fs",), randomization=ranges)
    assert list(payload["summary"]) == ["fs|noise off"]
    with open(tmp_path / "episodes.csv") as fh:
        detail = list(csv.DictReader(fh))
    assert [(d["seed"], d["setting"]) for d in detail] == [("1001", "noise off")]
    nominal = gym.make("PumaImpedance-v0").unwrapped
    nominal.reset(seed=0)
    nominal_plant = nominal.plant_parameters
    for d in detail:
        env = gym.make("PumaImpedance-v0", randomization=ranges, sensor_noise=False)
        m = episode_metrics(run_episode(env, make_controller("fs", env), seed=int(d["seed"])))
        plant = env.unwrapped.plant_parameters
        assert float(d["tracking_error"]) == pytest.approx(m["rms_error_reference"], rel=1e-5)
        assert float(d["rms_error_target"]) == pytest.approx(m["rms_error_target"], rel=1e-5)
        assert float(d["peak_force"]) == pytest.approx(m["peak_force"], rel=1e-5)
        assert float(d["wall_stiffness"]) == pytest.approx(plant.wall.stiffness, rel=1e-5)
        assert float(d["wall_offset"]) == pytest.approx(plant.wall.position - nominal_plant.wall.position, rel=1e-5)
        assert float(d["resistance"]) == pytest.approx(np.mean(plant.motor.R / nominal_plant.motor.R), rel=1e-5)
        assert float(d["inductance"]) == pytest.approx(np.mean(plant.motor.L / nominal_plant.motor.L), rel=1e-5)
        assert float(d["motor_constant"]) == pytest.approx(np.mean(plant.motor.Km / nominal_plant.motor.Km), rel=1e-5)
        assert float(d["link_mass"]) == pytest.approx(np.mean(plant.link_mass_scale), rel=1e-5)


@pytest.mark.parametrize("episodes, chunk_size", [(1, 1), (5, 1), (5, 2), (6, 3), (7, 3), (4, 4), (3, 10)])
def test_the_chunk_plan_covers_each_seed_once_in_order_whatever_the_chunk_size(episodes, chunk_size):
    """Episode k is seed + k for every controller and noise setting, whatever the chunk size: the chunks of a column
    hold the seeds seed ... seed + episodes - 1 once each, in order, at most chunk_size per chunk."""
    from controllers.experiments.robustness import plan_chunks

    chunks = plan_chunks(["fs", "voltage"], [False, True], episodes, 50, chunk_size, {"resistance": (0.9, 1.1)})
    for name in ("fs", "voltage"):
        for noisy in (False, True):
            mine = [c for c in chunks if c.controller == name and c.noise == noisy]
            assert [s for c in mine for s in c.seeds] == list(range(50, 50 + episodes))
            assert all(1 <= len(c.seeds) <= chunk_size for c in mine)
            assert len(mine) == -(-episodes // chunk_size)
            assert all(c.randomization == (("resistance", (0.9, 1.1)),) for c in mine)


def test_demo_prints_the_episodes_peak_force_and_error_after_the_first_second(tmp_path, capsys):
    """The demo's summary line against the same FS episode run by hand: its length, the peak normal contact force and
    the reproduction table's RMS |x - x_t| over t > 1 s."""
    import gymnasium as gym

    from controllers import make_controller
    from puma_impedance_env.evaluation import episode_metrics, run_episode

    assert main(["demo", "--out", str(tmp_path)]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    env = gym.make("PumaImpedance-v0")
    record = run_episode(env, make_controller("fs", env), seed=0)
    m = episode_metrics(record, timing=False)
    assert line == (f"episode of {record.steps} steps; peak force {m['peak_force']:.1f} N; "
                    f"RMS |x - x_t| over t > 1 s: {1e3 * m['rms_error_target']:.2f} mm")  # fmt: skip


def test_reproduction_verdicts_b_and_c_at_and_near_their_thresholds():
    """(b) takes an RMS ||x - xr|| up to 2.5 mm and a mean voltage change up to 0.5 V per period, both inclusive;
    (c) calls a rise short of 50 % (45 %) a reproduction in part only."""
    from controllers.experiments.reproduce import verdicts

    def got(**runs):
        m = {"voltage": _run_metrics(saturation_percent=[30.0] * 6, dominant_frequency=[45.0] * 6), "fs": _run_metrics(),
             "fs_no_corrective": _run_metrics(rms_error_reference=9e-3), "fs_ff": _run_metrics(rms_error_target=1.5e-3)}  # fmt: skip
        m.update(runs)
        return {v["claim"]: v["verdict"] for v in verdicts(m, [{"gamma": 1e-5, "rms_error_reference": 1.5e-3}])}

    assert got(fs=_run_metrics(rms_error_reference=2.5e-3))["b"] == "reproduced"
    assert got(fs=_run_metrics(rms_error_reference=2.2e-3))["b"] == "reproduced"
    assert got(fs=_run_metrics(mean_voltage_step=0.5))["b"] == "reproduced"
    assert got(fs=_run_metrics(mean_voltage_step=0.5001))["b"] == "not reproduced"
    exact = 2.0**-9
    assert got(fs=_run_metrics(rms_error_reference=exact),
               fs_no_corrective=_run_metrics(rms_error_reference=1.45 * exact))["c"] == "reproduced in part"  # fmt: skip
