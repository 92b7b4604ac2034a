"""The result figures of README.md, docs/bench/README.md and docs/compare/README.md against
the committed outputs they come from.

Every figure is read from a committed JSON output (never from another markdown), formatted at
the precision the page prints it, and looked for, with the words around it, in the page's
paragraph or table row that carries it (found by its label text). A change of either the JSON
or the page alone fails here. Pure file reading: no simulation.
"""

from __future__ import annotations

import functools
import json
import math
import re
from pathlib import Path

import pytest

from agents.residual import DEFAULT_ACTION_REPEAT as ACTION_REPEAT  # the agent step the bench's PPO runs at

ROOT = Path(__file__).resolve().parents[1]
README = "README.md"
BENCH_README = "docs/bench/README.md"
COMPARE_README = "docs/compare/README.md"

# ----------------------------------------------------------------------------------- reading


@functools.lru_cache(maxsize=None)
def _json(rel: str):
    return json.loads((ROOT / rel).read_text(encoding="utf-8"))


@functools.lru_cache(maxsize=None)
def _units(rel: str) -> tuple[str, ...]:
    """The page cut into table rows (one unit per row) and paragraphs (lines joined by spaces)."""
    text = (ROOT / rel).read_text(encoding="utf-8")
    units: list[str] = []
    for block in re.split(r"\n[ \t]*\n", text):
        lines = [line.strip() for line in block.splitlines() if line.strip()]
        if not lines:
            continue
        if all(line.startswith("|") for line in lines):
            units.extend(lines)
        else:
            units.append(" ".join(lines))
    return tuple(units)


def unit(rel: str, label: str) -> str:
    """The one paragraph or table row of the page that contains ``label``."""
    found = [u for u in _units(rel) if label in u]
    assert len(found) == 1, f"{rel}: {len(found)} paragraphs/rows contain {label!r}"
    return found[0]


def assert_printed(rel: str, label: str, expected: str) -> None:
    """``expected`` (figures from the JSON in the page's words) occurs in the labelled unit, not
    as part of a longer number."""
    text = unit(rel, label)
    pattern = r"(?<![\d.,])" + re.escape(expected) + r"(?!\.?\d)"
    assert re.search(pattern, text), f"{rel}: {expected!r} not in the unit labelled {label!r}:\n{text}"


# -------------------------------------------------------------------------------- formatting


def f(x: float, nd: int) -> str:
    return f"{x:.{nd}f}"


def neg(x: float, nd: int) -> str:
    """A negative figure as the pages print it (Unicode minus)."""
    return ("−" if x < 0 else "") + f(abs(x), nd)


def rng(lo: float, hi: float, nd: int, sep: str = "–") -> str:
    return f"{f(lo, nd)}{sep}{f(hi, nd)}"


def sig(x: float, n: int = 3) -> str:
    """n significant figures, trailing zeros kept, thousands with commas (the bench tables)."""
    exponent = math.floor(math.log10(abs(x)))
    decimals = n - 1 - exponent
    if decimals > 0:
        return f"{x:.{decimals}f}"
    return f"{int(round(x, decimals)):,}"


def ceil_to(x: float, nd: int) -> str:
    """The tightest upper bound at ``nd`` decimals ("within 0.4 %")."""
    scale = 10**nd
    return f(math.ceil(x * scale - 1e-9) / scale, nd)


def target_text(target: str) -> str:
    return target.replace("<=", "≤").replace(">=", "≥")


# ------------------------------------------------------------------------------ the outputs


def metrics():
    return _json("docs/reproduction/metrics.json")


def run(name: str):
    return metrics()["runs"][name]


def robustness(rel: str = "docs/robustness/robustness.json"):
    return _json(rel)


def rob(controller: str, noise: str = "off", rel: str = "docs/robustness/robustness.json"):
    return robustness(rel)["summary"][f"{controller}|noise {noise}"]


def sweep_onset(parameter: str, controller: str):
    rel = f"docs/robustness/sweeps/{parameter}/robustness.json"
    return rob(controller, rel=rel)["failure_onset"][parameter]


def contact_case(stiffness: float, damping: float):
    for case in _json("docs/accuracy/contact.json")["cases"]:
        if case["wall_stiffness"] == stiffness and case["wall_damping"] == damping:
            return case
    raise KeyError((stiffness, damping))


def contact_mm(stiffness: float, damping: float, which: str = "default") -> float:
    return contact_case(stiffness, damping)[which]["path_error_m"] * 1e3


def bench():
    return _json("docs/bench/bench.json")


def tgt(key: str) -> dict:
    return bench()["targets"][key]


def compiled():
    return _json("docs/bench/compiled_kinematics.json")


def video():
    return _json("docs/bench/video.json")


def results():
    return _json("docs/compare/results.json")


def cmean(policy: str, condition: str, metric: str) -> float:
    return results()["summary"][policy][condition]["summary"][metric]["mean"]


def cdiff(policy: str, condition: str, metric: str = "rms_error_target") -> dict:
    return results()["summary"][policy][condition]["difference_to_base"][metric]


def verdict(key: str) -> dict:
    return results()["verdicts"][key]["evidence"]


def roughness(policy: str) -> dict:
    return verdict("rl_beats_strongest_classical")["roughness_to_base"][policy]


def run_metrics(name: str) -> dict:
    return _json(f"docs/compare/runs/{name}/metrics.json")


def worst_motor_steps(name: str, condition: str = "nominal") -> int:
    episode = run_metrics(name)[condition][0]
    return round(max(episode["saturation_percent"]) * episode["steps"] / 100)


def study_minutes() -> float:
    return _json("docs/compare/timings/timings.json")["duration_seconds"] / 60


FS_FF_RESIDUALS = [f"residual:fs_ff:{a}:{t}" for a in ("sac", "td3", "ppo") for t in ("nominal", "randomized")]
FS_RESIDUALS = [f"residual:fs:{a}:{t}" for a in ("sac", "td3", "ppo") for t in ("nominal", "randomized")]
SMOOTH_SAC_PPO = ["residual:voltage:sac:nominal:smooth", "residual:voltage:ppo:nominal:smooth"]
PURE_OFF_POLICY_RUNS = [f"{a}_none_{t}_s{s}" for a in ("sac", "td3") for t in ("nominal", "randomized") for s in (0, 1, 2)]
PURE_PPO_RUNS = [f"ppo_none_{t}_s{s}" for t in ("nominal", "randomized") for s in (0, 1, 2)]


def _span(values, nd: int, sep: str = "–") -> str:
    values = list(values)
    return rng(min(values), max(values), nd, sep)


# ---------------------------------------------------------------------------------- the cases
# (section, page, label of the paragraph/row, expected text built from the JSON)

CASES: list[tuple[str, str, str, object]] = [
    # --- Using the env: accuracy limits (docs/accuracy/contact.json, verification.json)
    ("env", README, "**Accuracy limits.**", lambda: f"against a {_json('docs/accuracy/contact.json')['reference_substeps']}-sub-step reference (FS controller, first {_json('docs/accuracy/contact.json')['steps'] // 1000} s"),
    ("env", README, "**Accuracy limits.**", lambda: f"within {f(contact_mm(5e3, 0), 4)} mm at 5 kN/m, {f(contact_mm(1e6, 0), 3)} mm at 1e6 N/m and {f(contact_mm(1e8, 0), 2)} mm at 1e8 N/m"),
    ("env", README, "**Accuracy limits.**", lambda: f"(with 300 N s/m of wall damping: {f(contact_mm(5e3, 300), 4)}, {f(contact_mm(1e6, 300), 3)} and {f(contact_mm(1e8, 300), 1)} mm;"),
    ("env", README, "**Accuracy limits.**", lambda: f"with 3,000 N s/m: {f(contact_mm(5e3, 3000), 2)}, {f(contact_mm(1e6, 3000), 3)} and {f(contact_mm(1e8, 3000), 1)} mm)"),
    ("env", README, "**Accuracy limits.**", lambda: "the mean wall force within {} % undamped and {} % damped".format(
        ceil_to(max(abs(c["default"]["mean_force_error"]) for c in _json("docs/accuracy/contact.json")["cases"] if c["wall_damping"] == 0) * 100, 2),
        ceil_to(max(abs(c["default"]["mean_force_error"]) for c in _json("docs/accuracy/contact.json")["cases"] if c["wall_damping"] > 0) * 100, 1))),
    ("env", README, "**Accuracy limits.**", lambda: f"settled to {f(contact_mm(1e6, 0, 'reference_check'), 4)} mm at 1e6 N/m, {f(contact_mm(1e8, 0, 'reference_check'), 2)} mm at 1e8 N/m and {f(contact_mm(5e3, 3000, 'reference_check'), 2)} mm at 5 kN/m with 3,000 N s/m"),
    ("env", README, "**Accuracy limits.**", lambda: f"({_json('docs/accuracy/contact.json')['check_substeps']} against {_json('docs/accuracy/contact.json')['reference_substeps']} sub-steps), but only to {f(contact_mm(1e8, 3000, 'reference_check'), 1)} mm at 1e8 N/m with 3,000 N s/m"),
    ("env", README, "**Accuracy limits.**", lambda: f"the {f(contact_mm(1e8, 3000), 1)} mm says no more than that"),
    # --- Using the env: rendering and video (docs/bench/video.json)
    ("env", README, "A 4 s episode records in", lambda: f"A {video()['simulated_s']:.0f} s episode records in {f(video()['elapsed_s'], 1)} s ({f(video()['ratio_to_real_time'], 1)} × real time) into a video of {f(video()['video_duration_s'], 3)} s"),
    ("env", README, "`metadata[\"render_fps\"]`", lambda: f"(default {video()['render_every']}: {1000 // video()['render_every']} drawings per simulated second"),
    ("env", README, "`metadata[\"render_fps\"]`", lambda: f"({video()['render_fps']:,} at 1 ms)"),
    # --- The paper's claims (docs/reproduction/metrics.json)
    ("claims", README, "| (a) the earlier voltage law", lambda: f"rail-to-rail chattering up to {max(run('voltage')['dominant_frequency']):.0f} Hz, motors saturated up to {max(run('voltage')['saturation_percent']):.0f} % of the time, {max(run('voltage')['peak_current']):.0f} A currents (FS: {max(run('fs')['peak_current']):.0f} A)"),
    ("claims", README, "| (a) the earlier voltage law", lambda: f"| **{metrics()['verdicts'][0]['verdict']}** |"),
    ("claims", README, "| (b) the FS controller tracks", lambda: f"RMS \\|x − xr\\| {f(run('fs')['rms_error_reference'] * 1e3, 2)} mm, {f(run('fs')['mean_voltage_step'], 3)} V per period, no saturation, peak force {f(run('fs')['peak_force'], 1)} N"),
    ("claims", README, "| (b) the FS controller tracks", lambda: f"| **{metrics()['verdicts'][1]['verdict']}** |"),
    ("claims", README, "| (c) without its corrective term", lambda: "+{:.0f} % ({} → {} mm)".format(
        (run("fs_no_corrective")["rms_error_reference"] / run("fs")["rms_error_reference"] - 1) * 100,
        f(run("fs")["rms_error_reference"] * 1e3, 2), f(run("fs_no_corrective")["rms_error_reference"] * 1e3, 2))),
    ("claims", README, "| (c) without its corrective term", lambda: f"| **{metrics()['verdicts'][2]['verdict']}** |"),
    ("claims", README, "| beyond the paper: FS with the target's velocity", lambda: f"RMS \\|x − x_t\\| {f(run('fs_ff')['rms_error_target'] * 1e3, 2)} mm instead of {f(run('fs')['rms_error_target'] * 1e3, 2)} mm, as smooth ({f(run('fs_ff')['mean_voltage_step'], 3)} V per period)"),
    ("claims", README, "| beyond the paper: FS with the target's velocity", lambda: f"| **{metrics()['verdicts'][3]['verdict']}** |"),
    # --- Robustness (docs/robustness/robustness.json and sweeps/wall_stiffness/)
    ("robustness", README, "**Robustness** (`puma-impedance robustness`", lambda: f"{robustness()['episodes']:,} randomized plants per controller"),
    ("robustness", README, "**Robustness** (`puma-impedance robustness`", lambda: f"the FS controller's mean error barely moves ({f(rob('fs')['metrics']['tracking_error']['mean'] * 1e3, 2)} mm; 95 % of the plants under {f(rob('fs')['metrics']['tracking_error']['p95'] * 1e3, 2)} mm)"),
    ("robustness", README, "**Robustness** (`puma-impedance robustness`", lambda: f"stiffer than {f(sweep_onset('wall_stiffness', 'fs')['failed_min'] / 1e3, 1)} kN/m fails (peak force above {robustness()['force_bound']:.0f} N, or a motor saturated more than {robustness()['saturation_limit_percent']:.0f} % of the"),
    ("robustness", README, "**Robustness** (`puma-impedance robustness`", lambda: f"FS with feedforward holds to {f(sweep_onset('wall_stiffness', 'fs_ff')['passed_max'] / 1e3, 1)} kN/m and never exceeds {robustness()['force_bound']:.0f} N or {robustness()['error_bound'] * 1e3:.0f} mm"),
    ("robustness", README, "**Robustness** (`puma-impedance robustness`", lambda: f"{f(rob('voltage')['failures']['saturating']['p'] * 100, 1)} % of the plants saturate a motor more than 5 % of the time and {f(rob('voltage')['failures']['error_above']['p'] * 100, 1)} % track worse than 5 mm"),
    # --- Residual RL (docs/compare/results.json, runs/, timings/)
    ("rl", README, "The committed study ([`docs/compare/README.md`]", lambda: f"--overwrite`, {f(study_minutes(), 1)} min on 2 cores"),
    ("rl", README, "The committed study ([`docs/compare/README.md`]", lambda: f"{len(results()['config']['seeds'])} seeds, trained nominal and randomized"),
    ("rl", README, "| question | answer (RMS", lambda: f"mean over {len(results()['config']['seeds'])} seeds"),
    ("rl", README, "| does RL beat the strongest classical base", lambda: f"reach {_span((cmean(p, 'nominal', 'rms_error_target') * 1e3 for p in FS_FF_RESIDUALS), 2)} mm against its {f(cmean('base:fs_ff', 'nominal', 'rms_error_target') * 1e3, 2)} mm nominal"),
    ("rl", README, "| does RL beat the strongest classical base", lambda: "only SAC and PPO trained on randomized plants ({} ×)".format(
        _span((r for p in verdict("rl_beats_strongest_classical")["goal_met_by"] for r in roughness(p).values()), 1))),
    ("rl", README, "| does RL beat the strongest classical base", lambda: "trained nominal they roughen the stiff wall's voltages {}–{} ×, TD3 {} ×".format(
        f(roughness("residual:fs_ff:sac:nominal")["stiff_wall"], 1), f(roughness("residual:fs_ff:ppo:nominal")["stiff_wall"], 1),
        _span(roughness("residual:fs_ff:td3:nominal").values(), 1))),
    ("rl", README, "| do a smoothness term and a 500 Hz agent", lambda: "on the nominal plant SAC and PPO reach {:.0f} Hz".format(
        max(cmean(p, "nominal", "dominant_frequency_max") for p in SMOOTH_SAC_PPO))),
    ("rl", README, "| do a smoothness term and a 500 Hz agent", lambda: "(SAC {} % of the steps, {} on its worst motor; PPO {} %)".format(
        f(cmean(SMOOTH_SAC_PPO[0], "nominal", "saturation_percent_mean"), 2),
        _span((worst_motor_steps(f"sac_voltage_nominal_smooth_s{s}") for s in (0, 1, 2)), 0),
        f(cmean(SMOOTH_SAC_PPO[1], "nominal", "saturation_percent_mean"), 2))),
    ("rl", README, "| do a smoothness term and a 500 Hz agent", lambda: "the chattering returns ({} Hz)".format(
        _span((cmean(p, c, "dominant_frequency_max") for p in SMOOTH_SAC_PPO for c in ("randomized", "stiff_wall")), 0))),
    ("rl", README, "| does domain randomization buy held-out robustness?", lambda: "lower held-out error in {} of {} (configuration, condition) pairs, all beyond the ranges".format(
        sum(e["better"] for cfg in verdict("randomization_buys_robustness").values() for e in cfg.values()),
        sum(1 for cfg in verdict("randomization_buys_robustness").values() for _ in cfg.values()))),
    ("rl", README, "| what does pure RL need?", lambda: "more steps for PPO ({} mm at {:,} steps, still rising)".format(
        f(verdict("what_pure_rl_needs")["pure:none:ppo:randomized"]["rms_error_target_mm"], 1), verdict("what_pure_rl_needs")["pure:none:ppo:randomized"]["budget"])),
    ("rl", README, "| what does pure RL need?", lambda: "SAC and TD3 do not find the task ({} m; single runs {} m)".format(
        _span((cmean(f"pure:none:{a}:{t}", "nominal", "rms_error_target") for a in ("sac", "td3") for t in ("nominal", "randomized")), 2),
        _span((run_metrics(n)["nominal"][0]["rms_error_target"] for n in PURE_OFF_POLICY_RUNS), 2))),
    # --- Benchmarks (docs/bench/bench.json)
    ("bench", README, "| single env vs MuJoCo `Reacher-v5`", lambda: f"| {f(tgt('single_over_reacher')['value'], 2)} × its throughput ({f(bench()['single_env']['us_per_env_step'], 1)} µs per step) | {target_text(tgt('single_over_reacher')['target'])} × |"),
    ("bench", README, "| batched env, N = 256 |", lambda: f"| {f(bench()['batched']['256']['us_per_env_step'], 2)} µs per env-step: {f(tgt('batched_over_sync')['value'], 1)} × `SyncVectorEnv`, {f(tgt('batched_over_floor')['value'], 2)} × its two `abaInParallel` calls |"),
    ("bench", README, "| batched env, N = 256 |", lambda: f"| {target_text(tgt('batched_over_sync')['target'])} ×; {target_text(tgt('batched_over_floor')['target'])} × (**not met**"),
    ("bench", README, "| FS `predict` / the env step it drives", lambda: f"| {f(tgt('fs_single_over_env')['value'], 2)} (one env); {f(tgt('fs_batched_over_env')['value'], 2)} (N = {tgt('fs_batched_over_env')['n']}, per env) | {target_text(tgt('fs_single_over_env')['target'])}; {target_text(tgt('fs_batched_over_env')['target'])} |"),
    ("bench", README, "| robustness: a batched chunk of", lambda: f"a batched chunk of {tgt('robustness_over_single')['n']} episodes / looping single-env episodes | {f(tgt('robustness_over_single')['value'], 2)} × the episodes per second | {target_text(tgt('robustness_over_single')['target'])} × |"),
    ("bench", README, "| residual training over FS (8 envs)", lambda: f"| SAC {f(tgt('sac_over_pendulum')['value'], 2)} ×; PPO {f(tgt('ppo_over_pendulum')['value'], 2)} × | {target_text(tgt('ppo_over_pendulum')['target'])} × (PPO **not met**"),
    ("bench", README, "| single env step / its raw Pinocchio calls", lambda: f"| {f(tgt('single_over_pinocchio')['value'], 2)} × | {target_text(tgt('single_over_pinocchio')['target'])} × (**not met**"),
    # --- docs/bench/README.md: the committed run, the targets
    ("bench_readme", BENCH_README, "The committed run:", lambda: "the project's {}-core {} build machine, Python {}, NumPy {}, Pinocchio {}, MuJoCo {}".format(
        bench()["machine"]["cpus"], bench()["machine"]["processor"], bench()["machine"]["python"], bench()["machine"]["numpy"], bench()["machine"]["pinocchio"], bench()["machine"]["mujoco"])),
    ("bench_readme", BENCH_README, "The committed run:", lambda: f"the median over {bench()['settings']['repeats']} repeats of {bench()['settings']['block_seconds']} s blocks"),
    ("bench_readme", BENCH_README, "The committed run:", lambda: f"are timed {bench()['workload_repeats']} times each"),
    ("bench_readme", BENCH_README, "| 4 s FS episode (env + controller)", lambda: f"| N = 1 | {f(tgt('fs_episode_seconds')['value'], 2)} s | ≤ 0.5 s | yes |"),
    ("bench_readme", BENCH_README, "| FS without corrective term, the same two", lambda: f"| {f(tgt('fs_no_corrective_single_over_env')['value'], 2)}; {f(tgt('fs_no_corrective_batched_over_env')['value'], 2)} | {target_text(tgt('fs_no_corrective_single_over_env')['target'])}; {target_text(tgt('fs_no_corrective_batched_over_env')['target'])} | yes |"),
    ("bench_readme", BENCH_README, "| voltage law, the same two", lambda: f"| {f(tgt('voltage_single_over_env')['value'], 2)}; {f(tgt('voltage_batched_over_env')['value'], 2)} | {target_text(tgt('voltage_single_over_env')['target'])}; {target_text(tgt('voltage_batched_over_env')['target'])} | yes |"),
    # --- docs/bench/README.md: the cases
    ("bench_readme", BENCH_README, "| `PumaImpedance-v0`, single env", lambda: f"| {sig(bench()['single_env']['us_per_env_step'])} | {sig(bench()['single_env']['env_steps_per_s'])} |"),
    ("bench_readme", BENCH_README, "| batched, N = 1 / 16 / 64 / 256 |", lambda: "| {} | {} |".format(
        " / ".join(sig(bench()["batched"][n]["us_per_env_step"]) for n in ("1", "16", "64", "256")),
        " / ".join(sig(bench()["batched"][n]["env_steps_per_s"]) for n in ("1", "16", "64", "256")))),
    ("bench_readme", BENCH_README, "| `SyncVectorEnv` of single envs", lambda: "| {} | {} |".format(
        " / ".join(sig(bench()["sync"][n]["us_per_env_step"]) for n in ("1", "16", "64", "256")),
        " / ".join(sig(bench()["sync"][n]["env_steps_per_s"]) for n in ("1", "16", "64", "256")))),
    ("bench_readme", BENCH_README, "randomized plants (one model per env)", lambda: f"| {sig(bench()['batched_randomized']['256']['us_per_env_step'])} | {sig(bench()['batched_randomized']['256']['env_steps_per_s'])} |"),
    ("bench_readme", BENCH_README, "| Gymnasium MuJoCo `Reacher-v5` / `Pusher-v5`", lambda: "| {} / {} | {} / {} |".format(
        sig(bench()["peers"]["Reacher-v5"]["us_per_env_step"]), sig(bench()["peers"]["Pusher-v5"]["us_per_env_step"]),
        sig(bench()["peers"]["Reacher-v5"]["env_steps_per_s"]), sig(bench()["peers"]["Pusher-v5"]["env_steps_per_s"]))),
    ("bench_readme", BENCH_README, "| the Pinocchio calls of one single-env step", lambda: f"| {sig(bench()['pinocchio']['single_step_us'])} |"),
    ("bench_readme", BENCH_README, "| 2 × `abaInParallel`, N = 256", lambda: f"| {sig(bench()['pinocchio']['batched_aba_us_per_env_step'])} |"),
    ("bench_readme", BENCH_README, "| FS | ", lambda: f"| FS | {sig(bench()['controllers']['fs']['single_us_per_predict'])} | {sig(bench()['controllers']['fs']['batched_us_per_env'])} |"),
    ("bench_readme", BENCH_README, "| FS without corrective term | ", lambda: f"| {sig(bench()['controllers']['fs_no_corrective']['single_us_per_predict'])} | {sig(bench()['controllers']['fs_no_corrective']['batched_us_per_env'])} |"),
    ("bench_readme", BENCH_README, "| voltage law (9) | ", lambda: f"| {sig(bench()['controllers']['voltage']['single_us_per_predict'])} | {sig(bench()['controllers']['voltage']['batched_us_per_env'])} |"),
    ("bench_readme", BENCH_README, "| robustness episodes (FS, randomized plants", lambda: f"one batched chunk of {bench()['robustness']['chunk']} / single-env episodes | {sig(bench()['robustness']['batched_episodes_per_s'])} / {sig(bench()['robustness']['single_episodes_per_s'])} episodes |"),
    ("bench_readme", BENCH_README, "| PPO (n_steps 2,000", lambda: f"| {sig(bench()['rl']['ppo']['residual_fs_agent_steps_per_s'])} / {sig(bench()['rl']['ppo']['pendulum_agent_steps_per_s'], 4)} agent steps |"),
    ("bench_readme", BENCH_README, "| SAC (batch 256", lambda: f"| {sig(bench()['rl']['sac']['residual_fs_agent_steps_per_s'])} / {sig(bench()['rl']['sac']['pendulum_agent_steps_per_s'], 4)} agent steps |"),
    # --- docs/bench/README.md: video, targets not met, compiled kinematics
    ("bench_readme", BENCH_README, "**Video** (`video.json`)", lambda: f"({video()['steps']:,} steps, a drawing every {video()['render_every']}) in {f(video()['elapsed_s'], 1)} s, {f(video()['ratio_to_real_time'], 1)} × real time, and the video lasts {f(video()['video_duration_s'], 3)} s"),
    ("bench_readme", BENCH_README, "**Batched env at", lambda: f"**Batched env at {f(tgt('batched_over_floor')['value'], 2)} × its floor (target 1.4 ×).**"),
    ("bench_readme", BENCH_README, "**Batched env at", lambda: "cost {} µs per env-step and the whole step {} µs: the other {} µs per env-step".format(
        f(bench()["pinocchio"]["batched_aba_us_per_env_step"], 2), f(bench()["batched"]["256"]["us_per_env_step"], 2),
        f(bench()["batched"]["256"]["us_per_env_step"] - bench()["pinocchio"]["batched_aba_us_per_env_step"], 2))),
    ("bench_readme", BENCH_README, "**Batched env at", lambda: "1.4 × means {} µs per env-step, the non-ABA part cut from {} to {} µs".format(
        f(1.4 * bench()["pinocchio"]["batched_aba_us_per_env_step"], 2),
        f(bench()["batched"]["256"]["us_per_env_step"] - bench()["pinocchio"]["batched_aba_us_per_env_step"], 2),
        f(0.4 * bench()["pinocchio"]["batched_aba_us_per_env_step"], 2))),
    ("bench_readme", BENCH_README, "**Compiled code, measured**", lambda: f"Numba {compiled()['machine']['numba']} installs"),
    ("bench_readme", BENCH_README, "**Compiled code, measured**", lambda: "to {:.1e}: BLAS's".format(max(s["largest_difference"] for s in compiled()["sizes"].values()))),
    ("bench_readme", BENCH_README, "**Compiled code, measured**", lambda: "the kinematics costs {} µs per call in NumPy and {} µs in Numba (its trigonometry is most of either), the twist and pose {} against {} µs".format(
        *(sig(compiled()["sizes"]["256"]["us_per_call"][k]) for k in ("forward/numpy", "forward/numba", "pose_and_rate/numpy", "pose_and_rate/numba")))),
    ("bench_readme", BENCH_README, "**Compiled code, measured**", lambda: "both compiled save {} µs per env-step: the step goes from {} × to {} × its floor".format(
        f(compiled()["sizes"]["256"]["saving_us_per_env_step"], 2), f(compiled()["sizes"]["256"]["step_over_floor"], 2), f(compiled()["sizes"]["256"]["compiled_step_over_floor"], 2))),
    ("bench_readme", BENCH_README, "**Single env at", lambda: f"**Single env at {f(tgt('single_over_pinocchio')['value'], 1)} × its raw Pinocchio calls (target 3 ×).**"),
    ("bench_readme", BENCH_README, "**Single env at", lambda: f"more than the {sig(bench()['pinocchio']['single_step_us'])} µs of Pinocchio"),
    ("bench_readme", BENCH_README, "**Single env at", lambda: f"`Reacher-v5` ({f(tgt('single_over_reacher')['value'], 2)} ×)"),
    ("bench_readme", BENCH_README, "**PPO at", lambda: f"**PPO at {f(tgt('ppo_over_pendulum')['value'], 2)} × the Pendulum figure (target 0.5 ×).**"),
    ("bench_readme", BENCH_README, "**PPO at", lambda: "0.5 × is {:,} agent steps/s. The learner on Pendulum takes 1/{:,} s per agent step".format(
        round(0.5 * bench()["rl"]["ppo"]["pendulum_agent_steps_per_s"]), round(bench()["rl"]["ppo"]["pendulum_agent_steps_per_s"]))),
    ("bench_readme", BENCH_README, "**PPO at", lambda: "= {:.0f} µs per agent step".format(
        (2 / bench()["rl"]["ppo"]["pendulum_agent_steps_per_s"] - 1 / bench()["rl"]["ppo"]["pendulum_agent_steps_per_s"]) * 1e6)),
    ("bench_readme", BENCH_README, "**PPO at", lambda: "i.e. {:.0f} µs per env step".format(
        (1 / bench()["rl"]["ppo"]["pendulum_agent_steps_per_s"]) * 1e6 / ACTION_REPEAT)),
    ("bench_readme", BENCH_README, "**PPO at", lambda: f"costs {sig(bench()['batched']['16']['us_per_env_step'])} µs per env-step at N = 16"),
    ("bench_readme", BENCH_README, "**PPO at", lambda: f"({sig(bench()['batched']['1']['us_per_env_step'])} µs per call at N = 1)"),
    ("bench_readme", BENCH_README, "**PPO at", lambda: "at N = 8 the batched step costs {} µs per env-step and the two Numba kernels above save {} µs of it (`compiled_kinematics.json`), leaving the env alone at {} µs".format(
        f(compiled()["sizes"]["8"]["env_step_us_per_env_step"], 1), f(compiled()["sizes"]["8"]["saving_us_per_env_step"], 1),
        f(compiled()["sizes"]["8"]["env_step_us_per_env_step"] - compiled()["sizes"]["8"]["saving_us_per_env_step"], 1))),
    ("bench_readme", BENCH_README, "**PPO at", lambda: f"meets its target ({f(tgt('sac_over_pendulum')['value'], 2)} ×)"),
    # --- docs/compare/README.md
    ("compare_readme", COMPARE_README, "puma-impedance compare --out docs/compare --overwrite", lambda: f"the default grid: {len(results()['jobs'])} Ray jobs, {f(study_minutes(), 1)} min on 2 cores"),
    ("compare_readme", COMPARE_README, "The run's wall clock is in", lambda: f"({f(study_minutes(), 1)} min for the {len(results()['jobs'])} jobs on this 2-core machine)"),
    ("compare_readme", COMPARE_README, "* **Algorithms** SAC, TD3, PPO", lambda: "**seeds** {}: {} runs, plus {} runs of the *smooth* variant".format(
        ", ".join(str(s) for s in results()["config"]["seeds"]),
        sum(j["policy"].startswith(("residual:", "pure:")) and not j["policy"].endswith(":smooth") for j in results()["jobs"]),
        sum(j["policy"].endswith(":smooth") for j in results()["jobs"]))),
    ("compare_readme", COMPARE_README, "* **Algorithms** SAC, TD3, PPO", lambda: "SAC {:,}, TD3 {:,}, PPO {:,}".format(*(results()["config"]["timesteps"][a] for a in ("sac", "td3", "ppo")))),
    ("compare_readme", COMPARE_README, "* **Algorithms** SAC, TD3, PPO", lambda: "TD3 on FS and FS with feedforward at {:,}–{:,}, on the voltage law at {:,} (randomized); SAC on FS with feedforward at {:,} (randomized), on the voltage law at {:,} (randomized); PPO on FS with feedforward at {:,} (nominal)".format(
        min(results()["learning_curves"][f"residual:{b}:td3:{t}"]["plateau"] for b in ("fs", "fs_ff") for t in ("nominal", "randomized")),
        max(results()["learning_curves"][f"residual:{b}:td3:{t}"]["plateau"] for b in ("fs", "fs_ff") for t in ("nominal", "randomized")),
        results()["learning_curves"]["residual:voltage:td3:randomized"]["plateau"],
        results()["learning_curves"]["residual:fs_ff:sac:randomized"]["plateau"],
        results()["learning_curves"]["residual:voltage:sac:randomized"]["plateau"],
        results()["learning_curves"]["residual:fs_ff:ppo:nominal"]["plateau"])),
    ("compare_readme", COMPARE_README, "* **Statistics**:", lambda: "(with n = {}, t = {}: wide)".format(
        results()["summary"]["residual:fs_ff:sac:nominal"]["nominal"]["summary"]["peak_force"]["n"],
        f(results()["summary"]["residual:fs_ff:sac:nominal"]["nominal"]["summary"]["peak_force"]["ci95"] * math.sqrt(3)
          / results()["summary"]["residual:fs_ff:sac:nominal"]["nominal"]["summary"]["peak_force"]["std"], 2))),
    ("compare_readme", COMPARE_README, "**RL beats the strongest classical base", lambda: "to {} mm RMS ||x − x_t|| (nominal), {} (stiff wall), {} (soft wall) and {} mm (beyond the ranges)".format(
        *(f(cmean("base:fs_ff", c, "rms_error_target") * 1e3, 2) for c in ("nominal", "stiff_wall", "soft_wall", "beyond_ranges")))),
    ("compare_readme", COMPARE_README, "**RL beats the strongest classical base", lambda: "PPO and TD3 trained nominal reach {} and {} mm nominal ({} ± {} and {} ± {} mm against the base), SAC {} mm".format(
        f(cmean("residual:fs_ff:ppo:nominal", "nominal", "rms_error_target") * 1e3, 2), f(cmean("residual:fs_ff:td3:nominal", "nominal", "rms_error_target") * 1e3, 2),
        neg(cdiff("residual:fs_ff:ppo:nominal", "nominal")["mean"] * 1e3, 2), f(cdiff("residual:fs_ff:ppo:nominal", "nominal")["ci95"] * 1e3, 2),
        neg(cdiff("residual:fs_ff:td3:nominal", "nominal")["mean"] * 1e3, 2), f(cdiff("residual:fs_ff:td3:nominal", "nominal")["ci95"] * 1e3, 2),
        f(cmean("residual:fs_ff:sac:nominal", "nominal", "rms_error_target") * 1e3, 2))),
    ("compare_readme", COMPARE_README, "**RL beats the strongest classical base", lambda: "mean |Δu| {}x the base's on every condition".format(
        _span((r for p in verdict("rl_beats_strongest_classical")["goal_met_by"] for r in roughness(p).values()), 1))),
    ("compare_readme", COMPARE_README, "**RL beats the strongest classical base", lambda: "({}x and {}x the base's {} V per step)".format(
        f(roughness("residual:fs_ff:sac:nominal")["nominal"], 2), f(roughness("residual:fs_ff:ppo:nominal")["nominal"], 2), f(cmean("base:fs_ff", "nominal", "mean_voltage_step"), 3))),
    ("compare_readme", COMPARE_README, "**RL beats the strongest classical base", lambda: "roughen the voltages to {}x (SAC) and {}x (PPO) the base's {} V".format(
        f(roughness("residual:fs_ff:sac:nominal")["stiff_wall"], 1), f(roughness("residual:fs_ff:ppo:nominal")["stiff_wall"], 1), f(cmean("base:fs_ff", "stiff_wall", "mean_voltage_step"), 3))),
    ("compare_readme", COMPARE_README, "**RL beats the strongest classical base", lambda: "({}x nominal-trained, {}x randomized-trained)".format(
        _span(roughness("residual:fs_ff:td3:nominal").values(), 1), _span(roughness("residual:fs_ff:td3:randomized").values(), 1))),
    ("compare_readme", COMPARE_README, "**RL beats the strongest classical base", lambda: "{} % of the steps on the nominal plant (mean over motors) against its {} %, and {} saturated steps on the worst motor (over the {} runs".format(
        _span((cmean(p, "nominal", "saturation_percent_mean") for p in FS_FF_RESIDUALS), 2), f(cmean("base:fs_ff", "nominal", "saturation_percent_mean"), 2),
        _span((worst_motor_steps(f"{a}_fs_ff_{t}_s{s}") for a in ("sac", "td3", "ppo") for t in ("nominal", "randomized") for s in (0, 1, 2)), 0),
        3 * len(FS_FF_RESIDUALS))),
    ("compare_readme", COMPARE_README, "**RL beats the strongest classical base", lambda: "against the {:.0f} of its start-up transient".format(
        cmean("base:fs_ff", "nominal", "saturation_percent_max") * cmean("base:fs_ff", "nominal", "steps") / 100)),
    ("compare_readme", COMPARE_README, "**RL beats the strongest classical base", lambda: "the residuals bring {} mm to {} mm only ({} to {} mm)".format(
        f(cmean("base:fs_ff", "beyond_ranges", "rms_error_target") * 1e3, 2),
        _span((cmean(p, "beyond_ranges", "rms_error_target") * 1e3 for p in FS_FF_RESIDUALS), 2),
        neg(max(cdiff(p, "beyond_ranges")["mean"] for p in FS_FF_RESIDUALS) * 1e3, 2),
        neg(min(cdiff(p, "beyond_ranges")["mean"] for p in FS_FF_RESIDUALS) * 1e3, 2))),
    ("compare_readme", COMPARE_README, "**The plain FS base cannot be rescued", lambda: "end at {} mm nominal ({} to {} mm against FS's {})".format(
        _span((cmean(p, "nominal", "rms_error_target") * 1e3 for p in FS_RESIDUALS), 1),
        neg(max(cdiff(p, "nominal")["mean"] for p in FS_RESIDUALS) * 1e3, 1),
        neg(min(cdiff(p, "nominal")["mean"] for p in FS_RESIDUALS) * 1e3, 1),
        f(cmean("base:fs", "nominal", "rms_error_target") * 1e3, 2))),
    ("compare_readme", COMPARE_README, "**A smoothness term plus a faster agent", lambda: "voltage law chatters at {:.0f} Hz and saturates {:.0f} % of the time".format(
        cmean("base:voltage", "nominal", "dominant_frequency_max"), cmean("base:voltage", "nominal", "saturation_percent_mean"))),
    ("compare_readme", COMPARE_README, "**A smoothness term plus a faster agent", lambda: "keep {} Hz, raise |Δu| to {} V per step and saturate {} % of the time".format(
        _span((cmean(f"residual:voltage:{a}:nominal", "nominal", "dominant_frequency_max") for a in ("sac", "td3", "ppo")), 0),
        _span((cmean(f"residual:voltage:{a}:nominal", "nominal", "mean_voltage_step") for a in ("sac", "td3", "ppo")), 1),
        _span((cmean(f"residual:voltage:{a}:nominal", "nominal", "saturation_percent_mean") for a in ("sac", "td3", "ppo")), 0))),
    ("compare_readme", COMPARE_README, "**A smoothness term plus a faster agent", lambda: "bring the dominant frequency to {:.0f} Hz on the nominal plant (SAC: |Δu| {} V, {} mm; PPO: {} V, {} mm".format(
        max(cmean(p, "nominal", "dominant_frequency_max") for p in SMOOTH_SAC_PPO),
        f(cmean(SMOOTH_SAC_PPO[0], "nominal", "mean_voltage_step"), 2), f(cmean(SMOOTH_SAC_PPO[0], "nominal", "rms_error_target") * 1e3, 2),
        f(cmean(SMOOTH_SAC_PPO[1], "nominal", "mean_voltage_step"), 2), f(cmean(SMOOTH_SAC_PPO[1], "nominal", "rms_error_target") * 1e3, 2))),
    ("compare_readme", COMPARE_README, "**A smoothness term plus a faster agent", lambda: "SAC saturates {} % of the steps ({} steps on its worst motor per seed".format(
        f(cmean(SMOOTH_SAC_PPO[0], "nominal", "saturation_percent_mean"), 2), _span((worst_motor_steps(f"sac_voltage_nominal_smooth_s{s}") for s in (0, 1, 2)), 0))),
    ("compare_readme", COMPARE_README, "**A smoothness term plus a faster agent", lambda: f"PPO {f(cmean(SMOOTH_SAC_PPO[1], 'nominal', 'saturation_percent_mean'), 2)} %."),
    ("compare_readme", COMPARE_README, "**A smoothness term plus a faster agent", lambda: "does not remove the chattering ({:.0f} Hz, {:.0f} % saturation)".format(
        cmean("residual:voltage:td3:nominal:smooth", "nominal", "dominant_frequency_max"), cmean("residual:voltage:td3:nominal:smooth", "nominal", "saturation_percent_mean"))),
    ("compare_readme", COMPARE_README, "**A smoothness term plus a faster agent", lambda: "returns: {} Hz and {} % saturation on randomized plants, {} Hz on the stiff wall".format(
        _span((cmean(p, "randomized", "dominant_frequency_max") for p in SMOOTH_SAC_PPO), 0),
        _span((cmean(p, "randomized", "saturation_percent_mean") for p in SMOOTH_SAC_PPO), 0),
        _span((cmean(p, "stiff_wall", "dominant_frequency_max") for p in SMOOTH_SAC_PPO), 0))),
    ("compare_readme", COMPARE_README, "**Domain randomization buys little", lambda: "in {} of {} configurations on the stiff wall, {} of {} on the soft wall and {} of {} beyond the ranges".format(
        *(x for c in ("stiff_wall", "soft_wall", "beyond_ranges") for x in (
            sum(cfg[c]["better"] for cfg in verdict("randomization_buys_robustness").values()), len(verdict("randomization_buys_robustness")))))),
    ("compare_readme", COMPARE_README, "**Domain randomization buys little", lambda: "(TD3 on the voltage law {} mm, SAC on the voltage law {} mm, TD3 on FS with feedforward {} mm)".format(
        *(neg(verdict("randomization_buys_robustness")[p]["beyond_ranges"]["difference_rms_error_target_mm"], 2)
          for p in ("residual:voltage:td3:randomized", "residual:voltage:sac:randomized", "residual:fs_ff:td3:randomized")))),
    ("compare_readme", COMPARE_README, "**Domain randomization buys little", lambda: "walls differ by {} mm".format(
        _span((abs(verdict("randomization_buys_robustness")[p.replace(":nominal", ":randomized")][c]["difference_rms_error_target_mm"])
               for p in FS_FF_RESIDUALS if p.endswith(":nominal") for c in ("stiff_wall", "soft_wall")), 2))),
    ("compare_readme", COMPARE_README, "**Domain randomization buys little", lambda: "|Δu| there is {}x and {}x the base's trained randomized, {}x and {}x trained nominal".format(
        *(f(roughness(f"residual:fs_ff:{a}:{t}")["stiff_wall"], 1) for t in ("randomized", "nominal") for a in ("sac", "ppo")))),
    ("compare_readme", COMPARE_README, "**Pure RL needs more than this budget", lambda: "in {:,}–{:,} agent steps: {} m RMS error on the nominal plant".format(
        results()["config"]["timesteps"]["td3"], results()["config"]["timesteps"]["sac"],
        _span((run_metrics(n)["nominal"][0]["rms_error_target"] for n in PURE_OFF_POLICY_RUNS), 2))),
    ("compare_readme", COMPARE_README, "**Pure RL needs more than this budget", lambda: "{} of their {} runs never touch the wall, {} SAC runs end the episode by driving the tip through it".format(
        sum(run_metrics(n)["nominal"][0]["first_contact_time"] is None for n in PURE_OFF_POLICY_RUNS), len(PURE_OFF_POLICY_RUNS),
        sum(run_metrics(n)["nominal"][0]["termination_reason"].startswith("wall penetration") for n in PURE_OFF_POLICY_RUNS if n.startswith("sac")))),
    ("compare_readme", COMPARE_README, "**Pure RL needs more than this budget", lambda: "(mean force {} N) at {} mm RMS error ({} mm mean, randomized training; {} mm nominal)".format(
        _span((run_metrics(n)["nominal"][0]["mean_force"] for n in PURE_PPO_RUNS), 0),
        _span((run_metrics(n)["nominal"][0]["rms_error_target"] * 1e3 for n in PURE_PPO_RUNS), 0),
        f(cmean("pure:none:ppo:randomized", "nominal", "rms_error_target") * 1e3, 1), f(cmean("pure:none:ppo:nominal", "nominal", "rms_error_target") * 1e3, 1))),
    ("compare_readme", COMPARE_README, "**Pure RL needs more than this budget", lambda: f"still rising at {results()['config']['timesteps']['ppo']:,} agent steps"),
]

# Mismatches found on the committed files: (page, label, expected) -> reason. None so far.
MISMATCHES: dict[tuple[str, str, str], str] = {}


def _params():
    params = []
    counters: dict[str, int] = {}
    for section, page, label, expected in CASES:
        counters[section] = counters.get(section, 0) + 1
        case_id = f"{section}-{counters[section]}"
        params.append(pytest.param(page, label, expected, id=case_id))
    return params


@pytest.mark.parametrize(("page", "label", "expected"), _params())
def test_the_page_prints_the_committed_figure(page: str, label: str, expected) -> None:
    assert_printed(page, label, expected())


# ---------------------------------------------------------------- figures with a tie to check


def test_install_notes_name_the_python_versions_the_suite_passed_on() -> None:
    text = unit(README, "the test suite passes on")
    checks = _json("docs/python_versions.json")["checks"]
    versions = [c["python"] for c in checks]
    assert all(c["installed"] and c["tests_passed"] and c["failed"] == 0 and c["errors"] == 0 for c in checks)
    assert f"{', '.join(versions[:-1])} and {versions[-1]}" in text
    low, high = (".".join(versions[i].split(".")[:2]) for i in (0, -1))
    assert f"**Python** {low} to {high}" in text
    assert f"Python {low}–{high} virtual environment" in unit(README, "virtual environment, from a fresh clone")


def test_the_integrator_bound_holds_on_the_recorded_verification() -> None:
    assert_printed(README, "**Accuracy limits.**", "within 1e-5 m of a DOP853 solution at rtol 1e-10")
    assert _json("docs/accuracy/verification.json")["integration"]["tip_error_max_m_substeps_1"] < 1e-5


def test_claim_b_says_no_saturation_and_claim_a_rail_to_rail() -> None:
    assert max(run("fs")["saturation_percent"]) == 0.0
    assert max(run("voltage")["max_voltage"]) == metrics()["context"]["v_max"]


def test_robustness_edges_are_sharp_and_motors_come_next() -> None:
    fs = sweep_onset("wall_stiffness", "fs")
    ff = sweep_onset("wall_stiffness", "fs_ff")
    # "every plant stiffer than 17.3 kN/m fails": no passing plant beyond the first failing one
    assert fs["passed_max"] < fs["failed_min"]
    assert ff["passed_max"] < ff["failed_min"]
    # "strong motors (a high Km = Kb) come next": the second largest rank correlation of FS's error
    rho = {k: v["rho"] for k, v in rob("fs")["rank_correlation"].items()}
    assert sorted(rho, key=rho.get, reverse=True)[:2] == ["wall_stiffness", "motor_constant"]
    # "FS with feedforward ... never exceeds 150 N or 5 mm", with noise off and on
    for noise in ("off", "on"):
        failures = rob("fs_ff", noise)["failures"]
        assert failures["force_above"]["k"] == 0 and failures["error_above"]["k"] == 0


def test_rl_table_structure_claims() -> None:
    evidence = verdict("rl_beats_strongest_classical")
    # "beat it on every held-out condition" (every residual over FS with feedforward)
    for condition in results()["held_out_conditions"]:
        assert set(evidence["beat_fs_ff_per_condition"][condition]) == set(FS_FF_RESIDUALS)
    assert sorted(evidence["goal_met_by"]) == ["residual:fs_ff:ppo:randomized", "residual:fs_ff:sac:randomized"]
    assert len(results()["held_out_conditions"]) == 3 and "on three held-out ones" in unit(README, "The committed study ([`docs/compare/README.md`]")
    # "all beyond the ranges"
    better = [c for cfg in verdict("randomization_buys_robustness").values() for c, e in cfg.items() if e["better"]]
    assert better and set(better) == {"beyond_ranges"}
    # "still rising" / "still improving" for pure PPO
    for training in ("nominal", "randomized"):
        assert results()["learning_curves"][f"pure:none:ppo:{training}"]["status"] == "still improving"


def test_compare_readme_learning_curve_statuses() -> None:
    curves = results()["learning_curves"]
    flattened = {p for p, c in curves.items() if c["status"] == "flattened"}
    assert flattened == {
        "residual:fs:td3:nominal", "residual:fs:td3:randomized", "residual:fs_ff:td3:nominal", "residual:fs_ff:td3:randomized",
        "residual:voltage:td3:randomized", "residual:fs_ff:sac:randomized", "residual:voltage:sac:randomized", "residual:fs_ff:ppo:nominal",
    }
    no_gain = {p for p, c in curves.items() if c["status"] == "no gain"}
    assert no_gain == {"pure:none:sac:nominal", "pure:none:sac:randomized", "pure:none:td3:nominal", "pure:none:td3:randomized",
                       "residual:voltage:td3:nominal:smooth"}
    assert "except pure SAC, pure TD3 and the smooth TD3 variant, which show no gain" in unit(COMPARE_README, "* **Algorithms** SAC, TD3, PPO")


_BENCH_ROWS = {
    # key in bench.json targets -> (label of its docs/bench/README.md row, printed decimals)
    "single_over_reacher": ("| single env throughput / Gymnasium MuJoCo", 2),
    "batched_over_sync": ("| batched env throughput / `SyncVectorEnv`'s", 1),
    "batched_over_floor": ("| batched env step / its two `abaInParallel` calls", 2),
    "single_over_pinocchio": ("| single env step / the raw Pinocchio calls", 2),
    "fs_episode_seconds": ("| 4 s FS episode (env + controller)", 2),
    "fs_single_over_env": ("| FS `predict` / single env step", 2),
    "fs_batched_over_env": ("| FS batched `predict` / batched env step", 2),
    "robustness_over_single": ("| robustness episodes per second: batched chunk", 2),
    "sac_over_pendulum": ("| SAC agent steps per second", 2),
    "ppo_over_pendulum": ("| PPO agent steps per second", 2),
}


@pytest.mark.parametrize("key", sorted(_BENCH_ROWS))
def test_bench_readme_target_rows(key: str) -> None:
    label, nd = _BENCH_ROWS[key]
    row = unit(BENCH_README, label)
    target = tgt(key)
    cells = [c.strip() for c in row.strip("|").split("|")]
    measured, wanted, met = cells[2], cells[3], cells[4]
    assert measured.split(" ")[0] == f(target["value"], nd), row
    assert wanted.replace(" s", "") == target_text(target["target"]), row
    assert (met == "yes") == target["met"] and (met.startswith("**no**")) == (not target["met"]), row
    n = target["defined_at"]
    assert cells[1] in (f"N = {n}", f"{n} episodes per chunk", f"{n} envs"), row


@pytest.mark.parametrize("key", ["single_over_reacher", "batched_over_sync", "batched_over_floor", "fs_single_over_env",
                                 "fs_batched_over_env", "robustness_over_single", "sac_over_pendulum", "ppo_over_pendulum",
                                 "single_over_pinocchio"])
def test_readme_benchmark_rows_say_not_met_exactly_where_the_run_missed(key: str) -> None:
    labels = {
        "single_over_reacher": "| single env vs MuJoCo `Reacher-v5`",
        "batched_over_sync": "| batched env, N = 256 |",
        "batched_over_floor": "| batched env, N = 256 |",
        "fs_single_over_env": "| FS `predict` / the env step it drives",
        "fs_batched_over_env": "| FS `predict` / the env step it drives",
        "robustness_over_single": "| robustness: a batched chunk of",
        "sac_over_pendulum": "| residual training over FS (8 envs)",
        "ppo_over_pendulum": "| residual training over FS (8 envs)",
        "single_over_pinocchio": "| single env step / its raw Pinocchio calls",
    }
    row = unit(README, labels[key])
    missed = [k for k, lab in labels.items() if lab == labels[key] and not tgt(k)["met"]]
    assert ("**not met**" in row) == bool(missed), row
