"""Mutation-hardening tests of the vector faces: the batched vector env, the SB3 adaptor, env forms, agent observation.

Every test checks behaviour against an independent reference: Gymnasium's ``SyncVectorEnv`` or SB3's
``DummyVecEnv`` over the single env (same seeds, same actions), or arrays computed by hand from the documented
layout (``OBS_INDEX``) and scales.
"""

from __future__ import annotations


import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

from agents.envs import SeedCycle, condition_kwargs
from puma_impedance_env import ENV_ID
from puma_impedance_env.sb3_vec_env import PumaSB3VecEnv
from puma_impedance_env.vector_env import PumaImpedanceVectorEnv, info_row_dicts, select_info_rows

torch.set_num_threads(1)

#: the wall close to the start: the FS controller's sub-envs terminate on penetration at step 147, a sub-env
#: given zero volts is truncated at the limit (staggered episode ends)
STAGGERED = dict(wall_position=0.42, max_penetration=0.022, max_episode_steps=200)


def _staggered_actions(controller, obs: np.ndarray) -> np.ndarray:
    """The FS controller's voltages for every sub-env but the last, which gets zero volts."""
    actions = np.asarray(controller.predict(obs)[0], dtype=np.float32).copy()
    actions[-1] = 0.0
    return actions


# --- info helpers: partial masks -----------------------------------------------------------------------
def test_select_info_rows_keeps_a_keys_own_mask_within_the_kept_rows():
    """A sub-env that is kept but did not report a key keeps its mask False (mask AND keep)."""
    info = {
        "a": np.array([1.0, 2.0, 3.0]),
        "_a": np.array([True, False, True]),
        "b": np.array(["x", None, "z"], dtype=object),
        "_b": np.array([True, False, True]),
        "c": np.array([7.0, 8.0, 9.0]),
        "_c": np.array([True, False, False]),
        "d": np.array([4.0, 5.0, 6.0]),  # no mask: every sub-env reports it
    }
    keep = np.array([False, True, True])
    out = select_info_rows(info, keep)
    np.testing.assert_array_equal(out["_a"], [False, False, True])
    np.testing.assert_array_equal(out["_b"], [False, False, True])
    np.testing.assert_array_equal(out["_d"], [False, True, True])
    assert out["a"][0] == 0.0 and out["a"][2] == 3.0
    assert out["b"][0] is None and out["b"][2] == "z"
    np.testing.assert_array_equal(out["d"], [0.0, 5.0, 6.0])
    assert "c" not in out and "_c" not in out  # reported only by a dropped sub-env


def test_info_row_dicts_gives_a_key_only_to_the_sub_envs_its_mask_marks():
    info = {
        "a": np.array([1.0, 2.0, 3.0]),
        "_a": np.array([True, False, True]),
        "v": np.arange(6.0).reshape(3, 2),
        "_v": np.array([False, True, False]),
        "t": np.array([0.5, 0.25, 0.125]),
    }
    rows = info_row_dicts(info, 3)
    assert set(rows[0]) == {"a", "t"} and set(rows[1]) == {"v", "t"} and set(rows[2]) == {"a", "t"}
    assert rows[0]["a"] == 1.0 and rows[2]["a"] == 3.0 and rows[1]["t"] == 0.25
    np.testing.assert_array_equal(rows[1]["v"], [2.0, 3.0])
    assert info_row_dicts(info, 3, keys=("a",)) == [{"a": 1.0}, {}, {"a": 3.0}]


def test_same_step_with_a_held_sub_env_gives_it_no_step_keys():
    """SAME_STEP: a sub-env that ends is reset (final_obs/final_info carry its terminal step); a held sub-env
    reports no step keys, neither in the info nor in final_info (the documented hold semantics)."""
    venv = PumaImpedanceVectorEnv(2, wall_position=0.25, autoreset_mode=AutoresetMode.SAME_STEP)
    obs0, _ = venv.reset(seed=0)
    obs, reward, terminated, truncated, info = venv.step(np.zeros((2, 6)), hold=np.array([False, True]))
    np.testing.assert_array_equal(terminated, [True, False])
    np.testing.assert_array_equal(obs[1], obs0[1])
    assert reward[1] == 0.0
    for key in ("voltage", "saturated", "reward_position", "termination_reason"):
        assert key not in info and f"_{key}" not in info, key
        np.testing.assert_array_equal(info["final_info"][f"_{key}"], [True, False], err_msg=key)
    np.testing.assert_array_equal(info["_final_obs"], [True, False])
    np.testing.assert_array_equal(info["_plant_parameters"], [True, False])


# --- SB3 adaptor against DummyVecEnv, with sub-envs that end at different steps ------------------------
def test_sb3_adaptor_matches_dummy_vec_env_when_episodes_end_at_different_steps():
    """Terminations (two sub-envs at step 147) and a truncation (the third at 200) that do not coincide: every
    sub-env's info, reset info, done, reward and terminal observation as DummyVecEnv over ``gym.make``."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from controllers import FourierSeriesImpedanceController

    steps = STAGGERED["max_episode_steps"]
    kwargs = {k: v for k, v in STAGGERED.items() if k != "max_episode_steps"}
    ours = PumaSB3VecEnv(3, seed=4, max_episode_steps=steps, **kwargs)
    dummy = DummyVecEnv([lambda: gym.make(ENV_ID, max_episode_steps=steps, **kwargs) for _ in range(3)])
    dummy.seed(4)
    controller = FourierSeriesImpedanceController(ours)
    np.testing.assert_array_equal(ours.reset(), obs := dummy.reset())
    for i in range(3):
        assert set(ours.reset_infos[i]) == set(dummy.reset_infos[i])
    ends = []
    for k in range(steps + 10):
        actions = _staggered_actions(controller, obs)
        obs_a, rew_a, done_a, infos_a = ours.step(actions)
        obs, rew_b, done_b, infos_b = dummy.step(actions)
        where = f"step {k}"
        np.testing.assert_allclose(obs_a, obs, rtol=1e-6, atol=1e-6, err_msg=where)
        np.testing.assert_allclose(rew_a, rew_b, rtol=1e-6, atol=1e-9, err_msg=where)
        assert rew_a.dtype == rew_b.dtype == np.float32 and done_a.dtype == done_b.dtype
        np.testing.assert_array_equal(done_a, done_b, err_msg=where)
        for i in range(3):
            assert set(infos_a[i]) == set(infos_b[i]), (where, i, set(infos_a[i]) ^ set(infos_b[i]))
            assert infos_a[i]["TimeLimit.truncated"] == infos_b[i]["TimeLimit.truncated"], (where, i)
            assert set(ours.reset_infos[i]) == set(dummy.reset_infos[i]), (where, i)
            np.testing.assert_allclose(ours.reset_infos[i]["x"], dummy.reset_infos[i]["x"], rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(infos_a[i]["x"], infos_b[i]["x"], rtol=1e-9, atol=1e-12, err_msg=where)
            if done_b[i]:
                ends.append((k, i, infos_b[i]["TimeLimit.truncated"]))
                np.testing.assert_allclose(
                    infos_a[i]["terminal_observation"], infos_b[i]["terminal_observation"], rtol=1e-6, atol=1e-6
                )
                assert infos_a[i]["termination_reason"] == infos_b[i]["termination_reason"]
                np.testing.assert_allclose(infos_a[i]["voltage"], infos_b[i]["voltage"], rtol=1e-9, atol=1e-9)
    # the scenario: the controlled sub-envs terminate first, the idle one is truncated later
    assert {i for _, i, late in ends if not late} == {0, 1} and {i for _, i, late in ends if late} == {2}
    assert len({k for k, _, _ in ends}) >= 2


def test_sb3_adaptor_attributes_indices_and_metadata_as_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    ours = PumaSB3VecEnv(3, seed=3, randomization=True)
    dummy = DummyVecEnv([lambda: gym.make(ENV_ID, randomization=True) for _ in range(3)])
    dummy.seed(3)
    ours.reset()
    dummy.reset()
    for indices in ([2, 0], [1], 2, None):
        assert ours.get_attr("np_random_seed", indices=indices) == dummy.get_attr("np_random_seed", indices=indices)
        mine = ours.get_attr("plant_parameters", indices=indices)
        theirs = dummy.get_attr("plant_parameters", indices=indices)
        assert [repr(p) for p in mine] == [repr(p) for p in theirs], indices
        assert [s.steps for s in ours.env_method("get_state", indices=indices)] == [0] * len(mine)
    assert ours.metadata["render_fps"] == dummy.metadata["render_fps"] == 1000


def test_sb3_adaptor_refusals():
    """The documented refusals: step_wait without step_async (also a second time), seeds below 0, the batch's
    reset/step/close through env_method, set_attr on some sub-envs only."""
    env = PumaSB3VecEnv(2, seed=0)
    env.reset()
    env.step_async(np.zeros((2, 6), dtype=np.float32))
    env.step_wait()
    with pytest.raises(RuntimeError, match="step_async"):
        env.step_wait()
    with pytest.raises(ValueError, match="seed"):
        env.seed(-1)
    for name in ("reset", "step", "close"):
        with pytest.raises(AttributeError, match=name):
            env.env_method(name)
    with pytest.raises(ValueError, match="set them for all"):
        env.set_attr("reward_weights", {"position": 1.0}, indices=[1])
    with pytest.raises(ValueError, match="autoreset_mode"):
        PumaSB3VecEnv(2, autoreset_mode="NextStep")
    env.set_attr("reward_weights", {"position": 1.0, "orientation": 0.0, "voltage": 0.0}, indices=[0, 1])
    _, reward, _, infos = env.step(np.zeros((2, 6), dtype=np.float32))
    np.testing.assert_allclose(reward, [-infos[i]["position_error"] for i in range(2)], rtol=1e-6)


# --- agents.envs ------------------------------------------------------------------------------------------
def test_condition_kwargs_are_fresh_copies_of_the_documented_conditions():
    kwargs = condition_kwargs("beyond_ranges")
    kwargs["randomization"]["resistance"] = (9.0, 9.0)
    kwargs["extra"] = 1
    again = condition_kwargs("beyond_ranges")
    assert "extra" not in again
    assert again["randomization"]["resistance"] == (1.4, 1.4)  # R x1.4 (the condition's description)
    assert again["randomization"]["link_mass"] == (1.3, 1.3)
    stiff = condition_kwargs("stiff_wall")
    stiff["wall_stiffness"] = 1.0
    assert condition_kwargs("stiff_wall") == {"wall_stiffness": 2.0e4, "wall_position": 0.53}


def test_seed_cycle_keeps_an_explicit_seed_and_does_not_advance_on_it():
    env = SeedCycle(gym.make(ENV_ID, randomization=True), [7, 8])
    reference = gym.make(ENV_ID, randomization=True)

    def plant(info):
        return repr(info["plant_parameters"])

    assert plant(env.reset(seed=123)[1]) == plant(reference.reset(seed=123)[1])
    assert plant(env.reset()[1]) == plant(reference.reset(seed=7)[1])  # the cycle starts at its first seed
    assert plant(env.reset(seed=5)[1]) == plant(reference.reset(seed=5)[1])
    assert plant(env.reset()[1]) == plant(reference.reset(seed=8)[1])
    assert plant(env.reset()[1]) == plant(reference.reset(seed=7)[1])


# --- NEXT_STEP autoreset against SyncVectorEnv, with staggered episode ends -------------------------------
def test_next_step_autoreset_info_masks_and_reset_infos_as_sync_vector_env():
    """The step after a sub-env ended resets it: reward 0, no flags, the reset info (its plant) and no step keys
    for it, the others stepped, exactly as SyncVectorEnv over ``gym.make`` reports them."""
    from gymnasium.vector import SyncVectorEnv

    from controllers import FourierSeriesImpedanceController

    ours = gym.make_vec(ENV_ID, 3, vectorization_mode="vector_entry_point", **STAGGERED)
    sync = SyncVectorEnv([lambda: gym.make(ENV_ID, **STAGGERED) for _ in range(3)])
    controller = FourierSeriesImpedanceController(sync.envs[0])
    ours.reset(seed=9)
    obs, _ = sync.reset(seed=9)
    resets = 0
    for k in range(STAGGERED["max_episode_steps"] + 5):
        actions = _staggered_actions(controller, obs)
        obs_a, rew_a, term_a, trunc_a, info_a = ours.step(actions)
        obs, rew_b, term_b, trunc_b, info_b = sync.step(actions)
        where = f"step {k}"
        np.testing.assert_allclose(obs_a, obs, rtol=1e-6, atol=1e-6, err_msg=where)
        np.testing.assert_allclose(rew_a, rew_b, rtol=1e-9, atol=1e-12, err_msg=where)
        np.testing.assert_array_equal(term_a, term_b, err_msg=where)
        np.testing.assert_array_equal(trunc_a, trunc_b, err_msg=where)
        assert set(info_a) == set(info_b), (where, set(info_a) ^ set(info_b))
        for key in info_b:
            if key.startswith("_"):
                np.testing.assert_array_equal(info_a[key], info_b[key], err_msg=f"{where}: {key}")
        if "plant_parameters" in info_b:
            resets += int(info_b["_plant_parameters"].sum())
            for i in np.flatnonzero(info_b["_plant_parameters"]).tolist():
                np.testing.assert_allclose(info_a["x"][i], info_b["x"][i], rtol=1e-12, atol=1e-12)
    assert resets == 3  # two after the terminations, one after the truncation
