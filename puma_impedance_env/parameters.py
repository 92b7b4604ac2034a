"""The table of every env argument with its allowed range, built from the ranges the checks use.

:func:`parameter_table` gives the Markdown table of ``docs/parameters.md``: its ranges are
read from the same constants the parameter classes check against (``MOTOR_LIMITS``,
``WALL_LIMITS``, ...), and ``tests/test_validation.py`` holds the document equal to it, so
the documented ranges are the enforced ones.  Regenerate it with
``python -m puma_impedance_env.parameters``.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np

from .arm import LINK_LIMITS
from .config import INITIAL_JOINT_RANGE, MAX_SUBSTEPS, MIN_SAMPLES_PER_LAP, SCALAR_LIMITS
from .contact import WALL_LIMITS, WallParameters
from .core import MAX_REWARD_WEIGHT, RENDER_MODES, RewardWeights
from .motors import MOTOR_LIMITS, MotorParameters
from .randomization import NOISE_LIMITS, RANDOMIZATION_LIMITS, DomainRandomization, SensorNoise
from .rendering import PICTURE_RATE, default_render_every
from .task import IMPEDANCE_LIMITS, TRAJECTORY_LIMITS, CircleTrajectory, TargetImpedance
from .validation import range_text
from .vector_env import MAX_NUM_ENVS, MAX_NUM_THREADS

__all__ = ["parameter_rows", "parameter_table"]


def _default(value: Any) -> str:
    if isinstance(value, np.ndarray):
        values = value.tolist()
        if len(set(values)) == 1:
            return f"{values[0]:g}"
        return "(" + ", ".join(f"{v:.4g}" for v in values) + ")"
    if isinstance(value, tuple):
        return "(" + ", ".join(f"{v:.4g}" for v in value) + ")"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, str):
        return f'"{value}"'
    return str(value)


def _interval(minimum: float | None, maximum: float | None, unit: str = "") -> str:
    """The range in interval notation (``minimum`` None: > 0), as the checks' messages state it."""
    return range_text(minimum, minimum is None, maximum, unit).removeprefix("in ")


def parameter_rows() -> list[tuple[str, str, str, str]]:
    """``(argument, default, allowed values, note)`` of every env argument and parameter field."""
    rows: list[tuple[str, str, str, str]] = []
    motor = MotorParameters()
    for f in fields(MotorParameters):
        minimum, maximum, unit = MOTOR_LIMITS[f.name]
        count = "a real number" if f.name == "v_max" else "1 or 6 real numbers, each"
        rows.append((f"motor.{f.name}", _default(getattr(motor, f.name)), f"{count} in {_interval(minimum, maximum, unit)}",
                     "per motor" if f.name != "v_max" else ""))  # fmt: skip
    wall = WallParameters()
    for name, (keyword, low, high, unit) in WALL_LIMITS.items():
        rows.append((keyword, _default(getattr(wall, name)), f"a real number in {_interval(low, high, unit)}", ""))
    trajectory = CircleTrajectory()
    notes = {"period": f"and at least {MIN_SAMPLES_PER_LAP} control periods", "orientation": "pitch away from +-pi/2"}
    for f in fields(CircleTrajectory):
        default = _default(getattr(trajectory, f.name))
        if f.name == "plane":
            rows.append(("trajectory.plane", default, '"xy", "xz" or "yz"', ""))
            continue
        low, high, unit = TRAJECTORY_LIMITS[f.name]
        count = "3 real numbers, each" if f.name in ("center", "orientation") else "a real number"
        rows.append((f"trajectory.{f.name}", default, f"{count} in {_interval(low, high, unit)}", notes.get(f.name, "")))
    impedance = TargetImpedance()
    for name, (low, high, unit) in IMPEDANCE_LIMITS.items():
        rows.append((f"target_impedance.{name}", _default(getattr(impedance, name)),
                     f"1 or 6 real numbers, each in {_interval(low, high, unit)}", "per task axis (1)"))  # fmt: skip
    low, high, unit = SCALAR_LIMITS["control_period"]
    rows.append(("control_period", "0.001", f"a real number in {_interval(low, high, unit)}", ""))
    rows.append(("substeps", "1", f"an integer in [1, {MAX_SUBSTEPS}]", ""))
    low, high = INITIAL_JOINT_RANGE
    rows.append(("initial_joint_positions", "the paper's q(0)", f"6 real numbers, each in {_interval(low, high, 'rad')}", ""))
    link_ranges = "; ".join(f"{name} {_interval(low, high, unit)}" for name, (low, high, unit) in LINK_LIMITS.items())
    rows.append(("links", "PUMA 560 table", f"6 DHLink: {link_ranges}", "com and inertia: 3 values each"))
    weights = RewardWeights()
    for f in fields(RewardWeights):
        rows.append((f"reward_weights.{f.name}", _default(getattr(weights, f.name)),
                     f"a real number in {_interval(0.0, MAX_REWARD_WEIGHT)}", ""))  # fmt: skip
    ranges = DomainRandomization()
    for f in fields(DomainRandomization):
        low, high, unit = RANDOMIZATION_LIMITS[f.name]
        kind = "offset" if f.name == "wall_position" else "factor"
        rows.append((f"randomization.{f.name}", _default(getattr(ranges, f.name)),
                     f"(low, high), low <= high, each in {_interval(low, high, unit)}, or None", f"{kind} (2)"))  # fmt: skip
    noise = SensorNoise()
    for f in fields(SensorNoise):
        maximum, unit = NOISE_LIMITS[f.name]
        rows.append((f"sensor_noise.{f.name}", _default(getattr(noise, f.name)),
                     f"a real number in {_interval(0.0, maximum, unit)}", "standard deviation"))  # fmt: skip
    for name, default in (("max_penetration", 0.1), ("max_joint_velocity", 50.0)):
        low, high, unit = SCALAR_LIMITS[name]
        rows.append((name, _default(default), f"a real number in {_interval(low, high, unit)}", "termination bound"))
    rows.append(("track_energy", "False", "True or False", ""))
    rows.append(("render_mode", "None", " or ".join(f'"{m}"' for m in RENDER_MODES) + ", or None", ""))
    rows.append(("render_every", f"None ({default_render_every(1e-3)} at 1 ms)", "an integer >= 1, or None",
                 f"steps between two drawings; None: {PICTURE_RATE:g} per simulated second"))  # fmt: skip
    rows.append(("num_envs (vector env)", "1", f"an integer in [1, {MAX_NUM_ENVS}]", ""))
    rows.append(("max_episode_steps (vector env)", "4000", "an integer >= 1, or None", ""))
    rows.append(("num_threads (vector env)", "1", f"an integer in [1, {MAX_NUM_THREADS}]", ""))
    return rows


def parameter_table() -> str:
    """The Markdown table of :func:`parameter_rows` (the one in ``docs/parameters.md``)."""
    lines = ["| argument | default | allowed values | note |", "|---|---|---|---|"]
    for argument, default, allowed, note in parameter_rows():
        lines.append(f"| `{argument}` | {default} | {allowed} | {note} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # pragma: no cover
    print(parameter_table(), end="")
