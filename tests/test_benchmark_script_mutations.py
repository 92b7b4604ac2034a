"""The computations of the ``benchmarks/`` scripts whose outputs are committed in ``docs/`` (mutation-testing pass).

Each test calls a script's functions on tiny fabricated inputs (monkeypatched runners, fake envs, a fake
clock), so the figures it checks are known in closed form: error metrics, force averages, which run is the
reference, the tables' columns and units, and the refusal to replace a different output without --overwrite.
Nothing is timed on the wall clock.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from controllers.experiments.options import CommandError

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name: str):  # noqa: ANN202
    """Import ``benchmarks/<name>.py`` under a private module name (no clash with other modules)."""
    spec = importlib.util.spec_from_file_location(f"_bench_script_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def verification():  # noqa: ANN201
    return _load("verification")


@pytest.fixture(scope="module")
def contact():  # noqa: ANN201
    return _load("contact_accuracy")


@pytest.fixture(scope="module")
def feedforward():  # noqa: ANN201
    return _load("feedforward")


@pytest.fixture(scope="module")
def python_versions():  # noqa: ANN201
    return _load("python_versions")


@pytest.fixture(scope="module")
def bench_step():  # noqa: ANN201
    return _load("bench_step")


@pytest.fixture(scope="module")
def bench_video():  # noqa: ANN201
    return _load("bench_video")


def _table_rows(text: str) -> list[list[str]]:
    """The body rows of the Markdown tables of ``text``, as lists of stripped cells (header and rule rows dropped)."""
    rows = []
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if not line.startswith("|") or set(line) <= set("|-"):
            continue
        if i + 1 < len(lines) and set(lines[i + 1]) <= set("|-") and lines[i + 1]:
            continue  # (a header)
        rows.append([cell.strip() for cell in line.strip().strip("|").split("|")])
    return rows


# --- verification.py ---------------------------------------------------------------------------------------------
def _fake_integration(monkeypatch, verification, steps: int = 1500):  # noqa: ANN001, ANN202
    """Replace the solvers: the reference is fabricated, each fast run = reference + a known error; tips = q[:3]."""
    reference = np.zeros((steps + 1, 18))
    reference[:300, 0] = 0.6  # the tip's x beyond the wall (0.55 m) in the first 300 of the steps + 1 states
    reference[300:, 0] = 0.5
    errors = {1: {1000: 0.004, 1001: 0.05}, 2: {1000: 0.001, 1200: 0.02}}  # row -> error in joint 2 (and the tip's y)

    def reference_trajectory(plant, y0, voltages, dt, rtol, atol):  # noqa: ANN001, ANN202
        assert (rtol, atol) == (1e-10, 1e-12) and len(voltages) == steps
        return reference.copy()

    def replay(plant, q0, voltages):  # noqa: ANN001, ANN202
        fast = reference.copy()
        for row, e in errors[plant.integrator.substeps].items():
            fast[row, 1] += e
        return fast

    monkeypatch.setattr(verification, "reference_trajectory", reference_trajectory)
    monkeypatch.setattr(verification, "replay", replay)
    monkeypatch.setattr(verification, "tip_positions", lambda plant, states: states[:, :3])
    return np.zeros((steps, 6))


def test_verification_integration_errors_tip_maximum_first_second_window_ratio_and_wall_fraction(monkeypatch, verification):
    """Tip error = the largest distance over the whole run, per sub-step count; the joint error over the first second
    only (the states 0..1000 of a 1 ms period: row 1000 is in, row 1001 out); the ratio h / (h/2); the wall share."""
    out = verification.integration_errors(_fake_integration(monkeypatch, verification))
    assert out["steps"] == 1500
    assert out["tip_error_max_m_substeps_1"] == pytest.approx(0.05)
    assert out["tip_error_max_m_substeps_2"] == pytest.approx(0.02)
    assert out["joint_error_max_rad_first_second_substeps_1"] == pytest.approx(0.004)
    assert out["joint_error_max_rad_first_second_substeps_2"] == pytest.approx(0.001)
    assert out["convergence_ratio_h_over_h2"] == pytest.approx(4.0)
    assert out["fraction_of_steps_at_the_wall"] == pytest.approx(300 / 1501)
    assert verification.CONVERGENCE_STEPS * verification.DT == pytest.approx(1.0)  # ("the first second")


def test_verification_toolbox_differences_are_the_largest_absolute_ones_over_the_states(verification):
    """``worst`` grows with the states (a maximum, not the last state's value), and the first state's figures are the
    absolute differences from the toolbox at the first random state of the seed."""
    pytest.importorskip("roboticstoolbox")
    import roboticstoolbox as rtb

    from puma_impedance_env.arm import PumaArm

    one, three = verification.toolbox_differences(states=1), verification.toolbox_differences(states=3)
    assert set(one) == set(three) and len(one) == 7
    for name in one:
        assert 0.0 <= one[name] <= three[name], name
    robot = rtb.models.DH.Puma560()
    robot.links[0].d = 0.0
    for link in robot.links:
        link.Jm, link.B, link.Tc = 0.0, 0.0, np.zeros(2)
    rng = np.random.default_rng(0)
    q, dq = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-3.0, 3.0, 6)
    arm = PumaArm()
    assert one["mass_matrix"] == pytest.approx(np.max(np.abs(arm.mass_matrix(q) - robot.inertia(q))), rel=1e-9, abs=1e-15)
    assert one["gravity_torque"] == pytest.approx(np.max(np.abs(arm.gravity_torque(q) - robot.gravload(q))), rel=1e-9, abs=1e-15)
    coriolis = np.max(np.abs(arm.coriolis_torque(q, dq) - robot.coriolis(q, dq) @ dq))
    assert one["coriolis_torque"] == pytest.approx(coriolis, rel=1e-9, abs=1e-15)
    # the figures are small but not all zero (a real comparison, not an accumulator stuck at its start)
    assert max(three.values()) > 0.0 and max(three.values()) < 1e-6


def test_verification_energy_account_ratio_is_residual_over_input(verification):
    """On the first 100 recorded periods: the input is positive, and the ratio is residual / input (small)."""
    voltages = np.load(verification.RECORDED)[:100]
    e = verification.energy_account(voltages)
    assert e["electrical_input_J"] > 0.0
    assert e["residual_over_input"] == pytest.approx(e["residual_J"] / e["electrical_input_J"])
    assert abs(e["residual_over_input"]) < 1e-3


def _verification_result() -> dict:
    tb = dict.fromkeys(("pose_position", "pose_rpy", "geometric_jacobian", "analytical_jacobian", "mass_matrix",
                        "gravity_torque", "coriolis_torque"), 1e-12)  # fmt: skip
    tb["mass_matrix"] = 3e-11
    it = {"steps": 4000, "tip_error_max_m_substeps_1": 2e-6, "tip_error_max_m_substeps_2": 5e-7,
          "joint_error_max_rad_first_second_substeps_1": 4e-7, "joint_error_max_rad_first_second_substeps_2": 1e-7,
          "convergence_ratio_h_over_h2": 3.97, "fraction_of_steps_at_the_wall": 0.625}  # fmt: skip
    en = {"electrical_input_J": 123.45, "residual_J": 2e-4, "residual_over_input": 2e-4 / 123.45}
    return {"toolbox_states": 50, "toolbox_max_abs_difference": tb, "integration": it, "energy": en}


def test_verification_markdown_puts_each_figure_in_its_row(verification):
    rows = {r[0]: r[1:] for r in _table_rows(verification.markdown(_verification_result()))}
    assert rows["mass matrix"][0] == "3e-11" and rows["pose position"][0] == "1e-12"
    assert rows["largest end-effector distance, 1 sub-step (m)"][0] == "2e-06"
    assert rows["largest end-effector distance, 2 sub-steps (m)"][0] == "5e-07"
    assert rows["joint-position error ratio for h -> h/2, first second"][0] == "3.97"
    assert rows["fraction of the steps at the wall (reference)"][0] == "0.625"
    assert rows["123.5"][:2] == ["0.0002", "1.6e-06"]


def test_verification_main_regenerates_identically_and_refuses_different_results(monkeypatch, tmp_path, verification):
    monkeypatch.setattr(verification, "run", _verification_result)
    out = tmp_path / "accuracy"
    assert verification.main(["--out", str(out)]) == 0
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(first) == ["verification.json", "verification.md"]
    assert json.loads(first["verification.json"]) == _verification_result()
    verification.main(["--out", str(out)])  # (the same results are rewritten freely: no timings in them)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == first
    (out / "verification.md").write_text("a user's edit\n")
    with pytest.raises(CommandError, match="different results"):
        verification.main(["--out", str(out)])
    assert (out / "verification.md").read_text() == "a user's edit\n"
    verification.main(["--out", str(out), "--overwrite"])
    assert (out / "verification.md").read_bytes() == first["verification.md"]


# --- contact_accuracy.py -----------------------------------------------------------------------------------------
class _FakeContactEnv:
    """Five periods of known tip, period-mean force, sub-steps and energy account; optionally terminating."""

    forces = (0.0, 0.0, 3.0, 6.0, 9.0, 12.0, 15.0)
    substeps = (1, 1, 4, 2, 1, 7, 7)

    def __init__(self, made: list, terminate_at: int | None, **kwargs) -> None:  # noqa: ANN003
        made.append(kwargs)
        self.unwrapped = self
        self.plant = SimpleNamespace(integrator=SimpleNamespace(contact_aware=None, last_substeps=0))
        self.k, self.terminate_at = 0, terminate_at

    def reset(self, seed=None):  # noqa: ANN001, ANN202
        self.k = 0
        return np.zeros(3), {}

    def step(self, action):  # noqa: ANN001, ANN202
        k = self.k
        self.k += 1
        self.plant.integrator.last_substeps = self.substeps[k]
        terminated = self.terminate_at is not None and self.k >= self.terminate_at
        info = {"x": np.array([1e-3 * (k + 1), 2.0, 3.0, 9.0, 9.0, 9.0]), "f_ext_mean": self.forces[k],
                "energy": {"residual": -2.0, "electrical_input": 100.0}}  # fmt: skip
        if terminated:
            info["termination_reason"] = "joint_limit"
        return np.zeros(3), 0.0, terminated, False, info


def _fake_contact(monkeypatch, contact, steps: int, terminate_at: int | None = None) -> list:  # noqa: ANN001
    made: list = []
    monkeypatch.setattr(contact, "STEPS", steps)
    monkeypatch.setattr(contact, "gym", SimpleNamespace(make=lambda name, **kw: _FakeContactEnv(made, terminate_at, **kw)))
    monkeypatch.setattr(contact, "make_controller", lambda name, env: SimpleNamespace(predict=lambda obs: (np.zeros(6), None)))
    return made


def test_contact_run_averages_the_period_mean_force_and_takes_the_most_substeps(monkeypatch, contact):
    made = _fake_contact(monkeypatch, contact, steps=5)
    r = contact.run(1e6, 300.0, substeps=64, contact_aware=False)
    assert made == [{"wall_stiffness": 1e6, "wall_damping": 300.0, "substeps": 64, "track_energy": True}]
    assert r["mean_force"] == pytest.approx(18.0 / 5)  # mean of 0, 0, 3, 6, 9 (not the peak 9)
    assert r["max_substeps"] == 4
    assert r["energy_residual"] == pytest.approx(0.02)  # |-2| / 100
    assert r["terminated"] == ""
    np.testing.assert_allclose(r["path"], [[1e-3 * k, 2.0, 3.0] for k in range(1, 6)])  # the tip position only


def test_contact_run_sets_the_rule_and_stops_at_termination(monkeypatch, contact):
    _fake_contact(monkeypatch, contact, steps=7, terminate_at=3)
    env_seen = []
    original = contact.gym.make
    monkeypatch.setattr(contact, "gym", SimpleNamespace(make=lambda name, **kw: env_seen.append(original(name, **kw)) or env_seen[-1]))
    r = contact.run(5e3, 0.0)
    assert env_seen[0].plant.integrator.contact_aware is True
    assert len(r["path"]) == 3 and r["terminated"] == "joint_limit"
    assert r["mean_force"] == pytest.approx(1.0) and r["max_substeps"] == 4


def test_contact_compare_truncates_to_the_shorter_path_and_takes_the_largest_tip_distance(contact):
    reference = {"path": np.array([[0.0, 0, 0], [0, 0, 0], [0, 0, 0]]), "mean_force": 10.0}
    case = {"path": np.array([[0.0, 0, 0], [3.0, 4.0, 0], [0, 0, 1.0], [100.0, 0, 0]]), "mean_force": 11.0,
            "max_substeps": 5, "energy_residual": 0.25, "terminated": "x"}  # fmt: skip
    c = contact.compare(case, reference)
    assert c["path_error_m"] == pytest.approx(5.0)  # max over periods of the distance (the 4th period is beyond the reference)
    assert c["mean_force_error"] == pytest.approx(0.1)  # (11 - 10) / 10
    assert c["mean_force_N"] == 11.0 and c["max_substeps"] == 5 and c["energy_residual"] == 0.25 and c["terminated"] == "x"
    low = contact.compare({**case, "mean_force": 8.0}, reference)
    assert low["mean_force_error"] == pytest.approx(-0.2)


def _fake_runs(monkeypatch, contact) -> list:  # noqa: ANN001
    """``run`` replaced: a run's mean force encodes its sub-steps (+ 1000 if contact-aware), its path is constant."""
    calls: list = []

    def run(stiffness, damping, substeps=1, contact_aware=True):  # noqa: ANN001, ANN202
        calls.append((stiffness, damping, substeps, contact_aware))
        force = substeps + (1000.0 if contact_aware else 0.0)
        return {"path": np.full((4, 3), 1e-6 * force), "mean_force": force, "max_substeps": substeps,
                "energy_residual": 1e-7 * substeps, "terminated": ""}  # fmt: skip

    monkeypatch.setattr(contact, "run", run)
    monkeypatch.setattr(contact, "CASES", ((5e3, 0.0), (1e8, 3000.0)))
    return calls


def test_contact_main_compares_every_column_with_the_256_substep_reference(monkeypatch, contact):
    calls = _fake_runs(monkeypatch, contact)
    result = contact.main([])
    assert result["steps"] == contact.STEPS == 2000 and result["reference_substeps"] == 256 and result["check_substeps"] == 512
    assert len(result["cases"]) == 2 and len(calls) == 12
    for (k, c), e in zip(((5e3, 0.0), (1e8, 3000.0)), result["cases"], strict=True):
        assert (e["wall_stiffness"], e["wall_damping"]) == (k, c)
        assert e["reference_mean_force_N"] == 256.0  # the reference: 256 fixed sub-steps, rule off
        assert e["reference_energy_residual"] == pytest.approx(256e-7)
        expected = {"default": 1001.0, "one_substep": 1.0, "floor_64": 64.0, "floor_128": 128.0, "reference_check": 512.0}
        for column, force in expected.items():
            assert e[column]["mean_force_N"] == force, column
            assert e[column]["mean_force_error"] == pytest.approx((force - 256.0) / 256.0), column
            assert e[column]["path_error_m"] == pytest.approx(np.sqrt(3) * 1e-6 * abs(force - 256.0)), column
    assert set(calls) == {(k, c, n, aware) for k, c in contact.CASES
                          for n, aware in ((256, False), (1, True), (1, False), (64, False), (128, False), (512, False))}  # fmt: skip


def test_contact_markdown_columns_and_units(contact):
    col = lambda path, force, n, energy: {"path_error_m": path, "mean_force_error": force, "max_substeps": n,  # noqa: E731
                                          "energy_residual": energy, "mean_force_N": 0.0, "terminated": ""}  # fmt: skip
    case = {"wall_stiffness": 1e6, "wall_damping": 300.0, "reference_mean_force_N": 12.34,
            "default": col(1.5e-6, 0.0123, 9, 3.0e-6), "one_substep": col(2.5e-4, -0.25, 1, 1e-3),
            "floor_64": col(1e-7, 0, 64, 0), "floor_128": col(2e-7, 0, 128, 0), "reference_check": col(3e-7, 0, 512, 0)}  # fmt: skip
    text = contact.markdown({"steps": 2000, "reference_substeps": 256, "check_substeps": 512, "cases": [case]})
    (row,) = _table_rows(text)
    assert row == ["1e+06", "300", "12.3", "0.0015", "+1.23 %", "9", "3.0e-06", "0.250", "-25.0 %", "0.0001 / 0.0002", "0.0003"]
    assert "first 2000 steps (2 s)" in text and "against 256 sub-steps" in text


def test_contact_main_refuses_to_replace_different_results(monkeypatch, tmp_path, contact):
    _fake_runs(monkeypatch, contact)
    contact.main(["--out", str(tmp_path)])
    written = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert sorted(written) == ["contact.json", "contact.md"]
    contact.main(["--out", str(tmp_path)])  # (no timings: the same bytes again, accepted)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == written
    (tmp_path / "contact.json").write_text("{}\n")
    with pytest.raises(CommandError, match="different results"):
        contact.main(["--out", str(tmp_path)])
    assert (tmp_path / "contact.json").read_text() == "{}\n"
    contact.main(["--out", str(tmp_path), "--overwrite"])
    assert (tmp_path / "contact.json").read_bytes() == written["contact.json"]


# --- feedforward.py ----------------------------------------------------------------------------------------------
def _fake_episodes(monkeypatch, feedforward) -> list:  # noqa: ANN001
    """``run_episode``/``episode_metrics`` replaced: the target moves at 0.5 m/s until 1 s, then at 0.2 m/s; motor 3
    saturates in the periods 5..20; the metrics are distinct numbers."""
    calls: list = []
    dt, n = 1e-3, 3000
    time = dt * np.arange(n)
    speed = np.where(np.arange(n - 1) < 1000, 0.5, 0.2)  # the speed over (t_k, t_k+1]: 0.2 once t_k+1 > 1 s
    x_t = np.zeros((n, 6))
    x_t[1:, 0] = np.cumsum(speed * dt)
    saturated = np.zeros((n, 6), bool)
    saturated[5:21, 2] = True
    record = SimpleNamespace(time=time, x_t=x_t, saturated=saturated, dt=dt)

    def run_episode(env, controller, seed):  # noqa: ANN001, ANN202
        wall = env.unwrapped.plant.wall
        calls.append((wall.stiffness, wall.position, type(controller).__name__, controller.feedforward,
                      controller.estimator.gamma, seed))  # fmt: skip
        return record

    metrics = {"termination_reason": "", "rms_error_target": 1.0, "max_error_target": 2.0, "rms_error_reference": 3.0,
               "max_error_reference": 4.0, "mean_voltage_step": 5.0, "saturation_percent": [1.0, 0.0, 7.0, 3.0, 0.0, 0.0],
               "peak_force": 6.0}  # fmt: skip
    monkeypatch.setattr(feedforward, "run_episode", run_episode)
    monkeypatch.setattr(feedforward, "episode_metrics", lambda record: dict(metrics))
    return calls


def test_feedforward_run_covers_every_wall_variant_and_gamma(monkeypatch, feedforward):
    calls = _fake_episodes(monkeypatch, feedforward)
    rows = feedforward.run(seed=3)
    walls = [(5000.0, 0.55), (20000.0, 0.53), (2000.0, 0.56)]
    classes = [("FourierSeriesImpedanceController", False), ("FourierSeriesImpedanceController", True),
               ("LawOnlyFeedforward", True), ("AccelerationFeedforward", True)]  # fmt: skip
    expected = [(k, x, c, ff, 1e-5, 3) for k, x in walls for c, ff in classes]
    expected += [(5000.0, 0.55, c, ff, 1e-6, 3) for c, ff in classes[:3]]
    assert [tuple(pytest.approx(v) if isinstance(v, float) else v for v in c) for c in calls] == expected
    assert [(r["variant"], r["gamma"]) for r in rows[-3:]] == [("fs", 1e-6), ("fs_ff", 1e-6), ("law only", 1e-6)]
    assert all(r["wall"] == "nominal 5 kN/m at 0.55 m" for r in rows[-3:]) and len(rows) == 15


def test_feedforward_run_row_figures(monkeypatch, feedforward):
    _fake_episodes(monkeypatch, feedforward)
    row = feedforward.run()[0]
    assert (row["rms_error_target"], row["max_error_target"], row["rms_error_reference"], row["max_error_reference"]) == (1, 2, 3, 4)
    assert row["mean_voltage_step"] == 5.0 and row["peak_force"] == 6.0
    assert row["saturation_percent"] == 7.0  # the worst motor's
    assert row["saturated_from"] == pytest.approx(0.005) and row["saturated_until"] == pytest.approx(0.020)
    # (Kd / Kp) x RMS |x_t'| over t > 1 s = 0.01 s x 0.2 m/s (the 0.5 m/s of the first second left out)
    assert row["lag_of_22"] == pytest.approx(0.01 * 0.2)


def test_feedforward_variants_add_the_documented_terms(feedforward):
    import gymnasium as gym

    env = gym.make("PumaImpedance-v0")
    dx, ddx = np.arange(1.0, 7.0), np.arange(10.0, 16.0)
    full = feedforward.AccelerationFeedforward(env, feedforward=True)
    law_only = feedforward.LawOnlyFeedforward(env, feedforward=True)
    kd = full.kd
    np.testing.assert_allclose(full._law_feedforward(dx, ddx), kd * dx + ddx)  # Kp (wp^d - x_t) = Kd x_t' + x_t''
    np.testing.assert_allclose(full._reference_feedforward(dx, ddx), kd * dx + ddx)
    np.testing.assert_allclose(law_only._law_feedforward(dx, ddx), kd * dx)
    np.testing.assert_allclose(law_only._reference_feedforward(dx, ddx), 0.0)


def _ff_row(**changes) -> dict:  # noqa: ANN003
    row = {"wall": "w", "variant": "fs", "gamma": 1e-5, "termination_reason": "", "rms_error_target": 0.00746,
           "max_error_target": 0.00804, "rms_error_reference": 0.00155, "max_error_reference": 0.00202,
           "mean_voltage_step": 0.0571, "saturation_percent": 1.234, "saturated_from": None, "saturated_until": None,
           "peak_force": 62.24, "lag_of_22": 0.00311}  # fmt: skip
    return {**row, **changes}


def test_feedforward_table_columns_units_span_and_lag_note(feedforward):
    rows = [_ff_row(), _ff_row(variant="fs_ff", gamma=1e-6, saturated_from=0.0, saturated_until=0.0126,
                               termination_reason="joint_limit", lag_of_22=0.5)]  # fmt: skip
    text = feedforward.table(rows)
    body = _table_rows(text)
    assert body[0] == ["w", "fs", "1e-05", "7.46", "8.04", "1.55", "2.02", "0.057", "1.23", "62.2"]
    assert body[1][:3] == ["w", "fs_ff", "1e-06"]
    assert body[1][8] == "1.23 [0.000–0.013]" and body[1][10] == "joint_limit"
    assert "RMS |x_t'| (nominal wall, fs, t > 1 s): 3.11 mm" in text  # the first row's lag, in mm


def test_feedforward_main_refuses_to_replace_a_different_table(monkeypatch, tmp_path, feedforward):
    monkeypatch.setattr(feedforward, "run", lambda seed: [_ff_row()])
    md, js = tmp_path / "table.md", tmp_path / "rows.json"
    feedforward.main(["--md", str(md), "--json", str(js)])
    text = md.read_text()
    assert text.startswith(f"Generated by `python benchmarks/feedforward.py --md {md}` (seed 0).\n\n| wall |")
    assert json.loads(js.read_text()) == [_ff_row()]
    feedforward.main(["--md", str(md), "--json", str(js)])  # (the same table again: accepted)
    md.write_text("mine\n")
    with pytest.raises(CommandError, match="different content"):
        feedforward.main(["--md", str(md)])
    assert md.read_text() == "mine\n"
    js.write_text("[]\n")
    with pytest.raises(CommandError, match="different content"):
        feedforward.main(["--json", str(js)])
    assert js.read_text() == "[]\n"
    feedforward.main(["--md", str(md), "--overwrite"])
    assert md.read_text() == text


# --- python_versions.py ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "output, expected",
    [
        ("....\n4 passed in 1.20s\n", {"passed": 4, "skipped": 0, "failed": 0, "errors": 0}),
        ("F.s\nFAILED tests/test_a.py::test_x - assert 1 error\n1 failed, 1 passed, 1 skipped, 1 error in 2.00s\n",
         {"passed": 1, "skipped": 1, "failed": 1, "errors": 1}),
        ("3 passed\nother output\n2 failed, 10 passed, 3 errors in 9s\n", {"passed": 10, "skipped": 0, "failed": 2, "errors": 3}),
        ("no summary\n", {"passed": 0, "skipped": 0, "failed": 0, "errors": 0}),
        ("1 failed, 2 passed, 4 xfailed, 1 xpassed in 1s\n", {"passed": 2, "skipped": 0, "failed": 1, "errors": 0}),
    ],
)
def test_python_versions_summary_counts_read_the_last_summary_line(python_versions, output, expected):
    assert python_versions._summary_counts(output) == expected


@pytest.mark.parametrize(
    "status, output, failed, errors",
    [(1, "F..E\n1 failed, 2 passed, 1 error in 0.5s\n", 1, 1),
     (2, "!!! Interrupted: 1 error during collection !!!\n1 error in 0.3s\n", 0, 1)],  # (no failure, yet not passed)
)
def test_python_versions_check_records_failures_and_the_suites_status(monkeypatch, python_versions, status, output,
                                                                      failed, errors):  # fmt: skip
    """``tests_passed`` is pytest's exit status (a collection error fails the suite with no failed test)."""
    commands: list = []

    def run(cmd, **kwargs):  # noqa: ANN001, ANN003, ANN202
        commands.append(list(cmd))
        if "platform" in " ".join(cmd):
            return subprocess.CompletedProcess(cmd, 0, "3.12.9\n", "")
        if "pytest" in cmd:
            return subprocess.CompletedProcess(cmd, status, output, "")
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(python_versions.subprocess, "run", run)
    monkeypatch.setattr(python_versions.shutil, "copytree", lambda src, dst, ignore=None: Path(dst).mkdir())
    record = python_versions.check("python3.12")
    assert record == {"python": "3.12.9", "installed": True, "failed": failed, "errors": errors, "tests_passed": False}
    assert any("pytest" in c for c in commands) and any("install" in c for c in commands)


def test_python_versions_check_records_an_install_failure_without_running_the_tests(monkeypatch, python_versions):
    def run(cmd, **kwargs):  # noqa: ANN001, ANN003, ANN202
        assert "pytest" not in cmd
        if "platform" in " ".join(cmd):
            return subprocess.CompletedProcess(cmd, 0, "3.11.1\n", "")
        if "install" in cmd:
            return subprocess.CompletedProcess(cmd, 1, "", "resolving\nERROR: no matching distribution\n")
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(python_versions.subprocess, "run", run)
    monkeypatch.setattr(python_versions.shutil, "copytree", lambda src, dst, ignore=None: Path(dst).mkdir())
    assert python_versions.check("python3.11") == {"python": "3.11.1", "installed": False,
                                                   "install_error": ["ERROR: no matching distribution"]}  # fmt: skip


def test_python_versions_main_status_and_json(monkeypatch, tmp_path, python_versions):
    results = {"a": {"python": "3.11.0", "installed": True, "failed": 0, "errors": 0, "tests_passed": True},
               "b": {"python": "3.12.0", "installed": True, "failed": 2, "errors": 0, "tests_passed": False}}  # fmt: skip
    monkeypatch.setattr(python_versions, "check", lambda interpreter: results[interpreter])
    out = tmp_path / "versions.json"
    assert python_versions.main(["--json", str(out), "a", "b"]) == 1  # one suite failed
    assert json.loads(out.read_text()) == {"checks": [results["a"], results["b"]]}
    with pytest.raises(CommandError, match="exists"):
        python_versions.main(["--json", str(out), "a"])
    assert python_versions.main(["--json", str(out), "--overwrite", "a"]) == 0
    assert json.loads(out.read_text()) == {"checks": [results["a"]]}


# --- bench_step.py -----------------------------------------------------------------------------------------------
class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class _ClockedEnv:
    """Each step takes 1 s of the fake clock, each reset 100 s; episodes of 3 steps."""

    def __init__(self, clock: _Clock) -> None:
        self.clock, self.k, self.resets = clock, 0, 0

    def step(self, a):  # noqa: ANN001, ANN202
        self.clock.now += 1.0
        self.k += 1
        return None, 0.0, self.k % 3 == 0, False, {}

    def reset(self, **kwargs):  # noqa: ANN003, ANN202
        self.clock.now += 100.0
        self.resets += 1
        return None, {}


def test_bench_step_block_is_seconds_per_step_with_resets_left_out(monkeypatch, bench_step):
    clock = _Clock()
    monkeypatch.setattr(bench_step.time, "perf_counter", clock)
    env = _ClockedEnv(clock)
    assert bench_step._block(env, np.zeros((7, 6))) == pytest.approx(1.0)
    assert env.resets == 2


def test_bench_step_main_reports_medians_and_the_throughput_ratio(monkeypatch, tmp_path, bench_step):
    per_step = {"puma": iter([9.0, 1e-5, 2e-5, 3e-5, 1.0]), "reacher": iter([9.0, 4e-5, 6e-5, 8e-5, 1e-5])}  # warm-up first
    envs = {"PumaImpedance-v0": SimpleNamespace(name="puma", reset=lambda **kw: None),
            "Reacher-v5": SimpleNamespace(name="reacher", reset=lambda **kw: None)}  # fmt: skip
    monkeypatch.setattr(bench_step, "gym", SimpleNamespace(make=lambda name: envs[name], Env=object))
    monkeypatch.setattr(bench_step, "_block", lambda env, actions: next(per_step[env.name]))
    out = tmp_path / "step.json"
    result = bench_step.main(["--blocks", "4", "--steps", "10", "--json", str(out)])
    assert result["envs"]["PumaImpedance-v0"]["median_us_per_step"] == pytest.approx(25.0)  # median of 10, 20, 30, 1e6
    assert result["envs"]["PumaImpedance-v0"]["steps_per_s"] == pytest.approx(40000.0)
    assert result["envs"]["Reacher-v5"]["median_us_per_step"] == pytest.approx(50.0)
    assert result["ratio_puma_over_reacher_throughput"] == pytest.approx(2.0)  # Puma twice as fast
    assert json.loads(out.read_text()) == result


# --- bench_video.py ----------------------------------------------------------------------------------------------
def test_bench_video_refuses_a_non_empty_out_folder_before_recording(monkeypatch, tmp_path, bench_video):
    recorded: list = []
    monkeypatch.setattr(bench_video, "record", lambda out, steps, every: recorded.append(out) or {
        "simulated_s": 1.0, "steps": 1, "render_every": 1, "render_fps": 1, "elapsed_s": 1.0, "ratio_to_real_time": 1.0,
        "video_duration_s": 1.0, "video_vs_simulated": 1.0})  # fmt: skip
    (tmp_path / "old.mp4").write_text("a user's video")
    with pytest.raises(CommandError, match="not empty"):
        bench_video.main(["--out", str(tmp_path)])
    assert recorded == [] and (tmp_path / "old.mp4").read_text() == "a user's video"
    bench_video.main(["--out", str(tmp_path), "--overwrite"])
    assert recorded == [tmp_path]
    empty = tmp_path / "empty"
    empty.mkdir()
    bench_video.main(["--out", str(empty)])
    assert recorded[-1] == empty


# --- compiled_kinematics.py --------------------------------------------------------------------------------------
def test_compiled_kinematics_run_derives_saving_and_ratios_from_the_timed_blocks(monkeypatch):
    module = _load("compiled_kinematics")
    n = 4

    class Laws:
        def __init__(self, n: int) -> None:
            pass

        forward_numpy = staticmethod(lambda: 10e-6)
        forward_numba = staticmethod(lambda: 4e-6)
        pose_numpy = staticmethod(lambda: 8e-6)
        pose_numba = staticmethod(lambda: 2e-6)
        difference = staticmethod(lambda: 1e-15)

    class Stepping:
        def __init__(self, n: int) -> None:
            pass

        step = staticmethod(lambda: 2000e-6)
        floor = staticmethod(lambda: 1000e-6)
        restart_counts = staticmethod(lambda: None)
        calls_per_step = staticmethod(lambda: {"forward": 3.0, "pose_and_rate": 1.0})

    monkeypatch.setattr(module, "SIZES", (n,))
    monkeypatch.setattr(module, "_Laws", Laws)
    monkeypatch.setattr(module, "_Stepping", Stepping)
    monkeypatch.setattr(module, "_timer", lambda fn, block_seconds: fn)
    real_version = module.importlib.metadata.version  # (the record names Numba's version: CI's venv has no Numba)
    monkeypatch.setattr(module.importlib.metadata, "version", lambda name: "0.0" if name == "numba" else real_version(name))
    size = module.run(repeats=3, block_seconds=0.1)["sizes"][str(n)]
    assert size["us_per_call"] == pytest.approx({"forward/numpy": 10.0, "forward/numba": 4.0,
                                                 "pose_and_rate/numpy": 8.0, "pose_and_rate/numba": 2.0})  # fmt: skip
    saved = 3 * (10 - 4) + 1 * (8 - 2)  # us per batched step
    assert size["saving_us_per_env_step"] == pytest.approx(saved / n)
    assert size["env_step_us_per_env_step"] == pytest.approx(2000 / n)
    assert size["floor_us_per_env_step"] == pytest.approx(1000 / n)
    assert size["step_over_floor"] == pytest.approx(2.0)
    assert size["compiled_step_over_floor"] == pytest.approx((2000 - saved) / 1000)
    assert size["largest_difference"] == 1e-15


def test_bench_video_overwrite_into_a_folder_holding_another_video_keeps_the_measurement(tmp_path, bench_video):
    pytest.importorskip("moviepy")
    (tmp_path / "other.mp4").write_text("a user's video")
    result = bench_video.main(["--out", str(tmp_path), "--overwrite", "--steps", "5"])
    assert result["steps"] == 5 and Path(result["video"]).parent == tmp_path and Path(result["video"]).name != "other.mp4"
    assert (tmp_path / "other.mp4").read_text() == "a user's video"  # (the user's file stays)
