"""Evaluation of classical, residual and pure-RL policies on held-out seeds, with confidence intervals.

Each episode runs at 1 kHz through :func:`puma_impedance_env.evaluation.run_episode`
(trained agents as :class:`~agents.residual.ResidualPolicy`), and its metrics are
:func:`~puma_impedance_env.evaluation.episode_metrics` (the reproduction table), with
the per-motor lists also summarized as scalars (``<name>_mean``, ``<name>_max``).
Episode ``j`` is reset with seed ``HELD_OUT_SEED + seed + j``.  On the nominal
condition the env is deterministic (no randomization, no sensor noise), so every
episode of a deterministic policy is the same and the interval over episodes is 0.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import gymnasium as gym

from puma_impedance_env.evaluation import Policy, episode_metrics, run_batched_episodes, run_episode

from puma_impedance_env.registration import REGISTRATION

from .envs import CONDITIONS, HELD_OUT_SEED, condition_kwargs, make_env
from controllers.registry import CONTROLLERS, make_controller

from .residual import ResidualPolicy
from puma_impedance_env.reporting import Estimate, mean_ci
from puma_impedance_env.reporting import markdown_table as _markdown_table
from puma_impedance_env.validation import integer

__all__ = [
    "TABLE_METRICS",
    "PolicyFactory",
    "policy_factory",
    "scalar_metrics",
    "evaluate_episodes",
    "summarize",
    "markdown_table",
    "evaluate_to_files",
    "jsonable",
]

PolicyFactory = Callable[[gym.Env], Policy]
#: env steps of an evaluation episode: the registered env's time limit (4 s at 1 kHz)
EPISODE_STEPS: int = REGISTRATION["max_episode_steps"]

#: metrics of the Markdown tables: key -> (column label, scale, digits).
TABLE_METRICS: dict[str, tuple[str, float, int]] = {
    "return": ("return", 1.0, 0),
    "rms_error_target": ("RMS \\|x−x_t\\| (mm)", 1e3, 2),
    "rms_error_reference": ("RMS \\|x−x_r\\| (mm)", 1e3, 2),
    "rms_orientation_error": ("RMS orient. (mrad)", 1e3, 2),
    "saturation_percent_mean": ("saturation (%)", 1.0, 1),
    "dominant_frequency_max": ("dom. freq. (Hz)", 1.0, 1),
    "mean_voltage_step": ("mean \\|Δu\\| (V)", 1.0, 2),
    "peak_force": ("peak force (N)", 1.0, 1),
}


def policy_factory(spec: str, base: str | None = None, algo: str | None = None) -> tuple[str, PolicyFactory]:
    """``(label, factory)`` for ``"fs"``, ``"voltage"`` or the path of a trained ``model.zip``.

    :param spec: the policy.
    :param base: for a model, replace the base recorded in its ``run.json`` (``"fs"``, ``"voltage"``, ``"none"``).
    :param algo: for a model without ``run.json`` (trained by the RL Zoo): its algorithm.
    """
    if spec in CONTROLLERS:
        if base is not None or algo is not None:
            raise ValueError(f"--{'base' if base is not None else 'algo'} applies to a trained model, not to a "
                             "classical controller")  # fmt: skip
        return spec, lambda env: make_controller(spec, env)
    path = Path(spec)
    if path.suffix != ".zip":
        raise ValueError(f"policy must be a controller ({', '.join(CONTROLLERS)}) or the path of a model .zip, got {spec!r}")
    from .training import load_run

    model, info = load_run(path, algo)
    kwargs = info.wrapper_kwargs()
    if base is not None:
        kwargs["base"] = base
    label = f"{info.algo} on {kwargs['base']} ({path})"
    return label, lambda env: ResidualPolicy(env, model, **kwargs)


def scalar_metrics(metrics: dict[str, Any]) -> dict[str, float]:
    """The numeric metrics of :func:`episode_metrics`; per-motor lists become ``<name>_mean`` and ``<name>_max``."""
    out: dict[str, float] = {}
    for key, value in metrics.items():
        if isinstance(value, bool) or value is None or isinstance(value, str):
            continue
        if isinstance(value, (list, tuple)):
            out[f"{key}_mean"] = float(sum(value) / len(value))
            out[f"{key}_max"] = float(max(value))
        else:
            out[key] = float(value)
    return out


def evaluate_episodes(
    factory: PolicyFactory, episodes: int, seed: int, condition: str, batched: bool = True
) -> list[dict[str, Any]]:
    """Per-episode metrics of a policy on held-out seeds (episode ``j``: ``HELD_OUT_SEED + seed + j``).

    :param factory: builds the policy on the evaluation env (with ``batched``: on the vector env
        of all the episodes, so the policy must take a batch, as the classical controllers and
        :class:`~agents.residual.ResidualPolicy` do).
    :param episodes: number of episodes (>= 1).
    :param seed: first held-out seed offset.
    :param condition: one of :data:`~agents.envs.CONDITIONS`.
    :param batched: run every episode at once on the batched env
        (:func:`~puma_impedance_env.evaluation.run_batched_episodes`: the same episodes as one
        by one, but not bit for bit: the batched kernel's states agree to about 1e-12 at first, a
        closed loop can amplify a float32 voltage that rounds the other way (about 1e-3 V late in an
        FS episode), and a torch agent answers a batch with its own rounding; the metrics agree to
        about 1e-5 relative); ``False``: one single env, episode after episode.
    """
    episodes = integer(episodes, "episodes", minimum=1)
    kwargs = condition_kwargs(condition)
    seeds = [HELD_OUT_SEED + int(seed) + j for j in range(int(episodes))]
    if batched:
        from gymnasium.vector import AutoresetMode

        from puma_impedance_env.vector_env import PumaImpedanceVectorEnv

        venv = PumaImpedanceVectorEnv(len(seeds), max_episode_steps=EPISODE_STEPS, autoreset_mode=AutoresetMode.DISABLED,
                                      **kwargs)  # fmt: skip
        records = run_batched_episodes(venv, factory(venv), seeds)
        venv.close()
    else:
        env = make_env(kwargs)
        policy = factory(env)
        records = [run_episode(env, policy, seed=s) for s in seeds]
        env.close()
    rows = []
    for episode_seed, record in zip(seeds, records):
        metrics = episode_metrics(record, timing=False)  # (a batch has no per-episode wall clock)
        metrics.update(scalar_metrics(metrics))
        metrics["seed"] = episode_seed
        rows.append(metrics)
    return rows


def summarize(rows: Iterable[dict[str, Any]], keys: Sequence[str] | None = None) -> dict[str, Estimate]:
    """Mean and 95 % CI of each scalar metric over rows (episodes, or per-seed means).

    :param rows: dicts of metrics.
    :param keys: metrics to summarize; default every scalar present in all rows.
    """
    rows = list(rows)
    if not rows:
        return {}
    if keys is None:  # (the episode's seed identifies it: not a metric)
        keys = [k for k in scalar_metrics(rows[0]) if k != "seed" and all(k in scalar_metrics(r) for r in rows)]
    scalars = [scalar_metrics(r) for r in rows]
    return {k: mean_ci(s[k] for s in scalars) for k in keys}


def markdown_table(rows: Sequence[tuple[str, str, dict[str, Estimate]]], metrics: dict[str, tuple[str, float, int]] = TABLE_METRICS) -> str:
    """A Markdown table: one row per ``(policy label, condition, summary)``, ``mean ± 95 % CI`` cells.

    :param rows: the rows.
    :param metrics: columns (key -> (label, scale, digits)).
    """
    header = ["policy", "condition", "n"] + [label for label, _, _ in metrics.values()]
    body = []
    for label, condition, summary in rows:
        n = max((e.n for e in summary.values()), default=0)
        cells = [label, condition, str(n)]
        for key, (_, scale, digits) in metrics.items():
            estimate = summary.get(key)
            cells.append(estimate.format(scale, digits) if estimate is not None else "–")
        body.append(cells)
    return _markdown_table(header, body)


def jsonable(value: Any) -> Any:
    """``value`` with non-finite floats replaced by ``None`` (nested dicts, lists, tuples), for JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    return value


def evaluate_to_files(
    spec: str,
    episodes: int,
    seed: int,
    conditions: Sequence[str],
    out: Path | None = None,
    base: str | None = None,
    algo: str | None = None,
) -> tuple[dict[str, Any], str]:
    """Evaluate one policy on the given conditions; returns ``(JSON-able report, Markdown)`` and writes both to ``out``.

    :param spec: ``"fs"``, ``"voltage"`` or a model ``.zip``.
    :param episodes: episodes per condition.
    :param seed: held-out seed offset.
    :param conditions: names among :data:`~agents.envs.CONDITIONS`.
    :param out: folder for ``evaluation.json`` and ``evaluation.md`` (``None``: write nothing).
    :param base: override of a model's base.
    :param algo: algorithm of a model without ``run.json``.
    """
    for condition in conditions:
        if condition not in CONDITIONS:
            raise ValueError(f"condition must be one of {CONDITIONS}, got {condition!r}")
    label, factory = policy_factory(spec, base, algo)
    report: dict[str, Any] = {"policy": label, "episodes": int(episodes), "seed": int(seed), "conditions": {}}
    rows = []
    for condition in conditions:
        per_episode = evaluate_episodes(factory, episodes, seed, condition)
        summary = summarize(per_episode)
        report["conditions"][condition] = {
            "summary": {k: e.as_dict() for k, e in summary.items()},
            "episodes": per_episode,
        }
        rows.append((label, condition, summary))
    markdown = markdown_table(rows)
    report = jsonable(report)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "evaluation.json").write_text(json.dumps(report, indent=2))
        (out / "evaluation.md").write_text(markdown)
    return report, markdown
