"""``puma-impedance robustness``: the controllers on thousands of plants that differ from their nominal model.

The paper claims robustness to model uncertainty but shows one nominal run.  This study
runs each controller over ``N`` episodes of the env's domain randomization (motor R, L,
Km = Kb +-30 %, link masses +-20 %, wall 2,000-20,000 N/m and +-2 cm by default; every range
configurable), with the sensor noise off and on, while the controllers keep their nominal
models.  Episode ``k`` is reset with seed ``seed + k`` for every controller and noise
setting, so the comparison is paired (the same plants, the same noise draws).

**Batched.** Episodes run in fixed chunks of ``chunk_size`` consecutive seeds on the batched
vector env (one Pinocchio model per env) with one batched controller per chunk
(:func:`puma_impedance_env.evaluation.run_batched_episodes`; each episode equals its single-env
run to rounding).  Chunks are independent jobs, in process or through Ray (``--address``
joins a cluster, ``--workers`` starts a local one); their composition is fixed, so the
result does not depend on how they were spread.  The command keeps each finished chunk in
``OUT/.partial/`` until the study is written: rerunning an interrupted study (the same command)
runs only the chunks that had not finished, with the same result.

**Statistics** per controller and noise setting, over the episodes: mean with its 95 %
Student-t interval, percentiles 5/50/95/99 and the worst case of every metric; failure
probabilities with exact (Clopper-Pearson) 95 % intervals: terminated early, any motor
saturated more than 5 % of the time, peak contact force above ``force_bound``, RMS tracking
error above ``error_bound``; per randomized parameter, Spearman's rank correlation with the
RMS tracking error (which parameter drives it), with scatter plots of the error against the
wall stiffness, the resistance and the motor constant; and, per parameter, the probability of
any failure in five equal-count groups of its range (where robustness ends).

The **tracking error** holds each controller to what it is designed to follow (the registry's
``tracks``): the paper's FS controller to its reference model (22) ``xr``, which lags ``x_t`` by
design; the voltage law (9) and FS with feedforward to the target impedance ``x_t`` itself.
Both RMS errors are in the tables too.

Writes ``robustness.json`` (settings and statistics), ``robustness.md`` (tables),
``episodes.csv`` (one row per episode: metrics and plant), ``robustness.png`` (box plots)
and ``parameters.png`` (the scatter plots); no timings (the files regenerate identically).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from puma_impedance_env.reporting import (
    clopper_pearson,
    format_value,
    markdown_table,
    mean_ci,
    percentiles,
    rank_correlation,
    write_json,
)
from puma_impedance_env.validation import integer

from ..registry import CONTROLLERS, make_controller
from .jobs import EXECUTORS, PARTIAL, JobStore, run_jobs, run_stored_jobs
from .options import OVERWRITE_HELP, CommandError, episode_count, output_path, positive_float, positive_int, seed_int, write_outputs

__all__ = [
    "STUDY",
    "SUMMARY_METRICS",
    "FAILURES",
    "PARAMETERS",
    "Chunk",
    "run_chunk",
    "plan_chunks",
    "summarize",
    "run_robustness",
    "add_parser",
]

#: the registered controllers the study runs by default
STUDY: tuple[str, ...] = ("fs", "fs_ff", "fs_no_corrective", "voltage")
#: defaults of the study
DEFAULT_EPISODES = 1000
DEFAULT_SEED = 1000
#: episodes per batched job: large enough that the batched env's per-call cost is spread thin
DEFAULT_CHUNK = 200
#: a motor counts as saturating when it is at the rail more than this share of the steps (%)
SATURATION_LIMIT = 5.0
#: failure bounds: peak contact force (N) and RMS ||x - xr|| (m)
DEFAULT_FORCE_BOUND = 150.0
DEFAULT_ERROR_BOUND = 5e-3

#: scalar metrics of an episode: (key, label, scale, unit, worst is the largest)
SUMMARY_METRICS: tuple[tuple[str, str, float, str, bool], ...] = (
    ("tracking_error", "RMS tracking error (what the controller is designed to follow)", 1e3, "mm", True),
    ("rms_error_reference", "RMS \\|x - xr\\|", 1e3, "mm", True),
    ("rms_error_target", "RMS \\|x - x_t\\|", 1e3, "mm", True),
    ("max_error_reference", "max \\|x - xr\\|", 1e3, "mm", True),
    ("rms_orientation_error", "RMS orientation error", 1e3, "mrad", True),
    ("peak_force", "peak contact force", 1.0, "N", True),
    ("mean_force", "mean contact force (in contact)", 1.0, "N", True),
    ("max_saturation_percent", "time saturated (worst motor)", 1.0, "%", True),
    ("max_voltage_any", "max \\|v\\| (any joint)", 1.0, "V", True),
    ("mean_voltage_step", "mean \\|u(k+1) - u(k)\\|", 1.0, "V", True),
    ("return", "episode return", 1.0, "-", False),
)
#: failure events: (key, label)
FAILURES: tuple[tuple[str, str], ...] = (
    ("terminated", "terminated early"),
    ("saturating", f"a motor saturated > {SATURATION_LIMIT:g} % of the time"),
    ("force_above", "peak contact force above the bound"),
    ("error_above", "RMS tracking error above the bound"),
)
#: the event "any of the failures above"
ANY_FAILURE = "any failure"
#: bins of the failure probability against each parameter (equal counts of episodes)
RANGE_BINS = 5
#: the sensor-noise settings: off, on, or both in turn
NOISE_SETTINGS: tuple[str, ...] = ("off", "on", "both")
#: the randomization ranges the command line can set (fields of DomainRandomization) and their help
RANGE_OPTIONS: tuple[tuple[str, str], ...] = (
    ("resistance", "factor on each motor's R"),
    ("inductance", "factor on each motor's L"),
    ("motor_constant", "factor on each motor's Km = Kb"),
    ("link_mass", "factor on each link's mass and inertia"),
    ("wall_stiffness", "factor on the nominal wall stiffness"),
    ("wall_position", "offset of the wall (m)"),
)
#: randomized parameters, as factors on the nominal (wall stiffness in N/m, wall offset in m): (key, label)
PARAMETERS: tuple[tuple[str, str], ...] = (
    ("resistance", "R factor (mean over motors)"),
    ("inductance", "L factor (mean over motors)"),
    ("motor_constant", "Km = Kb factor (mean over motors)"),
    ("link_mass", "link mass factor (mean over links)"),
    ("wall_stiffness", "wall stiffness (N/m)"),
    ("wall_offset", "wall offset (m)"),
)


@dataclass(frozen=True)
class Chunk:
    """One job: consecutive seeds of one controller and noise setting, run as one batch.

    :param controller: a registered controller name.
    :param noise: sensor noise on.
    :param seeds: the episodes' reset seeds.
    :param randomization: the randomization ranges (``DomainRandomization`` overrides).
    """

    controller: str
    noise: bool
    seeds: tuple[int, ...]
    randomization: tuple[tuple[str, Any], ...]

    @property
    def setting(self) -> str:
        return "noise on" if self.noise else "noise off"

    def describe(self) -> str:
        return f"{self.controller}, {self.setting}, seeds {self.seeds[0]}-{self.seeds[-1]}"

    @property
    def name(self) -> str:
        """The chunk's file name in a :class:`~.jobs.JobStore` (the ranges are checked by the store's equality)."""
        return f"{self.controller}_noise-{'on' if self.noise else 'off'}_seeds-{self.seeds[0]}-{self.seeds[-1]}"


def _factors(parameters: Any, nominal: Any) -> dict[str, float]:
    """The randomized parameters of a plant relative to the nominal one."""
    m, n = parameters.motor, nominal.motor
    return {
        "resistance": float(np.mean(m.R / n.R)),
        "inductance": float(np.mean(m.L / n.L)),
        "motor_constant": float(np.mean(m.Km / n.Km)),
        "link_mass": float(np.mean(parameters.link_mass_scale)),
        "wall_stiffness": float(parameters.wall.stiffness),
        "wall_offset": float(parameters.wall.position - nominal.wall.position),
    }


def run_chunk(chunk: Chunk) -> list[dict[str, Any]]:
    """Run a chunk (a batched vector env, one batched controller); one row of metrics and plant per episode."""
    from gymnasium.vector import AutoresetMode

    from puma_impedance_env import PumaImpedanceVectorEnv
    from puma_impedance_env.evaluation import episode_metrics, reference_positions_batch, run_batched_episodes

    # NumPy's and BLAS's kernels round a batch row by row alike only in pairs (a lone row, or the last of an odd
    # batch, takes another path): an odd chunk runs with a copy of its last episode beside it, so that no
    # episode's result depends on the width of its chunk
    seeds = chunk.seeds + chunk.seeds[-1:] * (len(chunk.seeds) % 2)
    venv = PumaImpedanceVectorEnv(
        len(seeds),
        autoreset_mode=AutoresetMode.DISABLED,
        randomization=dict(chunk.randomization),
        sensor_noise=chunk.noise,
    )
    controller = make_controller(chunk.controller, venv)
    records = run_batched_episodes(venv, controller, seeds)
    references = reference_positions_batch(records)
    nominal = venv.config.nominal_plant
    rows = []
    for seed, record, xr, plant in zip(chunk.seeds, records, references, venv.plant_parameters):
        m = episode_metrics(record, reference=xr)
        row: dict[str, Any] = {"controller": chunk.controller, "setting": chunk.setting, "seed": int(seed)}
        for key, *_ in SUMMARY_METRICS:
            if key in m:
                row[key] = m[key]
        tracked = CONTROLLERS[chunk.controller].tracks
        row["tracking_error"] = m["rms_error_reference"] if tracked == "reference" else m["rms_error_target"]
        row["tracks"] = tracked
        row["max_saturation_percent"] = float(max(m["saturation_percent"]))
        row["max_voltage_any"] = float(max(m["max_voltage"]))
        row["steps"] = int(m["steps"])
        row["termination_reason"] = m["termination_reason"]
        row.update(_factors(plant, nominal))
        rows.append(row)
    venv.close()
    return rows


def plan_chunks(
    controllers: Sequence[str], settings: Sequence[bool], episodes: int, seed: int, chunk_size: int, randomization: dict
) -> list[Chunk]:
    """The study's jobs: per controller and noise setting, the seeds ``seed ... seed + episodes - 1`` in fixed chunks."""
    ranges = tuple(sorted(randomization.items()))
    seeds = [seed + k for k in range(episodes)]
    return [
        Chunk(name, noisy, tuple(seeds[i : i + chunk_size]), ranges)
        for noisy in settings
        for name in controllers
        for i in range(0, episodes, chunk_size)
    ]


def _events(row: dict[str, Any], force_bound: float, error_bound: float) -> dict[str, bool]:
    """An episode's failures; a value that is not finite counts as beyond its bound (``not value <= bound``)."""
    return {
        "terminated": bool(row["termination_reason"]),
        "saturating": not row["max_saturation_percent"] <= SATURATION_LIMIT,
        "force_above": not row["peak_force"] <= force_bound,
        "error_above": not row["tracking_error"] <= error_bound,
    }


def summarize(rows: Sequence[dict[str, Any]], force_bound: float, error_bound: float, bins: int = RANGE_BINS) -> dict[str, Any]:
    """The statistics of one controller and noise setting over its episodes (see the module doc)."""
    out: dict[str, Any] = {"episodes": len(rows), "metrics": {}, "failures": {}, "rank_correlation": {}}
    for key, _, _, _, worst_high in SUMMARY_METRICS:
        values = [r[key] for r in rows if r.get(key) is not None and math.isfinite(r[key])]
        if not values:
            continue
        est = mean_ci(values)
        entry = {"mean": est.mean, "ci95": est.half_width, "std": est.std, "n": est.n}
        entry.update(percentiles(values))
        entry["worst"] = float(max(values) if worst_high else min(values))
        out["metrics"][key] = entry
    events = [_events(r, force_bound, error_bound) for r in rows]
    for key, _ in FAILURES:
        out["failures"][key] = clopper_pearson(sum(e[key] for e in events), len(events)).as_dict()
    finite = [r for r in rows if math.isfinite(r["tracking_error"])]  # (the others count as failures above)
    error = [r["tracking_error"] for r in finite]
    for key, _ in PARAMETERS:
        out["rank_correlation"][key] = rank_correlation([r[key] for r in finite], error)
    failed = [any(e.values()) for e in events]
    out["failure_by_range"] = failure_by_range(rows, failed, bins)
    out["failure_onset"] = failure_onset(rows, failed)
    return out


def failure_onset(rows: Sequence[dict[str, Any]], failed: Sequence[bool]) -> dict[str, dict[str, float | None]]:
    """Per parameter: the smallest and largest value among the episodes with a failure and among those without.

    In a one-parameter sweep (every other parameter nominal) these bracket where the controller
    starts failing (e.g. no failure up to ``passed_max``, failures from ``failed_min`` on).
    """
    out: dict[str, dict[str, float | None]] = {}
    for key, _ in PARAMETERS:
        bad = [r[key] for r, f in zip(rows, failed) if f]
        good = [r[key] for r, f in zip(rows, failed) if not f]
        out[key] = {"failed_min": min(bad, default=None), "failed_max": max(bad, default=None),
                    "passed_min": min(good, default=None), "passed_max": max(good, default=None)}  # fmt: skip
    return out


def failure_by_range(rows: Sequence[dict[str, Any]], failed: Sequence[bool], bins: int = RANGE_BINS) -> dict[str, Any]:
    """Per randomized parameter: the episodes sorted by it, cut into ``bins`` groups of equal count, and in each
    the parameter's range and the probability of any failure with its exact 95 % interval (where robustness ends).

    :param rows: the episodes (their parameters).
    :param failed: per episode, whether any failure event occurred.
    """
    out: dict[str, Any] = {}
    n = len(rows)
    for key, _ in PARAMETERS:
        values = np.array([r[key] for r in rows], dtype=float)
        order = np.argsort(values, kind="stable")
        groups = []
        # (a parameter held constant is one group: splitting its episodes would only split them by seed)
        for part in np.array_split(order, 1 if np.all(values == values[0]) else min(bins, n)):
            if len(part) == 0:
                continue
            k = int(sum(failed[i] for i in part.tolist()))
            groups.append({"low": float(values[part].min()), "high": float(values[part].max()),
                           **clopper_pearson(k, len(part)).as_dict()})  # fmt: skip
        out[key] = groups
    return out


def study_settings(
    episodes: int = DEFAULT_EPISODES,
    seed: int = DEFAULT_SEED,
    noise: str = "both",
    randomization: dict[str, Any] | None = None,
    controllers: Sequence[str] = STUDY,
    chunk_size: int = DEFAULT_CHUNK,
    force_bound: float = DEFAULT_FORCE_BOUND,
    error_bound: float = DEFAULT_ERROR_BOUND,
    range_bins: int = RANGE_BINS,
) -> tuple[dict[str, Any], list[bool]]:
    """A study's settings, checked, as ``robustness.json`` records them (everything but its ``summary``), and its
    noise settings (``False``: off, ``True``: on).  The arguments are :func:`run_robustness`'s."""
    from puma_impedance_env import DomainRandomization, SensorNoise

    episodes = integer(episodes, "episodes", minimum=1)
    seed = integer(seed, "seed", minimum=0)
    chunk_size = integer(chunk_size, "chunk_size", minimum=1)
    range_bins = integer(range_bins, "range_bins", minimum=1)
    range_bins = min(range_bins, episodes)  # (the groups are of at least one episode; the record says how many)
    if noise not in NOISE_SETTINGS:
        raise ValueError(f"noise must be 'off', 'on' or 'both', got {noise!r}")
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown or not controllers or len(set(controllers)) != len(controllers):
        raise ValueError(
            f"controllers must be one or more distinct registered names ({', '.join(CONTROLLERS)}), got {list(controllers)}"
        )
    ranges = DomainRandomization.coerce(randomization or True)
    header = {
        "episodes": episodes,
        "seed": seed,
        "chunk_size": chunk_size,
        "controllers": list(controllers),
        "randomization": {f: getattr(ranges, f) for f in ranges.__dataclass_fields__},
        "sensor_noise": SensorNoise().__dict__,
        "saturation_limit_percent": SATURATION_LIMIT,
        "force_bound": force_bound,
        "error_bound": error_bound,
        "range_bins": range_bins,
    }
    return header, {"off": [False], "on": [True], "both": [False, True]}[noise]


def refuse_other_settings(out: Path, header: dict[str, Any], settings: Sequence[bool]) -> None:
    """Before a study runs: a ``robustness.json`` in ``out`` recorded with other settings (or noise columns) would
    be refused after the run, so :class:`CommandError` names the settings that differ now, before any episode.

    :param out: the output folder.
    :param header, settings: :func:`study_settings` of the study to run.
    """
    path = Path(out).expanduser() / "robustness.json"
    if not path.is_file():
        return
    try:
        recorded = json.loads(path.read_text())
        recorded_columns = list(recorded["summary"])
    except (ValueError, KeyError, TypeError):
        return  # (not a study this command wrote: the run's byte comparison decides)
    new = json.loads(json.dumps(header))
    differ = [f"{key} {recorded.get(key)!r} -> {value!r}" for key, value in new.items() if recorded.get(key) != value]
    recorded_noise = list(dict.fromkeys(column.split("|", 1)[-1] for column in recorded_columns))
    noise = ["noise on" if noisy else "noise off" for noisy in settings]
    if recorded_noise != noise:
        differ.append(f"{' and '.join(recorded_noise)} -> {' and '.join(noise)}")
    if differ:
        raise CommandError(f"--out {out} holds a study with other settings ({'; '.join(differ)}): nothing run; "
                           "choose another --out, or --overwrite")  # fmt: skip


def run_robustness(
    out: Path,
    episodes: int = DEFAULT_EPISODES,
    seed: int = DEFAULT_SEED,
    noise: str = "both",
    randomization: dict[str, Any] | None = None,
    controllers: Sequence[str] = STUDY,
    chunk_size: int = DEFAULT_CHUNK,
    executor: str = "serial",
    address: str | None = None,
    workers: int | None = None,
    force_bound: float = DEFAULT_FORCE_BOUND,
    error_bound: float = DEFAULT_ERROR_BOUND,
    progress: bool = False,
    range_bins: int = RANGE_BINS,
    store: Path | None = None,
) -> dict[str, Any]:
    """Run the study and write its files into ``out`` (see the module doc); returns the JSON payload.

    :param out: output directory.
    :param episodes: episodes per controller and noise setting.
    :param seed: first reset seed (episode ``k`` uses ``seed + k``).
    :param noise: ``"off"``, ``"on"`` or ``"both"``.
    :param randomization: overrides of :class:`puma_impedance_env.DomainRandomization`.
    :param controllers: registered controller names.
    :param chunk_size: episodes per batched job.
    :param executor: ``"serial"`` or ``"ray"``.
    :param address: a Ray cluster to join (implies ``"ray"``).
    :param workers: CPUs of a local Ray cluster.
    :param force_bound: the peak-force failure bound (N).
    :param error_bound: the failure bound on the RMS tracking error (m).
    :param progress: a progress bar over the jobs.
    :param range_bins: groups of the failure probability against each parameter (at most ``episodes``).
    :param store: a folder that keeps each finished chunk (:class:`~.jobs.JobStore`): a rerun of an interrupted study
        reuses them, the results unchanged.  ``None``: none kept.
    """
    header, settings = study_settings(episodes, seed, noise, randomization, controllers, chunk_size, force_bound,
                                      error_bound, range_bins)  # fmt: skip
    controllers, overrides, range_bins = header["controllers"], header["randomization"], header["range_bins"]
    chunks = plan_chunks(controllers, settings, header["episodes"], header["seed"], header["chunk_size"], overrides)
    if store is None:
        results = run_jobs(run_chunk, chunks, executor, address, workers, progress=progress)
    else:
        results = run_stored_jobs(run_chunk, chunks, JobStore(store), executor, address, workers, progress=progress,
                                  log=lambda line: print(f"robustness: {line}") if line.startswith("reusing") else None)  # fmt: skip
    grouped: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for chunk, rows in zip(chunks, results):
        grouped.setdefault((chunk.controller, chunk.setting), []).extend(rows)
    summary = {f"{name}|{setting}": summarize(rows, force_bound, error_bound, range_bins)
               for (name, setting), rows in grouped.items()}  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    payload = {**header, "summary": summary}
    write_json(out / "robustness.json", payload)
    (out / "episodes.csv").write_text(_csv([r for rows in grouped.values() for r in rows]))
    (out / "robustness.md").write_text(_tables(payload, grouped))
    _boxplots(out / "robustness.png", grouped, overrides)
    _parameter_plots(out / "parameters.png", grouped)
    return payload


# --- output ---------------------------------------------------------------------------------
def _csv(rows: Sequence[dict[str, Any]]) -> str:
    if not rows:
        return ""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buffer.getvalue()


def _label(name: str, setting: str) -> str:
    return f"{CONTROLLERS[name].label}, {setting}"


def _tables(payload: dict[str, Any], grouped: dict) -> str:
    columns = list(grouped)
    summary = payload["summary"]
    n = payload["episodes"]
    lines = [
        f"# Robustness over {n} randomized plants per column\n",
        f"Randomization: {payload['randomization']}; sensor noise (on): {payload['sensor_noise']}. "
        f"Episode k is reset with seed {payload['seed']} + k in every column (paired). Errors over t > 1 s. "
        "Generated by `puma-impedance robustness` (see `controllers/experiments/robustness.py`).\n",
        "## Mean ± 95 % CI\n",
    ]
    header = ["metric", "unit"] + [_label(*c) for c in columns]
    rows = []
    for key, label, scale, unit, _ in SUMMARY_METRICS:
        cells = []
        for c in columns:
            e = summary[f"{c[0]}|{c[1]}"]["metrics"].get(key)
            cells.append("–" if e is None else f"{format_value(e['mean'], scale)} ± {format_value(e['ci95'], scale, 2)}")
        rows.append([label, unit] + cells)
    lines.append(markdown_table(header, rows))
    lines.append("## Tails: median [5th, 95th percentile], 99th percentile, worst\n")
    rows = []
    for key, label, scale, unit, _ in SUMMARY_METRICS:
        cells = []
        for c in columns:
            e = summary[f"{c[0]}|{c[1]}"]["metrics"].get(key)
            cells.append(
                "–"
                if e is None
                else f"{format_value(e['p50'], scale)} [{format_value(e['p5'], scale)}, {format_value(e['p95'], scale)}]"
                f"; {format_value(e['p99'], scale)}; {format_value(e['worst'], scale)}"
            )
        rows.append([label, unit] + cells)
    lines.append(markdown_table(header, rows))
    lines.append(
        f"## Failure probability, % [exact 95 % CI] (force bound {payload['force_bound']:g} N, "
        f"error bound {1e3 * payload['error_bound']:g} mm)\n"
    )
    rows = []
    for key, label in FAILURES:
        cells = []
        for c in columns:
            f = summary[f"{c[0]}|{c[1]}"]["failures"][key]
            cells.append(f"{100 * f['p']:.1f} [{100 * f['ci_low']:.1f}, {100 * f['ci_high']:.1f}]")
        rows.append([label] + cells)
    lines.append(markdown_table(["event"] + header[2:], rows))
    lines.append("## What drives the error: Spearman rank correlation of the RMS tracking error with each parameter\n")
    rows = []
    for key, label in PARAMETERS:
        cells = []
        for c in columns:
            r = summary[f"{c[0]}|{c[1]}"]["rank_correlation"][key]
            cells.append("–" if not math.isfinite(r["rho"]) else f"{r['rho']:+.2f} (p {r['p_value']:.1g})")
        rows.append([label] + cells)
    lines.append(markdown_table(["parameter"] + header[2:], rows))
    lines.append(
        f"## Where robustness ends: probability of any failure, % [exact 95 % CI], against each parameter\n\n"
        f"The episodes of a column sorted by the parameter and cut into {payload['range_bins']} groups of equal count; a cell is "
        "the group's range of the parameter and its failure probability."
        + (" Noise-off columns (the noise-on ones are in robustness.json, `failure_by_range`).\n"
           if any(c[1] == "noise off" for c in columns) and any(c[1] == "noise on" for c in columns) else "\n")
    )
    shown = [c for c in columns if c[1] == "noise off"] or columns
    for c in shown:
        ranges = summary[f"{c[0]}|{c[1]}"]["failure_by_range"]
        width = max(len(v) for v in ranges.values())
        rows = []
        for key, label in PARAMETERS:
            scale, digits = (1e-3, 3) if key == "wall_stiffness" else (1e3, 3) if key == "wall_offset" else (1.0, 3)
            cells = [f"{format_value(g['low'], scale, digits)}–{format_value(g['high'], scale, digits)}: "
                     f"{100 * g['p']:.0f} [{100 * g['ci_low']:.0f}, {100 * g['ci_high']:.0f}]" for g in ranges[key]]  # fmt: skip
            rows.append([label.replace("(N/m)", "(kN/m)").replace("(m)", "(mm)")] + cells + [""] * (width - len(cells)))
        lines.append(f"### {_label(*c)}\n")
        lines.append(markdown_table(["parameter"] + [f"group {i + 1}" for i in range(width)], rows))
    lines.append("## Failure onset: each parameter's range over the episodes without any failure and over those with one\n\n"
                 "In a one-parameter sweep (the other parameters nominal) this brackets where failures begin.\n")  # fmt: skip
    rows = []
    for key, label in PARAMETERS:
        scale = 1e-3 if key == "wall_stiffness" else 1e3 if key == "wall_offset" else 1.0
        cells = []
        for c in shown:
            o = summary[f"{c[0]}|{c[1]}"]["failure_onset"][key]

            def span(lo: float | None, hi: float | None) -> str:
                return "none" if lo is None else f"{format_value(lo, scale)}–{format_value(hi, scale)}"

            cells.append(f"passed {span(o['passed_min'], o['passed_max'])}; failed {span(o['failed_min'], o['failed_max'])}")
        rows.append([label.replace("(N/m)", "(kN/m)").replace("(m)", "(mm)")] + cells)
    lines.append(markdown_table(["parameter"] + [_label(*c) for c in shown], rows))
    return "\n".join(lines)


def _boxplots(path: Path, grouped: dict, ranges: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (
        ("tracking_error", "RMS tracking error (mm)", 1e3),
        ("rms_error_target", "RMS |x - x_t| (mm)", 1e3),
        ("peak_force", "peak contact force (N)", 1.0),
        ("max_saturation_percent", "time saturated, worst motor (%)", 1.0),
    )
    columns = list(grouped)
    labels = [f"{CONTROLLERS[n].label}\n{s}" for n, s in columns]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.4))
    for ax, (key, title, scale) in zip(axes, panels):
        data = [np.array([r[key] for r in grouped[c]], dtype=float) * scale for c in columns]
        ax.boxplot(data, showmeans=True, whis=(1, 99), flierprops={"markersize": 2})
        ax.set_xticks(range(1, len(columns) + 1), labels, rotation=35, ha="right", fontsize=7)
        ax.set_title(title, fontsize=10)
        if key.startswith("rms"):
            ax.set_yscale("log")
    n = len(next(iter(grouped.values())))
    fig.suptitle(f"Robustness over {n} randomized plants per column (whiskers: 1st-99th percentile)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)


def _parameter_plots(path: Path, grouped: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (("wall_stiffness", "wall stiffness (N/m)"), ("resistance", "R factor (mean over motors)"),
              ("motor_constant", "Km = Kb factor (mean over motors)"))  # fmt: skip
    names = sorted({name for name, setting in grouped if setting == "noise off"}, key=list(CONTROLLERS).index)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2))
    for ax, (key, title) in zip(axes, panels):
        for k, name in enumerate(names):
            rows = grouped.get((name, "noise off"), [])
            ax.scatter([r[key] for r in rows], [1e3 * r["tracking_error"] for r in rows], s=4, alpha=0.5,
                       color=f"C{k}", label=CONTROLLERS[name].label)  # fmt: skip
        ax.set(xlabel=title, ylabel="RMS tracking error (mm)", yscale="log")
        if key == "wall_stiffness":
            ax.set_xscale("log")
        ax.grid(alpha=0.3)
    if names:
        axes[0].legend(fontsize=8, markerscale=3)
    else:  # (a study run with the noise on only)
        axes[0].text(0.5, 0.5, "no noise-off episodes in this study", ha="center", transform=axes[0].transAxes)
    fig.suptitle("What drives the error (noise off): RMS tracking error (xr for FS, x_t for FS with feedforward and the "
                 "voltage law) against the randomized parameters", fontsize=10)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)


# --- command line ------------------------------------------------------------------------------
def _range(values: list[float] | None) -> tuple[float, float] | None:
    return None if values is None else (float(values[0]), float(values[1]))


def add_parser(sub: argparse._SubParsersAction) -> None:
    from puma_impedance_env.randomization import DomainRandomization

    p = sub.add_parser(
        "robustness",
        help="controllers on randomized plants (model uncertainty): tails, failure probabilities, what drives the error",
        description=__doc__.split("\n\n")[1].replace("\n", " "),
    )
    p.add_argument("--out", type=output_path, default="docs/robustness", help="output directory (default: %(default)s)")
    p.add_argument("--episodes", type=episode_count, default=DEFAULT_EPISODES,
                   help="episodes (plants) per controller and noise setting (default: %(default)s)")  # fmt: skip
    p.add_argument("--seed", type=seed_int, default=DEFAULT_SEED, help="first reset seed (default: %(default)s)")
    p.add_argument("--noise", choices=NOISE_SETTINGS, default="both", help="sensor noise setting(s) (default: %(default)s)")
    p.add_argument("--controllers", default=",".join(STUDY),
                   help=f"registered controllers, comma-separated (default: %(default)s; known: {', '.join(CONTROLLERS)})")  # fmt: skip
    p.add_argument("--chunk-size", type=positive_int, default=DEFAULT_CHUNK, help="episodes per batched job (default: %(default)s)")
    p.add_argument("--executor", choices=EXECUTORS, default=None,
                   help="run the jobs in process or through Ray (default: serial, or ray with --workers or --address)")
    p.add_argument("--workers", type=positive_int, default=None, help="CPUs of a local Ray cluster (implies --executor ray)")
    p.add_argument("--address", default=None, help="an existing Ray cluster to spread the jobs over (implies --executor ray)")
    p.add_argument("--force-bound", type=positive_float, default=DEFAULT_FORCE_BOUND, help="failure bound on the peak force, N (default: %(default)s)")
    p.add_argument("--error-bound", type=positive_float, default=1e3 * DEFAULT_ERROR_BOUND,
                   help="failure bound on the RMS tracking error (|x - xr| for FS, |x - x_t| for FS with "
                   "feedforward and the voltage law), mm (default: %(default)s)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--range-bins", type=positive_int, default=RANGE_BINS,
                   help="groups of equal count of the failure probability against each parameter (default: %(default)s)")
    p.add_argument("--overwrite", action="store_true",
                   help=OVERWRITE_HELP + "; an --out holding a study with other settings is refused before it runs")
    ranges = DomainRandomization()
    g = p.add_argument_group("randomization ranges (relative factors unless noted)")
    for name, what in RANGE_OPTIONS:
        lo, hi = getattr(ranges, name)
        g.add_argument("--" + name.replace("_", "-"), nargs=2, type=float, metavar=("LO", "HI"),
                       help=f"{what} (default: {lo:g} {hi:g})")  # fmt: skip
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    overrides = {}
    for name, _ in RANGE_OPTIONS:
        value = _range(getattr(args, name))
        if value is not None:
            overrides[name] = value
    controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    if args.address is not None and args.workers is not None:
        raise CommandError("--workers sizes a local Ray cluster: not with --address (the cluster's CPUs serve)")
    if args.executor == "serial" and (args.workers or args.address):
        raise CommandError(f"--executor serial runs in process: not with {'--workers' if args.workers else '--address'}")
    executor = "ray" if (args.workers or args.address) else (args.executor or "serial")
    out = Path(args.out)
    if not args.overwrite:
        refuse_other_settings(out, *study_settings(args.episodes, args.seed, args.noise, overrides, controllers,
                                                   args.chunk_size, args.force_bound, args.error_bound / 1e3,
                                                   range_bins=args.range_bins))  # fmt: skip
    partial = out / PARTIAL  # (each finished chunk, kept until the study is written: a rerun after Ctrl-C reuses them)
    ran = []

    def produce(folder: Path) -> dict[str, Any]:
        payload = run_robustness(
            folder, args.episodes, args.seed, args.noise, overrides, controllers, args.chunk_size, executor, args.address,
            args.workers, args.force_bound, args.error_bound / 1e3, progress=not args.no_progress,
            range_bins=args.range_bins, store=partial,
        )  # fmt: skip
        ran.append(True)
        return payload

    try:
        payload = write_outputs(out, produce, args.overwrite)
    finally:
        if ran:  # (the study is written, or kept beside out: the chunks have served)
            shutil.rmtree(partial, ignore_errors=True)
    print((out / "robustness.md").read_text())
    print(f"{payload['episodes']} episodes per column; wrote {out}/")
    return 0
