"""The FS controller with the target's velocity fed forward (``fs_ff``) against the paper's law and two variants.

Runs the 4 s scenario (seed 0) on three walls: the nominal one (5 kN/m at 0.55 m), a
stiff close one (20 kN/m at 0.53 m) and a soft one (2 kN/m at 0.56 m), for

* ``fs``: the paper's law (20), reference model (22) driven by ``x_t``;
* ``fs_ff``: ``wp^d = x_t + (Kd/Kp) x_t'`` in the law and in (22) (``feedforward=True``);
* ``law only``: ``Kd x_t'`` in the law, (22) as in the paper (the adaptation sees the
  feedforward as uncertainty);
* ``with x_t''``: ``wp^d = x_t + (Kd x_t' + x_t'')/Kp`` in both (the full inverse of (22));

and the first three again with the faster adaptation ``Gamma = 1e-6`` (nominal wall).
Errors are over t > 1 s; ``xr`` in ``||x - xr||`` is the paper's reference model (22)
driven by the env's ``x_t`` (the reproduction's metric, the same for every run), so with
the feedforward it measures the paper's lag, not the controller's own reference.
Saturation is the worst motor's share of the whole episode (the feedforward's start from
rest saturates the first periods: ``first saturated .. last saturated`` gives the span).

    python benchmarks/feedforward.py [--json results.json] [--md docs/feedforward_table.md] [--overwrite]

``docs/feedforward.md`` discusses its output, committed as ``docs/feedforward_table.md``.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import gymnasium as gym
import numpy as np

from controllers import FourierSeriesImpedanceController
from controllers.experiments.options import check_writable_file, run_script, write_file
from puma_impedance_env.evaluation import episode_metrics, run_episode

#: wall -> env arguments
WALLS: dict[str, dict[str, float]] = {
    "nominal 5 kN/m at 0.55 m": {},
    "stiff 20 kN/m at 0.53 m": {"wall_stiffness": 20000.0, "wall_position": 0.53},
    "soft 2 kN/m at 0.56 m": {"wall_stiffness": 2000.0, "wall_position": 0.56},
}


class LawOnlyFeedforward(FourierSeriesImpedanceController):
    """``Kd x_t'`` in the law (20) only; the reference model (22) driven by ``x_t`` as in the paper."""

    def _reference_feedforward(self, dx_t: np.ndarray, ddx_t: np.ndarray) -> np.ndarray:
        return np.zeros_like(dx_t)


class AccelerationFeedforward(FourierSeriesImpedanceController):
    """``wp^d = x_t + (Kd x_t' + x_t'') / Kp`` in the law (20) and the reference model (22)."""

    def _law_feedforward(self, dx_t: np.ndarray, ddx_t: np.ndarray) -> np.ndarray:
        return self.kd * dx_t + ddx_t


#: variant -> (class, arguments)
VARIANTS: dict[str, tuple[type, dict[str, Any]]] = {
    "fs": (FourierSeriesImpedanceController, {}),
    "fs_ff": (FourierSeriesImpedanceController, {"feedforward": True}),
    "law only": (LawOnlyFeedforward, {"feedforward": True}),
    "with x_t''": (AccelerationFeedforward, {"feedforward": True}),
}


def run(seed: int = 0) -> list[dict[str, Any]]:
    """Every (wall, variant, Gamma) row: the metrics of one episode."""
    cases = [(wall, name, 1e-5) for wall in WALLS for name in VARIANTS]
    cases += [(next(iter(WALLS)), name, 1e-6) for name in ("fs", "fs_ff", "law only")]
    rows = []
    for wall, name, gamma in cases:
        env = gym.make("PumaImpedance-v0", **WALLS[wall])
        cls, kwargs = VARIANTS[name]
        record = run_episode(env, cls(env, gamma=gamma, **kwargs), seed=seed)
        m = episode_metrics(record)
        saturated = np.flatnonzero(record.saturated.any(axis=1))
        speed = np.linalg.norm(np.diff(record.x_t[:, :3], axis=0), axis=1) / record.dt
        steady = record.time[1:] > 1.0
        rows.append(
            {
                "wall": wall, "variant": name, "gamma": gamma, "termination_reason": m["termination_reason"],
                "rms_error_target": m["rms_error_target"], "max_error_target": m["max_error_target"],
                "rms_error_reference": m["rms_error_reference"], "max_error_reference": m["max_error_reference"],
                "mean_voltage_step": m["mean_voltage_step"], "saturation_percent": max(m["saturation_percent"]),
                "saturated_from": float(record.time[saturated[0]]) if len(saturated) else None,
                "saturated_until": float(record.time[saturated[-1]]) if len(saturated) else None,
                "peak_force": m["peak_force"],
                "lag_of_22": 80.0 / 8000.0 * float(np.sqrt(np.mean(speed[steady] ** 2))),
            }
        )  # fmt: skip
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table (mm, V, %, N)."""
    head = (
        "| wall | variant | Gamma | RMS \\|x - x_t\\| (mm) | max \\|x - x_t\\| (mm) | RMS \\|x - xr\\| (mm) "
        "| max \\|x - xr\\| (mm) | mean \\|Δu\\| (V) | saturated, worst motor (%) [span, s] | peak force (N) |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        span = "" if r["saturated_from"] is None else f" [{r['saturated_from']:.3f}–{r['saturated_until']:.3f}]"
        lines.append(
            f"| {r['wall']} | {r['variant']} | {r['gamma']:.0e} | {1e3 * r['rms_error_target']:.2f} "
            f"| {1e3 * r['max_error_target']:.2f} | {1e3 * r['rms_error_reference']:.2f} "
            f"| {1e3 * r['max_error_reference']:.2f} | {r['mean_voltage_step']:.3f} "
            f"| {r['saturation_percent']:.2f}{span} | {r['peak_force']:.1f} |"
            + (f" {r['termination_reason']}" if r["termination_reason"] else "")
        )
    lag = rows[0]["lag_of_22"]
    note = f"\n(Kd/Kp) x RMS |x_t'| (nominal wall, fs, t > 1 s): {1e3 * lag:.2f} mm, the lag of (22) driven by x_t.\n"
    return head + "\n".join(lines) + "\n" + note


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="reset seed (the scenario is deterministic)")
    parser.add_argument("--json", default=None, help="also write the rows to this JSON file")
    parser.add_argument("--md", default=None, help="also write the table to this Markdown file (docs/feedforward_table.md)")
    parser.add_argument("--overwrite", action="store_true", help="replace a file with different content")
    args = parser.parse_args(argv)
    for option, path in (("--json", args.json), ("--md", args.md)):
        check_writable_file(path, option, overwrite=True)  # (a file with the same content is regenerated freely)
    rows = run(args.seed)
    text = table(rows)
    print(text)
    if args.json:
        write_file(args.json, json.dumps(rows, indent=2) + "\n", "--json", args.overwrite)
    if args.md:
        header = f"Generated by `python benchmarks/feedforward.py --md {args.md}` (seed {args.seed})."
        write_file(args.md, f"{header}\n\n{text}\n", "--md", args.overwrite)
    return rows


if __name__ == "__main__":
    run_script(main)
