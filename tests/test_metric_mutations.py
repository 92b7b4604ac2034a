"""Tests found by mutation testing of the published metrics and statistics.

Each test holds a term of ``puma_impedance_env.evaluation.episode_metrics``, of the statistics of
``puma_impedance_env.reporting`` or of the robustness summary (``controllers.experiments.robustness``)
that a small wrong change (a dropped axis, a window moved by a sample, a mean for a maximum, ``n`` for
``n - 1``, a lost sign) left the rest of the suite passing.  Every expected value is computed
independently of the code under test: a closed form on a constructed signal, hand arithmetic,
NumPy or SciPy.  No simulation runs: the records are built by hand, so the file takes about a second.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from puma_impedance_env.evaluation import EpisodeRecord, episode_metrics
from puma_impedance_env.reporting import format_value, mean_ci, rank_correlation


def _record(steps: int, dt: float = 1e-3) -> EpisodeRecord:
    """A record of ``steps`` steps at times ``dt, 2 dt, ...`` with every signal zero."""
    t = dt * np.arange(1, steps + 1)
    zeros = np.zeros((steps, 6))
    return EpisodeRecord(time=t, x=zeros.copy(), x_d=zeros.copy(), x_t=zeros.copy(), force=np.zeros(steps),
                         voltage=zeros.copy(), action=zeros.copy(), saturated=np.zeros((steps, 6), dtype=bool),
                         current=zeros.copy(), reward=np.zeros(steps), dt=dt)  # fmt: skip


def _metrics(record: EpisodeRecord, **kw) -> dict:
    """The metrics with the reference model's ``xr`` at zero (the errors to xr are then ``||x||``)."""
    return episode_metrics(record, timing=False, reference=np.zeros_like(record.x), **kw)


# --- episode_metrics -------------------------------------------------------------------------------
def test_max_error_desired_is_the_largest_error_in_the_window_not_its_mean():
    """``max_error_desired`` is max ||x - x_d|| over t > 1 s: a ramp 0..4 mm in the window has its maximum at the end."""
    record = _record(2000)
    window = record.time > 1.0
    ramp = np.linspace(0.0, 4e-3, int(window.sum()))
    record.x_d[window, 1] = -ramp
    record.x_d[~window, 1] = -1e-4  # (smaller errors before the window)
    m = _metrics(record)
    assert m["max_error_desired"] == pytest.approx(4e-3, rel=1e-12)
    assert m["rms_error_desired"] == pytest.approx(math.sqrt(np.mean(ramp**2)), rel=1e-12)


def test_the_position_errors_are_euclidean_over_x_y_and_z():
    """An offset (3, 4, 12) mm of x from xr, x_t and x_d is a 13 mm error to each (the z axis counts too)."""
    record = _record(1500)
    record.x[:, :3] = [3e-3, 4e-3, 12e-3]
    m = _metrics(record)
    for key in ("rms_error_reference", "max_error_reference", "rms_error_target", "max_error_target",
                "rms_error_desired", "max_error_desired"):  # fmt: skip
        assert m[key] == pytest.approx(13e-3, rel=1e-12), key
    assert m["rms_orientation_error"] == 0.0


def test_the_orientation_error_is_the_euclidean_norm_of_all_three_wrapped_angle_errors():
    """Angle errors 0.3, -0.4 and 5.0 rad (wrapped to 5 - 2 pi) on the three orientation coordinates: the error is
    their Euclidean norm, not one component's or the largest's."""
    record = _record(1200)
    record.x[:, 3:] = [0.3, -0.4, 3.0]
    record.x_t[:, 5] = -2.0  # (3 - (-2) = 5 rad, the same orientation as 5 - 2 pi)
    m = _metrics(record)
    expected = math.sqrt(0.3**2 + 0.4**2 + (5.0 - 2 * math.pi) ** 2)
    assert m["rms_orientation_error"] == pytest.approx(expected, rel=1e-12)
    assert m["max_orientation_error"] == pytest.approx(expected, rel=1e-12)
    assert m["rms_error_target"] == 0.0  # (kept out of the position error)


def test_the_window_starts_after_steady_after_and_leaves_out_the_sample_at_it():
    """t > steady_after, strictly: a large error at t = 1.000 s exactly (and before) is outside the window;
    another ``steady_after`` moves the window."""
    record = _record(2000)
    assert record.time[999] == 1.0
    record.x[:, 0] = np.where(record.time > 1.0, 1e-3, 0.25)
    m = _metrics(record)
    assert m["max_error_target"] == pytest.approx(1e-3, rel=1e-12)
    assert m["rms_error_target"] == pytest.approx(1e-3, rel=1e-12)
    early = _metrics(record, steady_after=0.5)  # 500 samples of 0.25 m and 1000 of 1 mm
    assert early["max_error_target"] == 0.25
    assert early["rms_error_target"] == pytest.approx(math.sqrt((500 * 0.25**2 + 1000 * 1e-6) / 1500), rel=1e-12)


def test_a_short_episode_takes_its_errors_over_every_step_including_the_first():
    """An episode that ends before ``steady_after``: every step counts, the first too (an error at step 0 only)."""
    record = _record(300)
    record.x[0, 2] = 5e-3
    m = _metrics(record)
    assert m["max_error_target"] == 5e-3
    assert m["rms_error_target"] == pytest.approx(5e-3 / math.sqrt(300), rel=1e-12)


def test_mean_voltage_step_is_over_the_whole_episode_every_step_and_every_motor():
    """mean |u(k) - u(k-1)| of a 6 V step of motor 0 at 0.1 s and a 3 V step of motor 1 at 1.5 s over 2000 steps:
    (6 + 3) / (1999 * 6), not over the window, not an RMS, not the roughest motor alone."""
    record = _record(2000)
    record.voltage[100:, 0] = 6.0
    record.voltage[1500:, 1] = -3.0
    m = _metrics(record)
    assert m["mean_voltage_step"] == pytest.approx(9.0 / (1999 * 6), rel=1e-12)
    one = _record(1)
    assert _metrics(one)["mean_voltage_step"] == 0.0


def test_dominant_frequency_of_the_shortest_windows():
    """A window of four samples has a spectrum (0, 1, 0, -1 V at 1 kHz is 250 Hz); one of three is too short (0 Hz)."""
    four = _record(4)
    four.voltage[:, 0] = [0.0, 1.0, 0.0, -1.0]
    assert _metrics(four)["dominant_frequency"][0] == pytest.approx(250.0, rel=1e-12)
    three = _record(3)
    three.voltage[:, 0] = [0.0, 1.0, 0.0]
    assert _metrics(three)["dominant_frequency"] == [0.0] * 6


def test_dominant_frequency_of_a_small_sine_on_a_large_offset_and_of_two_tones():
    """A 1 mV, 10 Hz sine on a 300 V offset over the 2 s window (bins of 0.5 Hz) is found at 10 Hz (the offset is no
    tone); a two-tone voltage reports the larger tone even when it is the higher frequency."""
    record = _record(3000)
    t = record.time
    record.voltage[:, 0] = 300.0 + 1e-3 * np.sin(2 * np.pi * 10.0 * t)
    record.voltage[:, 1] = 0.5 * np.sin(2 * np.pi * 3.0 * t) + 2.0 * np.sin(2 * np.pi * 60.0 * t)
    m = _metrics(record)
    assert m["dominant_frequency"][0] == pytest.approx(10.0, rel=1e-12)
    assert m["dominant_frequency"][1] == pytest.approx(60.0, rel=1e-12)


def test_dominant_frequency_of_an_oscillation_of_one_ulp_on_an_offset_whose_mean_does_not_round_away():
    """Voltages on 33.3 V that alternate by one ulp each step (500 Hz) or every two steps (250 Hz) oscillate at those
    frequencies: the offset, which the FFT does not cancel exactly, is removed first, and the 0 Hz bin (which the
    removal of a mean that is not representable leaves non-zero) never counts."""
    record = _record(1000)  # (all before t = 1 s: the window is the whole episode)
    ulp = np.spacing(33.3)
    record.voltage[:, :2] = 33.3
    record.voltage[::2, 0] += ulp
    record.voltage[0::4, 1] += ulp
    record.voltage[1::4, 1] += ulp
    assert np.ptp(record.voltage[:, 0]) == ulp and np.ptp(record.voltage[:, 1]) == ulp
    m = _metrics(record)
    assert m["dominant_frequency"][:2] == [pytest.approx(500.0, rel=1e-12), pytest.approx(250.0, rel=1e-12)]
    assert m["dominant_frequency"][2:] == [0.0] * 4


# --- reporting ---------------------------------------------------------------------------------------
def test_mean_ci_of_two_values_uses_the_t_quantile_with_one_degree_of_freedom():
    """n = 2 is the smallest sample with an interval: half-width t(0.975; 1) s / sqrt(2) with s the ddof = 1 spread;
    ``as_dict`` reports that spread as ``std`` (not the half-width)."""
    from scipy.stats import t as student

    est = mean_ci([1.0, 4.0])
    s = math.sqrt(((1.0 - 2.5) ** 2 + (4.0 - 2.5) ** 2) / 1)
    assert est.n == 2 and est.mean == 2.5 and est.std == pytest.approx(s, rel=1e-12)
    assert est.half_width == pytest.approx(student.ppf(0.975, 1) * s / math.sqrt(2), rel=1e-12)
    assert est.half_width == pytest.approx(12.706204736174707 * s / math.sqrt(2), rel=1e-9)
    d = est.as_dict()
    assert d == {"mean": 2.5, "ci95": pytest.approx(est.half_width), "n": 2, "std": pytest.approx(s, rel=1e-12)}


def test_format_value_of_negative_values_switches_to_exponents_by_magnitude():
    """The exponent form is chosen by |v|: -5000 and -0.005 like 5000 and 0.005, -12.5 plainly."""
    assert format_value(-5000.0) == "-5.00e+03"
    assert format_value(-0.005) == "-5.00e-03"
    assert format_value(-12.5) == "-12.5"
    assert format_value(-0.5, scale=1e3) == "-500"


def test_format_value_passes_scale_and_digits_to_each_joint_of_a_list():
    """A per-joint list is scaled and given the digits asked, element by element (two digits, four digits)."""
    assert format_value([0.0123, 2.5], scale=1e3, digits=2) == "12 / 2.5e+03"
    assert format_value((3.14159, 12346.0, 1e-4), digits=4) == "3.142 / 1.235e+04 / 1.000e-04"
    assert format_value(np.array([0.5, -0.25]), scale=10.0) == "5 / -2.5"


def test_rank_correlation_of_three_points_against_the_textbook_formula_and_scipy():
    """n = 3 (the smallest sample it answers): ranks (1, 2, 3) against (1, 3, 2) give rho = 1 - 6 * 2 / (3 * 8) = 0.5."""
    from scipy.stats import spearmanr

    got = rank_correlation([10.0, 20.0, 30.0], [0.1, 0.9, 0.5])
    assert got["rho"] == pytest.approx(0.5, rel=1e-12) and got["n"] == 3
    assert got["p_value"] == pytest.approx(spearmanr([1, 2, 3], [1, 3, 2]).pvalue, rel=1e-9)


# --- the robustness summary -------------------------------------------------------------------------
def test_robustness_percentiles_of_a_large_column_are_numpys_over_every_episode():
    """40 episodes (more than the other tests use): each percentile of each metric over all of them."""
    from controllers.experiments.robustness import PARAMETERS, summarize

    rng = np.random.default_rng(21)
    rows = []
    for _ in range(40):
        row = {key: float(rng.uniform(0.5, 2.0)) for key, _ in PARAMETERS}
        row.update(termination_reason="", max_saturation_percent=float(rng.uniform(0, 3)),
                   peak_force=float(rng.uniform(50, 140)), tracking_error=float(rng.lognormal(-8.0, 0.5)))  # fmt: skip
        rows.append(row)
    out = summarize(rows, force_bound=150.0, error_bound=5e-3)
    for key in ("peak_force", "tracking_error", "max_saturation_percent"):
        values = np.array([r[key] for r in rows])
        entry = out["metrics"][key]
        assert entry["n"] == 40
        for q in (5, 50, 95, 99):
            assert entry[f"p{q}"] == pytest.approx(np.percentile(values, q), rel=1e-12), (key, q)
        assert entry["worst"] == values.max()
    assert all(f["k"] == 0 and f["n"] == 40 for f in out["failures"].values())


def test_plant_factors_are_means_of_per_motor_ratios_to_the_nominal():
    """A plant's R, L, Km factors are the mean over the six motors of X_i / X_i,nominal (not a ratio of means), the mass
    factor the mean link scale, the wall offset relative to the nominal wall."""
    from controllers.experiments.robustness import _factors
    from puma_impedance_env.motors import MotorParameters

    base = MotorParameters()  # (R = 2.1 ohm on motors 1-3, 6.7 ohm on 4-6)
    k = np.array([1.3, 1.3, 1.0, 1.0, 1.0, 1.0])  # (Km = Kb scaled together, as the randomization does)
    motor = MotorParameters(R=(4.2, 2.1, 2.1, 6.7, 6.7, 6.7), L=(1e-3, 2e-3, 2e-3, 2e-3, 2e-3, 5e-3),
                            Kb=base.Kb * k, Km=base.Km * k)  # fmt: skip
    nominal = SimpleNamespace(motor=base, wall=SimpleNamespace(position=0.55, stiffness=5000.0))
    plant = SimpleNamespace(motor=motor, link_mass_scale=np.array([0.8, 1.0, 1.3]),
                            wall=SimpleNamespace(position=0.57, stiffness=12000.0))  # fmt: skip
    f = _factors(plant, nominal)
    assert f["resistance"] == pytest.approx(7.0 / 6.0, rel=1e-12)  # (a ratio of means would be 28.5 / 26.4)
    assert f["inductance"] == pytest.approx((0.5 + 4 * 1.0 + 2.5) / 6, rel=1e-12)
    assert f["motor_constant"] == pytest.approx(6.6 / 6, rel=1e-12)
    assert f["link_mass"] == pytest.approx((0.8 + 1.0 + 1.3) / 3, rel=1e-12)
    assert f["wall_stiffness"] == 12000.0
    assert f["wall_offset"] == pytest.approx(0.02, abs=1e-15)
