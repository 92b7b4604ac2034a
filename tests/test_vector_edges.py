"""Edges of the batched vector env, its snapshots and its SB3 adaptor that the other tests leave out.

Covered here: nested infos kept for some sub-envs only, ``call("render")``, ``single_spec`` of a
rendering env, ``set_attr`` with a list of values, ``reset_mask`` refusals, ``advance()`` under
``SAME_STEP``, rendering in ``human`` mode (headless), snapshot refusals (wrong type, index,
size, shapes, bit generator, energy account) and that a refusal leaves the env as it was,
one sub-env restored under ``track_energy`` continuing bit for bit (energy account included),
and the SB3 adaptor's ``seed(None)``, ``env_method``, ``autoreset_mode`` and ``step_wait`` edges.

Every refusal is checked for its message and, where the env already runs, against an
untouched copy (``copy.deepcopy``, itself a snapshot round trip) fed the same actions.
"""

from __future__ import annotations

import copy
import dataclasses
import re
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded

from puma_impedance_env import ENV_ID, PumaImpedanceEnv, PumaImpedanceVectorEnv
from puma_impedance_env.sb3_vec_env import PumaSB3VecEnv
from puma_impedance_env.simulator import EnvState
from puma_impedance_env.vector_env import VectorEnvState, select_info_rows

NOISY: dict[str, Any] = {"randomization": True, "sensor_noise": True, "wall_position": 0.5}
ENERGY: dict[str, Any] = {**NOISY, "track_energy": True}
BALANCE_KEYS = ("electrical_input", "copper_loss", "friction_loss", "wall_damping_loss", "stored_change", "residual")


def _actions(steps: int, shape: tuple[int, ...], seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-25, 25, (steps,) + shape)


def _run(env: Any, actions: np.ndarray) -> list[tuple[np.ndarray, ...]]:
    """The raw step results (obs, reward, terminated, truncated) of ``actions``, copied."""
    out = []
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        out.append((obs.copy(), np.copy(reward), np.copy(terminated), np.copy(truncated)))
    return out


def _assert_same_run(a: list[tuple[np.ndarray, ...]], b: list[tuple[np.ndarray, ...]]) -> None:
    assert len(a) == len(b)
    for k, (x, y) in enumerate(zip(a, b)):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v, err_msg=f"step {k}")


def _running(num_envs: int = 2, steps: int = 10, seed: int = 3, **kwargs: Any) -> PumaImpedanceVectorEnv:
    """A vector env reset with ``seed`` and stepped ``steps`` times with random voltages."""
    kw = {**NOISY, "max_episode_steps": 200, **kwargs}
    venv = PumaImpedanceVectorEnv(num_envs, **kw)
    venv.reset(seed=seed)
    _run(venv, _actions(steps, (num_envs, 6), seed=seed))
    return venv


def _assert_untouched(venv: Any, twin: Any, shape: tuple[int, ...], steps: int = 6) -> None:
    """``venv`` continues exactly as ``twin`` (a copy taken before a refused call) under the same actions."""
    later = _actions(steps, shape, seed=99)
    _assert_same_run(_run(venv, later), _run(twin, later))


# --- infos ---------------------------------------------------------------------------------------
def test_select_info_rows_filters_nested_dicts_and_object_arrays_row_by_row() -> None:
    """A nested info (the reset's ``plant_parameters``) keeps only the kept rows at every level, others zero/None."""
    venv = PumaImpedanceVectorEnv(3, randomization=True)
    _, info = venv.reset(seed=0)
    keep = np.array([False, True, False])
    out = select_info_rows(info, keep)
    np.testing.assert_array_equal(out["_plant_parameters"], keep)
    params = out["plant_parameters"]
    assert isinstance(params, dict) and isinstance(params["motor"], dict)
    np.testing.assert_array_equal(params["_motor"], keep)
    np.testing.assert_array_equal(params["motor"]["_R"], keep)
    np.testing.assert_array_equal(params["_wall"], keep)
    wall = info["plant_parameters"]["wall"]
    assert params["wall"]["stiffness"][1] == wall["stiffness"][1] != 0.0  # float rows: zero where not kept
    np.testing.assert_array_equal(params["wall"]["stiffness"][[0, 2]], [0.0, 0.0])
    assert params["motor"]["R"][1] == info["plant_parameters"]["motor"]["R"][1]  # object rows: None where not kept
    assert params["motor"]["R"][0] is None and params["motor"]["R"][2] is None
    assert params["link_mass_scale"][0] is None and params["link_mass_scale"][2] is None
    assert params["link_mass_scale"][1] == info["plant_parameters"]["link_mass_scale"][1]
    # the original is not changed
    assert wall["stiffness"][0] != 0.0 and info["plant_parameters"]["motor"]["R"][0] is not None
    assert info["plant_parameters"]["_motor"].all()


def test_an_autoreset_step_with_energy_tracking_reports_the_energy_of_the_stepped_sub_envs_only() -> None:
    """NEXT_STEP: at the step that resets sub-env 0 alone, the nested ``energy`` info is masked off for it only."""
    venv = PumaImpedanceVectorEnv(2, max_episode_steps=6, track_energy=True)
    venv.reset(seed=0)
    _run(venv, np.zeros((2, 2, 6)))
    venv.reset(options={"reset_mask": np.array([False, True])})  # sub-env 1 now 2 steps behind
    _, _, _, truncated = zip(*_run(venv, np.full((4, 2, 6), 10.0)))
    np.testing.assert_array_equal(truncated[-1], [True, False])
    _, reward, terminated, truncated, info = venv.step(np.full((2, 6), 10.0))
    assert reward[0] == 0.0 and not terminated[0] and not truncated[0] and venv.elapsed_steps.tolist() == [0, 5]
    np.testing.assert_array_equal(info["_energy"], [False, True])
    np.testing.assert_array_equal(info["_plant_parameters"], [True, False])
    balance = venv.simulator.energy_balances()[1]
    for key in BALANCE_KEYS:
        np.testing.assert_array_equal(info["energy"][f"_{key}"], [False, True])
        assert info["energy"][key][0] == 0.0
        assert info["energy"][key][1] == balance[key]
    assert balance["electrical_input"] != 0.0


# --- rendering -----------------------------------------------------------------------------------
def test_call_render_gives_one_frame_per_sub_env_and_nones_without_a_render_mode() -> None:
    """``call("render")`` returns the sub-envs' frames as ``render()`` does, and a None per sub-env without a mode."""
    venv = PumaImpedanceVectorEnv(2, render_mode="rgb_array")
    venv.reset(seed=0)
    venv.step(np.full((2, 6), 20.0))
    frames = venv.call("render")
    assert isinstance(frames, tuple) and len(frames) == 2
    for frame, expected in zip(frames, venv.render()):
        assert frame.dtype == np.uint8 and frame.ndim == 3
        np.testing.assert_array_equal(frame, expected)
    venv.close()
    quiet = PumaImpedanceVectorEnv(2)
    quiet.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.call("render") == (None, None)


def test_render_without_a_render_mode_warns_and_returns_none() -> None:
    """``render()`` of an env made without ``render_mode`` warns (naming the argument) and draws nothing."""
    venv = PumaImpedanceVectorEnv(2)
    venv.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert venv.render() is None
    assert all(r.fig is None for r in venv.renderers)


def test_a_rendering_envs_single_spec_carries_its_render_mode_and_schedule() -> None:
    """``single_spec`` of a rendering env passes ``render_mode`` and ``render_every`` to the sub-env's make."""
    venv = PumaImpedanceVectorEnv(2, render_mode="rgb_array", render_every=7, max_episode_steps=50)
    spec = venv.single_spec
    assert spec.kwargs["render_mode"] == "rgb_array" and spec.kwargs["render_every"] == 7
    single = gym.make(spec)
    assert single.render_mode == "rgb_array" and single.unwrapped.render_every == 7
    assert single.unwrapped.config == venv.config
    single.close()
    assert "render_mode" not in PumaImpedanceVectorEnv(2).single_spec.kwargs


def test_human_mode_draws_sub_env_zero_at_every_step_and_advance_headless() -> None:
    """In ``human`` mode ``step`` and ``advance`` draw sub-env 0 (only), without changing the run."""
    import matplotlib

    matplotlib.use("Agg")
    venv = PumaImpedanceVectorEnv(2, render_mode="human", render_every=1)
    plain = PumaImpedanceVectorEnv(2, render_every=1)
    venv.reset(seed=0)
    plain.reset(seed=0)
    a = np.full((2, 6), 5.0)
    obs, reward, *_ = venv.step(a)
    expected = plain.step(a)
    np.testing.assert_array_equal(obs, expected[0])
    np.testing.assert_array_equal(reward, expected[1])
    assert venv.renderers[0].fig is not None and venv.renderers[1].fig is None
    assert venv.renderers[0].picture_state()["drawn"] is not None
    stepped = len(venv.renderers[0].picture_state()["trail"])
    got = venv.advance(a)
    np.testing.assert_array_equal(got[0], plain.advance(a)[0])
    assert len(venv.renderers[0].picture_state()["trail"]) == stepped + 1  # advance() drew too
    assert venv.render() is None
    venv.close()
    assert venv.renderers[0].fig is None


# --- set_attr ------------------------------------------------------------------------------------
def test_set_attr_with_a_list_takes_n_equal_values_and_refuses_others_unchanged() -> None:
    """A list of values must have N equal entries: a wrong length or differing entries are refused, weights kept."""
    venv = PumaImpedanceVectorEnv(2)
    venv.reset(seed=0)
    before = venv.reward_weights
    with pytest.raises(ValueError, match=r"set_attr\('reward_weights'\): expected 2 values, got 3"):
        venv.set_attr("reward_weights", [{"position": 1.0}] * 3)
    with pytest.raises(ValueError, match="share one value"):
        venv.set_attr("reward_weights", [{"position": 1.0}, {"position": 2.0}])
    assert venv.reward_weights is before and venv.simulator.config.reward_weights is before
    # equal (not identical) values are accepted, as a tuple too
    weights = {"position": 1.0, "orientation": 0.0, "voltage": 0.0}
    venv.set_attr("reward_weights", [dict(weights), dict(weights)])
    assert venv.reward_weights.position == 1.0 and venv.reward_weights.voltage == 0.0
    info = venv.step(np.zeros((2, 6)))[4]
    np.testing.assert_array_equal(info["reward_position"], -info["position_error"])
    venv.set_attr("reward_weights", (before, before))
    assert venv.reward_weights == before


# --- reset_mask ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "mask",
    [np.array([True]), np.array([1, 0]), [True, False], np.array([[True, False]]), "all"],
    ids=["shape", "dtype", "list", "2d", "text"],
)
def test_a_malformed_reset_mask_is_refused_and_nothing_is_reset(mask: Any) -> None:
    """``options["reset_mask"]`` must be a bool array of shape (N,); anything else is refused before any reset."""
    venv = _running()
    twin = copy.deepcopy(venv)
    with pytest.raises(ValueError, match=r"options\['reset_mask'\] must be a bool array of shape \(2,\)"):
        venv.reset(seed=5, options={"reset_mask": mask})
    np.testing.assert_array_equal(venv.elapsed_steps, [10, 10])
    _assert_untouched(venv, twin, (2, 6))


def test_an_all_false_reset_mask_is_refused_and_nothing_is_reset() -> None:
    """A mask selecting no sub-env is refused (naming the reason), leaving every sub-env running."""
    venv = _running()
    twin = copy.deepcopy(venv)
    with pytest.raises(ValueError, match="at least one sub-env"):
        venv.reset(seed=5, options={"reset_mask": np.zeros(2, dtype=bool)})
    _assert_untouched(venv, twin, (2, 6))


def test_the_first_reset_must_reset_every_sub_env() -> None:
    """A first reset with a partial mask is refused and leaves the env unreset; a full mask is a plain reset."""
    venv = PumaImpedanceVectorEnv(2, **NOISY)
    with pytest.raises(ValueError, match="first reset must reset every sub-env"):
        venv.reset(seed=0, options={"reset_mask": np.array([True, False])})
    assert venv.simulator.rngs == [None, None]
    with pytest.raises(ResetNeeded):
        venv.step(np.zeros((2, 6)))
    with pytest.raises(RuntimeError, match="before reset"):
        venv.get_state()
    obs, info = venv.reset(seed=0, options={"reset_mask": np.ones(2, dtype=bool)})
    plain = PumaImpedanceVectorEnv(2, **NOISY)
    expected, expected_info = plain.reset(seed=0)
    np.testing.assert_array_equal(obs, expected)
    np.testing.assert_array_equal(info["_plant_parameters"], [True, True])
    assert set(info) == set(expected_info)
    assert [repr(p) for p in venv.plant_parameters] == [repr(p) for p in plain.plant_parameters]
    later = _actions(5, (2, 6))
    _assert_same_run(_run(venv, later), _run(plain, later))


def test_a_partial_reset_keeps_the_other_sub_env_and_reports_only_the_reset_ones() -> None:
    """``reset_mask`` resets the masked sub-envs only; the info's keys are masked to them."""
    venv = _running()
    twin = copy.deepcopy(venv)
    obs, info = venv.reset(seed=[None, 7], options={"reset_mask": np.array([False, True])})
    np.testing.assert_array_equal(venv.elapsed_steps, [10, 0])
    np.testing.assert_array_equal(info["_q"], [False, True])
    np.testing.assert_array_equal(info["q"][0], np.zeros(6))
    np.testing.assert_array_equal(obs[0], twin.get_state(0).observation)
    later = _actions(4, (2, 6), seed=1)
    got, expected = _run(venv, later), _run(twin, later)
    for x, y in zip(got, expected):
        np.testing.assert_array_equal(x[0][0], y[0][0])  # sub-env 0 went on untouched
        np.testing.assert_array_equal(x[1][0], y[1][0])


# --- advance -------------------------------------------------------------------------------------
def test_advance_is_refused_under_same_step_autoreset_and_changes_nothing() -> None:
    """``advance()`` with ``autoreset_mode=SAME_STEP`` raises (pointing to step()) before stepping anything."""
    venv = _running(autoreset_mode="SameStep")
    twin = copy.deepcopy(venv)
    with pytest.raises(ValueError, match=r"advance\(\) does not support autoreset_mode=SAME_STEP.*use step\(\)"):
        venv.advance(np.zeros((2, 6)))
    np.testing.assert_array_equal(venv.elapsed_steps, [10, 10])
    _assert_untouched(venv, twin, (2, 6))
    # the other modes advance as step() does
    next_step = _running()
    stepped = copy.deepcopy(next_step)
    got, expected = next_step.advance(np.zeros((2, 6))), stepped.step(np.zeros((2, 6)))[:4]
    for u, v in zip(got, expected):
        np.testing.assert_array_equal(u, v)
    assert next_step.elapsed_steps.tolist() == [11, 11]


# --- get_state / set_state -----------------------------------------------------------------------
def test_get_state_before_the_first_reset_is_refused() -> None:
    """No snapshot of an env that has no episode yet: the whole one and a sub-env's one, and the kernel's own."""
    venv = PumaImpedanceVectorEnv(2)
    with pytest.raises(RuntimeError, match=r"get_state\(\) before reset\(\)"):
        venv.get_state()
    with pytest.raises(RuntimeError, match=r"get_state\(\) before reset\(\)"):
        venv.get_state(1)
    with pytest.raises(RuntimeError, match=r"get_state\(1\) before the sub-env's first reset"):
        venv.simulator.get_state(1)


def test_set_state_refuses_the_wrong_kind_of_snapshot_and_changes_nothing() -> None:
    """A whole snapshot for one sub-env, a sub-env's for all, or another object: refused, naming what it takes."""
    venv = _running()
    one, whole = venv.get_state(1), venv.get_state()
    _run(venv, _actions(5, (2, 6), seed=4))
    twin = copy.deepcopy(venv)
    with pytest.raises(ValueError, match=r"set_state\(state, index\) takes an EnvState, got VectorEnvState"):
        venv.set_state(whole, 0)
    whole_only = r"set_state\(state\) takes a VectorEnvState \(from get_state\(\)\), got EnvState"
    with pytest.raises(ValueError, match=whole_only):
        venv.set_state(one)
    with pytest.raises(ValueError, match="got dict"):
        venv.set_state({"plant": one.plant})
    for index in (2, -1, True):
        with pytest.raises(ValueError, match=r"index must be a sub-env index in \[0, 1\]"):
            venv.set_state(one, index)
    _assert_untouched(venv, twin, (2, 6))


def test_set_state_of_one_sub_env_before_the_first_reset_is_refused() -> None:
    """Setting one sub-env of a never-reset env is refused (the others would have no episode), the env stays unreset."""
    snapshot = _running().get_state(0)
    fresh = PumaImpedanceVectorEnv(2, **NOISY, max_episode_steps=200)
    with pytest.raises(RuntimeError, match=r"set_state\(state, index\) before the first reset\(\)"):
        fresh.set_state(snapshot, 0)
    assert fresh.simulator.rngs == [None, None] and fresh.elapsed_steps.tolist() == [0, 0]
    with pytest.raises(RuntimeError, match="before reset"):
        fresh.get_state()
    # the whole snapshot is accepted before a reset, and continues as its origin
    origin = _running()
    fresh.set_state(origin.get_state())
    _assert_untouched(fresh, origin, (2, 6))


def test_set_state_refuses_a_snapshot_of_another_size_and_changes_nothing() -> None:
    """A three-sub-env snapshot on a two-sub-env env is refused, naming both sizes."""
    three = _running(num_envs=3).get_state()
    venv = _running()
    twin = copy.deepcopy(venv)
    with pytest.raises(ValueError, match="the snapshot holds 3 sub-envs, this env 2"):
        venv.set_state(three)
    short = VectorEnvState(three.envs[:1], three.autoreset[:1])
    with pytest.raises(ValueError, match="the snapshot holds 1 sub-envs, this env 2"):
        venv.set_state(short)
    _assert_untouched(venv, twin, (2, 6))


@pytest.mark.parametrize(
    "field, value",
    [("plant", np.zeros(17)), ("impedance", np.zeros(13)), ("signals", np.zeros(66)), ("plant", np.zeros((3, 6)))],
    ids=["plant", "impedance", "signals", "plant_2d"],
)
def test_a_malformed_snapshot_is_refused_before_any_sub_env_changes(field: str, value: np.ndarray) -> None:
    """A snapshot whose arrays have the wrong shapes is refused, for one sub-env and inside a whole snapshot alike."""
    venv = _running()
    earlier = venv.get_state()
    _run(venv, _actions(5, (2, 6), seed=4))
    twin = copy.deepcopy(venv)
    bad = dataclasses.replace(earlier.envs[1], **{field: value})
    size = {"plant": 18, "impedance": 12, "signals": 67}[field]
    message = rf"set_state: snapshot {field} must be {size} real numbers \(.*\), each .*; got shape {re.escape(str(value.shape))}"
    with pytest.raises(ValueError, match=message):
        venv.set_state(bad, 0)
    # sub-env 0's part of the whole snapshot is fine, sub-env 1's is not: neither is applied
    with pytest.raises(ValueError, match=f"snapshot {field} must be {size} real numbers"):
        venv.set_state(VectorEnvState((earlier.envs[0], bad), earlier.autoreset))
    _assert_untouched(venv, twin, (2, 6))


@pytest.mark.parametrize("name", ["NoSuchBitGenerator", "Generator", "default_rng"])
def test_a_snapshot_with_an_unknown_bit_generator_is_refused(name: str) -> None:
    """The snapshot's generator must name a NumPy bit generator (a class deriving from BitGenerator)."""
    venv = _running()
    snapshot = venv.get_state(1)
    bad = dataclasses.replace(snapshot, rng={**snapshot.rng, "bit_generator": name})
    with pytest.raises(ValueError, match=f"snapshot: unknown bit generator '{name}'"):
        venv.set_state(bad, 0)
    single = PumaImpedanceEnv(**NOISY)
    single.reset(seed=1)
    with pytest.raises(ValueError, match=f"unknown bit generator '{name}'"):
        single.set_state(bad)
    # the genuine generator state is accepted and continues the sub-env
    single.set_state(snapshot)
    assert single.np_random.bit_generator.state == snapshot.rng


def test_a_snapshot_without_an_energy_account_is_refused_under_track_energy() -> None:
    """With ``track_energy`` a snapshot lacking the energy account is refused by a sub-env, whole env, single env."""
    venv = _running(track_energy=True)
    snapshot = venv.get_state()
    assert all(sub.energy is not None for sub in snapshot.envs)
    bare = dataclasses.replace(snapshot.envs[1], energy=None)
    with pytest.raises(ValueError, match=r"set_state: the snapshot has no energy account \(track_energy\)"):
        venv.set_state(bare, 0)
    with pytest.raises(ValueError, match="no energy account"):
        venv.set_state(VectorEnvState((snapshot.envs[0], bare), snapshot.autoreset))
    single = PumaImpedanceEnv(**ENERGY)
    single.reset(seed=0)
    with pytest.raises(ValueError, match=r"no energy account \(track_energy\)"):
        single.set_state(bare)
    # a snapshot with the account is taken by the single env, its account with it
    single.set_state(snapshot.envs[1])
    assert single.unwrapped.simulator.energy_meter.state() == snapshot.envs[1].energy


def _refused_snapshot(kind: str, target: Any, snapshot: EnvState) -> EnvState:
    if kind == "energy":
        return dataclasses.replace(snapshot, energy=None)
    return dataclasses.replace(snapshot, rng={**snapshot.rng, "bit_generator": "NoSuchBitGenerator"})


@pytest.mark.parametrize("form", ["sub_env", "whole", "single"])
@pytest.mark.parametrize("kind", ["energy", "bit_generator"])
def test_a_refused_snapshot_leaves_the_env_untouched(kind: str, form: str) -> None:
    """A snapshot refused for its energy account or bit generator changes nothing: the env continues as a copy."""
    source = _running(track_energy=True, seed=3)
    snapshot = source.get_state()
    bad = _refused_snapshot(kind, source, snapshot.envs[1])
    if form == "single":
        env: Any = PumaImpedanceEnv(**ENERGY)
        env.reset(seed=8)
        _run(env, _actions(4, (6,), seed=8))
        twin = copy.deepcopy(env)
        with pytest.raises(ValueError, match="energy account" if kind == "energy" else "bit generator"):
            env.set_state(bad)
        _assert_untouched(env, twin, (6,))
        return
    env = _running(track_energy=True, seed=8, steps=4)
    twin = copy.deepcopy(env)
    with pytest.raises(ValueError, match="energy account" if kind == "energy" else "bit generator"):
        if form == "sub_env":
            env.set_state(bad, 0)
        else:
            env.set_state(VectorEnvState((snapshot.envs[0], bad), snapshot.autoreset))
    _assert_untouched(env, twin, (2, 6))


def test_energy_balances_need_track_energy() -> None:
    """The batched kernel's ``energy_balances()`` is refused without ``track_energy``, naming it."""
    venv = _running()
    with pytest.raises(RuntimeError, match=r"energy_balances\(\) needs track_energy=True"):
        venv.simulator.energy_balances()
    assert venv.step_info().keys().isdisjoint({"energy", "_energy"})


def _energy_row(info: dict[str, Any], i: int) -> dict[str, float] | None:
    """Sub-env ``i``'s energy account in a step's info, ``None`` if the info has none for it (an autoreset step)."""
    if "energy" not in info or not info["_energy"][i]:
        return None
    return {key: float(info["energy"][key][i]) for key in BALANCE_KEYS}


def test_one_sub_env_restored_under_track_energy_continues_bit_for_bit_energy_account_included() -> None:
    """Sub-env 2's snapshot set into sub-env 1 of another env: observations, rewards, flags and the energy account
    (the info's and ``energy_balances()``) continue as the original's bit for bit; the target's sub-envs 0 and 2 are
    untouched."""
    src, dst = 2, 1
    origin = _running(num_envs=3, track_energy=True, seed=3, steps=17, max_episode_steps=60)
    for a in _actions(3, (3, 6), seed=5):  # advance() builds no info: the meters' plants lag behind
        origin.advance(a)
    snapshot = origin.get_state(src)
    # the sub-env's meter stands at its plant after get_state(i) (its balance needs no energy_balances() call first)
    assert origin.simulator.meters[src].balance() == origin.simulator.energy_balances()[src]
    balance_then = origin.simulator.energy_balances()[src]
    later = _actions(45, (3, 6), seed=6)  # crosses the truncation at 60 steps (an autoreset)
    expected = []
    for a in later:
        obs, reward, terminated, truncated, info = origin.step(a)
        expected.append((obs[src].copy(), reward[src], terminated[src], truncated[src], _energy_row(info, src),
                         origin.simulator.energy_balances()[src]))  # fmt: skip
    target = _running(num_envs=3, track_energy=True, seed=11, steps=7, max_episode_steps=60)
    twin = copy.deepcopy(target)
    target.set_state(snapshot, dst)
    assert target.simulator.meters[dst].balance() == balance_then  # the meter's plant is the restored one
    assert target.simulator.energy_balances()[dst] == balance_then
    restored = target.get_state(dst)
    np.testing.assert_array_equal(restored.plant, snapshot.plant)
    assert restored.energy == snapshot.energy and restored.steps == 20
    other = _actions(45, (3, 6), seed=7)
    for k, (a, b) in enumerate(zip(later, other)):
        actions = b.copy()
        actions[dst] = a[src]
        obs, reward, terminated, truncated, info = target.step(actions)
        obs_e, reward_e, term_e, trunc_e, energy_e, balance_e = expected[k]
        np.testing.assert_array_equal(obs[dst], obs_e, err_msg=f"step {k}")
        assert (reward[dst], terminated[dst], truncated[dst]) == (reward_e, term_e, trunc_e), f"step {k}"
        assert _energy_row(info, dst) == energy_e, f"step {k}"
        assert target.simulator.energy_balances()[dst] == balance_e, f"step {k}"
        # the target's other sub-envs go on as they would have without the restore
        obs_t, reward_t, _, _, info_t = twin.step(actions)
        for i in (0, 2):
            np.testing.assert_array_equal(obs[i], obs_t[i], err_msg=f"step {k}, sub-env {i}")
            assert reward[i] == reward_t[i] and _energy_row(info, i) == _energy_row(info_t, i), f"step {k}"
            assert target.simulator.energy_balances()[i] == twin.simulator.energy_balances()[i], f"step {k}"
    assert any(e[4] is None for e in expected) and expected[-1][4]["electrical_input"] != 0.0


def test_a_whole_snapshot_under_track_energy_continues_every_energy_account_bit_for_bit() -> None:
    """``set_state(get_state())`` of a ``track_energy`` env on a fresh env continues every sub-env's account exactly."""
    origin = _running(num_envs=3, track_energy=True, steps=15)
    fresh = PumaImpedanceVectorEnv(3, max_episode_steps=200, **ENERGY)
    fresh.set_state(origin.get_state())
    assert fresh.simulator.energy_balances() == origin.simulator.energy_balances()
    for a in _actions(20, (3, 6), seed=2):
        got, expected = fresh.step(a), origin.step(a)
        for u, v in zip(got[:4], expected[:4]):
            np.testing.assert_array_equal(u, v)
        for i in range(3):
            assert _energy_row(got[4], i) == _energy_row(expected[4], i)
    assert fresh.simulator.energy_balances() == origin.simulator.energy_balances()


# --- the SB3 adaptor -----------------------------------------------------------------------------
@pytest.fixture
def global_numpy_seed() -> Any:
    """Seeds NumPy's global generator (what SB3's ``seed(None)`` draws from) for a test, restored afterwards."""
    saved = np.random.get_state()
    yield lambda: np.random.seed(1234)
    np.random.set_state(saved)


def test_sb3_seed_none_draws_consecutive_seeds_that_the_next_reset_uses(global_numpy_seed: Any) -> None:
    """``seed(None)`` draws a random base seed ``s`` as a ``DummyVecEnv`` does and returns ``s + i``; the next reset
    uses them."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    ours = PumaSB3VecEnv(2, **NOISY)
    global_numpy_seed()
    seeds = ours.seed(None)
    assert len(seeds) == 2 and isinstance(seeds[0], int) and seeds[0] >= 0 and seeds[1] == seeds[0] + 1
    obs = ours.reset()
    assert ours.venv.np_random_seed == tuple(seeds)
    seeded = PumaSB3VecEnv(2, seed=seeds[0], **NOISY)
    np.testing.assert_array_equal(obs, seeded.reset())
    assert ours.reset_infos[1]["plant_parameters"] == seeded.reset_infos[1]["plant_parameters"]
    global_numpy_seed()
    assert DummyVecEnv([lambda: gym.make(ENV_ID)] * 2).seed(None) == seeds  # the same draw as SB3's own
    assert ours.seed(None) != ours.seed(None)  # a new draw each time


def test_sb3_env_method_calls_the_batchs_method_once_and_repeats_its_result(monkeypatch: pytest.MonkeyPatch) -> None:
    """A method of the batch other than the per-sub-env ones is called once; its value is repeated per index."""
    ours = PumaSB3VecEnv(3, seed=0)
    ours.reset()
    ours.step(np.zeros((3, 6), dtype=np.float32))
    calls = []
    original = ours.venv.step_info

    def counted() -> dict[str, Any]:
        calls.append(1)
        return original()

    monkeypatch.setattr(ours.venv, "step_info", counted)
    infos = ours.env_method("step_info", indices=[0, 2])
    assert len(calls) == 1 and len(infos) == 2 and infos[0] is infos[1]
    np.testing.assert_array_equal(infos[0]["voltage"], np.zeros((3, 6)))
    assert ours.env_method("get_attr", "dt") == [(1e-3,) * 3] * 3
    with pytest.raises(AttributeError, match="no sub-env method '_advance'"):
        ours.env_method("_advance", np.zeros((3, 6)), None)


def test_sb3_adaptor_refuses_an_autoreset_mode() -> None:
    """The SB3 adaptor resets ended sub-envs itself: an ``autoreset_mode`` argument is refused, naming it."""
    for mode in ("SameStep", "NextStep"):
        with pytest.raises(ValueError, match="do not pass autoreset_mode"):
            PumaSB3VecEnv(2, autoreset_mode=mode)
    assert PumaSB3VecEnv(2).venv.autoreset_mode == gym.vector.AutoresetMode.SAME_STEP


def test_sb3_step_wait_without_step_async_is_refused_and_steps_nothing() -> None:
    """``step_wait()`` needs actions from ``step_async()``, each pair once; a refused one steps nothing."""
    ours = PumaSB3VecEnv(2, seed=0, **NOISY)
    ours.reset()
    twin = copy.deepcopy(ours)
    with pytest.raises(RuntimeError, match=r"step_wait\(\) without step_async\(\)"):
        ours.step_wait()
    assert ours.venv.elapsed_steps.tolist() == [0, 0]
    a = _actions(1, (2, 6))[0].astype(np.float32)
    ours.step_async(a)
    got = ours.step_wait()
    with pytest.raises(RuntimeError, match="without step_async"):
        ours.step_wait()  # the actions were used once
    expected = twin.step(a)
    for u, v in zip(got[:3], expected[:3]):
        np.testing.assert_array_equal(u, v)
    assert ours.venv.elapsed_steps.tolist() == [1, 1]
