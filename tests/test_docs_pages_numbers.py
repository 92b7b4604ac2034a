"""The result figures of docs/reproduction/README.md, docs/robustness/README.md, docs/feedforward.md,
docs/physics.md, docs/parameters.md and agents/README.md against the committed outputs they come from.

Every figure is read from a committed output, formatted at the precision the page prints it,
and looked for, with the words around it, in the page's paragraph or table row that carries it
(found by its label text): a change of either the output or the page alone fails here. The
outputs are JSON where the command writes JSON (``docs/reproduction/metrics.json``, the
``robustness.json`` of ``docs/robustness/`` and its ``sweeps/`` and ``wide/``,
``docs/accuracy/verification.json`` and ``contact.json``, ``docs/compare/results.json``); the
feedforward measurements exist only as the Markdown table ``docs/feedforward_table.md`` that
``python benchmarks/feedforward.py --md docs/feedforward_table.md`` writes, so that table is
their source. Pure file reading: no simulation. Companion of ``tests/test_docs_numbers.py``.
"""

from __future__ import annotations

import csv
import functools
import math
import re
from decimal import ROUND_HALF_EVEN, Decimal

import pytest

from test_docs_numbers import ROOT, _json, _units, assert_printed, f, sig, unit  # (the same reading and formatting)

REPRO = "docs/reproduction/README.md"
ROBUST = "docs/robustness/README.md"
FEEDFORWARD = "docs/feedforward.md"
FEEDFORWARD_TABLE = "docs/feedforward_table.md"
PHYSICS = "docs/physics.md"
PARAMETERS = "docs/parameters.md"
AGENTS = "agents/README.md"


def cells(row: str) -> list[str]:
    """The cells of a Markdown table row (escaped pipes ``\\|`` stay in their cell)."""
    return [c.strip() for c in re.split(r"(?<!\\)\|", row.strip().strip("|"))]


# -------------------------------------------------------------------------------- formatting


def signed(x: float, nd: int = 2) -> str:
    """A rank correlation as the pages print it: always signed, Unicode minus."""
    return ("−" if x < 0 else "+") + f(abs(x), nd)


def half_even(x: float, nd: int) -> str:
    """``x`` at ``nd`` decimals, an exact tie of its decimal text rounded half to even: the JSON keeps
    10 significant digits, and a share of whole steps can be a tie there (0.225 % = 9 of 4,000 steps,
    printed 0.22 by the page and the generator's float)."""
    return str(Decimal(repr(x)).quantize(Decimal(1).scaleb(-nd), rounding=ROUND_HALF_EVEN))


def g(x: float, n: int = 3) -> str:
    """The reproduction page's compact figures: ``%.ng`` (ties half to even, see ``half_even``), a
    Unicode minus, 0 as ``0``."""
    if x == 0:
        return "0"
    d = Decimal(repr(x))
    rounded = d.quantize(Decimal(1).scaleb(d.adjusted() - n + 1), rounding=ROUND_HALF_EVEN)
    text = f"{float(rounded):.{n}g}"
    return text.replace("-", "−")


def g_list(values, n: int) -> str:
    """A per-joint list as the reproduction page prints it (all zeros collapse to ``0``)."""
    values = list(values)
    if all(v == 0 for v in values):
        return "0"
    return " / ".join(g(v, n) for v in values)


def e(x: float, nd: int = 1) -> str:
    """Scientific notation as physics.md prints it: ``3.6e-6``."""
    mantissa, exponent = f"{x:.{nd}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def pct(k: int, n: int, nd: int = 0) -> str:
    """A share ``k / n`` in percent (computed exactly from the counts, as the page rounds it)."""
    return f(k * 100 / n, nd)


# ------------------------------------------------------------------------------ the outputs


def metrics():
    return _json("docs/reproduction/metrics.json")


def run(name: str):
    return metrics()["runs"][name]


def gamma(value: float) -> dict:
    for row in metrics()["gamma_sensitivity"]:
        if math.isclose(row["gamma"], value):
            return row
    raise KeyError(value)


def verdict_of(claim: str) -> dict:
    return next(v for v in metrics()["verdicts"] if v["claim"] == claim)


ROBUSTNESS = "docs/robustness/robustness.json"
WIDE = "docs/robustness/wide/robustness.json"


def study(rel: str = ROBUSTNESS):
    return _json(rel)


def rob(controller: str, noise: str = "off", rel: str = ROBUSTNESS) -> dict:
    return study(rel)["summary"][f"{controller}|noise {noise}"]


def rm(controller: str, metric: str, stat: str, noise: str = "off", rel: str = ROBUSTNESS) -> float:
    return rob(controller, noise, rel)["metrics"][metric][stat]


def fail(controller: str, kind: str, rel: str = ROBUSTNESS) -> dict:
    return rob(controller, rel=rel)["failures"][kind]


def rho(controller: str, parameter: str, rel: str = ROBUSTNESS) -> float:
    return rob(controller, rel=rel)["rank_correlation"][parameter]["rho"]


def rbin(controller: str, parameter: str, i: int, rel: str = ROBUSTNESS) -> dict:
    return rob(controller, rel=rel)["failure_by_range"][parameter][i]


def sweep(parameter: str) -> str:
    return f"docs/robustness/sweeps/{parameter}/robustness.json"


def onset(parameter: str, controller: str, rel: str | None = None) -> dict:
    return rob(controller, rel=rel or sweep(parameter))["failure_onset"][parameter]


def bin_pct(b: dict) -> str:
    return pct(b["k"], b["n"])


@functools.lru_cache(maxsize=None)
def ff_table() -> dict[tuple[str, str, str], list[str]]:
    """docs/feedforward_table.md: (wall, variant, Gamma) -> the seven figure cells."""
    rows = {}
    for u in _units(FEEDFORWARD_TABLE):
        if u.startswith("| ") and not u.startswith("| wall") and not u.startswith("|---"):
            c = cells(u)
            rows[(c[0], c[1], c[2])] = c[3:]
    return rows


FF_COLUMNS = ("rms_target", "max_target", "rms_reference", "max_reference", "voltage_step", "saturation", "peak_force")
NOMINAL_WALL, STIFF_WALL, SOFT_WALL = "nominal 5 kN/m at 0.55 m", "stiff 20 kN/m at 0.53 m", "soft 2 kN/m at 0.56 m"


def ff(wall: str, variant: str, column: str, gamma_text: str = "1e-05") -> str:
    return ff_table()[(wall, variant, gamma_text)][FF_COLUMNS.index(column)]


def ff_x(wall: str, variant: str, column: str, gamma_text: str = "1e-05") -> float:
    return float(ff(wall, variant, column, gamma_text).split(" ")[0])


def ff_span(wall: str, variant: str, gamma_text: str = "1e-05") -> tuple[float, float]:
    text = ff(wall, variant, "saturation", gamma_text)
    low, high = re.search(r"\[([\d.]+)–([\d.]+)\]", text).groups()
    return float(low), float(high)


def ff_lag_note() -> float:
    text = unit(FEEDFORWARD_TABLE, "(Kd/Kp) x RMS |x_t'|")
    return float(re.search(r"t > 1 s\): ([\d.]+) mm", text).group(1))


def verification():
    return _json("docs/accuracy/verification.json")


def contact():
    return _json("docs/accuracy/contact.json")


# ---------------------------------------------------------------------------------- the cases
# (section, page, label of the paragraph/row, expected text built from the output)

_A, _B, _C, _FF = "| (a) the earlier voltage law", "| (b) the FS controller tracks", "| (c) removing the FS corrective term", "| (ff) beyond the paper"
_ROB_FS = "**Where the FS controller's robustness ends"
_ROB_FF = "**FS with feedforward moves the wall edge out.**"
_ROB_V = "**How the voltage law fails"
_ROB_WIDE = "**Everything widened at once**"
_ROB_NOISE = "Sensor noise moves four means"

CASES: list[tuple[str, str, str, object]] = [
    # --- docs/reproduction/README.md: the verdicts table (metrics.json runs, gamma_sensitivity, verdicts)
    ("repro_verdicts", REPRO, _A, lambda: f"| **{verdict_of('a')['verdict']}** |"),
    ("repro_verdicts", REPRO, _A, lambda: f"rail to rail at up to {max(run('voltage')['dominant_frequency']):.0f} Hz, motors saturate up to {max(run('voltage')['saturation_percent']):.0f} % of the time, currents reach {max(run('voltage')['peak_current']):.0f} A (FS: {max(run('fs')['peak_current']):.0f} A)"),
    ("repro_verdicts", REPRO, _A, lambda: f"(RMS \\|x − x_t\\| {f(run('voltage')['rms_error_target'] * 1e3, 2)} mm)"),
    ("repro_verdicts", REPRO, _B, lambda: f"| **{verdict_of('b')['verdict']}** |"),
    ("repro_verdicts", REPRO, _B, lambda: f"RMS \\|x − xr\\| {f(run('fs')['rms_error_reference'] * 1e3, 2)} mm (max {f(run('fs')['max_error_reference'] * 1e3, 2)} mm), {f(run('fs')['mean_voltage_step'], 3)} V mean change per period, {max(run('fs')['saturation_percent']):.0f} % saturation, peak force {f(run('fs')['peak_force'], 1)} N"),
    ("repro_verdicts", REPRO, _C, lambda: f"| **{verdict_of('c')['verdict']}** |"),
    ("repro_verdicts", REPRO, _C, lambda: "rises from {} to {} mm (+{:.0f} %)".format(
        f(run("fs")["rms_error_reference"] * 1e3, 2), f(run("fs_no_corrective")["rms_error_reference"] * 1e3, 2),
        (run("fs_no_corrective")["rms_error_reference"] / run("fs")["rms_error_reference"] - 1) * 100)),
    ("repro_verdicts", REPRO, _C, lambda: f"(Gamma = 1e-6: {f(min(r['rms_error_reference'] for r in metrics()['gamma_sensitivity']) * 1e3, 2)} mm)"),
    ("repro_verdicts", REPRO, _FF, lambda: f"| **{verdict_of('ff')['verdict']}** |"),
    ("repro_verdicts", REPRO, _FF, lambda: f"RMS \\|x − x_t\\| {f(run('fs_ff')['rms_error_target'] * 1e3, 2)} mm against the paper's law's {f(run('fs')['rms_error_target'] * 1e3, 2)} mm, {f(run('fs_ff')['mean_voltage_step'], 3)} V per period against {f(run('fs')['mean_voltage_step'], 3)} V, saturation {half_even(max(run('fs_ff')['saturation_percent']), 2)} % of the worst motor's steps"),
    # --- docs/reproduction/README.md: the discussion
    ("repro_a", REPRO, "**(a) The earlier voltage law.**", lambda: "five of the six at {}–{:.0f} Hz (joint 2's dominant frequency is {:.0f} Hz".format(
        g(min(v for v in run("voltage")["dominant_frequency"] if v > 1), 2), max(run("voltage")["dominant_frequency"]), run("voltage")["dominant_frequency"][1])),
    ("repro_a", REPRO, "**(a) The earlier voltage law.**", lambda: "saturates {:.0f}–{:.0f} % of the time".format(min(run("voltage")["saturation_percent"]), max(run("voltage")["saturation_percent"]))),
    ("repro_a", REPRO, "**(a) The earlier voltage law.**", lambda: "the three large motors reach {:.0f}–{:.0f} A, {} times the FS controller's".format(
        min(run("voltage")["peak_current"][:3]), max(run("voltage")["peak_current"][:3]),
        {3: "three"}[round(max(run("voltage")["peak_current"][:3]) / max(run("fs")["peak_current"][:3]))])),
    ("repro_a", REPRO, "**(a) The earlier voltage law.**", lambda: f"(RMS {f(run('voltage')['rms_error_target'] * 1e3, 2)} mm from `x_t`, and a {'higher' if run('voltage')['return'] > run('fs')['return'] else 'lower'} return than the FS controller"),
    ("repro_b", REPRO, "**(b) The FS controller.**", lambda: f"First contact at {f(run('fs')['first_contact_time'], 3)} s"),
    ("repro_b", REPRO, "**(b) The FS controller.**", lambda: f"peak force {f(run('fs')['peak_force'], 1)} N (paper ≈ 60 N; the impedance equilibrium predicts {f(metrics()['context']['equilibrium_force'], 1)} N)"),
    ("repro_b", REPRO, "**(b) The FS controller.**", lambda: f"RMS `||x − xr||` {f(run('fs')['rms_error_reference'] * 1e3, 2)} mm (max {f(run('fs')['max_error_reference'] * 1e3, 2)} mm)"),
    ("repro_b", REPRO, "**(b) The FS controller.**", lambda: f"voltage changes of {f(run('fs')['mean_voltage_step'], 3)} V per period with {g(min(run('fs')['dominant_frequency']), 2)}–{g(max(run('fs')['dominant_frequency']), 2)} Hz content"),
    ("repro_b", REPRO, "**(b) The FS controller.**", lambda: f"its target impedance `x_t` ({f(run('fs')['rms_error_target'] * 1e3, 2)} mm RMS)"),
    ("repro_c", REPRO, "**(c) The corrective term.**", lambda: "rises from {} to {} mm (+{:.0f} %) and the orientation error from {} to {} mrad".format(
        f(run("fs")["rms_error_reference"] * 1e3, 2), f(run("fs_no_corrective")["rms_error_reference"] * 1e3, 2),
        (run("fs_no_corrective")["rms_error_reference"] / run("fs")["rms_error_reference"] - 1) * 100,
        f(run("fs")["rms_orientation_error"] * 1e3, 2), f(run("fs_no_corrective")["rms_orientation_error"] * 1e3, 2))),
    ("repro_c", REPRO, "**(c) The corrective term.**", lambda: "`sensitivity.md` varies only `Gamma`: {} mm at 1e-4, {} mm at 1e-5, {} mm at 1e-6".format(
        g(gamma(1e-4)["rms_error_reference"] * 1e3), g(gamma(1e-5)["rms_error_reference"] * 1e3), g(gamma(1e-6)["rms_error_reference"] * 1e3))),
    ("repro_c", REPRO, "**(c) The corrective term.**", lambda: f"at 1e-7 the adaptation destabilizes the loop ({max(gamma(1e-7)['saturation_percent']):.0f} % saturation)"),
    ("repro_c", REPRO, "**(c) The corrective term.**", lambda: f"already makes `x` follow `xr` to {f(run('fs_no_corrective')['rms_error_reference'] * 1e3, 2)} mm"),
    ("repro_jt", REPRO, "**`J^T` mapping.**", lambda: f"misses its target by up to {g(run('fs_transpose')['max_error_target'] * 1e3)} mm"),
    ("repro_ff", REPRO, "**(ff) Beyond the paper: FS with feedforward.**", lambda: f"to {f(run('fs_ff')['rms_error_target'] * 1e3, 2)} mm RMS (max {f(run('fs_ff')['max_error_target'] * 1e3, 2)} mm)"),
    ("repro_ff", REPRO, "**(ff) Beyond the paper: FS with feedforward.**", lambda: f"as the paper's law ({g(run('fs_ff')['mean_voltage_step'])} V per period)"),
    ("repro_ff", REPRO, "**(ff) Beyond the paper: FS with feedforward.**", lambda: f"no saturation after the first {ff_span(NOMINAL_WALL, 'fs_ff')[1] * 1e3:.0f} ms"),
    ("repro_ff", REPRO, "**(ff) Beyond the paper: FS with feedforward.**", lambda: f"model is {f(run('fs_ff')['rms_error_reference'] * 1e3, 2)} mm by construction"),
    # --- docs/robustness/README.md: the folders table (robustness.json of each folder)
    ("rob_folders", ROBUST, "| `.` (this folder) | `puma-impedance robustness`", lambda: f"| {study()['episodes']:,} per controller and noise setting"),
    ("rob_folders", ROBUST, "| `.` (this folder) | `puma-impedance robustness`", lambda: "motor R, L, Km = Kb ×{}–{} (each motor its own factor), link masses ×{}–{}, wall {:.0f}–{:.0f} kN/m at 0.55 ± {} m".format(
        *study()["randomization"]["resistance"], *study()["randomization"]["link_mass"],
        *(5 * k for k in study()["randomization"]["wall_stiffness"]), study()["randomization"]["wall_position"][1])),
    ("rob_folders", ROBUST, "| `wide/` |", lambda: "--resistance {} {} --inductance {} {} --motor-constant {} {} --link-mass {} {} --wall-stiffness {} {:.0f} --wall-position {} {}".format(
        *(x for k in ("resistance", "inductance", "motor_constant", "link_mass", "wall_stiffness", "wall_position") for x in study(WIDE)["randomization"][k]))),
    ("rob_folders", ROBUST, "| `wide/` |", lambda: f"| {study(WIDE)['episodes']:,}, every range widened at once |"),
    ("rob_folders", ROBUST, "| `sweeps/<parameter>/` |", lambda: f"{study(sweep('wall_stiffness'))['episodes']} plants, `--range-bins {study(sweep('wall_stiffness'))['range_bins']}`"),
    ("rob_folders", ROBUST, "| `sweeps/<parameter>/` |", lambda: "wall stiffness {:.0f}–{:.0f} kN/m, Km = Kb ×{}–{}, R ×{}–{}, link masses ×{}–{}".format(
        *(5 * k for k in study(sweep("wall_stiffness"))["randomization"]["wall_stiffness"]), *study(sweep("motor_constant"))["randomization"]["motor_constant"],
        *study(sweep("resistance"))["randomization"]["resistance"], *study(sweep("link_mass"))["randomization"]["link_mass"])),
    ("rob_defs", ROBUST, "A **failure** is any of", lambda: f"a motor saturated more than {study()['saturation_limit_percent']:.0f} % of the time; a peak contact force above {study()['force_bound']:.0f} N; an RMS tracking error above {study()['error_bound'] * 1e3:.0f} mm"),
    ("rob_table", ROBUST, "## The default ranges, 1,000 plants (noise off)", lambda: f"{study()['episodes']:,} plants"),
    # --- docs/robustness/README.md: the sensor noise paragraph
    ("rob_noise", ROBUST, _ROB_NOISE, lambda: "corrective term ({} to {} V, {} to {} V)".format(
        sig(rm("fs", "mean_voltage_step", "mean")), sig(rm("fs", "mean_voltage_step", "mean", "on")),
        sig(rm("fs_no_corrective", "mean_voltage_step", "mean")), sig(rm("fs_no_corrective", "mean_voltage_step", "mean", "on")))),
    ("rob_noise", ROBUST, _ROB_NOISE, lambda: f"({sig(rm('fs_ff', 'mean_voltage_step', 'mean'))} to {sig(rm('fs_ff', 'mean_voltage_step', 'mean', 'on'))} V)"),
    ("rob_noise", ROBUST, _ROB_NOISE, lambda: "{} times for FS with feedforward".format(
        {6: "six"}[round(rm("fs_ff", "mean_voltage_step", "mean", "on") / rm("fs_ff", "mean_voltage_step", "mean"))])),
    ("rob_noise", ROBUST, _ROB_NOISE, lambda: "rises by a {} for FS".format(
        {6: "sixth"}[round(1 / (rm("fs", "mean_voltage_step", "mean", "on") / rm("fs", "mean_voltage_step", "mean") - 1))])),
    ("rob_noise", ROBUST, _ROB_NOISE, lambda: f"grows from {f(rm('fs_ff', 'max_error_reference', 'mean') * 1e3, 2)} to {f(rm('fs_ff', 'max_error_reference', 'mean', 'on') * 1e3, 2)} mm"),
    # --- docs/robustness/README.md: what the 1,000 plants show
    ("rob_fs", ROBUST, _ROB_FS, lambda: f"({f(rm('fs', 'tracking_error', 'mean') * 1e3, 2)} mm, 95 % of the plants under {f(rm('fs', 'tracking_error', 'p95') * 1e3, 2)} mm)"),
    ("rob_fs", ROBUST, _ROB_FS, lambda: f"but {f(fail('fs', 'force_above')['p'] * 100, 1)} % of the plants push the peak force above {study()['force_bound']:.0f} N (worst {rm('fs', 'peak_force', 'worst'):.0f} N) and {f(fail('fs', 'saturating')['p'] * 100, 1)} % saturate a motor more than {study()['saturation_limit_percent']:.0f} %"),
    ("rob_fs", ROBUST, _ROB_FS, lambda: "in the {} of the plants with {}–{:.0f} kN/m, {} % fail, against {}–{} % below".format(
        {5: "fifth"}[study()["episodes"] // rbin("fs", "wall_stiffness", 4)["n"]],
        f(rbin("fs", "wall_stiffness", 4)["low"] / 1e3, 1), rbin("fs", "wall_stiffness", 4)["high"] / 1e3, bin_pct(rbin("fs", "wall_stiffness", 4)),
        min((bin_pct(rbin("fs", "wall_stiffness", i)) for i in range(4)), key=float), max((bin_pct(rbin("fs", "wall_stiffness", i)) for i in range(4)), key=float))),
    ("rob_fs", ROBUST, _ROB_FS, lambda: f"no plant fails up to {f(onset('wall_stiffness', 'fs')['passed_max'] / 1e3, 1)} kN/m and every plant fails from {f(onset('wall_stiffness', 'fs')['failed_min'] / 1e3, 1)} kN/m"),
    ("rob_fs", ROBUST, _ROB_FS, lambda: f"ρ = {signed(rho('fs', 'motor_constant'))})"),
    ("rob_fs", ROBUST, _ROB_FS, lambda: "rises from {} % (Km ×{}–{}) to {} % (×{}–{})".format(
        bin_pct(rbin("fs", "motor_constant", 0)), f(rbin("fs", "motor_constant", 0)["low"], 2), f(rbin("fs", "motor_constant", 0)["high"], 2),
        bin_pct(rbin("fs", "motor_constant", 4)), f(rbin("fs", "motor_constant", 4)["low"], 2), f(rbin("fs", "motor_constant", 4)["high"], 2))),
    ("rob_fs", ROBUST, _ROB_FS, lambda: "(no failure over ×{}–{} with the rest nominal".format(
        f(onset("link_mass", "fs")["passed_min"], 2), g(onset("link_mass", "fs")["passed_max"], 2))),
    ("rob_ff", ROBUST, _ROB_FF, lambda: f"(worst error {f(rm('fs_ff', 'tracking_error', 'worst') * 1e3, 2)} mm, worst force {rm('fs_ff', 'peak_force', 'worst'):.0f} N); its only failures are saturation ({f(fail('fs_ff', 'saturating')['p'] * 100, 1)} %)"),
    ("rob_ff", ROBUST, _ROB_FF, lambda: "({} % of the plants with Km ×{}–{} against {} % with ×{}–{})".format(
        bin_pct(rbin("fs_ff", "motor_constant", 0)), f(rbin("fs_ff", "motor_constant", 0)["low"], 2), f(rbin("fs_ff", "motor_constant", 0)["high"], 2),
        bin_pct(rbin("fs_ff", "motor_constant", 4)), f(rbin("fs_ff", "motor_constant", 4)["low"], 2), f(rbin("fs_ff", "motor_constant", 4)["high"], 2))),
    ("rob_ff", ROBUST, _ROB_FF, lambda: f"it holds to {f(onset('wall_stiffness', 'fs_ff')['passed_max'] / 1e3, 1)} kN/m and fails from {f(onset('wall_stiffness', 'fs_ff')['failed_min'] / 1e3, 1)} kN/m"),
    ("rob_v", ROBUST, _ROB_V, lambda: f"{f(fail('voltage', 'saturating')['p'] * 100, 1)} % of the plants saturate a motor more than 5 % of the time (the worst motor {f(rm('voltage', 'max_saturation_percent', 'mean'), 1)} % of the time on average; {max(run('voltage')['saturation_percent']):.0f} % even on the nominal plant)"),
    ("rob_v", ROBUST, _ROB_V, lambda: f"and {f(fail('voltage', 'error_above')['p'] * 100, 1)} % track worse than 5 mm (mean {f(rm('voltage', 'tracking_error', 'mean') * 1e3, 1)} mm, worst {f(rm('voltage', 'tracking_error', 'worst') * 1e3, 1)} mm)"),
    ("rob_v", ROBUST, _ROB_V, lambda: f"the resistance (ρ = {signed(rho('voltage', 'resistance'))}) and the motor constant ({signed(rho('voltage', 'motor_constant'))})"),
    ("rob_v", ROBUST, _ROB_V, lambda: f"({f(fail('voltage', 'force_above')['p'] * 100, 1)} % above 150 N)"),
    ("rob_wide", ROBUST, _ROB_WIDE, lambda: "{} % (FS), {} % (FS with feedforward) and {} % (voltage law) of the plants exceed {:.0f} N".format(
        *(f(fail(c, "force_above", WIDE)["p"] * 100, 1) for c in ("fs", "fs_ff", "voltage")), study(WIDE)["force_bound"])),
    ("rob_wide", ROBUST, _ROB_WIDE, lambda: f"ρ = {signed(rho('fs', 'wall_offset', WIDE))}: a wall up to {study(WIDE)['randomization']['wall_position'][1] * 100:.0f} cm closer) and stiffness ({signed(rho('fs', 'wall_stiffness', WIDE))})"),
    # --- docs/feedforward.md prose (docs/feedforward_table.md; the fs rows cross-checked with metrics.json below)
    ("ff_lag", FEEDFORWARD, "so the arm inherits the reference's lag", lambda: f"RMS `||x - x_t||` = {ff(NOMINAL_WALL, 'fs', 'rms_target')} mm on the nominal scenario"),
    ("ff_lag", FEEDFORWARD, "so the arm inherits the reference's lag", lambda: f"`(Kd/Kp) RMS ||x_t'||` = {f(ff_lag_note(), 1)} mm"),
    ("ff_variants", FEEDFORWARD, "* **The law alone**", lambda: "lagging `xr`: {} mm at the paper's `Gamma = 1e-5`, and {} mm at `Gamma = 1e-6`".format(
        ff(NOMINAL_WALL, "law only", "rms_target"), ff(NOMINAL_WALL, "law only", "rms_target", "1e-06"))),
    ("ff_variants", FEEDFORWARD, "* **The law alone**", lambda: f"against {ff(NOMINAL_WALL, 'fs_ff', 'rms_target')} mm and {ff(NOMINAL_WALL, 'fs_ff', 'rms_target', '1e-06')} mm with (22) changed too"),
    ("ff_variants", FEEDFORWARD, "* **With `x_t''` as well**", lambda: "{} mm instead of {} mm, {} instead of {} V per step".format(
        ff(NOMINAL_WALL, "with x_t''", "rms_target"), ff(NOMINAL_WALL, "fs_ff", "rms_target"),
        ff(NOMINAL_WALL, "with x_t''", "voltage_step"), ff(NOMINAL_WALL, "fs_ff", "voltage_step"))),
    ("ff_variants", FEEDFORWARD, "* **With `x_t''` as well**", lambda: f"on the stiff wall a max of {ff(STIFF_WALL, 'with x_t' + chr(39) * 2, 'max_target')} mm instead of {ff(STIFF_WALL, 'fs_ff', 'max_target')} mm"),
    ("ff_measured", FEEDFORWARD, "Saturation is the worst motor's share", lambda: f"the only saturation is the first {ff_span(NOMINAL_WALL, 'fs_ff')[1] * 1e3:.0f} ms"),
    ("ff_measured", FEEDFORWARD, "(4 s scenario, seed 0; errors over t > 1 s;", lambda: "(about {:.0f} mm)".format(ff_x(NOMINAL_WALL, "fs_ff", "rms_reference"))),
    ("ff_stiff", FEEDFORWARD, "On the stiff, close wall the paper's law saturates", lambda: "saturates {:.0f} % of the time between {} and {} s and hits the wall with {:.0f} N".format(
        ff_x(STIFF_WALL, "fs", "saturation"), f(ff_span(STIFF_WALL, "fs")[0], 2), f(ff_span(STIFF_WALL, "fs")[1], 1), ff_x(STIFF_WALL, "fs", "peak_force"))),
    ("ff_stiff", FEEDFORWARD, "On the stiff, close wall the paper's law saturates", lambda: "follows its target impedance to {} mm and the peak force, {:.0f} N,".format(
        ff(STIFF_WALL, "fs_ff", "rms_target"), ff_x(STIFF_WALL, "fs_ff", "peak_force"))),
    # --- docs/physics.md: verification of the physics (docs/accuracy/verification.json)
    ("physics", PHYSICS, "| pose, geometric and analytical Jacobian", lambda: f"(observed ≤ {e(max(verification()['toolbox_max_abs_difference'].values()))} over {verification()['toolbox_states']})"),
    ("physics", PHYSICS, "| integration, 4 s scenario, recorded FS voltages", lambda: f"max end-effector error **{e(verification()['integration']['tip_error_max_m_substeps_1'])} m** (target 1e-5); {e(verification()['integration']['tip_error_max_m_substeps_2'])} m with 2 sub-steps"),
    ("physics", PHYSICS, "| energy balance of the env's integrator", lambda: f"residual {e(abs(verification()['energy']['residual_over_input']))} of the {verification()['energy']['electrical_input_J']:.0f} J input (tested < 1e-5)"),
    ("physics", PHYSICS, "`integration.py` uses an", lambda: f"the error falls by {f(verification()['integration']['convergence_ratio_h_over_h2'], 2)} per halving of the step"),
    ("physics", PHYSICS, "Stiff walls: the contact-aware sub-steps", lambda: f"against a {contact()['reference_substeps']}-sub-step reference"),
]

# The runs table of docs/reproduction/README.md: row label -> (metrics.json key, scale, significant digits)
_REPRO_ROWS = {
    "first contact": ("first_contact_time", 1.0, 3),
    "peak contact force": ("peak_force", 1.0, 3),
    "RMS \\|x − xr\\|": ("rms_error_reference", 1e3, 3),
    "RMS \\|x − x_t\\|": ("rms_error_target", 1e3, 3),
    "max \\|x − x_t\\|": ("max_error_target", 1e3, 3),
    "RMS orientation error": ("rms_orientation_error", 1e3, 3),
    "time saturated per motor": ("saturation_percent", 1.0, 2),
    "dominant voltage frequency per joint": ("dominant_frequency", 1.0, 2),
    "mean \\|u(k+1) − u(k)\\|": ("mean_voltage_step", 1.0, 3),
    "episode return (default reward)": ("return", 1.0, 3),
}
_REPRO_COLUMNS = ("voltage", "fs", "fs_no_corrective", "fs_transpose", "fs_ff")

# The table of docs/robustness/README.md: its columns, and row label -> the cell built from a summary
_ROB_COLUMNS = ("fs", "fs_ff", "fs_no_corrective", "voltage")


def _p_cell(failure: dict) -> str:
    return f"{f(failure['p'] * 100, 1)} % [{f(failure['ci_low'] * 100, 1)}, {f(failure['ci_high'] * 100, 1)}]"


_ROB_ROWS = {
    "RMS tracking error, mean ± CI (mm)": lambda s: f"{sig(s['metrics']['tracking_error']['mean'] * 1e3)} ± {sig(s['metrics']['tracking_error']['ci95'] * 1e3, 2)}",
    "median [5th, 95th]; 99th; worst (mm)": lambda s: "{} [{}, {}]; {}; {}".format(*(sig(s["metrics"]["tracking_error"][k] * 1e3) for k in ("p50", "p5", "p95", "p99", "worst"))),
    "peak contact force: mean; 99th; worst (N)": lambda s: "; ".join(sig(s["metrics"]["peak_force"][k]) for k in ("mean", "p99", "worst")),
    "P(a motor saturated > 5 %)": lambda s: _p_cell(s["failures"]["saturating"]),
    "P(peak force > 150 N)": lambda s: _p_cell(s["failures"]["force_above"]),
    "P(tracking error > 5 mm)": lambda s: _p_cell(s["failures"]["error_above"]),
    "P(terminated)": lambda s: _p_cell(s["failures"]["terminated"]),
    "Spearman ρ of the error with: wall stiffness; Km = Kb; R": lambda s: "; ".join(signed(s["rank_correlation"][k]["rho"]) for k in ("wall_stiffness", "motor_constant", "resistance")),
}

# Mismatches found on the committed files among CASES: case id ("section-n") -> reason. None so far (the one
# mismatch found, feedforward.md's "a third" against its test's 0.35, is test_feedforward_a_third_is_the_tested_bound).
MISMATCHES: dict[str, str] = {}


def _params():
    params = []
    counters: dict[str, int] = {}
    for section, page, label, expected in CASES:
        counters[section] = counters.get(section, 0) + 1
        case_id = f"{section}-{counters[section]}"
        marks = [pytest.mark.xfail(strict=True, reason=MISMATCHES[case_id])] if case_id in MISMATCHES else []
        params.append(pytest.param(page, label, expected, id=case_id, marks=marks))
    return params


@pytest.mark.parametrize(("page", "label", "expected"), _params())
def test_the_page_prints_the_committed_figure(page: str, label: str, expected) -> None:
    assert_printed(page, label, expected())


# ------------------------------------------------------------------------- whole tables, cell by cell


@pytest.mark.parametrize("label", sorted(_REPRO_ROWS))
def test_reproduction_runs_table_row(label: str) -> None:
    key, scale, digits = _REPRO_ROWS[label]
    row = cells(unit(REPRO, f"| {label} |"))
    assert row[0] == label and len(row) == 2 + len(_REPRO_COLUMNS), row
    for name, printed in zip(_REPRO_COLUMNS, row[2:]):
        value = run(name)[key]
        expected = g_list((v * scale for v in value), digits) if isinstance(value, list) else g(value * scale, digits)
        assert printed == expected, f"{label}, {name}: page {printed!r}, metrics.json {expected!r}"


def test_reproduction_runs_table_column_order() -> None:
    header = cells(unit(REPRO, "| metric | unit | voltage law (9)"))
    labels = [run(name)["label"].replace("J^T", "`J^T`") for name in _REPRO_COLUMNS]
    assert header[2:] == labels


@pytest.mark.parametrize("label", sorted(_ROB_ROWS))
def test_robustness_table_row(label: str) -> None:
    row = cells(unit(ROBUST, f"| {label} |"))
    assert row[0] == label and len(row) == 1 + len(_ROB_COLUMNS), row
    for controller, printed in zip(_ROB_COLUMNS, row[1:]):
        expected = _ROB_ROWS[label](rob(controller))
        assert printed == expected, f"{label}, {controller}: page {printed!r}, robustness.json {expected!r}"


def test_robustness_table_column_order() -> None:
    header = cells(unit(ROBUST, "| | FS controller | FS with feedforward"))
    assert header[1:] == ["FS controller", "FS with feedforward", "FS without corrective term", "voltage law (9)"]
    assert list(study()["controllers"]) == sorted(_ROB_COLUMNS)


@pytest.mark.parametrize("key", [pytest.param(k, id="|".join(k)) for k in (
    (w, v, gm) for gm, variants in (("1e-05", ("fs", "fs_ff", "law only", "with x_t''")), ("1e-06", ("fs", "fs_ff", "law only")))
    for w in ((NOMINAL_WALL, STIFF_WALL, SOFT_WALL) if gm == "1e-05" else (NOMINAL_WALL,)) for v in variants)])
def test_feedforward_page_table_is_the_committed_table(key: tuple[str, str, str]) -> None:
    """docs/feedforward.md's table, row by row, against docs/feedforward_table.md (the command's output)."""
    page_rows = {tuple(cells(u)[:3]): cells(u)[3:] for u in _units(FEEDFORWARD)
                 if u.startswith("| ") and cells(u)[0] in (NOMINAL_WALL, STIFF_WALL, SOFT_WALL)}
    assert set(page_rows) == set(ff_table())
    assert page_rows[key] == ff_table()[key], key


def test_feedforward_table_lag_note_on_the_page() -> None:
    assert_printed(FEEDFORWARD, "(Kd/Kp) × RMS \\|x_t'\\| (nominal wall, fs, t > 1 s)", f"{f(ff_lag_note(), 2)} mm, the lag of (22) driven by `x_t`")


# ------------------------------------------------------------------- figures with a tie to check


def test_sensitivity_figures_of_the_reproduction_page_are_in_metrics_json() -> None:
    """sensitivity.md is generated from metrics.json's gamma_sensitivity; the page quotes the JSON."""
    rows = metrics()["gamma_sensitivity"]
    assert [r["gamma"] for r in rows] == [1e-4, 1e-5, 1e-6, 1e-7]
    best = min(rows, key=lambda r: r["rms_error_reference"])
    assert best["gamma"] == 1e-6 and "(Gamma = 1e-6:" in unit(REPRO, _C)
    assert gamma(1e-5)["rms_error_reference"] == run("fs")["rms_error_reference"]  # the paper's Gamma is the fs run
    assert all(r["termination_reason"] == "" for r in rows)


def test_feedforward_table_agrees_with_the_reproduction_runs() -> None:
    """Two commands, one scenario: the nominal rows of benchmarks/feedforward.py's table and reproduce's metrics.json."""
    for variant, name in (("fs", "fs"), ("fs_ff", "fs_ff")):
        r = run(name)
        assert ff(NOMINAL_WALL, variant, "rms_target") == f(r["rms_error_target"] * 1e3, 2)
        assert ff(NOMINAL_WALL, variant, "max_target") == f(r["max_error_target"] * 1e3, 2)
        assert ff(NOMINAL_WALL, variant, "rms_reference") == f(r["rms_error_reference"] * 1e3, 2)
        assert ff(NOMINAL_WALL, variant, "max_reference") == f(r["max_error_reference"] * 1e3, 2)
        assert ff(NOMINAL_WALL, variant, "voltage_step") == f(r["mean_voltage_step"], 3)
        assert ff(NOMINAL_WALL, variant, "peak_force") == f(r["peak_force"], 1)
        assert ff(NOMINAL_WALL, variant, "saturation").split(" ")[0] == half_even(max(r["saturation_percent"]), 2)
    g6 = gamma(1e-6)
    assert ff(NOMINAL_WALL, "fs", "rms_target", "1e-06") == f(g6["rms_error_target"] * 1e3, 2)
    assert ff(NOMINAL_WALL, "fs", "rms_reference", "1e-06") == f(g6["rms_error_reference"] * 1e3, 2)
    assert ff(NOMINAL_WALL, "fs", "voltage_step", "1e-06") == f(g6["mean_voltage_step"], 3)


def test_robustness_noise_paragraph_counts_the_non_overlapping_means() -> None:
    """"Sensor noise moves four means ... so far that their 95 % intervals ... stop overlapping, and no other"."""
    moved = []
    for controller in study()["controllers"]:
        off, on = rob(controller)["metrics"], rob(controller, "on")["metrics"]
        for metric in off:
            if metric == "tracking_error":  # an alias of the controller's own error metric, not a mean of its own
                continue
            if abs(off[metric]["mean"] - on[metric]["mean"]) > off[metric]["ci95"] + on[metric]["ci95"]:
                moved.append((controller, metric))
    assert sorted(moved) == [("fs", "mean_voltage_step"), ("fs_ff", "max_error_reference"), ("fs_ff", "mean_voltage_step"),
                             ("fs_no_corrective", "mean_voltage_step")]
    assert {"four": 4}[unit(ROBUST, _ROB_NOISE).split("Sensor noise moves ")[1].split(" ")[0]] == len(moved)


def test_robustness_edges_and_sweeps_as_the_page_says() -> None:
    # "every plant fails from 17.3 kN/m" / "holds to 31.1 kN/m and fails from 32.7 kN/m": sharp edges
    for controller in ("fs", "fs_ff"):
        o = onset("wall_stiffness", controller)
        assert o["passed_max"] < o["failed_min"]
    # "The link masses change nothing": no failure of FS in the link-mass sweep
    assert onset("link_mass", "fs")["failed_min"] is None
    assert all(v["k"] == 0 for v in rob("fs", rel=sweep("link_mass"))["failures"].values())
    # "its only failures are saturation": FS with feedforward never above the force or error bound, never terminated
    for kind in ("force_above", "error_above", "terminated"):
        assert fail("fs_ff", kind)["k"] == 0
    # "not by the wall": its failure probability hardly moves over the wall-stiffness bins, unlike FS's last bin
    ff_bins = [b["p"] for b in rob("fs_ff")["failure_by_range"]["wall_stiffness"]]
    assert max(ff_bins) - min(ff_bins) < 0.1 < rbin("fs", "wall_stiffness", 4)["p"] - max(rbin("fs", "wall_stiffness", i)["p"] for i in range(4))
    # "the error follows the wall's position ... and stiffness": the two largest |rho| of FS on wide/
    rhos = {k: abs(v["rho"]) for k, v in rob("fs", rel=WIDE)["rank_correlation"].items()}
    assert sorted(rhos, key=rhos.get, reverse=True)[:2] == ["wall_offset", "wall_stiffness"]
    # voltage law: "follows the resistance and the motor constant, not the wall"
    rhos = {k: abs(v["rho"]) for k, v in rob("voltage")["rank_correlation"].items()}
    assert sorted(rhos, key=rhos.get, reverse=True)[:2] == ["resistance", "motor_constant"]


def test_robustness_episodes_csv_is_the_study_of_the_json() -> None:
    """episodes.csv holds every episode of robustness.json: the counts and a recomputed failure count."""
    for rel in ("docs/robustness", "docs/robustness/wide", "docs/robustness/sweeps/wall_stiffness"):
        s = study(f"{rel}/robustness.json")
        with (ROOT / rel / "episodes.csv").open(encoding="utf-8", newline="") as handle:
            rows = list(csv.DictReader(handle))
        for key, summary in s["summary"].items():
            controller, setting = key.split("|")
            mine = [r for r in rows if r["controller"] == controller and r["setting"] == setting]
            assert len(mine) == s["episodes"] == summary["episodes"], (rel, key)
            above = sum(float(r["peak_force"]) > s["force_bound"] for r in mine)
            assert above == summary["failures"]["force_above"]["k"], (rel, key)


def test_feedforward_closed_loop_bounds_named_on_the_page_are_the_tests() -> None:
    """Section 2's "within −15 % and +2 % ... under 3 mm and a third" has no committed output: the
    named test's bounds are its source."""
    text = unit(FEEDFORWARD, "In closed loop on the simulator the RMS error falls by")
    assert "to within −15 % and +2 % for `Kd` from 40 to 160 and `Kp` 4000 or 8000" in text
    assert "stays under 3 mm and a third of the error without it" in text
    test_text = (ROOT / "tests/test_feedforward.py").read_text(encoding="utf-8")
    assert "0.85 * lag < errors[0] - errors[1] < 1.02 * lag" in test_text
    assert "errors[1] < 3e-3" in test_text
    assert '[(8000.0, 40.0), (8000.0, 160.0), (4000.0, 80.0)]' in test_text


def test_feedforward_a_third_is_the_tested_bound() -> None:
    test_text = (ROOT / "tests/test_feedforward.py").read_text(encoding="utf-8")
    assert re.search(r"errors\[1\] < (errors\[0\] / 3|errors\[0\] \* 1 / 3|0\.33+ \* errors\[0\])", test_text)


def test_physics_bounds_hold_on_the_recorded_verification() -> None:
    v = verification()
    assert max(v["toolbox_max_abs_difference"].values()) < 1e-9
    assert v["integration"]["tip_error_max_m_substeps_1"] < 1e-5
    assert abs(v["energy"]["residual_over_input"]) < 1e-5
    assert 3.0 < v["integration"]["convergence_ratio_h_over_h2"] < 5.5
    assert "the test holds it between 3 and 5.5" in unit(PHYSICS, "`integration.py` uses an")


def test_parameters_page_wall_bounds_are_the_last_rows_of_contact_accuracy() -> None:
    """"accepted up to 1e8 N/m and the wall damping up to 3,000 N s/m ... (contact.md, whose last rows are at that bound)"."""
    cases = contact()["cases"]
    stiffest, most_damped = max(c["wall_stiffness"] for c in cases), max(c["wall_damping"] for c in cases)
    assert (cases[-1]["wall_stiffness"], cases[-1]["wall_damping"]) == (stiffest, most_damped)
    text = unit(PARAMETERS, "The wall stiffness is accepted up to")
    assert f"accepted up to {e(stiffest, 0)} N/m" in text
    assert f"wall damping up to {most_damped:,.0f} N s/m" in text
    for row in ("| `wall_stiffness` |", "| `wall_damping` |"):
        assert re.search(r"\[0, (1e\+08|3000)\]", unit(PARAMETERS, row))
    assert all(c["default"]["terminated"] == "" for c in cases)


def test_agents_readme_results_json_layout() -> None:
    """agents/README.md has no result figures; what it says of results.json's layout holds."""
    text = unit(AGENTS, "`results.json` keeps")
    assert '`summary[policy][condition]["summary"][metric] = {"mean", "ci", "ci95", "n", "std"}`' in text
    for policy in results_summary().values():
        for condition in policy.values():
            for stat in condition["summary"].values():
                assert set(stat) == {"mean", "ci", "ci95", "n", "std"}
    assert (ROOT / "docs/compare/timings/timings.json").is_file()


def results_summary() -> dict:
    return _json("docs/compare/results.json")["summary"]


def test_feedforward_page_stiff_wall_equilibrium_is_the_target_impedances() -> None:
    """"98 N at the deepest point": the target impedance's equilibrium on the stiff, close wall (20 kN/m at 0.53 m),
    from :meth:`TargetImpedance.equilibrium_force` and the default circle, not from the page's own formula."""
    from puma_impedance_env.config import EnvConfig

    config = EnvConfig()
    circle = config.trajectory
    deepest = float(circle.center[0] + circle.radius)
    force = config.target_impedance.equilibrium_force(deepest, 0.53, 20000.0)
    text = unit(FEEDFORWARD, "On the stiff, close wall the paper's law")
    assert f"({force:.0f} N at the deepest point" in text
    assert f"`δ` = {deepest - 0.53:.2f} m beyond the wall" in text
    assert f"`K` = {float(config.target_impedance.stiffness[0]):,.0f} N/m" in text
