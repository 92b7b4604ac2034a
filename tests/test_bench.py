"""``puma-impedance bench --quick`` runs in-process and reports every figure (no timing thresholds)."""

from __future__ import annotations

import json

import pytest

from agents import cli


def test_bench_quick_writes_the_json_and_the_plot(tmp_path, capsys):
    out = tmp_path / "bench.json"
    figure = tmp_path / "bench.png"
    assert cli.main(["bench", "--quick", "--json", str(out), "--plot", str(figure)]) == 0
    result = json.loads(out.read_text())
    assert {"machine", "settings", "single_env", "batched", "sync", "batched_randomized", "peers", "pinocchio",
            "fs_controller", "controllers", "fs_episode", "robustness", "rl", "targets"} <= set(result)  # fmt: skip
    assert result["settings"]["quick"] is True
    ns = [str(n) for n in result["settings"]["num_envs"]]
    assert list(result["batched"]) == ns and list(result["sync"]) == ns
    entries = [result["single_env"], *result["batched"].values(), *result["sync"].values()]
    for entry in entries + list(result["batched_randomized"].values()):
        assert entry["us_per_env_step"] > 0 and entry["env_steps_per_s"] > 0
    assert set(result["peers"]) == {"Reacher-v5", "Pusher-v5"}
    for peer in result["peers"].values():
        assert "us_per_env_step" in peer or "skipped" in peer
    assert result["pinocchio"]["single_step_us"] > 0 and result["pinocchio"]["batched_aba_us_per_env_step"] > 0
    assert result["fs_controller"]["us_per_predict"] > 0
    assert set(result["controllers"]) == {"fs", "fs_no_corrective", "voltage"}
    for c in result["controllers"].values():
        assert c["single_us_per_predict"] > 0 and c["batched_us_per_env"] > 0 and c["batched_n"] == int(ns[-1])
    assert result["fs_episode"]["steps"] == 4000 and result["fs_episode"]["seconds"] > 0
    assert set(result["targets"]) == {
        "batched_over_floor", "batched_over_sync", "single_over_reacher", "single_over_pinocchio",
        "fs_episode_seconds", "robustness_over_single", "ppo_over_pendulum", "sac_over_pendulum",
        *(f"{name}_{kind}_over_env" for name in ("fs", "fs_no_corrective", "voltage") for kind in ("single", "batched")),
    }  # fmt: skip
    for target in result["targets"].values():
        assert {"value", "target", "met", "what", "n", "defined_at"} <= set(target)
    targets = result["targets"]
    # --quick measures at other sizes than the targets': those targets do not apply (never a "NO")
    for name in ("batched_over_floor", "batched_over_sync", "robustness_over_single", "ppo_over_pendulum"):
        assert targets[name]["met"] is None, name
    assert targets["batched_over_floor"]["defined_at"] == 256 and targets["batched_over_floor"]["n"] == int(ns[-1])
    floor = result["pinocchio"]["batched_aba_us_per_env_step"]
    assert targets["batched_over_floor"]["value"] == result["batched"][ns[-1]]["us_per_env_step"] / floor
    rob = result["robustness"]
    assert rob["batched_episodes_per_s"] > 0 and rob["single_episodes_per_s"] > 0
    assert targets["robustness_over_single"]["value"] == rob["batched_episodes_per_s"] / rob["single_episodes_per_s"]
    for algo in ("ppo", "sac"):
        e = result["rl"][algo]
        assert e["n_envs"] == 8 and e["residual_fs_agent_steps_per_s"] > 0 and e["pendulum_agent_steps_per_s"] > 0
    for name in ("fs", "fs_no_corrective", "voltage"):  # the ratios, at the N they are defined at
        t = result["targets"][f"{name}_single_over_env"]
        assert t["n"] == 1 and t["target"] == "<= 1"
        assert t["value"] == result["controllers"][name]["single_us_per_predict"] / result["single_env"]["us_per_env_step"]
        t = result["targets"][f"{name}_batched_over_env"]
        assert t["n"] == int(ns[-1]) and t["target"] == "<= 0.5"
    assert figure.stat().st_size > 0
    printed = capsys.readouterr().out
    assert "batched N=" in printed and "SyncVectorEnv N=" in printed and "target" in printed
    for line in printed.splitlines():  # a target measured at another size than its own prints n/a, never NO
        if line.startswith(("batched_over_floor ", "batched_over_sync ", "robustness_over_single ")):
            assert " n/a " in line and " NO " not in line, line
    assert "target at N = 256, measured at 4" in printed


def test_the_numba_kinematics_of_the_compiled_benchmark_equal_the_librarys(monkeypatch):
    """``benchmarks/compiled_kinematics.py`` times its own kernels: they must compute the same laws (rounding apart).

    Its loops use plain 3 x 4 placements, not the library's swapped columns and complex
    rotation, so this is also an independent check of the batched kinematics and pose rate.
    """
    import importlib.util
    import sys
    from pathlib import Path

    import pytest

    pytest.importorskip("numba")
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "compiled_kinematics.py"
    spec = importlib.util.spec_from_file_location("compiled_kinematics", path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)  # (Numba's cache finds the kernels' module there)
    spec.loader.exec_module(module)
    for n in (1, 7):
        assert module._Laws(n).difference() < 1e-12


def test_the_benchs_batched_workload_takes_the_base_substep_count_in_every_period():
    """The floor (two ``abaInParallel`` calls per env-step) counts every ABA call of the bench's batched step.

    The bench drives N = 256 envs with uniform +-20 V actions; if some period took the contact-aware rule's
    extra sub-steps, the batched step would make more ABA calls than the floor counts (docs/bench/README.md).
    """
    import gymnasium as gym
    import numpy as np

    n = 256
    rng = np.random.default_rng(0)
    bank = rng.uniform(-20, 20, size=(8, n, 6)).astype(np.float32)
    env = gym.make_vec("PumaImpedance-v0", num_envs=n, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    integrator = env.simulator.plant.integrator
    touching = 0
    for k in range(1500):  # more periods than the bench's calibration and 15 timed blocks step
        env.step(bank[k % len(bank)])
        assert (integrator.last_substeps == integrator.substeps).all(), k
        touching += int((env.simulator.plant.penetration > 0).any())
    assert touching > 0  # (some arms do reach their walls: the contact path is exercised)
    env.close()


# --- the targets' ratios, comparisons and n/a verdicts, the medians, the table and the overwrite checks (fabricated
# --- measurements: nothing is timed)
def _fabricated(num_envs=(1, 256), quick=False, reacher=100.0):  # noqa: ANN001, ANN202
    """A result dict as ``run_bench`` returns it (before ``targets``), with round figures whose ratios are known."""
    from agents.bench import ROBUSTNESS_EPISODES

    big = num_envs[-1]
    entry = lambda us: {"us_per_env_step": us, "env_steps_per_s": 1e6 / us, "repeats": 3}  # noqa: E731
    return {
        "machine": {"processor": "x86_64", "cpus": 2, "python": "3.12", "numpy": "2", "pinocchio": "3",
                    "mujoco": None, "load_average_1min": 0.5},  # fmt: skip
        "settings": {"repeats": 3, "block_seconds": 0.1, "threads": 1, "quick": quick, "num_envs": list(num_envs)},
        "single_env": entry(50.0),
        "batched": {str(n): entry(40.0 if n != big else 10.0) for n in num_envs},
        "sync": {str(n): entry(45.0 if n != big else 60.0) for n in num_envs},
        "batched_randomized": {str(big): entry(30.0)},
        "peers": {"Reacher-v5": entry(reacher) if reacher else {"skipped": "ImportError: no mujoco"},
                  "Pusher-v5": {"skipped": "ImportError: no mujoco"}},  # fmt: skip
        "pinocchio": {"single_step_us": 20.0, "batched_aba_us_per_env_step": 8.0, "batched_n": big},
        "fs_controller": {"us_per_predict": 25.0},
        "controllers": {
            "fs": {"single_us_per_predict": 25.0, "batched_us_per_env": 2.0, "batched_n": big},
            "fs_no_corrective": {"single_us_per_predict": 10.0, "batched_us_per_env": 1.0, "batched_n": big},
            "voltage": {"single_us_per_predict": 60.0, "batched_us_per_env": 6.0, "batched_n": big},
        },
        "fs_episode": {"seconds": 0.4, "steps": 4000},
        "robustness": {"batched_episodes_per_s": 30.0, "single_episodes_per_s": 5.0,
                       "chunk": ROBUSTNESS_EPISODES["chunk"][1 if quick else 0]},  # fmt: skip
        "rl": {"ppo": {"residual_fs_agent_steps_per_s": 400.0, "pendulum_agent_steps_per_s": 1000.0, "n_envs": 8},
               "sac": {"residual_fs_agent_steps_per_s": 600.0, "pendulum_agent_steps_per_s": 1000.0, "n_envs": 8}},
        "workload_repeats": 3,
    }  # fmt: skip


def test_the_targets_ratios_and_verdicts_from_fabricated_measurements():
    from agents.bench import _targets

    t = _targets(_fabricated())
    # value, met: by hand from the figures above (costs in us per env-step; throughputs are their inverses)
    expected = {
        "batched_over_floor": (10 / 8, True),  # 1.25 <= 1.4
        "batched_over_sync": (60 / 10, True),  # throughput ratio = sync cost / batched cost = 6 >= 4
        "single_over_reacher": (100 / 50, True),  # 2 >= 1
        "single_over_pinocchio": (50 / 20, True),  # 2.5 <= 3
        "fs_episode_seconds": (0.4, True),
        "fs_single_over_env": (0.5, True),
        "fs_batched_over_env": (0.2, True),  # 2 us per env / the batched step's 10 us per env
        "fs_no_corrective_single_over_env": (0.2, True),
        "fs_no_corrective_batched_over_env": (0.1, True),
        "voltage_single_over_env": (1.2, False),  # 60 / 50 > 1
        "voltage_batched_over_env": (0.6, False),  # 6 / 10 > 0.5
        "robustness_over_single": (6.0, True),  # 30 / 5 >= 5
        "ppo_over_pendulum": (0.4, False),  # 400 / 1000 < 0.5
        "sac_over_pendulum": (0.6, True),
    }
    assert set(t) == set(expected)
    for name, (value, met) in expected.items():
        assert t[name]["value"] == pytest.approx(value), name
        assert t[name]["met"] is met, name
        assert t[name]["n"] == t[name]["defined_at"], name
    for name in ("single_over_reacher", "single_over_pinocchio", "fs_episode_seconds", "fs_single_over_env"):
        assert t[name]["n"] == t[name]["defined_at"] == 1, name
    assert t["batched_over_floor"]["defined_at"] == t["fs_batched_over_env"]["defined_at"] == 256
    assert t["ppo_over_pendulum"]["defined_at"] == 8
    assert t["batched_over_floor"]["target"] == "<= 1.4" and t["batched_over_sync"]["target"] == ">= 4"


def test_a_target_measured_at_another_size_or_under_quick_does_not_apply():
    from agents.bench import _targets

    t = _targets(_fabricated(num_envs=(1, 4)))  # largest N 4: the N = 256 targets do not apply, the N = 1 ones do
    for name in ("batched_over_floor", "batched_over_sync", "fs_batched_over_env", "voltage_batched_over_env"):
        assert t[name]["met"] is None and t[name]["n"] == 4 and t[name]["defined_at"] == 256, name
    assert t["batched_over_floor"]["value"] == pytest.approx(10 / 8)  # (the figure is still reported)
    for name in ("single_over_reacher", "single_over_pinocchio", "fs_episode_seconds", "fs_single_over_env"):
        assert t[name]["met"] is True, name
    assert t["voltage_single_over_env"]["met"] is False
    t = _targets(_fabricated(quick=True))  # --quick: the workloads are shortened (a smaller chunk)
    for name in ("robustness_over_single", "ppo_over_pendulum", "sac_over_pendulum"):
        assert t[name]["met"] is None, name
    assert t["batched_over_floor"]["met"] is True
    t = _targets(_fabricated(reacher=None))  # no MuJoCo: no peer figure, no verdict
    assert t["single_over_reacher"]["value"] is None and t["single_over_reacher"]["met"] is None


def test_the_table_prints_yes_no_and_n_a_as_the_verdicts_say():
    from agents.bench import _targets, format_table

    def lines(r):  # noqa: ANN001, ANN202
        r["targets"] = _targets(r)
        rows = [line for line in format_table(r).splitlines() if line.split()]
        return {line.split()[0]: line for line in rows if line.split()[0] in r["targets"]}

    rows = lines(_fabricated(reacher=None))
    assert " 1.25 " in rows["batched_over_floor"] and " yes " in rows["batched_over_floor"]
    assert " 1.20 " in rows["voltage_single_over_env"] and " NO " in rows["voltage_single_over_env"]
    assert rows["single_over_reacher"].split()[1:2] == ["n/a"] and " n/a " in rows["single_over_reacher"]
    assert "target at N = 256, measured at 256)" in rows["batched_over_floor"]
    rows = lines(_fabricated(num_envs=(1, 4), quick=True))
    assert " n/a " in rows["batched_over_floor"] and "measured at 4)" in rows["batched_over_floor"]
    assert "shortened" not in rows["batched_over_floor"]  # (not applicable for its size, not for --quick's job)
    assert "with --quick's shortened job" in rows["ppo_over_pendulum"]
    assert "episodes per chunk" in rows["robustness_over_single"]


def test_a_case_figure_is_the_median_of_its_samples_per_env_step():
    from agents.bench import _Case, _Workload

    calls = []

    def run(k):  # noqa: ANN001, ANN202
        calls.append(k)
        return 0.5 * k  # fabricated: 0.5 s per unit of 4 env-steps

    case = _Case("x", run, env_steps=4, units=10)
    case.sample()
    assert calls == [10] and case.samples == [pytest.approx(0.125)]  # 5 s / (10 units x 4 env-steps)
    case.samples = [1.0, 2.0, 10.0, 3.0, 0.5]
    assert case.median == 2.0  # (mean 3.3, min 0.5, max 10)
    w = _Workload("w", lambda: (2.0, 10))  # 10 units in 2 s
    w.sample()
    assert w.samples == [5.0]
    w.samples = [5.0, 1.0, 100.0]
    assert w.rate == 5.0


def test_the_fs_episode_figure_is_the_median_over_the_repeats(monkeypatch):
    """``run_bench`` with the episode, the workloads, the Pinocchio and predict cases replaced by scripted timings."""
    from agents import bench

    times = iter([9.0, 0.3, 0.1, 0.9])  # warm-up, then the three repeats: median 0.3 (min 0.1, mean 0.43)
    monkeypatch.setattr(bench, "_fs_episode", lambda: lambda: (next(times), 4000))
    fake = lambda name, env_steps=1: bench._Case(name, lambda k: 1e-6 * k, env_steps=env_steps)  # noqa: E731
    monkeypatch.setattr(bench, "_pinocchio_single_case", lambda: fake("pinocchio/single"))
    monkeypatch.setattr(bench, "_pinocchio_batched_case", lambda n, threads: fake(f"pinocchio/batched/{n}", n))
    monkeypatch.setattr(bench, "_controller_predict_case",
                        lambda name, n=None: fake(f"{name}/predict") if n is None else fake(f"{name}/predict/{n}", n))  # fmt: skip
    rates = {"robustness/batched": [(1.0, 30), (1.0, 10), (1.0, 20)], "robustness/single": [(1.0, 5)] * 3,
             "ppo/residual_fs": [(1.0, 400)] * 3, "ppo/pendulum": [(1.0, 1000)] * 3,
             "sac/residual_fs": [(1.0, 600)] * 3, "sac/pendulum": [(1.0, 1000)] * 3}  # fmt: skip

    def workloads(names):  # noqa: ANN001, ANN202
        return [bench._Workload(name, iter(rates[name]).__next__) for name in names]

    robustness = ["robustness/batched", "robustness/single"]
    monkeypatch.setattr(bench, "_robustness_workloads", lambda quick: workloads(robustness))
    monkeypatch.setattr(bench, "_rl_workloads", lambda quick: workloads(["ppo/residual_fs", "ppo/pendulum", "sac/residual_fs",
                                                                         "sac/pendulum"]))  # fmt: skip
    result = bench.run_bench(num_envs=(1,), repeats=3, block_seconds=1e-4, quick=True, log=lambda s: None,
                             workload_repeats=3)  # fmt: skip
    assert result["fs_episode"] == {"seconds": 0.3, "steps": 4000}
    assert result["robustness"]["batched_episodes_per_s"] == 20.0  # median of 30, 10, 20
    assert result["targets"]["robustness_over_single"]["value"] == pytest.approx(4.0)
    episode = result["targets"]["fs_episode_seconds"]
    assert episode["value"] == 0.3 and episode["met"] is True


def test_bench_refuses_to_replace_an_existing_json_or_plot_before_it_runs(tmp_path, monkeypatch):
    from agents import bench

    ran = []
    r = _fabricated()
    r["targets"] = bench._targets(r)
    monkeypatch.setattr(bench, "run_bench", lambda **kw: ran.append(kw) or r)  # (the mutant would time nothing)
    for option, name in (("--json", "res.json"), ("--plot", "res.png")):
        path = tmp_path / name
        path.write_text("mine")
        assert cli.main(["bench", "--quick", option, str(path)]) == 2, option
        assert path.read_text() == "mine" and ran == [], option
    assert cli.main(["bench", "--quick", "--plot", str(tmp_path / "res.png"), "--overwrite"]) == 0
    assert len(ran) == 1 and (tmp_path / "res.png").read_bytes()[:4] == b"\x89PNG"
