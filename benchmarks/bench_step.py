"""Single-env step rate of ``PumaImpedance-v0`` against Gymnasium's MuJoCo ``Reacher-v5``.

Both envs are stepped in the same process, interleaved in short blocks, each block
timed separately; the script prints the median steps/s of each and their ratio
(medians of interleaved blocks are robust to the machine's drifting load).

    python benchmarks/bench_step.py [--blocks 30] [--steps 2000] [--json out.json] [--overwrite]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import gymnasium as gym
import numpy as np

from controllers.experiments.options import check_writable_file, run_script, write_file


def _block(env: gym.Env, actions: np.ndarray) -> float:
    """Seconds per step over one block of steps (resets excluded from the timing)."""
    step = env.step
    elapsed = 0.0
    n = 0
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = step(a)
        n += 1
        if terminated or truncated:
            elapsed += time.perf_counter() - t0
            env.reset()
            t0 = time.perf_counter()
    elapsed += time.perf_counter() - t0
    return elapsed / n


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blocks", type=int, default=30, help="interleaved timing blocks per env")
    parser.add_argument("--steps", type=int, default=2000, help="steps per block")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    args = parser.parse_args(argv)
    check_writable_file(args.json, "--json", args.overwrite)  # (before the timing, not after it)

    rng = np.random.default_rng(0)
    puma = gym.make("PumaImpedance-v0")
    puma.reset(seed=0)
    puma_actions = rng.uniform(-20, 20, size=(args.steps, 6)).astype(np.float32)
    envs = {"PumaImpedance-v0": (puma, puma_actions)}
    try:
        reacher = gym.make("Reacher-v5")
        reacher.reset(seed=0)
        envs["Reacher-v5"] = (reacher, rng.uniform(-1, 1, size=(args.steps, 2)).astype(np.float32))
    except Exception as exc:  # mujoco not installed
        print(f"Reacher-v5 unavailable ({exc}); install the 'mujoco' extra for the peer measurement")

    for env, actions in envs.values():  # warm-up
        _block(env, actions[:200])
    times: dict[str, list[float]] = {name: [] for name in envs}
    for _ in range(args.blocks):
        for name, (env, actions) in envs.items():
            times[name].append(_block(env, actions))

    result = {"machine": f"{platform.processor() or platform.machine()}, {platform.python_version()}", "envs": {}}
    print(f"{'env':<20} {'median us/step':>15} {'steps/s':>10}")
    for name, ts in times.items():
        med = statistics.median(ts)
        result["envs"][name] = {"median_us_per_step": med * 1e6, "steps_per_s": 1.0 / med}
        print(f"{name:<20} {med * 1e6:>15.2f} {1.0 / med:>10.0f}")
    if "Reacher-v5" in times:
        ratio = statistics.median(times["Reacher-v5"]) / statistics.median(times["PumaImpedance-v0"])
        result["ratio_puma_over_reacher_throughput"] = ratio
        print(f"PumaImpedance-v0 / Reacher-v5 throughput ratio: {ratio:.2f} (>= 1 means at least as fast)")
    if args.json:
        write_file(args.json, json.dumps(result, indent=2) + "\n", "--json", overwrite=True)
    return result


if __name__ == "__main__":
    run_script(main)
