"""The residual-RL study: learned controllers against the strongest classical ones, on conditions never trained on.

The grid: algorithms (SAC, TD3, PPO) x bases (``none`` = pure RL, the voltage law ``voltage``, the
FS controller ``fs``, FS with feedforward ``fs_ff``) x training seeds x training condition
(``nominal`` or ``randomized``: domain randomization with sensor noise), plus the *smooth* variant
(by default on the voltage law, trained nominal): the agent at 500 Hz (``action_repeat`` 2) with the
reward's opt-in smoothness term, the question being whether it removes the voltage law's
chattering.  Every trained policy and every classical controller alone is evaluated on the same
held-out episodes of every condition of :data:`~agents.envs.CONDITIONS`: ``nominal``,
``randomized`` and three held out from training, ``stiff_wall`` (20 kN/m at 0.53 m),
``soft_wall`` (2 kN/m at 0.56 m) and ``beyond_ranges`` (R, Km = Kb x1.4, link masses x1.3).

Every run is an independent job (train on the batched env, then evaluate on the batched env);
the classical controllers are evaluation-only jobs.  The jobs go through Ray (a local cluster of
``num_cpus`` workers by default, an existing one with ``address``) or run one after the other
(``executor="serial"``); a job returns its files and metrics, so workers need no shared file
system, and the result does not depend on where a job ran.

**Policy names** (the keys of ``results.json["summary"]``):

* ``base:<controller>``: a classical controller alone (``base:fs``, ``base:fs_ff``, ``base:voltage``);
* ``residual:<base>:<algo>:<training>``: a residual agent on ``<base>`` trained by ``<algo>`` on
  ``<training>`` (``nominal`` or ``randomized``), e.g. ``residual:fs_ff:td3:nominal``;
* ``pure:none:<algo>:<training>``: pure RL (no base);
* a suffix ``:smooth`` for the smooth variant, e.g. ``residual:voltage:sac:nominal:smooth``.

**results.json** (:data:`RESULTS_LAYOUT`): ``summary[policy][condition]`` holds ``"unit"``
(``"training seeds"`` or ``"episodes"``), ``"summary"[metric] = {"mean", "ci", "ci95", "n", "std"}``
(``ci`` the 95 % interval ``[low, high]``, ``ci95`` its half-width) and, for a learned policy, the paired
differences ``"difference_to_base"`` (policy - its base alone), ``"difference_to_fs_ff"`` (policy -
FS with feedforward alone) and, for a randomized-trained one, ``"difference_to_nominal_training"``
(policy - the same configuration trained nominal, seed by seed), all on the same episodes.
``learning_curves[policy]`` holds the evaluation return against agent steps (mean and CI over
seeds, the seeds it averages) and where it plateaus (the step and its status); ``verdicts`` the
answers to the study's questions with their evidence.  No wall clock: timings go to ``timings/`` (``timings.json`` and the learning curves
against wall-clock time), the run's timing record, which differs from run to run as
``docs/bench/`` does; every other file regenerates identically.

**Statistics.** The unit of a learned policy is the training seed (its metrics first averaged
over its episodes): the 95 % interval is Student-t over seeds.  A classical controller's is over
episodes.  Deterministic conditions (all but ``randomized``: no randomization, no noise) have one
episode per policy (more would repeat it); ``randomized`` has ``episodes``.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from controllers.experiments.jobs import PARTIAL, JobStore, run_stored_jobs
from controllers.experiments.options import MAX_COUNT, MAX_EPISODES
from puma_impedance_env.reporting import Estimate, mean_ci
from puma_impedance_env.validation import integer

from .envs import (
    CONDITION_SPECS,
    CONDITIONS,
    HELD_OUT_CONDITIONS,
    MAX_EVAL_CALLBACK_EPISODES,
    MAX_TRAINING_SEED,
    STOCHASTIC_CONDITIONS,
    TRAINING_CONDITIONS,
)
from .evaluation import TABLE_METRICS, evaluate_episodes, jsonable, markdown_table, scalar_metrics, summarize
from .hyperparams import ALGORITHMS

__all__ = [
    "GRID_ALGOS",
    "GRID_BASES",
    "CLASSICAL",
    "VARIANTS",
    "Variant",
    "CompareConfig",
    "Job",
    "run_job",
    "run_compare",
    "summarize_results",
    "policy_name",
    "policy_label",
    "QUICK",
    "DEFAULT",
    "RESULTS_LAYOUT",
]

#: the algorithms of the grid
GRID_ALGOS: tuple[str, ...] = ALGORITHMS
#: the bases the grid can train on (``"none"``: pure RL)
GRID_BASES: tuple[str, ...] = ("none", "voltage", "fs", "fs_ff")
#: the classical controllers evaluated alone (``fs_ff``: the strongest)
CLASSICAL: tuple[str, ...] = ("voltage", "fs", "fs_ff")
#: the strongest classical controller, the reference of ``difference_to_fs_ff``
STRONGEST = "fs_ff"
#: the metrics of the paired differences
DIFF_METRICS: tuple[str, ...] = (
    "return",
    "rms_error_target",
    "rms_error_reference",
    "saturation_percent_mean",
    "dominant_frequency_max",
    "mean_voltage_step",
)
#: the chattering verdict's bounds: dominant voltage frequency (Hz) and saturation (% of steps)
SMOOTH_FREQUENCY_HZ = 5.0
SMOOTH_SATURATION_PERCENT = 0.0
#: the roughness goal: a residual's mean |du| at most this many times its base's
ROUGHNESS_FACTOR = 2.0
#: the study's questions (the keys of ``results.json["verdicts"]``)
QUESTIONS: dict[str, str] = {
    "rl_beats_strongest_classical": "Does RL beat the strongest classical base (FS with feedforward), nominal and held out?",
    "smoothness_removes_chattering": "Does a smoothness term plus a faster agent remove the voltage law's chattering?",
    "randomization_buys_robustness": "Does domain randomization buy held-out robustness?",
    "what_pure_rl_needs": "What does pure RL need?",
}
#: a learning curve has plateaued at the first point within this share of its total improvement from its end
PLATEAU_SHARE = 0.1

BASE_LABELS = {"none": "pure RL", "voltage": "voltage law", "fs": "FS", "fs_ff": "FS with feedforward"}

RESULTS_LAYOUT = (
    "summary[policy][condition] = {'unit', 'summary': {metric: {'mean', 'ci' [low, high], 'ci95' (half-width), 'n', "
    "'std'}}, 'difference_to_base', 'difference_to_fs_ff', 'difference_to_nominal_training' (learned policies; same "
    "layout)}; policy = 'base:<controller>' | 'residual:<base>:<algo>:<training>[:smooth]' | "
    "'pure:none:<algo>:<training>[:smooth]'; learning_curves[policy] = {'timesteps', 'mean', 'ci95', 'plateau', 'status', 'seeds'}; "
    "verdicts[key] = {'question', 'answer', 'evidence'}"
)


@dataclass(frozen=True)
class Variant:
    """Residual-interface options of a grid variant.

    :param action_repeat: env steps per agent step (``None``: the hyperparameters', 10 = 100 Hz).
    :param voltage_rate: weight of the reward's smoothness term (0: off).
    """

    action_repeat: int | None = None
    voltage_rate: float = 0.0


#: the variants: ``default`` (the hyperparameters' interface) and ``smooth`` (500 Hz agent, smoothness term)
VARIANTS: dict[str, Variant] = {"default": Variant(), "smooth": Variant(action_repeat=2, voltage_rate=5.0)}


def policy_name(kind: str, base: str, algo: str | None = None, training: str | None = None, variant: str = "default") -> str:
    """The results' name of a policy (see the module doc): ``base:fs_ff``, ``residual:fs:sac:nominal``, ..."""
    if kind == "base":
        return f"base:{base}"
    name = f"{'pure' if base == 'none' else 'residual'}:{base}:{algo}:{training}"
    return name if variant == "default" else f"{name}:{variant}"


def policy_label(name: str) -> str:
    """A table label of a policy name: ``FS with feedforward alone``, ``TD3 on FS (randomized)``, ..."""
    parts = name.split(":")
    if parts[0] == "base":
        return f"{BASE_LABELS[parts[1]]} alone"
    _, base, algo, training, *rest = parts
    what = f"pure {algo.upper()}" if base == "none" else f"{algo.upper()} on {BASE_LABELS[base]}"
    extra = ", smooth 500 Hz" if rest else ""
    return f"{what} ({training}{extra})"


#: the ``--quick`` preset (a few minutes on 2 cores, the CI's run): short runs of every algorithm and kind
QUICK: dict[str, Any] = {
    "algos": ("sac", "ppo"),
    "bases": ("fs_ff", "none"),
    "trainings": ("nominal", "randomized"),
    "seeds": (0, 1),
    "timesteps": {"sac": 600, "td3": 600, "ppo": 800},
    "eval_freq": {"sac": 200, "td3": 200, "ppo": 400},
    "episodes": 2,
    "smooth_bases": ("voltage",),
    "n_envs": 4,
    "eval_episodes": 1,
    "overrides": {  # learn within the short budget
        "sac": {"learning_starts": 200},
        "td3": {"learning_starts": 200},
        "ppo": {"n_steps": 100, "batch_size": 100},
    },
}
#: the default preset (about an hour on 2 cores through Ray): the budgets where the learning curves flatten
#: (see the README of docs/compare), 8 batched training envs; PPO rolls out 250 steps per env (2,000 per update,
#: the hyperparameter file's one-env figure)
DEFAULT: dict[str, Any] = {
    "algos": GRID_ALGOS,
    "bases": GRID_BASES,
    "trainings": TRAINING_CONDITIONS,
    "seeds": (0, 1, 2),
    "timesteps": {"sac": 60000, "td3": 40000, "ppo": 120000},
    "eval_freq": {"sac": 5000, "td3": 4000, "ppo": 10000},
    "episodes": 10,
    "smooth_bases": ("voltage",),
    "n_envs": 8,
    "eval_episodes": 3,
    "overrides": {"sac": {}, "td3": {}, "ppo": {"n_steps": 250}},
}


@dataclass
class CompareConfig:
    """The study's grid and budget.

    :param out: output folder (``results.json``, ``table.md``, ``details.md``, ``learning_curves.png``,
        ``timings/``, ``runs/``).
    :param algos: SB3 algorithms.
    :param bases: bases trained on (``"none"``: pure RL).
    :param trainings: training conditions (``"nominal"``, ``"randomized"``).
    :param seeds: training seeds.
    :param timesteps: agent steps per run, per algorithm.
    :param eval_freq: agent steps between learning-curve points, per algorithm.
    :param episodes: evaluation episodes of the ``randomized`` condition (deterministic conditions: 1).
    :param smooth_bases: bases that also get the ``smooth`` variant (trained nominal, every algorithm).
    :param n_envs: training envs (batched).
    :param eval_episodes: episodes of each learning-curve point under randomized training.
    :param overrides: hyperparameter overrides per algorithm.
    :param executor: ``"ray"`` or ``"serial"``.
    :param address: Ray cluster address (``None``: start a local one).
    :param num_cpus: CPUs of the local Ray cluster (``None``: all); one job per CPU.
    """

    out: Path
    algos: tuple[str, ...] = DEFAULT["algos"]
    bases: tuple[str, ...] = DEFAULT["bases"]
    trainings: tuple[str, ...] = DEFAULT["trainings"]
    seeds: tuple[int, ...] = DEFAULT["seeds"]
    timesteps: dict[str, int] = field(default_factory=lambda: dict(DEFAULT["timesteps"]))
    eval_freq: dict[str, int] = field(default_factory=lambda: dict(DEFAULT["eval_freq"]))
    episodes: int = DEFAULT["episodes"]
    smooth_bases: tuple[str, ...] = DEFAULT["smooth_bases"]
    n_envs: int = DEFAULT["n_envs"]
    eval_episodes: int = DEFAULT["eval_episodes"]
    overrides: dict[str, dict[str, Any]] = field(default_factory=lambda: {a: dict(v) for a, v in DEFAULT["overrides"].items()})
    executor: str = "ray"
    address: str | None = None
    num_cpus: int | None = None

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        self.algos, self.bases, self.trainings = tuple(self.algos), tuple(self.bases), tuple(self.trainings)
        self.smooth_bases = tuple(self.smooth_bases)
        for name, values, allowed in (
            ("algos", self.algos, GRID_ALGOS),
            ("bases", self.bases, GRID_BASES),
            ("trainings", self.trainings, TRAINING_CONDITIONS),
            ("smooth_bases", self.smooth_bases, GRID_BASES),
        ):
            bad = [v for v in values if v not in allowed]
            if bad or len(set(values)) != len(values):
                raise ValueError(f"{name} must be distinct values among {', '.join(map(repr, allowed))}, got {values}")
        if not self.algos or not self.seeds or not (self.bases or self.smooth_bases):
            raise ValueError("compare needs at least one algorithm, one seed and one base")
        if self.bases and not self.trainings:
            raise ValueError("compare needs at least one training condition")
        from .training import MAX_ENVS, check_overrides  # (SB3: only once a study is configured)

        # (in [0, MAX_TRAINING_SEED]: apart from the evaluation seeds)
        self.seeds = tuple(integer(s, "seeds", minimum=0, maximum=MAX_TRAINING_SEED) for s in self.seeds)
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"training seeds must be distinct, got {self.seeds}")
        if self.executor not in ("ray", "serial"):
            raise ValueError(f"executor must be 'ray' or 'serial', got {self.executor!r}")
        if self.address is not None and (self.executor != "ray" or self.num_cpus is not None):
            raise ValueError("address (a Ray cluster) goes with executor 'ray' and without num_cpus (the cluster's "
                             f"CPUs serve), got executor {self.executor!r}, num_cpus {self.num_cpus!r}")  # fmt: skip
        for name in ("timesteps", "eval_freq"):
            table = getattr(self, name)
            if not isinstance(table, dict):  # one number for every algorithm
                table = {algo: table for algo in self.algos}
            missing = [a for a in self.algos if a not in table]
            if missing:
                raise ValueError(f"{name} needs a value for {missing}")
            setattr(self, name, {a: integer(table[a], f"{name}[{a!r}]", minimum=1, maximum=MAX_COUNT) for a in self.algos})
        for name, maximum in (("episodes", MAX_EPISODES), ("n_envs", MAX_ENVS), ("eval_episodes", MAX_EVAL_CALLBACK_EPISODES)):
            setattr(self, name, integer(getattr(self, name), name, minimum=1, maximum=maximum))
        if not isinstance(self.overrides, dict) or any(a not in GRID_ALGOS for a in self.overrides):
            raise ValueError(f"overrides must map algorithms ({', '.join(GRID_ALGOS)}) to hyperparameters, got {self.overrides!r}")

        for algo, values in self.overrides.items():
            if not isinstance(values, dict):
                raise ValueError(f"overrides[{algo!r}] must map hyperparameters to values, got {values!r}")
            check_overrides(algo, values)
        if self.num_cpus is not None:
            self.num_cpus = integer(self.num_cpus, "num_cpus", minimum=1, maximum=MAX_COUNT)

    def jobs(self) -> list["Job"]:
        """Training jobs first (the long ones), algorithm by algorithm in the order of ``algos``, then the classical
        controllers alone."""
        jobs = []
        for algo in self.algos:
            for base in self.bases:
                for training in self.trainings:
                    for seed in self.seeds:
                        jobs.append(self._job("default", base, algo, training, seed))
            for base in self.smooth_bases:
                for seed in self.seeds:
                    jobs.append(self._job("smooth", base, algo, "nominal", seed))
        for controller in CLASSICAL:
            jobs.append(Job("base", controller, None, 0, "nominal", "default", 0, 0, self.episodes, 1, 1, {}))
        return jobs

    def _job(self, variant: str, base: str, algo: str, training: str, seed: int) -> "Job":
        overrides = dict(self.overrides.get(algo, {}))
        repeat = VARIANTS[variant].action_repeat
        if repeat is not None and "gamma" not in overrides:
            # the same discount per second of task as the hyperparameters' (0.98 per agent step at 100 Hz)
            overrides["gamma"] = float(round(0.98 ** (repeat / 10.0), 6))
        return Job("residual", base, algo, seed, training, variant, self.timesteps[algo], self.eval_freq[algo],
                   self.episodes, self.n_envs, self.eval_episodes, overrides)  # fmt: skip


@dataclass
class Job:
    """One independent unit of the grid.

    :param kind: ``"residual"`` (train, then evaluate; pure RL with base ``"none"``) or ``"base"`` (a controller alone).
    :param base: the base (``"none"``: pure RL), or the controller evaluated alone.
    :param algo: SB3 algorithm (``None`` for a controller alone).
    :param seed: training seed.
    :param training: training condition.
    :param variant: a key of :data:`VARIANTS`.
    :param timesteps: agent steps.
    :param eval_freq: agent steps between learning-curve points.
    :param episodes: evaluation episodes of the stochastic conditions.
    :param n_envs: training envs.
    :param eval_episodes: episodes of a learning-curve point under randomized training.
    :param overrides: hyperparameter overrides.
    """

    kind: str
    base: str
    algo: str | None
    seed: int
    training: str
    variant: str
    timesteps: int
    eval_freq: int
    episodes: int
    n_envs: int
    eval_episodes: int
    overrides: dict[str, Any]

    @property
    def policy(self) -> str:
        """The policy's name in the results."""
        return policy_name(self.kind, self.base, self.algo, self.training, self.variant)

    @property
    def name(self) -> str:
        """The run's folder name under ``runs/``."""
        if self.kind == "base":
            return f"{self.base}_alone"
        suffix = "" if self.variant == "default" else f"_{self.variant}"
        return f"{self.algo}_{self.base}_{self.training}{suffix}_s{self.seed}"


def _evaluate(factory: Callable[[Any], Any], episodes: int) -> dict[str, list[dict[str, Any]]]:
    """Per-episode metrics on every condition (one episode on the deterministic ones), batched."""
    return {c: evaluate_episodes(factory, episodes if c in STOCHASTIC_CONDITIONS else 1, 0, c) for c in CONDITIONS}


def run_job(job: Job) -> dict[str, Any]:
    """Run one job; returns its metrics, learning curve, timings and files (``name -> bytes``).

    :param job: the job.
    """
    import torch

    torch.set_num_threads(1)
    result: dict[str, Any] = {"job": asdict(job), "name": job.name, "policy": job.policy, "files": {}}
    if job.kind == "base":
        from controllers.registry import make_controller

        start = time.perf_counter()
        result["episodes"] = _evaluate(lambda env: make_controller(job.base, env), job.episodes)
        result["timings"] = {"train_seconds": 0.0, "eval_seconds": time.perf_counter() - start}
        return result
    from .residual import ResidualPolicy
    from .training import TrainConfig, algorithm_class, train

    variant = VARIANTS[job.variant]
    with tempfile.TemporaryDirectory(prefix=f"puma_{job.name}_") as tmp:
        run = train(
            TrainConfig(
                out=Path(tmp),
                algo=job.algo,
                base=job.base,
                timesteps=job.timesteps,
                seed=job.seed,
                n_envs=job.n_envs,
                randomize=job.training == "randomized",
                action_repeat=variant.action_repeat,
                voltage_rate=variant.voltage_rate,
                overrides=dict(job.overrides),
                eval_freq=job.eval_freq,
                eval_episodes=job.eval_episodes,
                checkpoint_freq=0,
                progress_bar=False,
            )
        )
        if run.info.status != "complete":  # (Ctrl-C in a serial study: the job is not finished, nor stored)
            raise KeyboardInterrupt
        result["learning_curve"] = {"timesteps": run.eval_timesteps.tolist(), "returns": run.eval_returns.tolist()}
        model = algorithm_class(job.algo).load(str(run.model_path), device="cpu")
        kwargs = run.info.wrapper_kwargs()
        start = time.perf_counter()
        result["episodes"] = _evaluate(lambda env: ResidualPolicy(env, model, **kwargs), job.episodes)
        result["timings"] = {
            "train_seconds": run.info.wall_clock,
            "eval_seconds": time.perf_counter() - start,
            "curve_train_seconds": run.eval_train_seconds.tolist(),
        }
        record = json.loads((Path(tmp) / "run.json").read_text())
        record["wall_clock"] = None  # (timings are in timings/, so the run folder regenerates identically)
        result["files"]["run.json"] = (json.dumps(record, indent=2) + "\n").encode()
        result["files"]["model.zip"] = run.model_path.read_bytes()
        evaluations = Path(tmp) / "eval" / "evaluations.npz"
        if evaluations.is_file():
            result["files"]["eval/evaluations.npz"] = evaluations.read_bytes()
    return result


def _dispatch(config: CompareConfig, jobs: Sequence[Job], log: Callable[[str], None]) -> list[dict[str, Any]]:
    """Every job's result, in the order of ``jobs`` (whatever order they finished in). Results of an interrupted run of
    the same grid (in ``out/.partial``, :class:`~controllers.experiments.jobs.JobStore`) are reused; each new result is
    stored there as soon as it arrives."""
    return run_stored_jobs(run_job, jobs, JobStore(config.out / PARTIAL), config.executor, config.address,
                           config.num_cpus, log=lambda line: log(f"compare: {line}" if line.startswith("reusing") else line))  # fmt: skip


# --- statistics ------------------------------------------------------------------------------------
def _estimate_dict(e: Estimate) -> dict[str, Any]:
    d = e.as_dict()
    d["ci"] = None if math.isnan(e.half_width) else [float(e.low), float(e.high)]
    return d


def _seed_means(runs: Sequence[dict[str, Any]], condition: str) -> list[dict[str, float]]:
    """Each run's scalar metrics averaged over its episodes of ``condition``."""
    return [{k: e.mean for k, e in summarize(r["episodes"][condition]).items()} for r in runs]


def _paired(runs: Sequence[dict[str, Any]], others: Sequence[dict[str, Any]], condition: str) -> dict[str, Estimate]:
    """Per run: mean over the shared episodes of (run - other); then mean and CI over runs.

    ``others`` is one run (a controller alone: the same for every run) or one per run (paired by seed).
    """
    diffs: dict[str, list[float]] = {k: [] for k in DIFF_METRICS}
    for i, r in enumerate(runs):
        other = others[0] if len(others) == 1 else others[i]
        for k in DIFF_METRICS:
            d = [scalar_metrics(e)[k] - scalar_metrics(b)[k] for e, b in zip(r["episodes"][condition], other["episodes"][condition])]
            diffs[k].append(float(np.mean(d)))
    return {k: mean_ci(v) for k, v in diffs.items()}


def _group(results: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    by_policy: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        by_policy.setdefault(r["policy"], []).append(r)
    for runs in by_policy.values():
        runs.sort(key=lambda r: r["job"]["seed"])
    return by_policy


def summarize_results(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per policy and condition: the summary and the paired differences (see the module doc); Estimates."""
    by_policy = _group(results)
    summary: dict[str, Any] = {}
    for policy, runs in by_policy.items():
        summary[policy] = {}
        parts = policy.split(":")
        learned = parts[0] != "base"
        for condition in CONDITIONS:
            if learned:
                entry: dict[str, Any] = {"unit": "training seeds", "summary": summarize(_seed_means(runs, condition))}
                base = by_policy.get(f"base:{parts[1]}")
                if base is not None:
                    entry["difference_to_base"] = _paired(runs, base, condition)
                strongest = by_policy.get(f"base:{STRONGEST}")
                if strongest is not None:
                    entry["difference_to_fs_ff"] = _paired(runs, strongest, condition)
                if parts[3] == "randomized":
                    twin = by_policy.get(":".join([*parts[:3], "nominal", *parts[4:]]))
                    if twin is not None and [r["job"]["seed"] for r in twin] == [r["job"]["seed"] for r in runs]:
                        entry["difference_to_nominal_training"] = _paired(runs, twin, condition)
            else:
                entry = {"unit": "episodes", "summary": summarize(runs[0]["episodes"][condition])}
            summary[policy][condition] = entry
    return summary


def _plateau(steps: np.ndarray, mean: np.ndarray) -> tuple[int | None, str]:
    """``(agent step, status)``: where the mean curve flattens.

    Status ``"flattened"``: from the returned step on, the curve stays within :data:`PLATEAU_SHARE`
    of its total gain of its end value, and its last third gains less than that; ``"still
    improving"``: its last third gains more (step ``None``); ``"no gain"``: it ends no higher
    than it starts (step ``None``); ``"too short"``: fewer than 3 points, or a point that is not finite.
    """
    if len(steps) < 3 or not np.all(np.isfinite(mean)):
        return None, "too short"
    gain = mean[-1] - mean[0]
    if gain <= 0:
        return None, "no gain"
    tolerance = PLATEAU_SHARE * gain
    third = max(1, len(steps) // 3)
    if mean[-1] - mean[-third - 1] > tolerance:
        return None, "still improving"
    within = np.abs(mean - mean[-1]) <= tolerance
    first = len(steps) - 1
    while first > 0 and within[first - 1]:
        first -= 1
    return int(steps[first]), "flattened"


def learning_curves(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per learned policy: evaluation return against agent steps, mean and 95 % half-width over seeds, and its plateau."""
    out: dict[str, Any] = {}
    for policy, runs in _group(results).items():
        runs = [r for r in runs if "learning_curve" in r]
        if not runs:
            continue
        n = min(len(r["learning_curve"]["timesteps"]) for r in runs)
        steps = np.asarray(runs[0]["learning_curve"]["timesteps"][:n])
        curves = np.asarray([r["learning_curve"]["returns"][:n] for r in runs])
        estimates = [mean_ci(curves[:, i]) for i in range(n)]
        mean = np.array([e.mean for e in estimates])
        plateau, status = _plateau(steps, mean)
        out[policy] = {
            "timesteps": steps.tolist(),
            "mean": mean.tolist(),
            "ci95": [None if math.isnan(e.half_width) else e.half_width for e in estimates],
            "plateau": plateau,
            "status": status,
            "seeds": len(runs),
        }
    return out


# --- verdicts -------------------------------------------------------------------------------------
def _mean(summary: dict[str, Any], policy: str, condition: str, metric: str, key: str = "summary") -> float:
    entry = summary.get(policy, {}).get(condition, {}).get(key, {}).get(metric)
    return float("nan") if entry is None else entry.mean


def _below_zero(summary: dict[str, Any], policy: str, condition: str, key: str, metric: str) -> bool:
    """Whether the paired difference's 95 % interval lies entirely below 0 (n >= 2) or, for n = 1, its value does."""
    e = summary[policy][condition].get(key, {}).get(metric)
    if e is None:
        return False
    return bool(e.mean < 0 and (e.n < 2 or e.high < 0))


def verdicts(summary: dict[str, Any], curves: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The study's questions answered from the summary (each with the evidence it rests on)."""
    learned = [p for p in summary if not p.startswith("base:")]
    out: dict[str, dict[str, Any]] = {}
    strongest = f"base:{STRONGEST}"
    # 1. RL against the strongest classical base, nominal and held out
    if strongest in summary:
        beats: dict[str, list[str]] = {}
        for condition in ("nominal", *HELD_OUT_CONDITIONS):
            beats[condition] = [
                p for p in learned if p.split(":")[-1] != "smooth" and _below_zero(summary, p, condition, "difference_to_fs_ff", "rms_error_target")
            ]
        everywhere = [p for p in beats["nominal"] if all(p in beats[c] for c in HELD_OUT_CONDITIONS)]
        # roughness against the policy's own base (FS with feedforward for pure RL), on every condition it beats on
        roughness: dict[str, dict[str, float]] = {}
        for p in everywhere:
            base = f"base:{p.split(':')[1]}" if f"base:{p.split(':')[1]}" in summary else strongest
            roughness[p] = {
                c: _mean(summary, p, c, "mean_voltage_step") / _mean(summary, base, c, "mean_voltage_step")
                for c in ("nominal", *HELD_OUT_CONDITIONS)
            }
        smooth_enough = [p for p in everywhere if max(roughness[p].values()) <= ROUGHNESS_FACTOR]
        best = min(learned, key=lambda p: _mean(summary, p, "nominal", "rms_error_target")) if learned else None
        evidence = {
            "fs_ff_rms_error_target_mm": {c: 1e3 * _mean(summary, strongest, c, "rms_error_target") for c in ("nominal", *HELD_OUT_CONDITIONS)},
            "beat_fs_ff_per_condition": beats,
            "best_nominal": best,
            "best_nominal_rms_error_target_mm": None if best is None else 1e3 * _mean(summary, best, "nominal", "rms_error_target"),
            "roughness_to_base": roughness,
            "goal_met_by": smooth_enough,
        }
        if smooth_enough:
            answer = (f"yes: {len(smooth_enough)} learned configuration(s) beat FS with feedforward on RMS ||x - x_t|| "
                      f"nominal and on every held-out condition (95 % CI of the paired difference below 0), with "
                      f"voltages at most {ROUGHNESS_FACTOR:g}x as rough as their base's on each: "
                      f"{', '.join(smooth_enough)}")  # fmt: skip
        elif everywhere:
            worst = {p: max(roughness[p], key=roughness[p].get) for p in everywhere}
            answer = (f"partly: {', '.join(everywhere)} beat FS with feedforward nominal and held out, but with "
                      f"voltages more than {ROUGHNESS_FACTOR:g}x as rough as their base's on some condition ("
                      + ", ".join(f"{p}: {roughness[p][c]:.2f}x on {c}" for p, c in worst.items()) + ")")  # fmt: skip
        elif beats["nominal"]:
            answer = (f"nominal only: {len(beats['nominal'])} configuration(s) beat FS with feedforward on the nominal "
                      "plant, none on every held-out condition")  # fmt: skip
        else:
            answer = "no: no learned configuration beats FS with feedforward on the nominal plant"
        out["rl_beats_strongest_classical"] = {"question": QUESTIONS["rl_beats_strongest_classical"], "answer": answer,
                                               "evidence": evidence}  # fmt: skip
    # 2. the voltage law's chattering: a smoothness term plus a faster agent
    smooth = [p for p in learned if p.endswith(":smooth") and p.split(":")[1] == "voltage"]
    if smooth:
        rows = {}
        for p in smooth:
            freq = _mean(summary, p, "nominal", "dominant_frequency_max")
            sat = _mean(summary, p, "nominal", "saturation_percent_mean")
            rows[p] = {"dominant_frequency_hz": freq, "saturation_percent": sat,
                       "rms_error_target_mm": 1e3 * _mean(summary, p, "nominal", "rms_error_target"),
                       "mean_voltage_step_v": _mean(summary, p, "nominal", "mean_voltage_step"),
                       "removes_chattering": bool(freq <= SMOOTH_FREQUENCY_HZ and sat <= SMOOTH_SATURATION_PERCENT)}  # fmt: skip
        default = [p for p in learned if p.split(":")[1] == "voltage" and p.split(":")[3] == "nominal" and not p.endswith(":smooth")]
        for p in default:
            rows[p] = {"dominant_frequency_hz": _mean(summary, p, "nominal", "dominant_frequency_max"),
                       "saturation_percent": _mean(summary, p, "nominal", "saturation_percent_mean"),
                       "mean_voltage_step_v": _mean(summary, p, "nominal", "mean_voltage_step")}  # fmt: skip
        fixed = [p for p in smooth if rows[p]["removes_chattering"]]
        answer = (f"yes for {', '.join(fixed)}: dominant frequency <= {SMOOTH_FREQUENCY_HZ:g} Hz and no saturation"
                  if fixed else f"no: no smooth variant brings the dominant frequency to {SMOOTH_FREQUENCY_HZ:g} Hz or "
                  "below without saturation")  # fmt: skip
        out["smoothness_removes_chattering"] = {"question": QUESTIONS["smoothness_removes_chattering"], "answer": answer, "evidence": rows}
    # 3. does domain randomization buy held-out robustness?
    pairs = [p for p in learned if p.split(":")[3] == "randomized"]
    if pairs:
        rows = {}
        for p in pairs:
            rows[p] = {
                c: {"difference_rms_error_target_mm": 1e3 * _mean(summary, p, c, "rms_error_target", "difference_to_nominal_training"),
                    "better": _below_zero(summary, p, c, "difference_to_nominal_training", "rms_error_target")}  # fmt: skip
                for c in HELD_OUT_CONDITIONS
                if "difference_to_nominal_training" in summary[p][c]
            }
        # a configuration counts in a condition only where it has a nominal-trained twin to be compared with
        compared = {c: [p for p in pairs if c in rows[p]] for c in HELD_OUT_CONDITIONS}
        better = {c: [p for p in compared[c] if rows[p][c]["better"]] for c in HELD_OUT_CONDITIONS}
        counts = ", ".join(f"{c}: {len(better[c])} of {len(compared[c])}" for c in HELD_OUT_CONDITIONS if compared[c])
        answer = (f"configurations whose randomized training lowers the held-out RMS ||x - x_t|| (95 % CI below 0): {counts}"
                  if counts else "nothing to compare: no randomized configuration has a nominal-trained twin on the "
                  "same seeds")  # fmt: skip
        out["randomization_buys_robustness"] = {"question": QUESTIONS["randomization_buys_robustness"], "answer": answer, "evidence": rows}
    # 4. what pure RL needs
    pure = [p for p in learned if p.startswith("pure:")]
    if pure:
        rows = {}
        for p in pure:
            curve = curves.get(p, {})
            rows[p] = {"rms_error_target_mm": 1e3 * _mean(summary, p, "nominal", "rms_error_target"),
                       "return_nominal": _mean(summary, p, "nominal", "return"),
                       "plateau": curve.get("plateau"), "budget": curve.get("timesteps", [None])[-1]}  # fmt: skip
        best = min(pure, key=lambda p: rows[p]["rms_error_target_mm"])
        climbing = [p for p in pure if curves.get(p, {}).get("status") == "still improving"]
        answer = (f"best pure RL: {best} at {rows[best]['rms_error_target_mm']:.1f} mm RMS ||x - x_t|| nominal "
                  f"(FS with feedforward: {1e3 * _mean(summary, strongest, 'nominal', 'rms_error_target'):.2f} mm); "
                  + (f"still improving at the end of its budget: {', '.join(climbing)}" if climbing
                     else "no pure-RL curve is still improving at the end of its budget"))  # fmt: skip
        out["what_pure_rl_needs"] = {"question": QUESTIONS["what_pure_rl_needs"], "answer": answer, "evidence": rows}
    return out


# --- outputs --------------------------------------------------------------------------------------
def _summary_json(summary: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for policy, conditions in summary.items():
        out[policy] = {}
        for condition, entry in conditions.items():
            out[policy][condition] = {
                k: (v if k == "unit" else {m: _estimate_dict(e) for m, e in v.items()}) for k, v in entry.items()
            }
    return out


def _order(policies: Sequence[str]) -> list[str]:
    """Table order: classical alone, then by base, algorithm, training, variant."""
    def key(p: str) -> tuple:
        parts = p.split(":")
        if parts[0] == "base":
            return (0, CLASSICAL.index(parts[1]) if parts[1] in CLASSICAL else 9, "", "", "")
        return (1, GRID_BASES.index(parts[1]), GRID_ALGOS.index(parts[2]), parts[3], ":".join(parts[4:]))

    return sorted(policies, key=key)


def _config_text(config: CompareConfig) -> str:
    budgets = ", ".join(f"{a.upper()} {config.timesteps[a]:,}" for a in config.algos)
    return (f"{budgets} agent steps per run; seeds {list(config.seeds)}; {config.n_envs} batched training envs; "
            f"{config.episodes} held-out episodes on the randomized condition, 1 on the deterministic ones")  # fmt: skip


def _matrix(summary: dict[str, Any], metric: str, scale: float, digits: int) -> str:
    from puma_impedance_env.reporting import markdown_table as table

    header = ["policy", *CONDITIONS]
    body = []
    for p in _order(list(summary)):
        body.append([policy_label(p), *(summary[p][c]["summary"][metric].format(scale, digits) if metric in summary[p][c]["summary"] else "–" for c in CONDITIONS)])
    return table(header, body)


def _tables(config: CompareConfig, summary: dict[str, Any], curves: dict[str, Any], answers: dict[str, Any]) -> tuple[str, str]:
    """``(table.md, details.md)``."""
    from puma_impedance_env.reporting import markdown_table as table

    lines = [
        "# Residual RL study\n",
        f"{_config_text(config)}. Mean ± 95 % CI (Student t): learned policies over training seeds (each seed first "
        "averaged over its episodes), classical controllers over episodes. Errors over t > 1 s. Conditions: "
        + "; ".join(f"**{c}**: {CONDITION_SPECS[c][1]}" for c in CONDITIONS) + ".\n",
        "## Verdicts\n",
    ]
    for question, v in answers.items():
        lines.append(f"* **{QUESTIONS[question]}** {v['answer'][0].upper()}{v['answer'][1:]}.")
    lines.append("")
    for metric, title in (("rms_error_target", "RMS ||x − x_t|| (mm)"), ("mean_voltage_step", "mean |Δu| per 1 ms step (V)"),
                          ("dominant_frequency_max", "dominant voltage frequency, max over motors (Hz)"),
                          ("saturation_percent_mean", "saturation (% of steps, mean over motors)")):  # fmt: skip
        label, scale, digits = TABLE_METRICS[metric]
        lines.append(f"## {title}\n")
        lines.append(_matrix(summary, metric, scale, digits))
    header = ["policy", *CONDITIONS]
    for key, title in (("difference_to_fs_ff", "Paired difference to FS with feedforward alone, RMS ||x − x_t|| (mm)"),
                       ("difference_to_base", "Paired difference to the policy's own base alone, RMS ||x − x_t|| (mm)"),
                       ("difference_to_nominal_training",
                        "Randomized minus nominal training (same algorithm, base and seed), RMS ||x − x_t|| (mm)")):  # fmt: skip
        body = []
        for p in _order(list(summary)):
            if key in summary[p]["nominal"]:
                body.append([policy_label(p), *(summary[p][c][key]["rms_error_target"].format(1e3, 2) for c in CONDITIONS)])
        if body:
            lines.append(f"## {title}\n")
            lines.append("Negative: the policy's error is lower. Same episodes for both; n = training seeds.\n")
            lines.append(table(header, body))
    body = [[policy_label(p), f"{c['timesteps'][-1]:,}", c["status"] if c["plateau"] is None else f"{c['plateau']:,}"]
            for p, c in ((p, curves[p]) for p in _order(list(curves)))]  # fmt: skip
    lines.append("## Learning curves: where each flattens\n")
    lines.append(f"First learning-curve point within {PLATEAU_SHARE:.0%} of the curve's total gain of its end value "
                 "(mean over seeds; 'still improving': the last third still gains more; 'no gain': it ends no higher than it "
                 "starts). Curves: learning_curves.png.\n")  # fmt: skip
    lines.append(table(["policy", "budget (agent steps)", "flattens at (agent steps)"], body))
    details = [f"# Residual RL study: every metric per condition\n\n{_config_text(config)}.\n"]
    for condition in CONDITIONS:
        rows = [(policy_label(p), condition, summary[p][condition]["summary"]) for p in _order(list(summary))]
        details.append(f"## {condition}: {CONDITION_SPECS[condition][1]}\n")
        details.append(markdown_table(rows))
        diff_metrics = {k: TABLE_METRICS[k] for k in DIFF_METRICS if k in TABLE_METRICS}
        rows = [(f"{policy_label(p)} − its base", condition, summary[p][condition]["difference_to_base"])
                for p in _order(list(summary)) if "difference_to_base" in summary[p][condition]]  # fmt: skip
        if rows:
            details.append(f"### {condition}: paired difference to the base alone\n")
            details.append(markdown_table(rows, diff_metrics))
    return "\n".join(lines), "\n".join(details)


def _plot_curves(config: CompareConfig, results: Sequence[dict[str, Any]], path: Path, wall_clock: bool) -> None:
    """Learning curves (mean ± 95 % CI over seeds): one panel per algorithm and training condition."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    colors = {"fs": "tab:blue", "voltage": "tab:orange", "none": "tab:green", "fs_ff": "tab:purple"}
    trainings = [t for t in TRAINING_CONDITIONS if t in config.trainings] or ["nominal"]
    fig = Figure(figsize=(5.2 * len(trainings), 3.6 * len(config.algos)))
    axes = np.asarray(fig.subplots(len(config.algos), len(trainings), squeeze=False))
    by_policy = _group(results)
    levels = {p.split(":")[1]: {t: float(np.mean([e["return"] for e in runs[0]["episodes"][t]])) for t in trainings}
              for p, runs in by_policy.items() if p.startswith("base:")}  # fmt: skip
    for i, algo in enumerate(config.algos):
        for j, training in enumerate(trainings):
            ax = axes[i, j]
            for policy, runs in by_policy.items():
                parts = policy.split(":")
                if parts[0] == "base" or parts[2] != algo or parts[3] != training or "learning_curve" not in runs[0]:
                    continue
                n = min(len(r["learning_curve"]["timesteps"]) for r in runs)
                curves = np.asarray([r["learning_curve"]["returns"][:n] for r in runs])
                if wall_clock:
                    x = np.mean([r["timings"]["curve_train_seconds"][:n] for r in runs], axis=0)
                else:
                    x = np.asarray(runs[0]["learning_curve"]["timesteps"][:n])
                est = [mean_ci(curves[:, k]) for k in range(n)]
                mean = np.array([e.mean for e in est])
                half = np.array([0.0 if math.isnan(e.half_width) else e.half_width for e in est])
                smooth = policy.endswith(":smooth")
                ax.plot(x, mean, color=colors[parts[1]], ls=":" if smooth else "-",
                        label=f"{BASE_LABELS[parts[1]]}{' (smooth, 500 Hz)' if smooth else ''}")  # fmt: skip
                ax.fill_between(x, mean - half, np.minimum(mean + half, 0.0), color=colors[parts[1]], alpha=0.15)
            for base, level in levels.items():
                ax.axhline(level[training], color=colors[base], ls="--", lw=0.8, label=f"{BASE_LABELS[base]} alone")
            ax.set_yscale("symlog", linthresh=100.0)
            ax.set_ylim(top=0.0)  # (the reward is a cost: returns are never positive)
            ax.set_title(f"{algo.upper()}, trained {training}", fontsize=10)
            ax.set_xlabel("training wall clock (s, evaluations excluded)" if wall_clock else "agent steps")
            ax.set_ylabel(f"evaluation return ({training})")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6)
    fig.suptitle("learning curves: mean ± 95 % CI over training seeds (symlog)" + (" against wall clock" if wall_clock else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})


def _timings(results: Sequence[dict[str, Any]], duration: float) -> dict[str, Any]:
    return {
        "note": "wall-clock record of this run (differs from run to run); every other output regenerates identically",
        "duration_seconds": duration,
        "jobs": {r["name"]: r["timings"] for r in results},
    }


def run_compare(config: CompareConfig, log: Callable[[str], None] = print, overwrite: bool = False) -> dict[str, Any]:
    """Run the grid; write ``results.json``, ``table.md``, ``details.md``, ``learning_curves.png``, ``timings/`` and
    ``runs/`` under ``config.out``; returns the report (the content of ``results.json``).

    :param config: the grid.
    :param log: progress messages.
    :param overwrite: write into an ``out`` that already holds a study's outputs (otherwise refused before any job runs).
    """
    out = config.out
    outputs = ("results.json", "table.md", "details.md", "learning_curves.png", "timings", "runs")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    existing = [name for name in outputs if (out / name).exists()]
    if existing and not overwrite:
        raise ValueError(f"--out {out} already holds a study ({', '.join(existing)}): choose another folder, or --overwrite")
    jobs = config.jobs()
    log(f"compare: {len(jobs)} jobs ({config.executor}) -> {out}")
    start = time.perf_counter()
    results = _dispatch(config, jobs, log)
    duration = time.perf_counter() - start
    out.mkdir(parents=True, exist_ok=True)
    for name in existing:  # (overwrite: no file of the previous study is left beside the new ones)
        target = out / name
        shutil.rmtree(target) if target.is_dir() else target.unlink()
    report = write_study(config, results, duration, log)
    shutil.rmtree(out / PARTIAL, ignore_errors=True)  # (the study is written: the per-job store has served)
    return report


def write_study(config: CompareConfig, results: Sequence[dict[str, Any]], duration: float,
                log: Callable[[str], None] = print) -> dict[str, Any]:  # fmt: skip
    """Write the study's outputs under ``config.out`` from its jobs' results; returns the report.

    :param config: the grid.
    :param results: every job's result (as :func:`run_job` returns it), in the order of ``config.jobs()``.
    :param duration: the run's wall clock (s), recorded in ``timings/`` only.
    :param log: progress messages.
    """
    out = config.out
    for r in results:
        folder = out / "runs" / r["name"]
        for rel, data in r.pop("files", {}).items():
            target = folder / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "metrics.json").write_text(json.dumps(jsonable(r["episodes"]), indent=2) + "\n")
    summary = summarize_results(results)
    curves = learning_curves(results)
    answers = verdicts(summary, curves)
    table_md, details_md = _tables(config, summary, curves, answers)
    (out / "table.md").write_text(table_md)
    (out / "details.md").write_text(details_md)
    _plot_curves(config, results, out / "learning_curves.png", wall_clock=False)
    (out / "timings").mkdir(exist_ok=True)
    _plot_curves(config, results, out / "timings" / "learning_curves_wall_clock.png", wall_clock=True)
    (out / "timings" / "timings.json").write_text(json.dumps(jsonable(_timings(results, duration)), indent=2) + "\n")
    config_json = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(config).items()}
    config_json.pop("out")
    for key in ("executor", "address", "num_cpus"):  # (how the jobs were spread does not change the result)
        config_json.pop(key)
    report = {
        "layout": RESULTS_LAYOUT,
        "config": config_json,
        "conditions": {c: CONDITION_SPECS[c][1] for c in CONDITIONS},
        "held_out_conditions": list(HELD_OUT_CONDITIONS),
        "variants": {k: asdict(v) for k, v in VARIANTS.items()},
        "jobs": [{"name": r["name"], "policy": r["policy"], "seed": r["job"]["seed"]} for r in results],
        "summary": _summary_json(summary),
        "learning_curves": curves,
        "verdicts": answers,
    }
    (out / "results.json").write_text(json.dumps(jsonable(report), indent=2) + "\n")
    log(table_md)
    log(f"wrote {out / 'table.md'}, {out / 'details.md'}, {out / 'results.json'}, {out / 'learning_curves.png'}, "
        f"{out / 'timings'}/ (wall clock: {duration / 60:.1f} min)")  # fmt: skip
    return report
