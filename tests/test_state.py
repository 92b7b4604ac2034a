"""Explicit state: every copy and snapshot route continues bit for bit, mid-episode, randomized and noisy.

Routes: ``copy.deepcopy``, ``pickle``, ``get_state``/``set_state`` on the same object, and on a
fresh one built with the same arguments.  Objects: the single env (bare and through
``gym.make``'s wrappers), the batched vector env (all sub-envs and one), the SB3 adaptor,
the controllers (single and batched), the residual wrapper and the residual vec env.
"""

from __future__ import annotations

import copy
import pickle
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import pytest

import puma_impedance_env as pe
from controllers import FourierSeriesImpedanceController, VoltageImpedanceController, make_controller
from puma_impedance_env import ENV_ID, PumaImpedanceEnv, PumaImpedanceVectorEnv

NOISY = dict(randomization=True, sensor_noise=True, wall_position=0.5)
ROUTES = ("deepcopy", "pickle", "state_same", "state_fresh")


def _actions(steps: int, shape: tuple[int, ...], seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-25, 25, (steps,) + shape).astype(np.float32)


def _copy(obj: Any, route: str, fresh: Callable[[], Any], restore: Callable[[Any, Any], None], take: Callable[[Any], Any]) -> Any:
    """The object to continue with: a copy, or the same/a fresh object restored from a snapshot."""
    if route == "deepcopy":
        return copy.deepcopy(obj)
    if route == "pickle":
        return pickle.loads(pickle.dumps(obj))
    snapshot = pickle.loads(pickle.dumps(take(obj)))  # snapshots are plain: they pickle
    target = fresh() if route == "state_fresh" else obj
    restore(target, snapshot)
    return target


def _run(env: Any, actions: np.ndarray) -> list[tuple]:
    out = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs.copy(), np.copy(reward), np.copy(terminated), np.copy(truncated)))
    return out


def _assert_same(a: list[tuple], b: list[tuple]) -> None:
    assert len(a) == len(b)
    for k, (x, y) in enumerate(zip(a, b)):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v, err_msg=f"step {k}")


# --- single env ------------------------------------------------------------------------------
@pytest.mark.parametrize("route", ROUTES)
def test_single_env_continues_bit_for_bit(route: str) -> None:
    env = PumaImpedanceEnv(**NOISY)
    env.reset(seed=4)
    first, later = _actions(300, (6,)), _actions(500, (6,), seed=1)
    _run(env, first)
    if route == "state_same":  # the same env, restored after a detour
        snapshot = env.get_state()
        expected = _run(env, later)
        env.set_state(snapshot)
        _assert_same(_run(env, later), expected)
        return
    other = _copy(env, route, lambda: PumaImpedanceEnv(**NOISY), lambda e, s: e.set_state(s), lambda e: e.get_state())
    _assert_same(_run(other, later), _run(env, later))
    # and the next episode (a reset without a seed draws a new plant from the same generator)
    assert env.reset()[1]["plant_parameters"] == other.reset()[1]["plant_parameters"]
    _assert_same(_run(other, first[:100]), _run(env, first[:100]))


@pytest.mark.parametrize("route", ROUTES)
def test_made_env_with_its_wrappers_continues_and_truncates_at_the_same_step(route: str) -> None:
    make = lambda: gym.make(ENV_ID, max_episode_steps=700, **NOISY)  # noqa: E731
    env = make()
    env.reset(seed=9)
    _run(env, _actions(400, (6,)))
    if route == "state_same":
        snapshot = pe.get_state(env)
        expected = _run(env, _actions(300, (6,), 2))
        pe.set_state(env, snapshot)
        other = env
    else:
        other = _copy(env, route, make, pe.set_state, pe.get_state)
        expected = _run(env, _actions(300, (6,), 2))
    got = _run(other, _actions(300, (6,), 2))
    _assert_same(got, expected)
    assert got[-1][3] and not got[-2][3]  # truncated at step 700, as the original


@pytest.mark.parametrize("copier", [copy.deepcopy, lambda env: pickle.loads(pickle.dumps(env))], ids=["deepcopy", "pickle"])
@pytest.mark.parametrize("form", ["single", "vector"])
def test_copies_carry_the_spaces_generators_and_a_not_yet_reset_envs_generator(copier: Callable, form: str) -> None:
    """``action_space.sample()`` exploration and the first randomized reset continue in a copy as in the original."""

    def make() -> Any:
        if form == "single":
            return gym.make(ENV_ID, randomization=True, sensor_noise=True)
        return PumaImpedanceVectorEnv(2, randomization=True, sensor_noise=True)

    env = make()
    env.action_space.seed(7)
    env.action_space.sample()
    env.np_random  # (the env's generator made, with a random seed, before any reset)
    clone = copier(env)
    np.testing.assert_array_equal(clone.action_space.sample(), env.action_space.sample())
    np.testing.assert_array_equal(clone.reset()[0], env.reset()[0])  # the same randomized plant and noise
    assert clone.np_random_seed == env.np_random_seed
    env.observation_space.seed(3)
    env.step(env.action_space.sample())
    clone = copier(env)
    np.testing.assert_array_equal(clone.observation_space.sample(), env.observation_space.sample())
    action = env.action_space.sample()
    np.testing.assert_array_equal(clone.action_space.sample(), action)
    np.testing.assert_array_equal(clone.step(action)[0], env.step(action)[0])


def test_snapshot_contents_and_refusals() -> None:
    env = PumaImpedanceEnv(**NOISY)
    with pytest.raises(RuntimeError, match="reset"):
        env.get_state()
    obs, _ = env.reset(seed=1)
    for a in _actions(10, (6,)):
        obs, *_ = env.step(a)
    s = env.get_state()
    assert s.steps == 10 and s.time == pytest.approx(0.01) and s.plant.shape == (18,) and s.impedance.shape == (12,)
    np.testing.assert_array_equal(s.observation, obs)
    assert s.plant_parameters == env.plant_parameters and s.noise is not None and s.rng is not None
    assert not s.plant.flags.writeable  # a snapshot cannot be changed behind the env's back
    other = PumaImpedanceEnv(**{**NOISY, "wall_stiffness": 20000.0})
    with pytest.raises(ValueError, match="other arguments"):
        other.set_state(s)
    with pytest.raises(ValueError, match="EnvState"):
        env.set_state({"plant": s.plant})


def test_a_snapshot_continues_under_the_envs_current_reward_weights() -> None:
    """The reward weights weigh the reward, not the dynamics: a snapshot restores onto the same env after its weights
    were changed (or onto an env made with other weights) and the states continue bit for bit, the rewards weighed
    by the weights in force."""
    env = PumaImpedanceEnv(**NOISY)
    env.reset(seed=1)
    _run(env, _actions(50, (6,)))
    s = env.get_state()
    later = _actions(30, (6,), 2)
    expected = _run(env, later)
    env.reward_weights = {"voltage_rate": 2.0, "position": 50.0}
    env.set_state(s)
    got = _run(env, later)
    for k, (x, y) in enumerate(zip(got, expected)):
        np.testing.assert_array_equal(x[0], y[0], err_msg=f"step {k}")
    assert all(x[1] != y[1] for x, y in zip(got, expected))  # the rewards follow the new weights
    fresh = PumaImpedanceEnv(**NOISY, reward_weights={"voltage_rate": 2.0, "position": 50.0})
    fresh.set_state(s)
    _assert_same(_run(fresh, later), got)


# --- vector env ------------------------------------------------------------------------------
def _vec(**kw: Any) -> PumaImpedanceVectorEnv:
    return PumaImpedanceVectorEnv(3, max_episode_steps=250, **NOISY, **kw)


@pytest.mark.parametrize("route", ROUTES)
def test_vector_env_continues_bit_for_bit_through_autoresets(route: str) -> None:
    venv = _vec()
    venv.reset(seed=3)
    _run(venv, _actions(200, (3, 6)))
    later = _actions(400, (3, 6), 5)  # crosses the truncation at 250 steps: autoresets
    if route == "state_same":
        snapshot = venv.get_state()
        expected = _run(venv, later)
        venv.set_state(snapshot)
        _assert_same(_run(venv, later), expected)
        return
    other = _copy(venv, route, _vec, lambda e, s: e.set_state(s), lambda e: e.get_state())
    _assert_same(_run(other, later), _run(venv, later))


def test_one_sub_env_snapshot_moves_between_vector_and_single_envs() -> None:
    venv = _vec()
    venv.reset(seed=3)
    _run(venv, _actions(120, (3, 6)))
    snapshot = venv.get_state(1)
    # into a single env made with the same arguments: the same continuation (batched vs single: to 1e-12)
    single = PumaImpedanceEnv(**NOISY)
    single.set_state(snapshot)
    later = _actions(100, (3, 6), 8)
    got = _run(venv, later)
    for k, a in enumerate(later):
        obs = single.step(a[1])[0]
        np.testing.assert_allclose(obs, got[k][0][1], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(single.plant.state, venv.plant.state[:, 1].reshape(18), rtol=1e-12, atol=1e-12)
    # and into another sub-env: sub-env 0 continues as sub-env 1 did, bit for bit
    venv.set_state(snapshot, 0)
    np.testing.assert_array_equal(venv.plant.state[:, 0], np.asarray(snapshot.plant).reshape(3, 6))
    with pytest.raises(ValueError, match="index"):
        venv.get_state(3)


# --- the picture -------------------------------------------------------------------------------
def _frames(env: Any, steps: int, shape: tuple[int, ...]) -> list[Any]:
    """The frames of ``steps`` steps of constant 5 V, one render per step (as ``RecordVideo`` takes them)."""
    out = []
    for _ in range(steps):
        env.step(np.full(shape, 5.0))
        out.append(env.render())
    return out


def _assert_same_frames(a: list[Any], b: list[Any]) -> None:
    """Equal frames, pixel for pixel (a vector env's frame is a tuple of its sub-envs')."""
    assert len(a) == len(b)
    for k, (x, y) in enumerate(zip(a, b)):
        x, y = (x, y) if isinstance(x, tuple) else ((x,), (y,))
        assert all(np.array_equal(u, v) for u, v in zip(x, y)), f"frame {k}"


@pytest.mark.parametrize("route", ROUTES)
def test_a_copy_or_a_restored_env_renders_the_frames_the_original_would(route: str) -> None:
    """The trail and the drawing schedule (a drawing every 40 steps) travel with the snapshot: a copy taken between
    two drawings returns the original's last frame until the next one, then draws the same trail."""
    def make() -> Any:
        return gym.make(ENV_ID, render_mode="rgb_array")

    env = make()
    env.reset(seed=0)
    _frames(env, 90, (6,))  # drawings at steps 1, 41, 81: the next at 121
    other = _copy(env, route, lambda: (e := make(), e.reset(seed=5))[0], pe.set_state, pe.get_state)
    if route == "state_same":  # the original's frames were recorded before: run a twin for them
        twin = make()
        twin.reset(seed=0)
        _frames(twin, 90, (6,))
        expected = _frames(twin, 60, (6,))
    else:
        expected = _frames(env, 60, (6,))
    _assert_same_frames(_frames(other, 60, (6,)), expected)


def test_vector_sub_env_pictures_travel_with_their_snapshots() -> None:
    venv = PumaImpedanceVectorEnv(2, render_mode="rgb_array")
    venv.reset(seed=0)
    _frames(venv, 90, (2, 6))
    copied, whole, one = copy.deepcopy(venv), venv.get_state(), venv.get_state(1)
    expected = _frames(venv, 60, (2, 6))
    _assert_same_frames(_frames(copied, 60, (2, 6)), expected)
    venv.set_state(whole)
    _assert_same_frames(_frames(venv, 60, (2, 6)), expected)
    venv.set_state(whole)
    venv.set_state(one, 0)  # sub-env 0 continues as sub-env 1 did, its picture too
    assert all(np.array_equal(f[0], e[1]) for f, e in zip(_frames(venv, 60, (2, 6)), expected))


@pytest.mark.parametrize("mode", ["NextStep", "Disabled"])
def test_a_sub_env_set_from_an_ended_episode_continues_as_the_original(mode: str) -> None:
    """``set_state(snapshot, i)`` of a sub-env whose episode just ended keeps its pending reset (or refusal)."""
    venv = PumaImpedanceVectorEnv(2, max_episode_steps=5, autoreset_mode=mode, **NOISY)
    venv.reset(seed=0)
    zeros = np.zeros((2, 6))
    for _ in range(5):
        *_, truncated, _ = venv.step(zeros)
    assert truncated.all()
    twin = copy.deepcopy(venv)
    snapshot = twin.get_state(0)
    assert snapshot.ended
    twin.set_state(snapshot, 0)
    if mode == "Disabled":
        for env in (venv, twin):
            with pytest.raises(RuntimeError, match=r"\[0, 1\] ended"):
                env.step(zeros)
        return
    _assert_same(_run(twin, np.zeros((3, 2, 6))), _run(venv, np.zeros((3, 2, 6))))
    # a single env's snapshot at a termination moves into a sub-env as ended too, and one at the time limit
    single = PumaImpedanceEnv(wall_position=0.25, max_penetration=0.1, **{k: v for k, v in NOISY.items() if k != "wall_position"})
    single.reset(seed=0)
    assert single.step(np.zeros(6))[2] and single.get_state().ended
    same = PumaImpedanceVectorEnv(2, max_episode_steps=5, wall_position=0.25, max_penetration=0.1,
                                  **{k: v for k, v in NOISY.items() if k != "wall_position"})  # fmt: skip
    same.reset(seed=0)
    same.set_state(single.get_state(), 1)
    obs, reward, terminated, truncated, _ = same.step(np.zeros((2, 6)))
    assert reward[1] == 0.0 and not terminated[1] and not truncated[1]  # (the autoreset step)
    same_step = PumaImpedanceVectorEnv(2, max_episode_steps=5, autoreset_mode="SameStep", **NOISY)
    same_step.reset(seed=0)
    with pytest.raises(ValueError, match="SAME_STEP"):
        same_step.set_state(snapshot, 0)


def test_sb3_vec_env_snapshots_per_sub_env_as_a_dummy_vec_env() -> None:
    """``env_method("get_state"/"set_state", indices=...)`` acts per sub-env, as on a ``DummyVecEnv``."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from puma_impedance_env.sb3_vec_env import PumaSB3VecEnv

    ours, theirs = PumaSB3VecEnv(2, seed=0, **NOISY), DummyVecEnv([lambda: gym.make(ENV_ID, **NOISY)] * 2)
    theirs.seed(0)
    for env in (ours, theirs):
        env.reset()
        for a in _actions(20, (2, 6)):
            env.step(a)
    (mine,), (dummy,) = ours.env_method("get_state", indices=[1]), theirs.env_method("get_state", indices=[1])
    np.testing.assert_allclose(mine.plant, dummy.plant, rtol=1e-12, atol=1e-12)
    ours.env_method("set_state", mine, indices=[0])  # (sub-env 0 continues as sub-env 1)
    x = ours.step(np.zeros((2, 6), np.float32))[0]
    np.testing.assert_array_equal(x[0], x[1])


def test_sb3_vec_env_copies_continue() -> None:
    from puma_impedance_env.sb3_vec_env import PumaSB3VecEnv

    env = PumaSB3VecEnv(2, seed=0, **NOISY)
    env.reset()
    for a in _actions(50, (2, 6)):
        env.step(a)
    for clone in (copy.deepcopy, lambda o: pickle.loads(pickle.dumps(o))):
        other = clone(env)
        for a in _actions(30, (2, 6), 3):
            x, y = env.step(a), other.step(a)
            np.testing.assert_array_equal(x[0], y[0])
            np.testing.assert_array_equal(x[1], y[1])


# --- controllers -------------------------------------------------------------------------------
@pytest.mark.parametrize("batch", [None, 2])
@pytest.mark.parametrize("name", ["fs", "fs_ff", "voltage"])
@pytest.mark.parametrize("route", ROUTES)
def test_controllers_continue_bit_for_bit(name: str, route: str, batch: int | None) -> None:
    env = gym.make(ENV_ID, **NOISY)
    controller = make_controller(name, env)
    obs, _ = env.reset(seed=2)
    observations = []
    for _ in range(600):  # record a closed-loop observation sequence
        obs, *_ = env.step(controller.predict(obs)[0])
        observations.append(obs if batch is None else np.stack([obs, obs + np.float32(1e-3)]))  # a batch: two rows
    controller = make_controller(name, env)
    for o in observations[:300]:
        controller.predict(o)
    if route == "state_same":
        snapshot = controller.get_state()
        expected = [controller.predict(o)[0] for o in observations[300:]]
        controller.set_state(snapshot)
        other = controller
    else:
        other = _copy(
            controller, route, lambda: make_controller(name, env), lambda c, s: c.set_state(s), lambda c: c.get_state()
        )
        expected = [controller.predict(o)[0] for o in observations[300:]]
    got = [other.predict(o)[0] for o in observations[300:]]
    np.testing.assert_array_equal(np.array(got), np.array(expected))
    assert isinstance(other, (FourierSeriesImpedanceController, VoltageImpedanceController))


# --- residual layer ----------------------------------------------------------------------------
@pytest.mark.parametrize("route", ["deepcopy", "pickle"])
def test_residual_wrapper_and_vec_env_copies_continue(route: str) -> None:
    from agents import ResidualVecEnv, ResidualWrapper

    clone = copy.deepcopy if route == "deepcopy" else (lambda o: pickle.loads(pickle.dumps(o)))
    wrapper = ResidualWrapper(gym.make(ENV_ID, **NOISY), "fs", action_repeat=5)
    wrapper.reset(seed=1)
    agent = _actions(60, (6,)) / 25.0
    for a in agent[:30]:
        wrapper.step(a)
    other = clone(wrapper)
    for a in agent[30:]:
        x, y = wrapper.step(a), other.step(a)
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1] == y[1] and x[2:4] == y[2:4]

    venv = ResidualVecEnv(2, "fs", action_repeat=5, seed=0, max_episode_steps=120, **NOISY)
    venv.reset()
    batch = _actions(60, (2, 6)) / 25.0
    for a in batch[:30]:
        venv.step(a)
    twin = clone(venv)
    for a in batch[30:]:  # through an end of episode (120 env steps = 24 agent steps) and its reset
        x, y = venv.step(a), twin.step(a)
        np.testing.assert_array_equal(x[0], y[0])
        np.testing.assert_array_equal(x[1], y[1])
        np.testing.assert_array_equal(x[2], y[2])


@pytest.mark.parametrize("route", ["state_same", "state_fresh"])
def test_residual_wrapper_and_vec_env_snapshots_continue(route: str) -> None:
    """``get_state``/``set_state`` of the residual layer (and ``pe.get_state`` through it) restore the rule and the base."""
    from agents import ResidualState, ResidualVecEnv, ResidualWrapper

    def make() -> ResidualWrapper:
        return ResidualWrapper(gym.make(ENV_ID, **NOISY), "fs", action_repeat=7)

    wrapper = make()
    wrapper.reset(seed=1)
    agent = _actions(80, (6,)) / 25.0
    for a in agent[:30]:
        wrapper.step(a)
    snapshot = pickle.loads(pickle.dumps(pe.get_state(wrapper)))
    assert isinstance(snapshot, ResidualState)
    expected = [wrapper.step(a) for a in agent[30:]]
    target = make() if route == "state_fresh" else wrapper
    pe.set_state(target, snapshot)
    for a, x in zip(agent[30:], expected):
        y = target.step(a)
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:4] == y[1:4]
        np.testing.assert_array_equal(x[4]["base_voltage"], y[4]["base_voltage"])
    with pytest.raises(ValueError, match="ResidualWrapper"):
        pe.set_state(target, target.unwrapped.get_state())  # (an EnvState lacks the rule's and the base's state)

    def make_vec() -> ResidualVecEnv:
        return ResidualVecEnv(2, "fs", action_repeat=5, seed=0, max_episode_steps=120, **NOISY)

    venv = make_vec()
    venv.reset()
    batch = _actions(60, (2, 6)) / 25.0
    for a in batch[:20]:
        venv.step(a)
    state = pickle.loads(pickle.dumps(venv.get_state()))
    expected = [venv.step(a) for a in batch[20:]]  # through an end of episode and its reset
    other = make_vec() if route == "state_fresh" else venv
    if route == "state_fresh":
        other.reset()
    other.set_state(state)
    for a, x in zip(batch[20:], expected):
        y = other.step(a)
        for u, v in zip(x[:3], y[:3]):
            np.testing.assert_array_equal(u, v)
    with pytest.raises(ValueError, match="2 envs"):
        other.set_state(ResidualState(state.env, state.rule, state.observation[:1]))


def test_residual_snapshots_refuse_other_arguments_and_outer_time_limits() -> None:
    """A residual snapshot goes only into a layer made with the same arguments (nothing changed when refused)."""
    from gymnasium.wrappers import TimeLimit

    from agents import ResidualWrapper

    wrapper = ResidualWrapper(gym.make(ENV_ID, **NOISY), "fs", action_repeat=5)
    wrapper.reset(seed=1)
    for a in _actions(5, (6,)) / 25.0:
        wrapper.step(a)
    snapshot = wrapper.get_state()
    for kwargs, named in ((dict(base="fs", scale=5.0), "scale"), (dict(base="fs", action_repeat=4), "action_repeat"),
                          (dict(base="fs_ff"), "base"), (dict(base="voltage"), "base"),
                          (dict(base="fs", base_kwargs={"kp": 1234.0}), "base_kwargs")):  # fmt: skip
        kwargs.setdefault("action_repeat", 5)
        other = ResidualWrapper(gym.make(ENV_ID, **NOISY), **kwargs)
        other.reset(seed=7)
        before = other.unwrapped.get_state()
        with pytest.raises(ValueError, match=named):
            other.set_state(snapshot)
        np.testing.assert_array_equal(other.unwrapped.get_state().plant, before.plant)  # (the env untouched)
    outer = TimeLimit(ResidualWrapper(gym.make(ENV_ID, max_episode_steps=None), "fs"), max_episode_steps=3)
    outer.reset(seed=0)
    with pytest.raises(ValueError, match="TimeLimit wraps the ResidualWrapper"):
        pe.get_state(outer)


def test_a_same_step_vector_env_refuses_a_whole_snapshot_with_ended_sub_envs() -> None:
    venv = PumaImpedanceVectorEnv(2, max_episode_steps=5, **NOISY)
    venv.reset(seed=0)
    for _ in range(5):
        venv.step(np.zeros((2, 6)))
    same_step = PumaImpedanceVectorEnv(2, max_episode_steps=5, autoreset_mode="SameStep", **NOISY)
    same_step.reset(seed=0)
    with pytest.raises(ValueError, match=r"sub-env\(s\) \[0, 1\] .* ended"):
        same_step.set_state(venv.get_state())


def _closed_loop_controller(name: str, steps: int = 60, **kwargs: Any) -> tuple[Any, Any, np.ndarray]:
    env = gym.make(ENV_ID, **NOISY)
    controller = make_controller(name, env, **kwargs)
    obs, _ = env.reset(seed=2)
    for _ in range(steps):
        obs, *_ = env.step(controller(obs))
    return env, controller, obs


@pytest.mark.parametrize("name", ["fs", "voltage"])
def test_a_controller_refuses_a_foreign_state_and_stays_as_it_was(name: str) -> None:
    """A controller's state goes only into a controller of the same kind built with the same arguments and of its
    layout; a refused state (named) changes nothing: the controller then acts as an untouched copy."""
    env, controller, obs = _closed_loop_controller(name)
    state = controller.get_state()
    other = "voltage" if name == "fs" else "fs"
    changed = {"fs": {"n_terms": 3}, "voltage": {"stiffness": 1000.0}}[name]
    arrays = {k: v for k, v in state.items() if k not in ("controller", "parameters", "batch")}
    refused = [
        (_closed_loop_controller(other, 5)[1].get_state(), "takes the state of a"),
        (_closed_loop_controller(name, 5, **changed)[1].get_state(), f"other arguments \\({next(iter(changed))}\\)"),
        ({**state, "batch": 2}, "not those of a .* of batch 2"),  # (one-row arrays for two rows)
        ({**state, "batch": 1.0}, r"batch must be an integer >= 0; got 1.0"),
        ({k: v for k, v in state.items() if k != next(iter(arrays))}, "arrays"),
        ({**state, next(iter(arrays)): np.zeros((1, 1))}, "arrays"),
        ({k: v for k, v in state.items() if k != "controller"}, "got None"),
        ([state], "got 'list'"),
    ]
    twin = copy.deepcopy(controller)
    for bad, message in refused:
        target = _closed_loop_controller(name, 30)[1]
        target_twin = copy.deepcopy(target)
        with pytest.raises(ValueError, match=message):
            target.set_state(bad)
        np.testing.assert_array_equal(target.command(obs), target_twin.command(obs))
    controller.set_state(state)  # (its own state: accepted)
    np.testing.assert_array_equal(controller.command(obs), twin.command(obs))


def test_a_residual_layer_refuses_a_snapshot_whose_base_state_is_foreign_changing_nothing() -> None:
    """A residual snapshot whose base state is of another layout is refused before the env or the rule is touched."""
    from agents import ResidualState, ResidualWrapper

    wrapper = ResidualWrapper(gym.make(ENV_ID, **NOISY), "fs", action_repeat=5)
    wrapper.reset(seed=1)
    for a in _actions(5, (6,)) / 25.0:
        wrapper.step(a)
    snapshot = wrapper.get_state()
    bad_base = {**snapshot.rule["base"], "batch": 2}
    bad = ResidualState(snapshot.env, {**snapshot.rule, "base": bad_base}, snapshot.observation)
    target = ResidualWrapper(gym.make(ENV_ID, **NOISY), "fs", action_repeat=5)
    target.reset(seed=9)
    target.step(np.full(6, 0.1, dtype=np.float32))
    twin = copy.deepcopy(target)
    with pytest.raises(ValueError, match="of batch 2"):
        target.set_state(bad)
    _assert_same(_run(target, _actions(8, (6,), seed=3) / 25.0), _run(twin, _actions(8, (6,), seed=3) / 25.0))
