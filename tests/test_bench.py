"""``puma-impedance bench --quick`` runs in-process and reports every figure (no timing thresholds)."""

from __future__ import annotations

import json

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
