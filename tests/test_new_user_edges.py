"""Edge cases found by a new user's stress test: the documented promises, checked literally.

The first tests pin defects found there and since fixed (an empty batch, unhashable controller names, bad
``links``, a residual wrapper around no env or a vector env, tampered snapshots); the last ones pin promises that
held but had no test of their own.
"""

from __future__ import annotations

import copy
import dataclasses
import pickle

import gymnasium as gym
import numpy as np
import pytest

import puma_impedance_env as pe
from agents import ResidualWrapper
from controllers import FourierSeriesImpedanceController, VoltageImpedanceController, make_controller


def _env(**kwargs):
    return gym.make("PumaImpedance-v0", **kwargs)


def _running(seed: int = 1, steps: int = 3, **kwargs):
    env = _env(**kwargs)
    env.reset(seed=seed)
    for _ in range(steps):
        env.step(np.ones(6))
    return env


def _same_state(a, b) -> bool:
    sa, sb = pe.get_state(a), pe.get_state(b)
    return (
        sa.steps == sb.steps
        and all(np.array_equal(getattr(sa, f), getattr(sb, f)) for f in ("plant", "impedance", "signals", "voltage"))
    )


@pytest.fixture(scope="module")
def snapshot():
    """A snapshot of a nominal env 5 steps into an episode (seed 0, zero volts)."""
    env = _env()
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(6))
    return pe.get_state(env)


# --- controllers ------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", [FourierSeriesImpedanceController, VoltageImpedanceController])
def test_an_empty_batch_gets_no_voltages_and_leaves_the_controller_as_it_was(kind) -> None:
    """An empty batch (0, 67) is answered with (0, 6) float32 volts; the controller continues its episode as a twin
    that never saw it (its state, sized for the last batch, is untouched)."""
    env = _env()
    obs, _ = env.reset(seed=0)
    policy, twin = kind(env), kind(env)
    for _ in range(20):
        action, _ = policy.predict(obs)
        np.testing.assert_array_equal(action, twin.predict(obs)[0])
        obs = env.step(action)[0]
    empty, _ = policy.predict(np.zeros((0, 67)))
    assert empty.shape == (0, 6) and empty.dtype == np.float32
    for _ in range(5):
        action, _ = policy.predict(obs)
        np.testing.assert_array_equal(action, twin.predict(obs)[0])
        obs = env.step(action)[0]


def test_make_controller_refuses_an_unhashable_name_with_a_value_error() -> None:
    with pytest.raises(ValueError, match=r"controller must be one of \[.*'fs'.*\], got \['fs'\]"):
        make_controller(["fs"], _env())


@pytest.mark.parametrize("kind", [FourierSeriesImpedanceController, VoltageImpedanceController])
@pytest.mark.parametrize("links", [None, (), "abc"])
def test_the_controllers_refuse_links_that_are_not_six_dh_links(kind, links) -> None:
    with pytest.raises(ValueError, match="links must be a sequence of 6 DHLink entries"):
        kind(_env(), links=links)


# --- ResidualWrapper's env ----------------------------------------------------------------------
def test_residual_wrapper_refuses_no_env_with_a_value_error() -> None:
    with pytest.raises(ValueError, match=r"env must be one PumaImpedance-v0 env \(a gymnasium.Env\); got NoneType"):
        ResidualWrapper(None)


def test_residual_wrapper_refuses_a_vector_env_and_names_the_vector_face() -> None:
    venv = gym.make_vec("PumaImpedance-v0", num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="for a vector env use agents.ResidualVecEnv"):
        ResidualWrapper(venv)


# --- tampered snapshots: refused with the field's name, before anything is written ------------------
@pytest.mark.parametrize(
    "field, value, message",
    [
        ("signals", np.full(67, np.nan), "snapshot signals must be 67 real numbers"),
        ("signals", np.full(67, 1e39), "snapshot signals must be 67 real numbers"),
        ("voltage", np.zeros(3), r"snapshot voltage must be 6 real numbers .*got shape \(3,\)"),
        ("plant", np.full(18, np.inf), "snapshot plant must be 18 real numbers"),
        ("picture", {"a": 1}, "snapshot picture must be None or a renderer's picture_state"),
        ("rng", {"state": 1}, "not the state of a NumPy bit generator"),
        ("plant_parameters", None, "snapshot plant_parameters must be a PlantParameters; got NoneType"),
        ("noise", 5, "snapshot noise must be a NoiseState or None; got int"),
        ("steps", -5, r"snapshot steps must be an integer >= 0; got -5"),
        ("steps", 2.0, r"snapshot steps must be an integer >= 0; got 2.0 \(float\)"),
        ("ended", "no", "snapshot ended must be True or False"),
        ("time", np.nan, "snapshot time must be a real number"),
    ],
    ids=["nan_signals", "signals_beyond_float32", "short_voltage", "inf_plant", "junk_picture",
         "rng_without_bit_generator", "plant_parameters_none", "noise_junk", "negative_steps", "float_steps",
         "ended_junk", "nan_time"],  # fmt: skip
)
def test_a_tampered_snapshot_is_refused_naming_the_field_and_changes_nothing(snapshot, field, value, message) -> None:
    env, twin = _running(), _running()
    with pytest.raises(ValueError, match=message):
        pe.set_state(env, dataclasses.replace(snapshot, **{field: value}))
    assert _same_state(env, twin)
    np.testing.assert_array_equal(env.step(np.ones(6))[0], twin.step(np.ones(6))[0])


def test_a_tampered_energy_account_is_refused_naming_the_entry() -> None:
    env = _env(track_energy=True)
    env.reset(seed=0)
    env.step(np.ones(6))
    good = pe.get_state(env)
    with pytest.raises(ValueError, match="snapshot energy must be a mapping of electrical_input, copper_loss"):
        pe.set_state(env, dataclasses.replace(good, energy={"electrical_input": 1.0}))
    with pytest.raises(ValueError, match=r"snapshot energy\['copper_loss'\] must be a real number"):
        pe.set_state(env, dataclasses.replace(good, energy=dict(good.energy, copper_loss=np.nan)))
    pe.set_state(env, good)


def test_a_tampered_picture_of_a_rendering_env_is_refused(snapshot) -> None:
    """A rendering env's picture state is checked too (a trail of points, a drawn entry of five inputs)."""
    env = _env(render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(6))
    env.render()
    good = pe.get_state(env)
    assert good.picture is not None
    bad_trail = dict(good.picture, trail=np.zeros((2, 2)))
    bad_drawn = dict(good.picture, drawn=(np.zeros(6), 0.55, 0.0, 0.001, 99))
    with pytest.raises(ValueError, match="its trail is not finite points"):
        pe.set_state(env, dataclasses.replace(good, picture=bad_trail))
    points = len(good.picture["trail"])
    with pytest.raises(ValueError, match=rf"picture drawn trail length must be an integer in \[0, {points}\]; got 99"):
        pe.set_state(env, dataclasses.replace(good, picture=bad_drawn))
    pe.set_state(env, good)  # (the genuine one is taken)


def test_a_vector_sub_env_refuses_a_snapshot_with_non_finite_signals() -> None:
    venv = gym.make_vec("PumaImpedance-v0", num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    obs = venv.step(np.zeros((2, 6)))[0]
    bad = dataclasses.replace(venv.get_state(1), signals=np.full(67, np.nan))
    with pytest.raises(ValueError, match="snapshot signals must be 67 real numbers"):
        venv.set_state(bad, 0)
    np.testing.assert_array_equal(venv.unwrapped.get_state(0).observation, obs[0])


def test_a_snapshot_of_an_env_given_a_generator_without_its_seed_restores() -> None:
    """Gymnasium's ``np_random_seed`` is -1 for a generator assigned directly: such a snapshot is genuine."""
    env, twin = _env(sensor_noise=True), _env(sensor_noise=True)
    env.unwrapped.np_random = np.random.default_rng(5)
    env.reset()
    env.step(np.ones(6))
    state = pe.get_state(env)
    assert state.rng_seed == -1
    twin.reset(seed=1)
    pe.set_state(twin, state)
    np.testing.assert_array_equal(twin.step(np.ones(6))[0], env.step(np.ones(6))[0])


# --- promises that held ------------------------------------------------------------------------
def test_a_refused_snapshot_of_another_env_leaves_the_single_env_untouched(snapshot) -> None:
    """Another env's snapshot is refused naming the arguments, and the env continues as its twin."""
    env, twin = _running(), _running()
    other = _env(wall_position=0.5)
    other.reset(seed=0)
    with pytest.raises(ValueError, match="other arguments"):
        pe.set_state(env, pe.get_state(other))
    assert _same_state(env, twin)
    np.testing.assert_array_equal(env.step(np.ones(6))[0], twin.step(np.ones(6))[0])


def test_a_rendering_randomized_noisy_env_pickles_and_continues_bit_for_bit() -> None:
    env = _env(render_mode="rgb_array", render_every=2, randomization=True, sensor_noise=True)
    env.reset(seed=3)
    actions = np.random.default_rng(0).uniform(-30, 30, (8, 6))
    for a in actions[:4]:
        env.step(a)
    for clone in (copy.deepcopy(env), pickle.loads(pickle.dumps(env))):
        original = copy.deepcopy(env)
        for a in actions[4:]:
            o1, r1, te1, tr1, _ = original.step(a)
            o2, r2, te2, tr2, _ = clone.step(a)
            np.testing.assert_array_equal(o1, o2)
            assert (r1, te1, tr1) == (r2, te2, tr2)
            np.testing.assert_array_equal(original.render(), clone.render())


def test_numpy_scalars_are_accepted_as_documented() -> None:
    """'NumPy integer and floating values' are real numbers for every keyword and controller argument."""
    env = _env(wall_position=np.float32(0.5), substeps=np.int64(2), motor={"v_max": np.int16(60)})
    assert env.unwrapped.config.wall.position == pytest.approx(0.5)
    venv = gym.make_vec("PumaImpedance-v0", num_envs=np.int64(2), vectorization_mode="vector_entry_point")
    assert venv.num_envs == 2
    FourierSeriesImpedanceController(env, kp=np.float32(8000.0), n_terms=np.int32(5))
