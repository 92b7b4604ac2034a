"""``puma-impedance reproduce``: the paper's section-4 scenario with both controllers, figures and metrics.

Runs the 4 s, two-lap scenario with

* ``voltage``: the earlier voltage-based law (9) (the paper's figures 3-4);
* ``fs``: the Fourier-series controller (figures 5-8);
* ``fs_no_corrective``: the FS controller without its corrective term (figures 9-10);
* ``fs_transpose``: the FS controller mapping task commands with ``J^T`` (the paper's
  eq. (16) read literally), to show why the project maps with ``J^-1``;
* ``fs_ff`` (beyond the paper): the FS controller with the target impedance's velocity fed
  forward in the law (20) and the reference model (22) (``docs/feedforward.md``);

and writes into ``--out`` the figures (PNG), ``metrics.md`` and ``metrics.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from puma_impedance_env.reporting import format_value, markdown_table, write_json

from ..registry import CONTROLLERS, make_controller
from .options import OVERWRITE_HELP, output_path, seed_int, write_outputs

__all__ = ["RUNS", "CLAIMS", "run_reproduction", "verdicts", "add_parser"]

#: significant digits of metrics.json: the same file on CPUs whose kernels round differently (``write_json``)
JSON_DIGITS = 10

#: the runs of the reproduction: registered controller names (labels from the registry)
RUNS: tuple[str, ...] = ("voltage", "fs", "fs_no_corrective", "fs_transpose", "fs_ff")

#: rows of the Markdown table: (metric key, label, scale, unit)
TABLE_ROWS: tuple[tuple[str, str, float, str], ...] = (
    ("first_contact_time", "first contact", 1.0, "s"),
    ("peak_force", "peak contact force", 1.0, "N"),
    ("mean_force", "mean contact force (in contact)", 1.0, "N"),
    ("rms_error_reference", "RMS \\|x - xr\\|, t > 1 s", 1e3, "mm"),
    ("max_error_reference", "max \\|x - xr\\|, t > 1 s", 1e3, "mm"),
    ("rms_error_target", "RMS \\|x - x_t\\|, t > 1 s", 1e3, "mm"),
    ("max_error_target", "max \\|x - x_t\\|, t > 1 s", 1e3, "mm"),
    ("rms_error_desired", "RMS \\|x - x_d\\|, t > 1 s", 1e3, "mm"),
    ("max_error_desired", "max \\|x - x_d\\|, t > 1 s", 1e3, "mm"),
    ("rms_orientation_error", "RMS orientation error, t > 1 s", 1e3, "mrad"),
    ("max_voltage", "max \\|v\\| per joint", 1.0, "V"),
    ("saturation_percent", "time saturated per motor", 1.0, "%"),
    ("peak_current", "peak \\|Ia\\| per motor", 1.0, "A"),
    ("dominant_frequency", "dominant voltage frequency per joint, t > 1 s", 1.0, "Hz"),
    ("mean_voltage_step", "mean \\|u(k+1) - u(k)\\|", 1.0, "V"),
    ("return", "episode return (default reward)", 1.0, "-"),
)


def run_reproduction(out: Path, seed: int = 0, runs: tuple[str, ...] = RUNS, max_steps: int | None = None) -> dict:
    """Run the scenario for every registered controller in ``runs`` and write figures and tables into ``out``.

    The files depend only on the code and ``seed`` (no timings, no dates in the figures): running it
    again writes the same bytes, so regenerating committed results leaves ``git status`` clean.

    :param max_steps: stop every episode after this many steps (``None``: the full 4 s; shorter for tests).
    """
    import gymnasium as gym

    from puma_impedance_env.evaluation import episode_metrics, reference_positions, run_episode

    out.mkdir(parents=True, exist_ok=True)
    records, metrics = {}, {}
    for name in runs:
        env = gym.make("PumaImpedance-v0")
        record = run_episode(env, make_controller(name, env), seed=seed, max_steps=max_steps)
        records[name] = record
        metrics[name] = episode_metrics(record, timing=False)
        env.close()
    reference = {name: reference_positions(rec) for name, rec in records.items()}
    env = gym.make("PumaImpedance-v0").unwrapped
    context = {
        "wall_position": env.wall.position,
        "wall_stiffness": env.wall.stiffness,
        "equilibrium_force": env.target_impedance.equilibrium_force(
            float(env.trajectory.center[0] + env.trajectory.radius), env.wall.position, env.wall.stiffness
        ),
        "v_max": env.motor.v_max,
    }
    _figures(out, runs, records, reference, context)
    _arm_picture(out / "arm.png", seed)
    sensitivity = _gamma_sensitivity(seed, max_steps)
    (out / "sensitivity.md").write_text(_sensitivity_table(sensitivity))
    payload = {"scenario": "PumaImpedance-v0 defaults (paper, section 4)", "seed": seed, "context": context,
               "runs": {name: {"label": CONTROLLERS[name].label, **m} for name, m in metrics.items()},
               "gamma_sensitivity": sensitivity}  # fmt: skip
    payload["verdicts"] = verdicts(metrics, sensitivity) if set(VERDICT_RUNS) <= set(metrics) else []
    write_json(out / "metrics.json", payload, significant=JSON_DIGITS)
    (out / "metrics.md").write_text(_table(runs, metrics, context) + _verdict_table(payload["verdicts"]))
    return payload


#: the runs the verdicts compare
VERDICT_RUNS: tuple[str, ...] = ("voltage", "fs", "fs_no_corrective", "fs_ff")
#: the paper's claims and the project's row beyond it: (key, claim); the verdicts are computed from the metrics
CLAIMS: tuple[tuple[str, str], ...] = (
    ("a", "the earlier voltage law (9) cannot be used in practice (saturation, chattering)"),
    ("b", "the FS controller tracks with a steady-state error around 2e-3 m, smooth voltages, no saturation"),
    ("c", "removing the FS corrective term degrades the tracking markedly (figures 9-10)"),
    ("ff", "beyond the paper: FS with feedforward follows the target impedance x_t itself, as smoothly"),
)
#: thresholds of the verdicts: chattering (Hz), saturation (% of steps), smooth voltages (V per step),
#: the paper's steady-state error (m), a marked degradation (relative rise of RMS ||x - xr||)
CHATTER_HZ, SATURATING_PERCENT, SMOOTH_STEP_V, PAPER_ERROR_M, MARKED_RISE = 10.0, 5.0, 0.5, 2.5e-3, 0.5


def verdicts(m: dict[str, dict[str, Any]], sensitivity: list[dict[str, Any]]) -> list[dict[str, str]]:
    """One verdict per claim of :data:`CLAIMS` (``reproduced``, ``reproduced in part`` or ``not reproduced``), with
    the sentence of evidence, from the runs' metrics and the Gamma sensitivity."""
    v, fs, nc, ff = (m[k] for k in VERDICT_RUNS)
    out = []
    saturating = max(v["saturation_percent"])
    freq = max(v["dominant_frequency"])
    ok = saturating > SATURATING_PERCENT and freq > CHATTER_HZ
    out.append(("a", "reproduced" if ok else "not reproduced",
                f"the voltages swing rail to rail at up to {freq:.0f} Hz, motors saturate up to {saturating:.0f} % of "
                f"the time, currents reach {max(v['peak_current']):.0f} A (FS: {max(fs['peak_current']):.0f} A); its "
                f"position error stays bounded (RMS ||x - x_t|| {1e3 * v['rms_error_target']:.2f} mm): the failure is in "
                "the actuation"))  # fmt: skip
    err, step, sat = fs["rms_error_reference"], fs["mean_voltage_step"], max(fs["saturation_percent"])
    ok = err <= PAPER_ERROR_M and step <= SMOOTH_STEP_V and sat == 0.0
    out.append(("b", "reproduced" if ok else "not reproduced",
                f"RMS ||x - xr|| {1e3 * err:.2f} mm (max {1e3 * fs['max_error_reference']:.2f} mm), "
                f"{step:.3f} V mean change per period, {sat:.0f} % saturation, peak force {fs['peak_force']:.1f} N"))  # fmt: skip
    rise = nc["rms_error_reference"] / fs["rms_error_reference"] - 1.0
    best = min(sensitivity, key=lambda r: r["rms_error_reference"])
    verdict = "reproduced" if rise >= MARKED_RISE else "reproduced in part" if rise > 0 else "not reproduced"
    out.append(("c", verdict,
                f"without it RMS ||x - xr|| rises from {1e3 * fs['rms_error_reference']:.2f} to "
                f"{1e3 * nc['rms_error_reference']:.2f} mm ({100 * rise:+.0f} %); with the paper's Gamma = 1e-5 the FS "
                f"weights barely adapt in two laps (best Gamma of the sensitivity table: {best['gamma']:.0e}, "
                f"{1e3 * best['rms_error_reference']:.2f} mm)"))  # fmt: skip
    late = ff["rms_error_target"] < 0.5 * fs["rms_error_target"] and ff["mean_voltage_step"] <= 2 * fs["mean_voltage_step"]
    out.append(("ff", "holds" if late else "does not hold",
                f"RMS ||x - x_t|| {1e3 * ff['rms_error_target']:.2f} mm against the paper's law's "
                f"{1e3 * fs['rms_error_target']:.2f} mm, {ff['mean_voltage_step']:.3f} V per period against "
                f"{fs['mean_voltage_step']:.3f} V, saturation {max(ff['saturation_percent']):.2f} % of the worst "
                "motor's steps (only while starting from rest)"))  # fmt: skip
    claims = dict(CLAIMS)
    return [{"claim": key, "statement": claims[key], "verdict": verdict, "evidence": evidence} for key, verdict, evidence in out]


def _verdict_table(rows: list[dict[str, str]]) -> str:
    if not rows:
        return ""
    body = [[f"({r['claim']}) {r['statement']}", f"**{r['verdict']}**", r["evidence"].replace("|", "\\|")] for r in rows]
    return "\n## Verdicts\n\n" + markdown_table(["claim", "verdict", "evidence"], body)


#: adaptation gains of the sensitivity table (the paper's is 1e-5)
GAMMAS: tuple[float, ...] = (1e-4, 1e-5, 1e-6, 1e-7)


def _gamma_sensitivity(seed: int, max_steps: int | None = None) -> list[dict[str, Any]]:
    """The FS controller with other adaptation gains ``Gamma`` (everything else nominal)."""
    import gymnasium as gym

    from puma_impedance_env.evaluation import episode_metrics, run_episode

    rows = []
    for gamma in GAMMAS:
        env = gym.make("PumaImpedance-v0")
        m = episode_metrics(run_episode(env, make_controller("fs", env, gamma=gamma), seed=seed, max_steps=max_steps),
                            timing=False)  # fmt: skip
        rows.append({"gamma": gamma, **{k: m[k] for k in ("rms_error_reference", "rms_error_target", "mean_voltage_step",
                                                          "saturation_percent", "termination_reason")}})  # fmt: skip
    return rows


def _sensitivity_table(rows: list[dict[str, Any]]) -> str:
    header = ["Gamma", "RMS \\|x - xr\\| (mm)", "RMS \\|x - x_t\\| (mm)", "mean \\|u(k+1) - u(k)\\| (V)", "time saturated, worst motor (%)"]
    body = [
        [f"{r['gamma']:.0e}", format_value(r["rms_error_reference"], 1e3), format_value(r["rms_error_target"], 1e3),
         format_value(r["mean_voltage_step"]), format_value(max(r["saturation_percent"]), 1.0, 2)]
        for r in rows
    ]  # fmt: skip
    return "FS controller, adaptation gain Gamma (paper: 1e-5), nominal scenario, t > 1 s.\n\n" + markdown_table(header, body)


def _table(runs: dict, metrics: dict, context: dict) -> str:
    header = ["metric", "unit"] + [CONTROLLERS[name].label for name in metrics]
    rows = []
    for key, label, scale, unit in TABLE_ROWS:
        digits = 2 if key in ("max_voltage", "saturation_percent", "peak_current", "dominant_frequency") else 3
        rows.append([label, unit] + [format_value(metrics[name][key], scale, digits) for name in metrics])
    note = (
        f"\nImpedance equilibrium force at the deepest desired point: {context['equilibrium_force']:.1f} N "
        f"(k_e K_R (x_d - x_e) / (K_R + k_e)). xr is the reference model (22) driven by the env's x_t.\n"
    )
    return markdown_table(header, rows) + note


def _figures(out: Path, runs: dict, records: dict, reference: dict, context: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(records)
    n = len(names)

    def grid(title: str) -> tuple[Any, np.ndarray]:
        fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), squeeze=False)
        fig.suptitle(title)
        return fig, axes[0]

    # end-effector path
    fig, axes = grid("End-effector path in the horizontal plane (z = 0.4 m)")
    for ax, name in zip(axes, names):
        r = records[name]
        ax.plot(r.x_d[:, 0], r.x_d[:, 1], "--", color="0.5", lw=1, label="desired $x_d$")
        ax.plot(r.x_t[:, 0], r.x_t[:, 1], color="C2", lw=1, label="target $x_t$")
        ax.plot(r.x[:, 0], r.x[:, 1], color="C3", lw=1, label="end effector $x$")
        ax.axvline(context["wall_position"], color="k", lw=1)
        ax.set(title=CONTROLLERS[name].label, xlabel="x (m)", ylabel="y (m)", aspect="equal")
        ax.legend(fontsize=7, loc="lower left")
    _save(fig, out / "paths.png")

    fig, axes = grid("Contact force f_ext")
    for ax, name in zip(axes, names):
        r = records[name]
        ax.plot(r.time, r.force, color="C0", lw=1)
        ax.axhline(context["equilibrium_force"], color="0.5", ls=":", lw=1, label="impedance equilibrium")
        ax.set(title=CONTROLLERS[name].label, xlabel="t (s)", ylabel="f (N)")
        ax.legend(fontsize=7)
    _save(fig, out / "force.png")

    fig, axes = grid("Position error norms (log scale)")
    for ax, name in zip(axes, names):
        r = records[name]
        floor = 1e-7
        for data, label, color in (
            (reference[name], "$\\|x - x_r\\|$", "C3"),
            (r.x_t, "$\\|x - x_t\\|$", "C2"),
            (r.x_d, "$\\|x - x_d\\|$", "0.5"),
        ):
            ax.semilogy(r.time, np.maximum(np.linalg.norm(r.x[:, :3] - data[:, :3], axis=1), floor), color=color, lw=1, label=label)
        ax.set(title=CONTROLLERS[name].label, xlabel="t (s)", ylabel="error (m)", ylim=(1e-5, 0.2))
        ax.legend(fontsize=7)
    _save(fig, out / "errors.png")

    for key, title, unit, fname in (
        ("voltage", "Applied motor voltages u", "V", "voltages.png"),
        ("current", "Armature currents Ia", "A", "currents.png"),
    ):
        fig, axes = grid(title)
        for ax, name in zip(axes, names):
            r = records[name]
            data = getattr(r, key)
            for j in range(6):
                ax.plot(r.time, data[:, j], lw=0.7, label=f"joint {j + 1}")
            if key == "voltage":
                for s in (-1, 1):
                    ax.axhline(s * context["v_max"], color="k", lw=0.6, ls=":")
            ax.set(title=CONTROLLERS[name].label, xlabel="t (s)", ylabel=f"{key} ({unit})")
            ax.legend(fontsize=6, ncol=2)
        _save(fig, out / fname)

    fig, axes = grid("Applied motor voltages, zoom on 1.0-1.1 s")
    for ax, name in zip(axes, names):
        r = records[name]
        window = (r.time >= 1.0) & (r.time <= 1.1)
        for j in range(6):
            ax.plot(r.time[window], r.voltage[window, j], lw=0.8, marker=".", ms=2, label=f"joint {j + 1}")
        ax.set(title=CONTROLLERS[name].label, xlabel="t (s)", ylabel="voltage (V)", ylim=(-65, 65))
        ax.legend(fontsize=6, ncol=2)
    _save(fig, out / "voltages_zoom.png")


#: the step of the picture of the arm: t = 0.5 s, the deepest point of the circle, in contact
PICTURE_STEP = 500


def _arm_picture(path: Path, seed: int) -> None:
    """The env's own rendering (``render_mode="rgb_array"``) of the FS controller's run at :data:`PICTURE_STEP`."""
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = gym.make("PumaImpedance-v0", render_mode="rgb_array", render_every=PICTURE_STEP)
    controller = make_controller("fs", env)
    obs, _ = env.reset(seed=seed)
    for _ in range(PICTURE_STEP):
        obs, *_ = env.step(controller.predict(obs)[0])
    plt.imsave(path, env.render(), metadata={"Software": None})
    env.close()


def _save(fig: Any, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)


def add_parser(sub: argparse._SubParsersAction) -> None:
    runs = ", ".join(f"{name} ({CONTROLLERS[name].label})" for name in RUNS)
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's simulation: figures and metrics table",
        description=f"The paper's scenario (section 4) under each controller of the reproduction: {runs}. "
        "Writes the figures, metrics.md and metrics.json into OUT.",
    )
    p.add_argument("--out", type=output_path, default="docs/reproduction", help="output directory (default: %(default)s)")
    p.add_argument("--seed", type=seed_int, default=0,
                   help="reset seed (default: %(default)s; the nominal scenario is deterministic)")  # fmt: skip
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    out = Path(args.out)
    payload = write_outputs(out, lambda folder: run_reproduction(folder, seed=args.seed), args.overwrite)
    print((out / "metrics.md").read_text())
    for name, m in payload["runs"].items():
        print(f"{name:>18}: RMS |x - xr| = {1e3 * m['rms_error_reference']:.2f} mm, "
              f"peak force {m['peak_force']:.1f} N, max saturation {max(m['saturation_percent']):.1f} %")  # fmt: skip
    print(f"wrote figures and metrics to {out}/")
    return 0
