"""The env specification (core.py, the env face, the snapshot) against independent expectations.

Written to kill mutants that the rest of the suite let live: the angle wrap's period, the
priority of the termination codes, the finite-signal check over every signal and every reward
term (single and batched, in the kernels too), the reason text naming what went non-finite, a
restored snapshot's ``ended`` flag, a step before any reset, and a vector sub-env set from a
single env's snapshot continuing its voltage-rate term.  Expectations are hand-built arrays,
the README's reward formula evaluated by hand, and replays against the original continuation.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from gymnasium.error import ResetNeeded

from puma_impedance_env import PumaImpedanceEnv, PumaImpedanceVectorEnv
from puma_impedance_env.core import (
    NONFINITE_SIGNAL_REASON,
    OBS_INDEX,
    OBS_SIZE,
    REWARD_TERMS,
    SIGNAL_NAMES,
    TERMINATION_NONE,
    TERMINATION_NONFINITE,
    TERMINATION_NONFINITE_SIGNAL,
    TERMINATION_PENETRATION,
    TERMINATION_SPEED,
    RewardWeights,
    nonfinite_signal_reason,
    reward_terms,
    reward_terms_batch,
    signal_halves,
    signals_finite,
    signals_finite_batch,
    termination_code,
    termination_codes,
)

V_MAX = 60.0
SUFFIX = " (the last finite observation is kept)"


def _named(reason: str) -> list[str]:
    """The names listed by a non-finite-signal reason text."""
    head = NONFINITE_SIGNAL_REASON + ": "
    assert reason.startswith(head) and reason.endswith(SUFFIX), reason
    return reason[len(head) : -len(SUFFIX)].split(", ")


# --- reward: the wrap of the orientation error has period 2 pi --------------------------------------
def test_orientation_error_wraps_with_period_two_pi_not_less() -> None:
    """``wrap`` maps to [-pi, pi] with period 2 pi: an angle just inside (-pi, pi) is its own error, one beyond pi is
    taken the short way round (hand-computed values)."""
    w = RewardWeights()
    cases = [
        ([math.pi - 0.1, -(math.pi - 0.2), 0.3], [math.pi - 0.1, -(math.pi - 0.2), 0.3]),  # inside: unchanged
        ([1.5 * math.pi, -1.25 * math.pi, 2 * math.pi + 0.05], [-0.5 * math.pi, 0.75 * math.pi, 0.05]),
        ([3.0, -3.0, 4 * math.pi - 3.0], [3.0, -3.0, -3.0]),
    ]
    u = np.zeros(6)
    errors = np.array([[0.0, 0.0, 0.0, *angles] for angles, _ in cases])
    batch = reward_terms_batch(errors, np.zeros((len(cases), 6)), np.zeros((len(cases), 6)), w, V_MAX)
    for k, (angles, wrapped) in enumerate(cases):
        expected = math.sqrt(sum(a * a for a in wrapped))
        single = reward_terms([0.0, 0.0, 0.0, *angles], u, u, w, V_MAX)
        assert single[5] == pytest.approx(expected, rel=1e-12)
        assert single[1] == pytest.approx(-10.0 * expected, rel=1e-12)
        assert batch[5][k] == pytest.approx(expected, rel=1e-12)
        assert batch[1][k] == pytest.approx(-10.0 * expected, rel=1e-12)


# --- termination: priority of the codes ------------------------------------------------------
def test_a_non_finite_signal_outranks_the_bounds_and_a_non_finite_state_outranks_it() -> None:
    """By priority: non-finite state, non-finite signal, penetration, joint speed (hand-built cases where several
    hold at once)."""
    pen, speed2 = 0.5, 1e6  # both bounds exceeded
    assert termination_code(True, pen, speed2, 0.1, 2500.0, False) == TERMINATION_NONFINITE_SIGNAL
    assert termination_code(False, pen, speed2, 0.1, 2500.0, False) == TERMINATION_NONFINITE
    assert termination_code(True, pen, speed2, 0.1, 2500.0, True) == TERMINATION_PENETRATION
    assert termination_code(True, 0.0, speed2, 0.1, 2500.0, True) == TERMINATION_SPEED
    finite = np.array([True, False, False, True, True, True])
    signals = np.array([False, False, True, True, True, False])
    penetration = np.array([0.5, 0.5, 0.5, 0.5, 0.0, 0.0])
    speed = np.array([1e6, 1e6, 1e6, 1e6, 1e6, 0.0])
    codes = termination_codes(finite, penetration, speed, 0.1, 2500.0, signals)
    assert codes.tolist() == [TERMINATION_NONFINITE_SIGNAL, TERMINATION_NONFINITE, TERMINATION_NONFINITE,
                              TERMINATION_PENETRATION, TERMINATION_SPEED, TERMINATION_NONFINITE_SIGNAL]  # fmt: skip
    assert termination_codes(np.array([True]), np.array([0.0]), np.array([0.0]), 0.1, 2500.0).tolist() == [TERMINATION_NONE]


# --- the finite-signal check covers every signal and the whole reward ---------------------------------
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 2e38])
def test_the_finite_check_covers_every_signal_index(bad: float) -> None:
    zeros = (0.0, 0.0, 0.0, 0.0)
    clean = np.zeros(OBS_SIZE)
    assert signals_finite(signal_halves(clean), zeros)
    assert signals_finite_batch(clean[None], [np.zeros(1)] * 4).tolist() == [True]
    for i in range(OBS_SIZE):
        s = np.zeros(OBS_SIZE)
        s[i] = bad
        assert not signals_finite(signal_halves(s), zeros), i
    batch = np.zeros((OBS_SIZE, OBS_SIZE))
    np.fill_diagonal(batch, bad)
    assert not signals_finite_batch(batch, [np.zeros(OBS_SIZE)] * 4).any()
    # just inside the float32 range of the observation is fine
    s = np.zeros(OBS_SIZE)
    s[7] = 9e37
    assert signals_finite(signal_halves(s), zeros)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -2e38])
def test_the_finite_check_covers_every_reward_term(bad: float) -> None:
    halves = signal_halves(np.zeros(OBS_SIZE))
    for j in range(4):
        terms = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        terms[j] = bad
        assert not signals_finite(halves, terms), REWARD_TERMS[j]
        batch_terms = [np.zeros(3) for _ in range(6)]
        batch_terms[j][1] = bad
        assert signals_finite_batch(np.zeros((3, OBS_SIZE)), batch_terms).tolist() == [True, False, True], REWARD_TERMS[j]


def test_the_reason_names_exactly_what_went_non_finite() -> None:
    terms = dict.fromkeys(REWARD_TERMS, 0.0)
    for name in SIGNAL_NAMES:
        s = np.zeros(OBS_SIZE)
        s[OBS_INDEX[name].stop - 1] = math.nan
        assert _named(nonfinite_signal_reason(s, terms)) == [name]
    for term in REWARD_TERMS:
        assert _named(nonfinite_signal_reason(np.zeros(OBS_SIZE), {**terms, term: math.inf})) == [term]
    s = np.zeros(OBS_SIZE)
    s[OBS_INDEX["x_d"].start] = 5e38  # finite but beyond float32: the largest is named
    s[OBS_INDEX["q"].start] = 1.0
    assert _named(nonfinite_signal_reason(s, terms)) == ["x_d"]


# --- the kernels check the signals after x_d too -----------------------------------------------
def _far_target_snapshot(env: PumaImpedanceEnv):
    """A snapshot whose target orientation is far beyond the float32 range (phi_t = phi_d + 1e100; the reward stays
    finite, its orientation error is wrapped): the next step's x_t, dx_t cannot be observed."""
    env.reset(seed=3)
    for _ in range(5):
        env.step(np.full(6, 2.0))
    s = env.get_state()
    return s, replace(s, impedance=np.array([0.0] * 3 + [1e100] * 3 + [0.0] * 6))


def test_single_env_terminates_on_a_target_beyond_the_float32_range_and_keeps_the_last_observation() -> None:
    env = PumaImpedanceEnv()
    s, far = _far_target_snapshot(env)
    env.set_state(far)
    obs, reward, terminated, truncated, info = env.step(np.zeros(6))
    assert terminated and not truncated
    names = _named(info["termination_reason"])
    assert "x_t" in names and set(names) <= {"x_t", "dx_t"}
    np.testing.assert_array_equal(obs, s.observation)  # the last finite observation
    assert np.isfinite(obs).all() and math.isfinite(reward)


def test_vector_sub_env_terminates_on_a_target_beyond_the_float32_range() -> None:
    s, far = _far_target_snapshot(PumaImpedanceEnv())
    venv = PumaImpedanceVectorEnv(2, autoreset_mode="Disabled")
    venv.reset(seed=[0, 1])
    venv.set_state(far, 1)
    obs, reward, terminated, truncated, info = venv.step(np.zeros((2, 6)))
    assert terminated.tolist() == [False, True] and not truncated.any()
    assert info["termination_reason"][0] == ""
    assert "x_t" in _named(info["termination_reason"][1])
    np.testing.assert_array_equal(obs[1], s.observation)
    assert np.isfinite(obs).all() and np.isfinite(reward).all()


# --- the env face ----------------------------------------------------------------------------
def test_a_bare_env_refuses_to_step_before_its_first_reset_but_not_after_a_set_state() -> None:
    env = PumaImpedanceEnv()
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(6))
    source = PumaImpedanceEnv()
    source.reset(seed=0)
    source.step(np.ones(6))
    s = source.get_state()
    expected = source.step(np.ones(6))
    env.set_state(s)  # a snapshot is an episode: stepping is allowed
    got = env.step(np.ones(6))
    np.testing.assert_array_equal(got[0], expected[0])
    assert got[1] == expected[1]


def test_a_restored_ended_snapshot_is_still_ended() -> None:
    """``ended`` travels through set_state: a fresh env set from a terminated step's snapshot reports it ended (and
    its own snapshot hands it on), until it is reset."""
    env = PumaImpedanceEnv(wall_position=0.25)  # beyond max_penetration at once
    env.reset(seed=0)
    assert env.step(np.zeros(6))[2]
    s = env.get_state()
    assert s.ended
    fresh = PumaImpedanceEnv(wall_position=0.25)
    fresh.set_state(s)
    assert fresh.get_state().ended
    fresh.reset(seed=0)
    fresh.set_state(replace(s, ended=False))
    assert not fresh.get_state().ended


def test_a_vector_sub_env_set_from_a_single_snapshot_continues_its_voltage_rate() -> None:
    """The previous voltage is part of the snapshot: a sub-env set from a single env's mid-episode snapshot gives the
    rate term the README's ``-w mean|u(k) - u(k-1)| / v_max`` with ``u(k-1)`` the snapshot's voltage, and the same
    step as the single env's continuation."""
    kw = dict(reward_weights={"voltage_rate": 2.0})
    env = PumaImpedanceEnv(**kw)
    env.reset(seed=4)
    for a in np.random.default_rng(1).uniform(-30, 30, (4, 6)):
        env.step(a)
    s = env.get_state()
    a = np.array([50.0, -70.0, 10.0, 0.0, -5.0, 61.0])
    obs1, reward1, *_, info1 = env.step(a)
    u = np.clip(a, -V_MAX, V_MAX)
    expected_rate = -2.0 * np.mean(np.abs(u - s.voltage)) / V_MAX
    assert info1["reward_voltage_rate"] == pytest.approx(expected_rate, rel=1e-12)
    venv = PumaImpedanceVectorEnv(2, **kw)
    venv.reset(seed=[8, 9])
    venv.step(np.full((2, 6), 20.0))  # the sub-envs' own last voltages are 20 V
    venv.set_state(s, 0)
    obs, reward, _, _, info = venv.step(np.stack([a, a]))
    assert info["reward_voltage_rate"][0] == pytest.approx(expected_rate, rel=1e-12)
    assert info["reward_voltage_rate"][1] == pytest.approx(-2.0 * np.mean(np.abs(u - 20.0)) / V_MAX, rel=1e-12)
    np.testing.assert_allclose(obs[0], obs1, rtol=1e-6, atol=1e-9)
    assert reward[0] == pytest.approx(reward1, rel=1e-9)
