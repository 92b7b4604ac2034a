"""Accuracy of the contact against a fine reference, from the nominal wall to 1e8 N/m, with and without damping.

For each wall (stiffness ``k_e``, damping ``c_e``) the FS controller runs the paper's
scenario for 2 s on the default env (contact-aware sub-steps) and on the env with the
rule switched off (one sub-step per period, the behaviour before it), each against a
reference with 256 sub-steps in every period.  Reported per case: the largest distance
of the tip from the reference's over the 2 s (m), the time-averaged wall force over the
2 s (``info["f_ext_mean"]``, the impulse per period over ``dt``) and its relative error,
the largest number of sub-steps a period took, and the energy account's residual as a
fraction of the electrical input (``track_energy``).  The closed loop makes the runs
sensitive: a stiff contact rings and bounces, and two fine runs (64 or 128 against 256
sub-steps) already differ at 1e8 N/m; they are reported beside as that floor, with a
finer run (512 sub-steps) against the reference: how settled the reference itself is.

    python benchmarks/contact_accuracy.py [--out docs/accuracy] [--overwrite]

writes ``contact.json`` and ``contact.md`` there (no timings: the files regenerate
identically).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from controllers import make_controller
from controllers.experiments.options import check_writable_folder, run_script, write_outputs

STEPS = 2000
#: (k_e, c_e): no damping, light damping, and the most damping the env accepts (MAX_WALL_DAMPING) at each stiffness
CASES: tuple[tuple[float, float], ...] = tuple((k, c) for c in (0.0, 300.0, 3000.0) for k in (5e3, 1e6, 1e8))
REFERENCE_SUBSTEPS = 256
#: coarser fixed sub-steps against the reference: how far two fine runs of the closed loop already differ
FLOOR_SUBSTEPS = (64, 128)
#: a finer run against the reference: how far the reference itself is from settled
CHECK_SUBSTEPS = 512


def run(stiffness: float, damping: float, substeps: int = 1, contact_aware: bool = True) -> dict[str, Any]:
    """One 2 s FS run; its tip path, the period-mean wall force, the sub-steps taken and the energy account."""
    env = gym.make("PumaImpedance-v0", wall_stiffness=stiffness, wall_damping=damping, substeps=substeps, track_energy=True)
    env.unwrapped.plant.integrator.contact_aware = contact_aware
    controller = make_controller("fs", env)
    obs, info = env.reset(seed=0)
    path, force, counts = [], [], []
    terminated = False
    for _ in range(STEPS):
        obs, _, terminated, truncated, info = env.step(controller.predict(obs)[0])
        path.append(info["x"][:3])
        force.append(info["f_ext_mean"])
        counts.append(env.unwrapped.plant.integrator.last_substeps)
        if terminated:
            break
    energy = info["energy"]
    return {
        "path": np.array(path),
        "mean_force": float(np.mean(force)),
        "max_substeps": int(max(counts)),
        "energy_residual": abs(energy["residual"]) / energy["electrical_input"],
        "terminated": info.get("termination_reason", "") if terminated else "",
    }


def compare(case: dict[str, Any], reference: dict[str, Any]) -> dict[str, Any]:
    n = min(len(case["path"]), len(reference["path"]))
    error = float(np.linalg.norm(case["path"][:n] - reference["path"][:n], axis=1).max())
    rel = (case["mean_force"] - reference["mean_force"]) / reference["mean_force"] if reference["mean_force"] else 0.0
    return {
        "path_error_m": error,
        "mean_force_N": case["mean_force"],
        "mean_force_error": float(rel),
        "max_substeps": case["max_substeps"],
        "energy_residual": float(case["energy_residual"]),
        "terminated": case["terminated"],
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="folder for contact.json and contact.md")
    parser.add_argument("--overwrite", action="store_true", help="replace files with different content")
    args = parser.parse_args(argv)
    if args.out is not None:
        check_writable_folder(args.out)
    rows = []
    for stiffness, damping in CASES:
        reference = run(stiffness, damping, REFERENCE_SUBSTEPS, contact_aware=False)
        entry = {"wall_stiffness": stiffness, "wall_damping": damping, "reference_mean_force_N": reference["mean_force"]}
        entry["default"] = compare(run(stiffness, damping), reference)
        entry["one_substep"] = compare(run(stiffness, damping, 1, contact_aware=False), reference)
        for n in FLOOR_SUBSTEPS:
            entry[f"floor_{n}"] = compare(run(stiffness, damping, n, contact_aware=False), reference)
        entry["reference_check"] = compare(run(stiffness, damping, CHECK_SUBSTEPS, contact_aware=False), reference)
        entry["reference_energy_residual"] = float(reference["energy_residual"])
        rows.append(entry)
        print(
            f"k_e={stiffness:.0e} c_e={damping:g}: default {1e3 * entry['default']['path_error_m']:.4f} mm, "
            f"force {100 * entry['default']['mean_force_error']:+.2f} % (<= {entry['default']['max_substeps']} sub-steps); "
            f"one sub-step {1e3 * entry['one_substep']['path_error_m']:.3f} mm, "
            f"{100 * entry['one_substep']['mean_force_error']:+.1f} %; 64 / 128 vs 256: {1e3 * entry['floor_64']['path_error_m']:.4f} / "
            f"{1e3 * entry['floor_128']['path_error_m']:.4f} mm; {CHECK_SUBSTEPS} vs 256: "
            f"{1e3 * entry['reference_check']['path_error_m']:.4f} mm"
        )
    result = {"steps": STEPS, "reference_substeps": REFERENCE_SUBSTEPS, "check_substeps": CHECK_SUBSTEPS, "cases": rows}
    if args.out is not None:

        def produce(folder: Path) -> None:
            (folder / "contact.json").write_text(json.dumps(result, indent=2) + "\n")
            (folder / "contact.md").write_text(markdown(result))

        write_outputs(args.out, produce, args.overwrite)  # (the same results are rewritten freely)
        print(f"wrote {args.out / 'contact.json'} and {args.out / 'contact.md'}")
    return result


def markdown(result: dict[str, Any]) -> str:
    lines = [
        (f"Contact accuracy: FS controller, paper's scenario, first {result['steps']} steps (2 s), against "
        f"{result['reference_substeps']} sub-steps in every period. Path = largest tip distance (mm); force = "
        "time-averaged wall force over the 2 s (relative error); sub-steps = most taken in a period; energy = "
        "|residual| / electrical input of the energy account. The last two columns run the fixed sub-steps "
        "everywhere (no contact-aware rule): 64 and 128 against the reference show how far coarser fine runs of the "
        f"closed loop fall, {result['check_substeps']} against it how far the reference itself is from settled (the "
        "limit of what the default's figure can resolve). Generated by `python benchmarks/contact_accuracy.py --out docs/accuracy`."),
        "",
        ("| k_e (N/m) | c_e (N s/m) | reference force (N) | default: path (mm) | force | sub-steps | energy | one sub-step: "
         f"path (mm) | force | 64 / 128 vs 256 sub-steps: path (mm) | {result['check_substeps']} vs 256: path (mm) |"),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in result["cases"]:
        d, o, f, g, c = e["default"], e["one_substep"], e["floor_64"], e["floor_128"], e["reference_check"]
        lines.append(
            f"| {e['wall_stiffness']:.0e} | {e['wall_damping']:g} | {e['reference_mean_force_N']:.1f} | "
            f"{1e3 * d['path_error_m']:.4f} | {100 * d['mean_force_error']:+.2f} % | {d['max_substeps']} | "
            f"{d['energy_residual']:.1e} | {1e3 * o['path_error_m']:.3f} | {100 * o['mean_force_error']:+.1f} % | "
            f"{1e3 * f['path_error_m']:.4f} / {1e3 * g['path_error_m']:.4f} | {1e3 * c['path_error_m']:.4f} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    run_script(main)
