"""The observed figures of the physics verification (``docs/physics.md``): what the tests bound, measured.

The tests assert bounds (``tests/test_arm.py``, ``tests/test_integration.py``,
``tests/test_energy.py``); this script records the values those checks observe, so the
verification table quotes committed numbers:

* the arm's pose, geometric and analytical Jacobians, ``D(q)``, ``g(q)`` and ``C(q,q')q'``
  against the Robotics Toolbox for Python's ``Puma560`` (with ``d1 = 0``, motors dropped) at
  random states: the largest absolute difference of each;
* the fast integrator replaying the recorded 4 s FS voltages (``tests/data/``) against SciPy's
  DOP853 (rtol 1e-10, atol 1e-12, the same held voltages): the largest end-effector distance
  with 1 and 2 sub-steps, and the joint-position error ratio for ``h -> h/2`` over the first
  second (second order: about 4);
* the env's energy account over that run (``track_energy``): the residual and the electrical input.

    python benchmarks/verification.py [--out docs/accuracy] [--overwrite]

writes ``verification.json`` and ``verification.md`` there (no timings: they regenerate
identically). Needs the test extra (``roboticstoolbox-python``, SciPy).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from controllers.experiments.options import check_writable_folder, run_script, write_outputs
from puma_impedance_env.arm import PAPER_INITIAL_JOINT_POSITIONS, PumaArm
from puma_impedance_env.reference_solver import reference_trajectory, replay, tip_positions
from puma_impedance_env.plant import ElectromechanicalPlant, PlantParameters

DT = 1e-3
RECORDED = Path(__file__).resolve().parents[1] / "tests" / "data" / "recorded_voltages.npy"
#: random states of the toolbox comparison
TOOLBOX_STATES = 50
#: env steps of the convergence ratio (the first second)
CONVERGENCE_STEPS = 1000


def toolbox_differences(states: int = TOOLBOX_STATES, seed: int = 0) -> dict[str, float]:
    """Largest absolute differences from the Robotics Toolbox's Puma560 at ``states`` random ``(q, q')``."""
    import roboticstoolbox as rtb

    robot = rtb.models.DH.Puma560()
    robot.links[0].d = 0.0
    for link in robot.links:  # the rigid arm: the env's rotor inertia is compared on its own below
        link.Jm, link.B, link.Tc = 0.0, 0.0, np.zeros(2)
    arm = PumaArm()
    rng = np.random.default_rng(seed)
    worst = dict.fromkeys(("pose_position", "pose_rpy", "geometric_jacobian", "analytical_jacobian", "mass_matrix",
                           "gravity_torque", "coriolis_torque"), 0.0)  # fmt: skip
    for _ in range(states):
        q, dq = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-3.0, 3.0, 6)
        T = robot.fkine(q)
        pose = arm.pose(q)
        pairs = {
            "pose_position": (pose[:3], T.t),
            # (spatialmath's 'zyx' rpy is [roll, pitch, yaw] of Rz(yaw) Ry(pitch) Rx(roll); angles compared modulo 2 pi)
            "pose_rpy": (np.angle(np.exp(1j * (pose[3:] - T.rpy(order="zyx")))), np.zeros(3)),
            "geometric_jacobian": (arm.geometric_jacobian(q), robot.jacob0(q)),
            "analytical_jacobian": (arm.jacobian(q), robot.jacob0_analytical(q, representation="rpy/zyx")),
            "mass_matrix": (arm.mass_matrix(q), robot.inertia(q)),
            "gravity_torque": (arm.gravity_torque(q), robot.gravload(q)),
            "coriolis_torque": (arm.coriolis_torque(q, dq), robot.coriolis(q, dq) @ dq),
        }
        for name, (mine, theirs) in pairs.items():
            worst[name] = max(worst[name], float(np.abs(np.asarray(mine) - np.asarray(theirs)).max()))
    return worst


def integration_errors(voltages: np.ndarray) -> dict[str, float]:
    """The fast integrator against DOP853 on the recorded voltages."""
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(), DT)
    y0 = np.concatenate([PAPER_INITIAL_JOINT_POSITIONS, np.zeros(12)])
    reference = reference_trajectory(plant, y0, voltages, DT, rtol=1e-10, atol=1e-12)
    ref_tip = tip_positions(plant, reference)
    out: dict[str, float] = {"steps": len(voltages)}
    joint_errors = []
    for substeps in (1, 2):
        fast_plant = ElectromechanicalPlant(PumaArm(), PlantParameters(), DT, substeps=substeps)
        fast = replay(fast_plant, PAPER_INITIAL_JOINT_POSITIONS, voltages)
        out[f"tip_error_max_m_substeps_{substeps}"] = float(np.linalg.norm(tip_positions(fast_plant, fast) - ref_tip, axis=1).max())
        joint_errors.append(float(np.abs(fast[: CONVERGENCE_STEPS + 1, :6] - reference[: CONVERGENCE_STEPS + 1, :6]).max()))
    out["joint_error_max_rad_first_second_substeps_1"], out["joint_error_max_rad_first_second_substeps_2"] = joint_errors
    out["convergence_ratio_h_over_h2"] = joint_errors[0] / joint_errors[1]
    out["fraction_of_steps_at_the_wall"] = float(np.mean(ref_tip[:, 0] > plant.wall.position))
    return out


def energy_account(voltages: np.ndarray) -> dict[str, float]:
    """The env's energy account (``track_energy``) over the recorded run."""
    env = gym.make("PumaImpedance-v0", track_energy=True)
    env.reset(seed=0)
    for u in voltages:
        info = env.step(u)[4]
    e = info["energy"]
    return {"electrical_input_J": float(e["electrical_input"]), "residual_J": float(e["residual"]),
            "residual_over_input": float(e["residual"] / e["electrical_input"])}  # fmt: skip


def run() -> dict[str, Any]:
    voltages = np.load(RECORDED)
    return {
        "toolbox_states": TOOLBOX_STATES,
        "toolbox_max_abs_difference": toolbox_differences(),
        "integration": integration_errors(voltages),
        "energy": energy_account(voltages),
    }


def markdown(result: dict[str, Any]) -> str:
    tb, it, en = result["toolbox_max_abs_difference"], result["integration"], result["energy"]
    lines = [
        "# Physics verification: the observed figures",
        "",
        "Generated by `python benchmarks/verification.py --out docs/accuracy`; the tests bound the same",
        "quantities (`tests/test_arm.py`, `tests/test_integration.py`, `tests/test_energy.py`).",
        "",
        f"## Against the Robotics Toolbox's Puma560 ({result['toolbox_states']} random states), largest |difference|",
        "",
        "| quantity | largest difference | test bound |",
        "|---|---|---|",
        *(f"| {name.replace('_', ' ')} | {value:.2g} | 1e-9 |" for name, value in tb.items()),
        "",
        f"## The fast integrator against DOP853 (rtol 1e-10), recorded FS voltages, {it['steps']} steps",
        "",
        "| quantity | value | test bound |",
        "|---|---|---|",
        f"| largest end-effector distance, 1 sub-step (m) | {it['tip_error_max_m_substeps_1']:.2g} | 1e-5 |",
        f"| largest end-effector distance, 2 sub-steps (m) | {it['tip_error_max_m_substeps_2']:.2g} | |",
        f"| joint-position error ratio for h -> h/2, first second | {it['convergence_ratio_h_over_h2']:.2f} | 3.0 to 5.5 |",
        f"| fraction of the steps at the wall (reference) | {it['fraction_of_steps_at_the_wall']:.3f} | > 0.2 |",
        "",
        "## The env's energy account over the run (`track_energy`)",
        "",
        "| electrical input (J) | residual (J) | residual / input | test bound |",
        "|---|---|---|---|",
        f"| {en['electrical_input_J']:.1f} | {en['residual_J']:.2g} | {en['residual_over_input']:.2g} | 1e-5 |",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/accuracy"), help="folder of verification.json/.md")
    parser.add_argument("--overwrite", action="store_true", help="replace files with different content")
    args = parser.parse_args(argv)
    check_writable_folder(args.out)
    result = run()

    def produce(folder: Path) -> None:
        (folder / "verification.json").write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
        (folder / "verification.md").write_text(markdown(result))

    write_outputs(args.out, produce, args.overwrite)  # (the same results are rewritten freely)
    print(markdown(result))
    return 0


if __name__ == "__main__":
    run_script(main)
