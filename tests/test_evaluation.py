"""Episode recording and metrics (``puma_impedance_env.evaluation``), the statistics and tables of
``puma_impedance_env.reporting``, and the robustness study's rows, summary and chunk plan
(``controllers.experiments.robustness``), each checked against an independent computation:
the env stepped by hand, NumPy and SciPy formulas, or single-env runs of the same seeds.

The episodes are short (a few hundred steps) so that the file runs in seconds.
"""

from __future__ import annotations

import functools
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from controllers import make_controller
from puma_impedance_env import PumaImpedanceVectorEnv
from puma_impedance_env.evaluation import (
    EpisodeRecord,
    episode_metrics,
    reference_positions,
    reference_positions_batch,
    run_batched_episodes,
    run_episode,
)

#: a scenario where the sub-envs' plants differ, the sensor noise is on and one episode of 5, 6, 7 ends early
NOISY = dict(randomization=True, sensor_noise=True, wall_position=0.45, max_penetration=0.03)
HORIZON = 300


def _record(steps: int = 2000, dt: float = 1e-3) -> EpisodeRecord:
    """A record of ``steps`` steps with every signal zero (the caller sets the one under test)."""
    t = dt * np.arange(1, steps + 1)
    zeros = np.zeros((steps, 6))
    return EpisodeRecord(time=t, x=zeros.copy(), x_d=zeros.copy(), x_t=zeros.copy(), force=np.zeros(steps),
                         voltage=zeros.copy(), action=zeros.copy(), saturated=np.zeros((steps, 6), dtype=bool),
                         current=zeros.copy(), reward=np.zeros(steps), dt=dt)  # fmt: skip


# --- recording one episode ------------------------------------------------------------------------
def test_run_episode_records_the_true_force_and_current_of_a_noisy_env_stepped_by_hand():
    """With the sensor noise on, the record holds the true contact force and currents (``f_ext_true``,
    ``current_true``), not the measured ones; ``max_steps`` ends it after exactly that many steps."""
    env = gym.make("PumaImpedance-v0", max_episode_steps=HORIZON, **NOISY)
    record = run_episode(env, make_controller("voltage", env), seed=5, max_steps=150)
    assert record.steps == 150 and record.termination_reason == ""

    by_hand = gym.make("PumaImpedance-v0", max_episode_steps=HORIZON, **NOISY)
    controller = make_controller("voltage", by_hand)
    obs, _ = by_hand.reset(seed=5)
    true_force, measured_force, true_current, measured_current, rewards, times = [], [], [], [], [], []
    for k in range(150):
        action, _ = controller.predict(obs, episode_start=np.array([k == 0]), deterministic=True)
        obs, reward, terminated, truncated, info = by_hand.step(action)
        assert not (terminated or truncated)
        true_force.append(info["f_ext_true"][0])
        measured_force.append(info["f_ext"][0])
        true_current.append(info["current_true"])
        measured_current.append(info["current"])
        rewards.append(reward)
        times.append(info["time"])
    np.testing.assert_array_equal(record.force, true_force)
    np.testing.assert_array_equal(record.current, np.array(true_current))
    np.testing.assert_array_equal(record.reward, rewards)
    np.testing.assert_array_equal(record.time, times)
    # (the measured signals are not the true ones: the comparison above tells them apart)
    assert np.any(np.array(measured_force) != np.array(true_force))
    assert np.any(np.array(measured_current) != np.array(true_current))


class _LoggingPolicy:
    """A policy that commands zero voltage and logs its calls: ``reset`` and each ``predict``'s ``episode_start``."""

    def __init__(self) -> None:
        self.calls: list = []

    def reset(self) -> None:
        self.calls.append("reset")

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls.append(np.asarray(episode_start, dtype=bool).tolist())
        return np.zeros(np.shape(observation)[:-1] + (6,), dtype=np.float32), state


def test_a_policy_is_reset_before_each_episode_and_told_only_its_first_step_starts_it():
    env = gym.make("PumaImpedance-v0", max_episode_steps=HORIZON)
    policy = _LoggingPolicy()
    for _ in range(2):
        assert run_episode(env, policy, seed=0, max_steps=4).steps == 4
    assert policy.calls == ["reset", [True], [False], [False], [False]] * 2
    venv = PumaImpedanceVectorEnv(2, max_episode_steps=3, autoreset_mode=AutoresetMode.DISABLED)
    batched = _LoggingPolicy()
    assert [r.steps for r in run_batched_episodes(venv, batched, [0, 1])] == [3, 3]
    assert batched.calls == ["reset", [True, True], [False, False], [False, False]]
    venv.close()


# --- batched episodes against single-env ones -----------------------------------------------------
@pytest.fixture(scope="module")
def batched_and_single():
    """Seeds 5, 6, 7 of the noisy scenario on the batched env and, one by one, on the single env."""
    seeds = [5, 6, 7]
    venv = PumaImpedanceVectorEnv(3, max_episode_steps=HORIZON, autoreset_mode=AutoresetMode.DISABLED, **NOISY)
    batched = run_batched_episodes(venv, make_controller("voltage", venv), seeds)
    venv.close()
    singles, walls = [], []
    for seed in seeds:
        env = gym.make("PumaImpedance-v0", max_episode_steps=HORIZON, **NOISY)
        singles.append(run_episode(env, make_controller("voltage", env), seed=seed))
        walls.append(env.unwrapped.plant_parameters.wall.position)
    return batched, singles, walls


def test_batched_records_hold_each_seeds_true_force_current_and_wall(batched_and_single):
    """Each sub-env's record equals its seed's single-env record: the true (noise-free) force and currents, the
    wall of its own plant, the actions, saturation flags, rewards and time; the early end is the right episode's."""
    batched, singles, walls = batched_and_single
    assert [r.steps for r in batched] == [r.steps for r in singles]
    assert min(r.steps for r in batched) < HORIZON  # (one ended early and was held)
    assert [r.termination_reason for r in batched] == [r.termination_reason for r in singles]
    assert sum(bool(r.termination_reason) for r in batched) == 1 and not batched[0].termination_reason
    for b, s, wall in zip(batched, singles, walls):
        assert b.wall_position == s.wall_position == wall
        np.testing.assert_allclose(b.force, s.force, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(b.current, s.current, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(b.action, s.action, rtol=1e-6, atol=1e-5)
        np.testing.assert_array_equal(b.saturated, s.saturated)
        np.testing.assert_allclose(b.reward, s.reward, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(b.time, s.time, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.x_t, s.x_t, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(b.initial_target, s.initial_target)
        for key in b.reward_terms:
            np.testing.assert_allclose(b.reward_terms[key], s.reward_terms[key], rtol=1e-6, atol=1e-6)
    assert len({r.wall_position for r in batched}) == 3  # (the plants differ)


def test_batched_metrics_equal_single_env_metrics(batched_and_single):
    batched, singles, _ = batched_and_single
    for b, s in zip(batched, singles):
        mb, ms = episode_metrics(b, timing=False), episode_metrics(s, timing=False)
        assert mb.keys() == ms.keys()
        for key in ("peak_force", "mean_force", "rms_error_reference", "rms_error_target", "rms_error_desired",
                    "max_error_reference", "rms_orientation_error", "return"):  # fmt: skip
            assert mb[key] == pytest.approx(ms[key], rel=1e-6, abs=1e-9), key
        np.testing.assert_allclose(mb["peak_current"], ms["peak_current"], rtol=1e-6)
        assert mb["saturation_percent"] == ms["saturation_percent"]


# --- the reference model -------------------------------------------------------------------------
def _moving_target_records() -> list[EpisodeRecord]:
    """Two records of different lengths and starting targets whose x_t moves (a ramp, a sine)."""
    a, b = _record(240), _record(170)
    a.initial_target = np.array([0.40, -0.20, 0.40, 1.5, 0.7, 0.0])
    a.x_t[:] = a.initial_target + np.outer(a.time, [0.3, 0.1, -0.2, 0.0, 0.5, 0.0])
    b.initial_target = np.array([0.50, 0.10, 0.30, 0.0, 0.0, 1.0])
    b.x_t[:] = b.initial_target + 0.01 * np.sin(2 * np.pi * 4.0 * b.time)[:, None]
    return [a, b]


def test_reference_model_against_scipy_lsim_with_a_first_order_hold():
    """``xr`` of model (22) (xr'' = Kp (x_t - xr) - Kd xr', at rest at x_t(0)) driven by the recorded x_t, linear between
    samples: SciPy's ``lsim`` of the same system; the batch form gives each record its own model."""
    from scipy.signal import lsim

    kp, kd = 8000.0, 80.0
    system = (np.array([[0.0, 1.0], [-kp, -kd]]), np.array([[0.0], [kp]]), np.array([[1.0, 0.0]]), np.array([[0.0]]))
    records = _moving_target_records()
    batch = reference_positions_batch(records)
    for record, xr_batch in zip(records, batch):
        xr = reference_positions(record)
        assert xr.shape == record.x.shape and xr_batch.shape == record.x.shape
        times = np.concatenate([[0.0], record.time])
        for j in range(6):
            inputs = np.concatenate([[record.initial_target[j]], record.x_t[:, j]])
            _, expected, _ = lsim(system, inputs, times, X0=[record.initial_target[j], 0.0], interp=True)
            np.testing.assert_allclose(xr[:, j], expected[1:], rtol=0, atol=1e-9)
            np.testing.assert_allclose(xr_batch[:, j], expected[1:], rtol=0, atol=1e-9)


# --- the metrics of one record ---------------------------------------------------------------------
def test_an_episode_shorter_than_the_settling_time_takes_its_errors_over_every_step():
    record = _record(400)  # (0.4 s, all before steady_after = 1 s)
    record.x[:, 0] = np.linspace(1e-3, 5e-3, 400)
    m = episode_metrics(record, timing=False, reference=np.zeros_like(record.x))
    e = np.linspace(1e-3, 5e-3, 400)
    assert m["rms_error_target"] == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-12)
    assert m["max_error_target"] == pytest.approx(5e-3)
    assert m["steps"] == 400


def test_the_errors_are_root_mean_squares_over_the_window_and_maxima_over_the_window():
    """RMS by hand over t > 1 s, of errors whose median and mean square differ; maxima over the window only (a larger
    error before 1 s is left out); each error against its own signal (xr, x_t, x_d) and the orientation apart."""
    record = _record(2000)
    t = record.time
    window = t > 1.0
    rng = np.random.default_rng(3)
    e_target = rng.exponential(2e-3, size=2000)
    record.x[:, 1] = e_target
    record.x_d[:, 1] = e_target - 1e-2  # (x - x_d = 1 cm everywhere, x - x_t the exponential error)
    record.x_d[:, 2] = -3e-3
    xr = np.zeros_like(record.x)
    xr[:, 0] = np.where(window, -rng.uniform(0.0, 4e-3, size=2000), -0.5)  # (a large error before the window)
    record.x[:, 4] = np.where(window, rng.normal(0.0, 0.02, size=2000), 1.0)
    record.reward[:] = -1.0
    m = episode_metrics(record, timing=False, reference=xr)

    def rms(e):
        return math.sqrt(sum(v * v for v in e) / len(e))

    e_ref = np.sqrt(xr[:, 0] ** 2 + e_target**2)
    assert m["rms_error_reference"] == pytest.approx(rms(e_ref[window]), rel=1e-12)
    assert m["max_error_reference"] == pytest.approx(e_ref[window].max(), rel=1e-12)
    assert m["rms_error_target"] == pytest.approx(rms(e_target[window]), rel=1e-12)
    assert m["max_error_target"] == pytest.approx(e_target[window].max(), rel=1e-12)
    assert m["rms_error_desired"] == pytest.approx(math.hypot(1e-2, 3e-3), rel=1e-12)
    assert m["max_error_desired"] == pytest.approx(math.hypot(1e-2, 3e-3), rel=1e-12)
    assert m["rms_orientation_error"] == pytest.approx(rms(np.abs(record.x[window, 4])), rel=1e-12)
    assert m["max_orientation_error"] == pytest.approx(np.abs(record.x[window, 4]).max(), rel=1e-12)
    assert m["return"] == -2000.0  # (the return is over the whole episode, not the window)


def test_peaks_are_of_magnitudes_and_the_mean_force_is_over_the_contact():
    """max |v| and max |i| take the negative peaks too; the mean contact force is over the steps in contact."""
    record = _record(1500)
    record.voltage[:, 2] = np.linspace(-45.0, 10.0, 1500)
    record.voltage[:, 3] = 12.0
    record.current[:, 0] = np.linspace(3.0, -7.5, 1500)
    record.force[500:800] = np.linspace(1.0, 100.0, 300)  # (contact for 0.3 s only)
    m = episode_metrics(record, timing=True, reference=np.zeros_like(record.x))
    assert m["max_voltage"] == [0.0, 0.0, 45.0, 12.0, 0.0, 0.0]
    assert m["peak_current"] == [7.5, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert m["mean_force"] == pytest.approx(50.5, rel=1e-12) and m["peak_force"] == 100.0
    assert m["first_contact_time"] == record.time[500]
    assert "wall_clock" in m and "wall_clock" not in episode_metrics(record, timing=False, reference=np.zeros_like(record.x))


def test_dominant_frequency_is_the_largest_fft_bin_of_the_window_and_zero_for_a_constant():
    """The dominant frequency of each motor's voltage over t > 1 s against NumPy's FFT by hand: 12.5 Hz on a 30 V
    offset (with a smaller 40 Hz tone), 0 for constant voltages (33.3 V and 0.1 V, whose means round) and for a zero one."""
    record = _record(3000)
    t = record.time
    record.voltage[:, 0] = 30.0 + 3.0 * np.sin(2 * np.pi * 12.5 * t) + 1.0 * np.sin(2 * np.pi * 40.0 * t)
    record.voltage[:, 1] = 33.3  # (a constant whose mean is not representable: its rounding is no oscillation)
    record.voltage[:, 3] = 0.1
    record.voltage[:, 2] = np.where(t > 1.0, 1.0, 0.0)  # (a step before the window: constant in it)
    m = episode_metrics(record, timing=False, reference=np.zeros_like(record.x))
    window = record.voltage[t > 1.0, 0]
    spectrum = np.abs(np.fft.fft(window - window.mean()))[: len(window) // 2 + 1]
    freqs = np.arange(len(spectrum)) / (len(window) * record.dt)
    assert m["dominant_frequency"][0] == pytest.approx(freqs[1 + np.argmax(spectrum[1:])], rel=1e-12)
    assert m["dominant_frequency"][0] == pytest.approx(12.5, rel=1e-12)
    assert m["dominant_frequency"][1:] == [0.0] * 5


# --- statistics ------------------------------------------------------------------------------------
def test_mean_ci_at_other_confidences_against_scipy():
    from scipy.stats import t as student

    from puma_impedance_env.reporting import mean_ci

    x = np.array([2.0, 3.5, -1.0, 4.25, 0.5, 7.0])
    for confidence in (0.8, 0.95, 0.99):
        est = mean_ci(x, confidence)
        low, high = student.interval(confidence, len(x) - 1, loc=x.mean(), scale=x.std(ddof=1) / math.sqrt(len(x)))
        assert est.low == pytest.approx(low, rel=1e-12) and est.high == pytest.approx(high, rel=1e-12)
        assert est.std == pytest.approx(np.std(x, ddof=1), rel=1e-12) and est.n == 6
    one = mean_ci([3.0])
    assert one.mean == 3.0 and math.isnan(one.half_width) and math.isnan(one.std) and one.n == 1
    assert one.as_dict() == {"mean": 3.0, "ci95": None, "n": 1, "std": None}
    assert one.format(scale=10.0) == "30.00"


def test_estimate_and_proportion_text():
    from puma_impedance_env.reporting import Estimate, Proportion

    assert Estimate(0.0123, 0.0045, 5, 0.004).format(scale=1e3, digits=1) == "12.3 ± 4.5"
    assert Estimate(math.nan, math.nan, 0, math.nan).format() == "–"
    assert Proportion(3, 40, 0.0157, 0.2039).format() == "7.5 [1.6, 20.4]"


def test_clopper_pearson_at_other_confidences_against_scipy():
    from scipy.stats import binomtest

    from puma_impedance_env.reporting import clopper_pearson

    for confidence in (0.8, 0.9, 0.99):
        for k, n in ((0, 12), (3, 12), (12, 12), (7, 30)):
            got = clopper_pearson(k, n, confidence)
            exact = binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
            assert got.low == pytest.approx(exact.low, rel=1e-9, abs=1e-15)
            assert got.high == pytest.approx(exact.high, rel=1e-9)
            assert got.confidence == confidence and got.as_dict()["confidence"] == confidence
            assert got.as_dict()["p"] == k / n


def test_rank_correlation_and_its_p_value_against_scipy_with_ties():
    from scipy.stats import spearmanr

    from puma_impedance_env.reporting import rank_correlation

    rng = np.random.default_rng(11)
    x = rng.integers(0, 6, size=25).astype(float)  # (many ties)
    y = 0.3 * x + rng.normal(size=25)
    got = rank_correlation(x, y)
    expected = spearmanr(x, y)
    assert got["rho"] == pytest.approx(expected.statistic, rel=1e-12)
    assert got["p_value"] == pytest.approx(expected.pvalue, rel=1e-9)
    assert got["n"] == 25
    assert math.isnan(rank_correlation([1.0, 2.0, 3.0, 4.0], [5.0, 5.0, 5.0, 5.0])["rho"])
    assert math.isnan(rank_correlation([2.0, 2.0, 2.0], [1.0, 3.0, 2.0])["p_value"])


def test_percentiles_of_any_quantiles_against_numpy():
    from puma_impedance_env.reporting import percentiles

    x = np.random.default_rng(5).lognormal(size=37)
    got = percentiles(x, (1.0, 12.5, 50.0, 99.9))
    assert list(got) == ["p1", "p12.5", "p50", "p99.9"]
    for q in (1.0, 12.5, 50.0, 99.9):
        assert got[f"p{q:g}"] == pytest.approx(np.percentile(x, q), rel=1e-12)
    assert all(math.isnan(v) for v in percentiles([]).values())


def test_format_value_switches_to_exponents_at_its_bounds():
    from puma_impedance_env.reporting import format_value

    assert format_value(1000.0) == "1.00e+03" and format_value(999.0) == "999"
    assert format_value(0.01) == "0.01" and format_value(0.00999) == "9.99e-03"
    assert format_value(0.5, scale=1e3) == "500" and format_value(0.0) == "0"
    assert format_value([1.5, None, ""]) == "1.5 / - / -"


def test_write_json_accepts_the_ends_of_the_significant_range(tmp_path):
    import json

    from puma_impedance_env.reporting import write_json

    for significant in (1, 17):
        write_json(tmp_path / "x.json", {"x": 0.123456789012345678}, significant=significant)
        assert json.loads((tmp_path / "x.json").read_text())["x"] == float(f"{0.123456789012345678:.{significant}g}")
    with pytest.raises(ValueError):
        write_json(tmp_path / "x.json", {}, significant=18)


# --- the robustness summary ---------------------------------------------------------------------------
def _rows(n: int, seed: int) -> list[dict]:
    from controllers.experiments.robustness import PARAMETERS

    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        row = {key: float(rng.uniform(0.5, 2.0)) for key, _ in PARAMETERS}
        row.update(termination_reason="", max_saturation_percent=float(rng.uniform(0.0, 8.0)),
                   peak_force=float(rng.uniform(50.0, 200.0)), tracking_error=float(rng.lognormal(-7.0, 1.0)),
                   mean_voltage_step=float(rng.uniform(0.0, 1.0)), **{"return": float(-rng.uniform(100, 200))})  # fmt: skip
        rows.append(row)
    return rows


def test_robustness_summary_statistics_against_scipy():
    """Mean with its 95 % Student-t interval, standard deviation, count and percentiles of each metric (over the
    episodes that have it), and the failures' exact 95 % intervals, against SciPy and NumPy."""
    from scipy.stats import binomtest
    from scipy.stats import t as student

    from controllers.experiments.robustness import summarize

    rows = _rows(17, 4)
    rows[2]["mean_voltage_step"] = None  # (a metric missing from one episode)
    rows[5]["mean_voltage_step"] = float("nan")
    out = summarize(rows, force_bound=150.0, error_bound=2e-3, bins=3)
    assert out["episodes"] == 17
    for key, n in (("peak_force", 17), ("tracking_error", 17), ("mean_voltage_step", 15), ("return", 17)):
        values = np.array([r[key] for r in rows if r[key] is not None and math.isfinite(r[key])])
        entry = out["metrics"][key]
        assert entry["n"] == n == len(values)
        low, high = student.interval(0.95, n - 1, loc=values.mean(), scale=values.std(ddof=1) / math.sqrt(n))
        assert entry["mean"] == pytest.approx(values.mean(), rel=1e-12)
        assert entry["ci95"] == pytest.approx((high - low) / 2, rel=1e-12)
        assert entry["std"] == pytest.approx(values.std(ddof=1), rel=1e-12)
        for q in (5, 50, 95, 99):
            assert entry[f"p{q}"] == pytest.approx(np.percentile(values, q), rel=1e-12)
    counts = {"saturating": sum(r["max_saturation_percent"] > 5.0 for r in rows),
              "force_above": sum(r["peak_force"] > 150.0 for r in rows),
              "error_above": sum(r["tracking_error"] > 2e-3 for r in rows), "terminated": 0}  # fmt: skip
    for key, k in counts.items():
        f = out["failures"][key]
        exact = binomtest(k, 17).proportion_ci(confidence_level=0.95, method="exact")
        assert f["k"] == k and f["n"] == 17 and f["confidence"] == 0.95
        assert f["ci_low"] == pytest.approx(exact.low, rel=1e-9, abs=1e-15)
        assert f["ci_high"] == pytest.approx(exact.high, rel=1e-9)
    assert 0 < counts["saturating"] < 17 and 0 < counts["force_above"] < 17 and 0 < counts["error_above"] < 17


def test_robustness_rank_correlations_are_spearmans_with_their_p_values():
    from scipy.stats import spearmanr

    from controllers.experiments.robustness import PARAMETERS, summarize

    rows = _rows(20, 9)
    for r in rows:
        r["tracking_error"] = 1e-3 * r["resistance"] ** 3 + 1e-4 * r["wall_offset"]
    out = summarize(rows, force_bound=150.0, error_bound=5e-3)
    error = [r["tracking_error"] for r in rows]
    for key, _ in PARAMETERS:
        expected = spearmanr([r[key] for r in rows], error)
        got = out["rank_correlation"][key]
        assert got["rho"] == pytest.approx(expected.statistic, rel=1e-12) and got["n"] == 20
        assert got["p_value"] == pytest.approx(expected.pvalue, rel=1e-9)


def test_every_failure_event_counts_a_value_that_is_not_finite_as_beyond_its_bound():
    from controllers.experiments.robustness import summarize

    rows = _rows(6, 2)
    for r in rows:
        r.update(max_saturation_percent=0.0, peak_force=10.0, tracking_error=1e-4)
    rows[1]["max_saturation_percent"] = float("nan")
    rows[2]["peak_force"] = float("nan")
    rows[3]["tracking_error"] = float("inf")
    rows[4]["termination_reason"] = "non-finite state"
    out = summarize(rows, force_bound=150.0, error_bound=5e-3, bins=2)
    assert {key: f["k"] for key, f in out["failures"].items()} == {"terminated": 1, "saturating": 1, "force_above": 1,
                                                                   "error_above": 1}  # fmt: skip
    assert out["metrics"]["max_saturation_percent"]["n"] == 5


# --- the study's chunks --------------------------------------------------------------------------------
RANGES = {"wall_stiffness": (0.5, 2.0), "resistance": (0.7, 1.3), "wall_position": (-0.01, 0.02), "link_mass": (1.0, 1.0)}
SHORT = dict(max_episode_steps=HORIZON, motor={"v_max": 33.0})  # (motor 1 saturates, motor 0 does not)


@pytest.fixture
def short_study(monkeypatch):
    """The study's vector envs with episodes of HORIZON steps and a lower voltage limit."""
    import puma_impedance_env

    monkeypatch.setattr(puma_impedance_env, "PumaImpedanceVectorEnv", functools.partial(PumaImpedanceVectorEnv, **SHORT))


def test_chunk_rows_are_the_single_env_episodes_of_their_seeds(short_study):
    """Each row of a chunk against its seed run in one env: the worst motor's saturation share and |v|, the
    plant's wall offset, in the chunk's seed order."""
    from controllers.experiments.robustness import Chunk, run_chunk

    rows = run_chunk(Chunk("fs", False, (40, 41, 42), tuple(sorted(RANGES.items()))))
    assert [r["seed"] for r in rows] == [40, 41, 42]
    nominal = gym.make("PumaImpedance-v0").unwrapped.config.nominal_plant
    for row in rows:
        env = gym.make("PumaImpedance-v0", randomization=RANGES, sensor_noise=False, **SHORT)
        m = episode_metrics(run_episode(env, make_controller("fs", env), seed=row["seed"]), timing=False)
        plant = env.unwrapped.plant_parameters
        assert row["max_saturation_percent"] == pytest.approx(max(m["saturation_percent"]), abs=1e-9)
        assert row["max_voltage_any"] == pytest.approx(max(m["max_voltage"]), rel=1e-6)
        assert row["tracking_error"] == pytest.approx(m["rms_error_reference"], rel=1e-6)
        assert row["peak_force"] == pytest.approx(m["peak_force"], rel=1e-6)
        assert row["wall_offset"] == pytest.approx(plant.wall.position - nominal.wall.position, abs=1e-12)
        assert row["steps"] == m["steps"] == HORIZON
    assert any(r["max_saturation_percent"] > 0 for r in rows)
    assert any(r["max_voltage_any"] > 30.0 for r in rows)


def test_a_study_gives_the_same_rows_whatever_its_chunk_size(short_study, tmp_path, monkeypatch):
    """Episode k of a column is seed + k and its row does not depend on how the seeds were cut into chunks."""
    from controllers.experiments import robustness

    for plot in ("_boxplots", "_parameter_plots"):  # (the figures are not what this test is about)
        monkeypatch.setattr(robustness, plot, lambda *args: None)
    run_robustness = robustness.run_robustness

    common = dict(episodes=3, seed=70, noise="off", controllers=("voltage",), randomization=RANGES)
    run_robustness(tmp_path / "one", chunk_size=1, **common)
    run_robustness(tmp_path / "all", chunk_size=3, **common)
    for name in ("episodes.csv", "robustness.json"):
        one = (tmp_path / "one" / name).read_text().replace('"chunk_size": 1', "")
        whole = (tmp_path / "all" / name).read_text().replace('"chunk_size": 3', "")
        assert one == whole, name
    lines = (tmp_path / "one" / "episodes.csv").read_text().splitlines()
    seed_column = lines[0].split(",").index("seed")
    assert [line.split(",")[seed_column] for line in lines[1:]] == ["70", "71", "72"]


# --- statistics at their ends, metrics on signals with known answers, the robustness summary ----------
def test_exact_binomial_interval_and_rank_correlation() -> None:
    from scipy.stats import binomtest

    from puma_impedance_env.reporting import clopper_pearson, rank_correlation

    p = clopper_pearson(0, 20)
    assert p.low == 0.0 and p.high == pytest.approx(1 - 0.025 ** (1 / 20), rel=1e-12)  # closed form at k = 0
    q = clopper_pearson(20, 20)
    assert q.high == 1.0 and q.low == pytest.approx(0.025 ** (1 / 20), rel=1e-12)
    for k, n in ((3, 50), (17, 40), (1, 1000)):
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")  # SciPy's own implementation
        got = clopper_pearson(k, n)
        assert got.low == pytest.approx(ci.low, rel=1e-9) and got.high == pytest.approx(ci.high, rel=1e-9)
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    assert math.isnan(rank_correlation([1.0, 2.0], [2.0, 1.0])["rho"])  # (two points always rank +-1: undefined)
    assert rank_correlation(x, x**3)["rho"] == pytest.approx(1.0)
    assert rank_correlation(x, -np.exp(x))["rho"] == pytest.approx(-1.0)
    ranks_y = np.array([2, 1, 4, 3, 5])
    expected = 1 - 6 * np.sum((np.arange(1, 6) - ranks_y) ** 2) / (5 * (25 - 1))  # no ties: the textbook formula
    assert rank_correlation(x, ranks_y * 1.0)["rho"] == pytest.approx(expected)


def test_written_json_is_strict(tmp_path) -> None:
    """An undefined statistic (NaN, inf) is written as ``null``: every parser reads the file."""
    import json

    from puma_impedance_env.reporting import write_json

    path = tmp_path / "x.json"
    write_json(path, {"rho": math.nan, "rows": [1.0, math.inf, -math.inf, (2.0, math.nan)], "n": 3})

    def refuse(constant: str) -> None:
        raise ValueError(constant)

    assert json.loads(path.read_text(), parse_constant=refuse) == {"rho": None, "rows": [1.0, None, None, [2.0, None]], "n": 3}


def test_written_json_rounds_to_the_significant_digits_asked(tmp_path) -> None:
    """``significant=10``: values that differ only in later digits (another CPU's rounding) write the same file."""
    import json

    from puma_impedance_env.reporting import write_json

    a, b = tmp_path / "a.json", tmp_path / "b.json"
    x = 0.1234567890123
    write_json(a, {"x": x, "rows": [x * 1e-9, 7, math.nan]}, significant=10)
    write_json(b, {"x": x * (1 + 3e-14), "rows": [x * 1e-9 * (1 - 3e-14), 7, math.nan]}, significant=10)
    assert a.read_bytes() == b.read_bytes()
    assert json.loads(a.read_text()) == {"x": 0.123456789, "rows": [1.23456789e-10, 7, None]}
    write_json(a, {"x": x})
    assert json.loads(a.read_text()) == {"x": x}  # (all digits by default)
    with pytest.raises(ValueError, match="significant"):
        write_json(a, {"x": x}, significant=0)


def test_percentiles_interpolate_linearly() -> None:
    """The percentile q of 1..n is 1 + q (n - 1) / 100 (linear interpolation between order statistics)."""
    from puma_impedance_env.reporting import percentiles

    got = percentiles(range(1, 101))
    for q in (5, 50, 95, 99):
        assert got[f"p{q}"] == pytest.approx(1 + q * 99 / 100, rel=1e-12)


def test_episode_metrics_on_records_with_known_answers():
    """Each metric of the reproduction table against a closed form or NumPy/SciPy on a signal built for it:
    the RMS over t > 1 s only (a square wave of known RMS and another mean absolute value), the dominant frequency
    of a 7 Hz sine on a large offset (SciPy's periodogram agrees), saturation per motor, the first contact time."""
    from scipy.signal import periodogram

    from puma_impedance_env.evaluation import episode_metrics

    record = _record(3000)
    t = record.time
    # the error to x_t: 1 m before t = 1 s (outside the window), then a square wave between 1 mm and 3 mm
    square = np.where((np.arange(len(t)) // 50) % 2 == 0, 1e-3, 3e-3)
    record.x[:, 0] = np.where(t > 1.0, square, 1.0)
    m = episode_metrics(record, timing=False, reference=np.zeros_like(record.x))
    window = square[t > 1.0]
    assert m["rms_error_target"] == pytest.approx(math.sqrt(np.mean(window**2)), rel=1e-12)  # sqrt(5) mm
    assert m["rms_error_target"] == pytest.approx(math.sqrt(5.0) * 1e-3, rel=1e-3)
    assert m["max_error_target"] == pytest.approx(3e-3)
    # voltages: motor 0 a 7 Hz sine on a 30 V offset; motor 1 saturated half of the steps, the others never
    record.voltage[:, 0] = 30.0 + 2.0 * np.sin(2 * np.pi * 7.0 * t)
    record.saturated[::2, 1] = True
    record.force[1234:] = 10.0  # contact from step 1234 on
    m = episode_metrics(record, timing=False, reference=np.zeros_like(record.x))
    freqs, power = periodogram(record.voltage[t > 1.0, 0], fs=1.0 / record.dt, detrend="constant")
    assert m["dominant_frequency"][0] == pytest.approx(7.0, abs=0.5) and m["dominant_frequency"][0] == freqs[np.argmax(power)]
    assert m["saturation_percent"] == [0.0, 50.0, 0.0, 0.0, 0.0, 0.0]
    assert m["first_contact_time"] == t[1234]
    steps = np.abs(np.diff(record.voltage, axis=0))
    assert m["mean_voltage_step"] == pytest.approx(steps.sum() / steps.size, rel=1e-12)  # (mean over steps and motors)


def test_exact_binomial_interval_next_to_the_ends_and_summary_statistics() -> None:
    """k = n - 1 and k = 1 (the intervals' ends are not pinned to 0 or 1 there): SciPy's exact interval; the summary
    statistics against NumPy and SciPy's t (``None`` skipped)."""
    from scipy.stats import binomtest, t

    from puma_impedance_env.reporting import clopper_pearson, summary_statistics

    for k, n in ((19, 20), (1, 20), (4, 5)):
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
        got = clopper_pearson(k, n)
        assert got.low == pytest.approx(ci.low, rel=1e-9) and got.high == pytest.approx(ci.high, rel=1e-9) and got.high < 1.0
    values = [3.0, None, -1.0, 2.0, 7.5]  # (the largest last, the smallest not first)
    x = np.array([3.0, -1.0, 2.0, 7.5])
    s = summary_statistics(values)
    assert s["n"] == 4 and s["min"] == -1.0 and s["max"] == 7.5 and s["mean"] == pytest.approx(x.mean())
    assert s["std"] == pytest.approx(x.std(ddof=1)) and s["ci95"] == pytest.approx(t.ppf(0.975, 3) * x.std(ddof=1) / 2.0)
    one = summary_statistics([4.0])
    assert one["std"] == 0.0 and math.isnan(one["ci95"]) and one["max"] == 4.0


def test_episode_metrics_windows_and_angles():
    """Which window each metric covers: the saturation share and the peak force over the whole episode, the dominant
    frequency over t > 1 s (a large 50 Hz voltage before it, a 7 Hz one after); the orientation error wrapped
    (3.1 against -3.1 rad is 2 pi - 6.2 apart) and kept out of the position error."""
    from scipy.signal import periodogram

    from puma_impedance_env.evaluation import episode_metrics

    record = _record(3000)
    t = record.time
    record.saturated[:600, 2] = True  # the first 0.6 s only: 20 % of the 3 s
    record.force[400:700] = 200.0  # an impact at 0.4-0.7 s, then a light contact
    record.force[700:] = 10.0
    record.voltage[:, 0] = np.where(t > 1.0, 2.0 * np.sin(2 * np.pi * 7.0 * t), 20.0 * np.sin(2 * np.pi * 50.0 * t))
    record.x[:, 3] = 3.1
    record.x_t[:, 3] = -3.1
    m = episode_metrics(record, timing=False, reference=np.zeros_like(record.x))
    assert m["saturation_percent"] == pytest.approx([0.0, 0.0, 20.0, 0.0, 0.0, 0.0], abs=1e-12)
    assert m["peak_force"] == 200.0
    freqs, power = periodogram(record.voltage[t > 1.0, 0], fs=1.0 / record.dt, detrend="constant")
    assert m["dominant_frequency"][0] == freqs[np.argmax(power)] and m["dominant_frequency"][0] == pytest.approx(7.0, abs=0.5)
    assert m["rms_orientation_error"] == pytest.approx(2 * math.pi - 6.2, rel=1e-9)
    assert m["rms_error_target"] == 0.0 and m["rms_error_reference"] == 0.0


def test_robustness_summary_percentiles_intervals_and_the_tracked_error():
    """The robustness summary's percentiles (NumPy's linear ones over every episode), the failures' exact 95 %
    intervals (SciPy's), and the error bound applied to the tracking error (an FS-with-feedforward-like column whose
    ||x - xr|| is large by design but ||x - x_t||, what it tracks, is small)."""
    from scipy.stats import binomtest

    from controllers.experiments.robustness import PARAMETERS, summarize

    rng = np.random.default_rng(7)
    rows = []
    for i in range(15):
        row = {key: float(rng.uniform(0.5, 2.0)) for key, _ in PARAMETERS}
        row.update(termination_reason="", max_saturation_percent=0.0, peak_force=float(rng.uniform(50.0, 200.0)),
                   tracking_error=float(rng.uniform(1e-4, 2e-3)), rms_error_reference=1e-2)  # fmt: skip
        rows.append(row)
    out = summarize(rows, force_bound=150.0, error_bound=5e-3, bins=3)
    force = np.array([r["peak_force"] for r in rows])
    for q in (5, 50, 95, 99):
        assert out["metrics"]["peak_force"][f"p{q}"] == pytest.approx(np.percentile(force, q), rel=1e-12)
    assert out["failures"]["error_above"]["k"] == 0
    k = int(np.sum(force > 150.0))
    assert 0 < k < 15 and out["failures"]["force_above"]["k"] == k
    exact = binomtest(k, 15).proportion_ci(confidence_level=0.95, method="exact")
    assert out["failures"]["force_above"]["ci_low"] == pytest.approx(exact.low, rel=1e-9)
    assert out["failures"]["force_above"]["ci_high"] == pytest.approx(exact.high, rel=1e-9)
