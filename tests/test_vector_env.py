"""The batched vector env against N single envs, its Gymnasium/SB3 interfaces, seeding, errors and autoreset."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from puma_impedance_env import ENV_ID, OBS_INDEX
from puma_impedance_env.core import OBS_SIZE
from puma_impedance_env.sb3_vec_env import PumaSB3VecEnv
from puma_impedance_env.vector_env import PumaImpedanceVectorEnv, info_row_dicts, select_info_rows

TOL = 1e-12
#: the wall force is k_e times the penetration: compare the penetration to 1e-12 m (k_e <= 20,000 N/m)
FORCE_TOL = 2e4 * TOL
#: wall close to the start (0.4 m) so that the circle presses on it for most of the run; a penetration
#: bound that the paper's target impedance reaches after about 0.15 s (the episode terminates) and short
#: episodes (the randomized ones with a softer wall are truncated): every sub-env is autoreset
SCENARIO = dict(wall_position=0.42, max_penetration=0.022, max_episode_steps=220)


def _make_pair(num_envs: int, mode: AutoresetMode, **kwargs: Any) -> tuple[gym.vector.VectorEnv, SyncVectorEnv]:
    kwargs = {**SCENARIO, **kwargs}
    batched = gym.make_vec(ENV_ID, num_envs, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kwargs)
    reference = SyncVectorEnv([lambda: gym.make(ENV_ID, **kwargs) for _ in range(num_envs)], autoreset_mode=mode)
    return batched, reference


def _tolerance(key: str, scale: float = 1.0) -> float:
    return scale * (FORCE_TOL if key.startswith("f_ext") else TOL)


def _assert_info_equal(a: dict[str, Any], b: dict[str, Any], where: str, scale: float = 1.0) -> None:
    """Same keys and masks; values equal to 1e-12 (relative or absolute) where present."""
    assert set(a) == set(b), f"{where}: keys differ: {sorted(set(a) ^ set(b))}"
    for key, value in b.items():
        other = a[key]
        if key.startswith("_"):
            np.testing.assert_array_equal(other, value, err_msg=f"{where}: mask {key}")
        elif isinstance(value, dict):
            _assert_info_equal(other, value, f"{where}/{key}", scale)
        elif value.dtype == object:
            mask = b.get(f"_{key}", np.ones(len(value), dtype=bool))
            for x, y in zip(other[mask], value[mask]):
                if isinstance(y, np.ndarray):
                    np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-6, err_msg=f"{where}: {key}")
                else:
                    assert x == y, f"{where}: {key}: {x!r} != {y!r}"
        else:
            assert other.shape == value.shape and other.dtype == value.dtype, f"{where}: {key}"
            tol = _tolerance(key, scale)
            np.testing.assert_allclose(other, value, rtol=tol, atol=tol, err_msg=f"{where}: {key}")


def _run_pair(
    num_envs: int, mode: AutoresetMode, steps: int, seed: int = 3, scale: float = 1.0, **kwargs: Any
) -> dict[str, int]:
    """Drive both vector envs with the same actions (the FS controller on the reference plus per-env offsets)."""
    from controllers import FourierSeriesImpedanceController

    batched, reference = _make_pair(num_envs, mode, **kwargs)
    controller = FourierSeriesImpedanceController(reference.envs[0])
    obs_b, info_b = batched.reset(seed=seed)
    obs_r, info_r = reference.reset(seed=seed)
    np.testing.assert_array_equal(obs_b, obs_r)
    _assert_info_equal(info_b, info_r, "reset")
    phase = np.arange(num_envs)[:, None] * 0.7 + np.arange(6)[None, :]
    counts = {"terminated": 0, "truncated": 0, "contact": 0}
    for k in range(steps):
        actions = controller.predict(obs_r)[0] + (4.0 * np.sin(0.013 * k + phase)).astype(np.float32)
        out_b = batched.step(actions)
        out_r = reference.step(actions)
        where = f"step {k}"
        np.testing.assert_allclose(out_b[0], out_r[0], rtol=1e-6, atol=1e-6, err_msg=where)
        np.testing.assert_allclose(out_b[1], out_r[1], rtol=scale * TOL, atol=scale * TOL, err_msg=where)
        np.testing.assert_array_equal(out_b[2], out_r[2], err_msg=where)
        np.testing.assert_array_equal(out_b[3], out_r[3], err_msg=where)
        _assert_info_equal(out_b[4], out_r[4], where, scale)
        for i, env in enumerate(reference.envs):
            y = env.unwrapped.plant.state
            y_batched = batched.unwrapped.plant.state[:, i].reshape(18)
            np.testing.assert_allclose(y_batched, y, rtol=scale * TOL, atol=scale * TOL, err_msg=where)
        obs_r = out_r[0]
        counts["terminated"] += int(out_r[2].sum())
        counts["truncated"] += int(out_r[3].sum())
        counts["contact"] += int((out_r[4]["f_ext"][:, 0] > 0).sum())
    return counts


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"randomization": True, "sensor_noise": True, "reward_weights": {"voltage_rate": 1.0}}],
    ids=["nominal", "randomized+noise+voltage_rate"],
)
def test_sub_envs_follow_single_envs_through_contact_and_autoreset(kwargs):
    counts = _run_pair(3, AutoresetMode.NEXT_STEP, 420, **kwargs)
    # the comparison covered contact and episode ends (and the autoresets after them)
    assert counts["contact"] > 600 and counts["terminated"] >= 1, counts
    if kwargs:
        assert counts["truncated"] >= 1, counts


@pytest.mark.parametrize("damping", [0.0, 3000.0])
def test_sub_envs_follow_single_envs_at_the_stiffest_accepted_wall(damping: float) -> None:
    """At 1e8 N/m (the bound) the stiff contact amplifies the two kinematics' rounding: equal to 1e-9, not 1e-12.

    The arms bounce on such a wall, touching down at different steps: then the sub-envs take different
    sub-step counts in one period (the batched integrator runs each count from the period's start; it
    once left the first sub-step's contact-free test reading the previous count's end state).
    """
    counts = _run_pair(2, AutoresetMode.NEXT_STEP, 300, scale=1000.0, wall_stiffness=1e8, wall_damping=damping)
    assert counts["contact"] >= 5 and counts["truncated"] >= 1, counts


def test_stiff_randomized_walls_take_their_own_substeps_as_single_envs_do():
    """Each sub-env takes the sub-steps the single env takes (contact-aware rule), while they differ."""
    randomization = {"wall_stiffness": (0.3, 3.0), "wall_position": (-0.02, 0.02), "resistance": None,
                     "inductance": None, "motor_constant": None, "link_mass": None}  # fmt: skip
    kwargs = dict(wall_stiffness=3e5, randomization=randomization)
    batched, reference = _make_pair(3, AutoresetMode.NEXT_STEP, **kwargs)
    counts = _run_pair(3, AutoresetMode.NEXT_STEP, 300, scale=100.0, **kwargs)  # (stiff walls amplify rounding)
    assert counts["contact"] > 100
    batched.reset(seed=3)
    differ = False
    for _ in range(300):
        batched.step(np.zeros((3, 6), np.float32) + np.float32([[25, 0, 0, 0, 0, 0]]))
        taken = batched.unwrapped.plant.integrator.last_substeps
        differ |= len(set(taken.tolist())) > 1
    assert differ


def test_same_step_autoreset_matches_sync_vector_env():
    counts = _run_pair(3, AutoresetMode.SAME_STEP, 420, randomization=True, sensor_noise=True)
    assert counts["truncated"] >= 1 and counts["terminated"] >= 1, counts


def test_substeps_damping_and_two_threads_match():
    kwargs = {**SCENARIO, "substeps": 2, "wall_damping": 150.0, "wall_position": 0.405}
    batched, reference = _make_pair(2, AutoresetMode.NEXT_STEP, **kwargs)
    threaded = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", num_threads=2, **kwargs)
    for env in (batched, reference, threaded):
        env.reset(seed=8)
    rng = np.random.default_rng(0)
    contact = np.zeros(2, dtype=bool)
    for _ in range(80):  # (OpenMP threads are slow on a loaded machine: keep it short)
        actions = rng.uniform(-8, 8, (2, 6)).astype(np.float32) + np.float32([[25, 0, 0, 0, 0, 0]])
        a, b, c = batched.step(actions), reference.step(actions), threaded.step(actions)
        np.testing.assert_array_equal(a[0], c[0])
        _assert_info_equal(a[4], b[4], "damped")
        contact |= b[4]["f_ext"][:, 0] > 0
    assert contact.all()


def test_custom_links_with_a_tip_frame_off_the_last_joint_match():
    from puma_impedance_env.arm import PUMA560_LINKS, DHLink

    last = PUMA560_LINKS[-1]
    links = PUMA560_LINKS[:-1] + (DHLink(0.06, 0.01, 0.0, last.mass, last.com, last.inertia),)
    batched, reference = _make_pair(2, AutoresetMode.NEXT_STEP, links=links)
    tip = batched.unwrapped.arm.model.frames[batched.unwrapped.arm.ee_frame_id].placement
    assert not tip.isIdentity()
    batched.reset(seed=2)
    reference.reset(seed=2)
    rng = np.random.default_rng(4)
    contact = 0
    for k in range(150):
        actions = rng.uniform(-8, 8, (2, 6)).astype(np.float32) + np.float32([[0, 30, 0, 0, 0, 0]])
        info = reference.step(actions)[4]
        _assert_info_equal(batched.step(actions)[4], info, f"links step {k}")
        contact += int((info["f_ext"][:, 0] > 0).sum())
    assert contact > 100


def test_no_truncation_runs_past_the_desired_table():
    from puma_impedance_env import PumaImpedanceEnv

    env = PumaImpedanceVectorEnv(1, max_episode_steps=None)
    single = PumaImpedanceEnv()
    env.reset(seed=0)
    single.reset(seed=0)
    for _ in range(4200):  # the table holds 4097 rows at first
        _, _, _, truncated, info = env.step(np.zeros((1, 6)))
        expected = single.step(np.zeros(6))[4]
    assert not truncated[0]
    np.testing.assert_array_equal(info["x_d"][0], expected["x_d"])
    np.testing.assert_array_equal(info["ddx_d"][0], expected["ddx_d"])
    assert info["time"][0] == expected["time"]


@pytest.mark.parametrize("wall", [{}, {"wall_position": 0.405, "wall_damping": 200.0}], ids=["free", "damped_wall"])
def test_energy_account_matches(wall):
    """The batched energy account equals the single env's, the wall's terms too (a damped wall in contact: its
    stored energy and its damping loss, which uses the tip speed at both ends of each period)."""
    batched, reference = _make_pair(2, AutoresetMode.NEXT_STEP, track_energy=True, max_episode_steps=60, **wall)
    batched.reset(seed=1)
    reference.reset(seed=1)
    touched = False
    for _ in range(80):
        actions = np.full((2, 6), 12.0, dtype=np.float32)
        info = batched.step(actions)[4]
        _assert_info_equal(info, reference.step(actions)[4], "energy")
        if "energy" in info:  # (not at the autoreset step)
            touched |= bool(np.any(info["energy"]["wall_damping_loss"] > 1e-6))
    assert touched == bool(wall)


@pytest.mark.parametrize("joint", range(6))
def test_speed_bound_counts_every_joint_in_the_batched_kernel(joint):
    """The batched kernel's speed termination is on ``||q'||`` over all six joints (any one alone trips it).

    Sub-env 0 spins motor ``joint`` only, sub-env 1 is left at 0 V; each must end exactly at the first
    step where the NumPy norm of its observed joint speeds exceeds the bound.
    """
    env = gym.make_vec(ENV_ID, 2, vectorization_mode="vector_entry_point", max_joint_velocity=2.0)
    env.reset(seed=0)
    action = np.zeros((2, 6), dtype=np.float32)
    action[0, joint] = 60.0
    for _ in range(100):
        _, _, terminated, _, info = env.step(action)
        speed = np.linalg.norm(info["dq"], axis=1)
        np.testing.assert_array_equal(terminated, speed > 2.0, err_msg=str(speed))
        if terminated[0]:
            break
    assert terminated[0] and not terminated[1] and "speed" in info["termination_reason"][0]


def test_make_vec_returns_the_batched_env():
    env = gym.make_vec(ENV_ID, num_envs=4)  # the vector entry point is the default mode
    assert isinstance(env, PumaImpedanceVectorEnv) and env.num_envs == 4
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert env.spec.id == ENV_ID and env.max_episode_steps == 4000
    single = gym.make(ENV_ID)
    assert env.single_observation_space == single.observation_space
    assert env.single_action_space == single.action_space
    assert env.observation_space.shape == (4, OBS_SIZE) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (4, 6) and env.action_space.dtype == np.float32
    assert env.obs_index == OBS_INDEX
    assert env.dt == single.unwrapped.dt and env.motor == single.unwrapped.motor
    assert "num_envs=4" in repr(env)


def test_spaces_dtype_and_nan_free_observations():
    env = PumaImpedanceVectorEnv(3, randomization=True, sensor_noise=True, max_episode_steps=50)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    rng = np.random.default_rng(2)
    for _ in range(120):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-60, 60, (3, 6)))
        assert obs.dtype == np.float32 and env.observation_space.contains(obs) and np.all(np.isfinite(obs))
        assert reward.dtype == np.float64 and reward.shape == (3,)
        assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_
    for name in ("q", "x", "x_t", "f_ext", "voltage"):
        assert info[name].dtype == np.float64 and info[name].shape == (3, 6)
        assert info[f"_{name}"].dtype == np.bool_


@pytest.mark.parametrize(
    "action, message",
    [
        (np.array([[0, 0, np.nan, 0, 0, 0.0], [0.0] * 6]), r"finite.*\(0, 2\)"),
        (np.array([[0.0] * 6, [0, 0, 0, 0, 0, np.inf]]), r"finite.*\(1, 5\)"),
        (np.zeros(6), "shape"),
        (np.zeros((3, 6)), "shape"),
        (np.zeros((2, 5)), "shape"),
    ],
)
def test_bad_actions_raise_and_leave_every_sub_env_untouched(action, message):
    env = PumaImpedanceVectorEnv(2, sensor_noise=True)
    ref = PumaImpedanceVectorEnv(2, sensor_noise=True)
    for e in (env, ref):
        e.reset(seed=0)
        e.step(np.full((2, 6), 10.0))
    state = env.plant.state.copy()
    steps = env.elapsed_steps
    with pytest.raises(ValueError, match=message):
        env.step(action)
    np.testing.assert_array_equal(env.plant.state, state)
    np.testing.assert_array_equal(env.elapsed_steps, steps)
    np.testing.assert_array_equal(env.step(np.ones((2, 6)))[0], ref.step(np.ones((2, 6)))[0])


@pytest.mark.parametrize("num_envs", [3, 8])
def test_a_non_finite_action_is_refused_in_a_larger_batch(num_envs):
    """Beyond two sub-envs (more than 12 voltages) the finiteness check takes its array path: the same refusal."""
    env = PumaImpedanceVectorEnv(num_envs)
    env.reset(seed=0)
    state = env.plant.state.copy()
    for bad in (np.nan, np.inf, -np.inf):
        action = np.zeros((num_envs, 6))
        action[1, 2] = bad
        with pytest.raises(ValueError, match=r"finite.*\(1, 2\)"):
            env.step(action)
        np.testing.assert_array_equal(env.plant.state, state)


def test_step_before_reset_and_bad_arguments():
    env = PumaImpedanceVectorEnv(2)
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        env.step(np.zeros((2, 6)))
    with pytest.raises(ValueError, match="num_envs"):
        PumaImpedanceVectorEnv(0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        PumaImpedanceVectorEnv(2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="num_threads"):
        PumaImpedanceVectorEnv(2, num_threads=0)
    with pytest.raises(ValueError, match="wall_stiffness"):  # the single env's validation
        PumaImpedanceVectorEnv(2, wall_stiffness=-1.0)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=[1, 2, 3])


@pytest.mark.parametrize(
    "bad, named",
    [([7, "x", 9], "seed\\[1\\]"), ([7, 2.5, 9], "seed\\[1\\]"), ([1, -2, 3], "seed\\[1\\]"), ([[1], [2], [3]], "seed\\[0\\]"),
     (True, "seed"), (1.5, "seed"), ("abc", "seed"), (-1, "seed"), ([1, 2], "3 entries")],
)  # fmt: skip
def test_bad_seeds_are_refused_before_any_sub_env_is_reseeded(bad, named):
    env = PumaImpedanceVectorEnv(3)
    env.reset(seed=0)
    before = env.get_state()
    with pytest.raises(ValueError, match=named):
        env.reset(seed=bad)
    assert env.np_random_seed == (0, 1, 2)
    after = env.get_state()
    assert [s.rng for s in after.envs] == [s.rng for s in before.envs]
    np.testing.assert_array_equal(env.step(np.zeros((3, 6)))[0], _step_zero(3))  # the episode goes on untouched


def _step_zero(n: int) -> np.ndarray:
    env = PumaImpedanceVectorEnv(n)
    env.reset(seed=0)
    return env.step(np.zeros((n, 6)))[0]


def test_same_seed_same_run_bit_for_bit_and_seeds_per_sub_env():
    def run(seed):
        env = PumaImpedanceVectorEnv(3, randomization=True, sensor_noise=True, max_episode_steps=40)
        out = [env.reset(seed=seed)[0]]
        rng = np.random.default_rng(7)
        for _ in range(100):
            out.append(env.step(rng.uniform(-30, 30, (3, 6)))[0])
        return np.array(out), env

    a, env_a = run(11)
    b, _ = run(11)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, run(12)[0])
    assert env_a.np_random_seed == (11, 12, 13)
    stiffness = [p.wall.stiffness for p in env_a.get_attr("plant_parameters")]
    assert len(set(stiffness)) == 3  # every sub-env its own plant
    # a list of seeds: sub-env i with seed s is the single env reset with s
    env = PumaImpedanceVectorEnv(2, randomization=True)
    env.reset(seed=[5, None])
    single = gym.make(ENV_ID, randomization=True)
    single.reset(seed=5)
    assert env.plant_parameters[0].as_dict() == single.unwrapped.plant_parameters.as_dict()


def test_partial_reset_and_disabled_autoreset():
    env = PumaImpedanceVectorEnv(3, max_episode_steps=5, autoreset_mode="Disabled")
    env.reset(seed=0)
    for _ in range(5):
        obs, _, _, truncated, _ = env.step(np.full((3, 6), 5.0))
    assert truncated.all()
    with pytest.raises(RuntimeError, match="DISABLED"):
        env.step(np.zeros((3, 6)))
    mask = np.array([True, False, True])
    obs2, info = env.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(obs2[1], obs[1])  # untouched
    assert obs2[0, 0] == 0.0 and obs2[2, 0] == 0.0
    np.testing.assert_array_equal(info["_q"], mask)
    np.testing.assert_array_equal(info["_plant_parameters"], mask)
    with pytest.raises(RuntimeError, match="DISABLED"):  # sub-env 1 still ended
        env.step(np.zeros((3, 6)))
    env.reset(options={"reset_mask": np.array([False, True, False])})
    env.step(np.zeros((3, 6)))
    np.testing.assert_array_equal(env.elapsed_steps, [1, 1, 1])


def test_hold_keeps_sub_envs_exactly_and_leaves_the_others_bit_for_bit():
    """Sub-env 0 is never held (bit for bit the run without hold); 1 and 2 are held at times, 2 right after
    its episodes end (keeping its pending autoreset): they continue as single envs that skipped those calls (the
    smoothness term too: a held sub-env's last applied voltage is the one before the hold)."""
    kwargs = dict(randomization=True, sensor_noise=True, wall_position=0.42, max_penetration=0.022,
                  reward_weights={"voltage_rate": 2.0})  # fmt: skip
    held_env = PumaImpedanceVectorEnv(3, max_episode_steps=120, **kwargs)
    free_env = PumaImpedanceVectorEnv(3, max_episode_steps=120, **kwargs)
    refs = {i: SyncVectorEnv([lambda: gym.make(ENV_ID, max_episode_steps=120, **kwargs)]) for i in (1, 2)}
    previous = held_env.reset(seed=3)[0]
    free_env.reset(seed=3)
    for i, ref in refs.items():
        ref.reset(seed=3 + i)
    rng = np.random.default_rng(0)
    hold_until = -1
    counts = {"held": 0, "held_ended": 0, "ended": 0}
    for k in range(330):
        actions = rng.uniform(-8, 8, (3, 6)) + np.array([25.0, 0, 0, 0, 0, 0])
        hold = np.array([False, 20 <= k < 35 or 150 <= k < 190, k <= hold_until])
        out = held_env.step(actions, hold)
        free = free_env.step(actions)
        where = f"step {k}"
        np.testing.assert_array_equal(out[0][0], free[0][0], err_msg=where)
        assert out[1][0] == free[1][0] and out[2][0] == free[2][0] and out[3][0] == free[3][0], where
        np.testing.assert_array_equal(held_env.plant.state[:, 0], free_env.plant.state[:, 0], err_msg=where)
        for i, ref in refs.items():
            if hold[i]:
                counts["held"] += 1
                counts["held_ended"] += int(held_env._autoreset[i])
                np.testing.assert_array_equal(out[0][i], previous[i], err_msg=where)
                assert out[1][i] == 0.0 and not out[2][i] and not out[3][i], where
                assert not out[4]["_voltage"][i] and not out[4]["_reward_position"][i], where
                continue
            expected = ref.step(actions[i : i + 1])
            np.testing.assert_allclose(out[0][i], expected[0][0], rtol=1e-6, atol=1e-6, err_msg=where)
            np.testing.assert_allclose(out[1][i], expected[1][0], rtol=TOL, atol=TOL, err_msg=where)
            assert out[2][i] == expected[2][0] and out[3][i] == expected[3][0], where
            y = ref.envs[0].unwrapped.plant.state
            np.testing.assert_allclose(held_env.plant.state[:, i].reshape(18), y, rtol=TOL, atol=TOL, err_msg=where)
            if i == 2 and (expected[2][0] or expected[3][0]):
                hold_until = k + 7  # hold it through its pending autoreset
                counts["ended"] += 1
        previous = out[0]
    assert counts["ended"] >= 2 and counts["held_ended"] >= 14 and counts["held"] > 60, counts


def test_hold_in_disabled_mode_and_bad_holds():
    env = PumaImpedanceVectorEnv(3, max_episode_steps=4, autoreset_mode="Disabled")
    env.reset(seed=0)
    hold = np.array([False, False, True])
    for _ in range(4):
        _, _, _, truncated, _ = env.step(np.full((3, 6), 5.0), hold=hold)
    np.testing.assert_array_equal(truncated, [True, True, False])
    np.testing.assert_array_equal(env.elapsed_steps, [4, 4, 0])
    with pytest.raises(RuntimeError, match=r"\[0, 1\] ended"):
        env.step(np.zeros((3, 6)))
    # the ended sub-envs may be held (and their actions are ignored, even NaN) while the others go on
    actions = np.zeros((3, 6))
    actions[0, 0] = np.nan
    _, _, _, truncated, _ = env.step(actions, hold=np.array([True, True, False]))
    assert not truncated.any() and list(env.elapsed_steps) == [4, 4, 1]
    for bad in (np.array([True, False]), np.array([1, 0, 0]), [True, False, False]):
        with pytest.raises(ValueError, match="hold"):
            env.step(np.zeros((3, 6)), hold=bad)
    energy = PumaImpedanceVectorEnv(2, track_energy=True)
    energy.reset(seed=0)
    with pytest.raises(ValueError, match="track_energy"):
        energy.step(np.zeros((2, 6)), hold=np.array([True, False]))


def test_info_helpers():
    env = PumaImpedanceVectorEnv(2)
    env.reset(seed=0)
    info = env.step(np.zeros((2, 6)))[4]
    rows = info_row_dicts(info, 2)
    single = gym.make(ENV_ID)
    single.reset(seed=0)
    expected = single.step(np.zeros(6))[4]
    assert set(rows[0]) == set(expected)
    assert isinstance(rows[1]["reward_position"], float)
    np.testing.assert_allclose(rows[1]["x"], expected["x"], rtol=TOL, atol=TOL)
    kept = select_info_rows(info, np.array([False, True]))
    np.testing.assert_array_equal(kept["_voltage"], [False, True])
    assert kept["termination_reason"][0] is None and np.all(kept["q"][0] == 0)


def test_get_and_set_attr():
    env = PumaImpedanceVectorEnv(2)
    env.reset(seed=0)
    assert env.get_attr("dt") == (1e-3, 1e-3)
    assert len(env.get_attr("np_random")) == 2
    env.set_attr("reward_weights", {"position": 1.0, "orientation": 0.0, "voltage": 0.0})
    info = env.step(np.zeros((2, 6)))[4]
    np.testing.assert_allclose(info["reward_position"], -info["position_error"])
    with pytest.raises(AttributeError):
        env.get_attr("no_such_attribute")
    with pytest.raises(AttributeError):
        env.set_attr("dt", 2e-3)


@pytest.mark.parametrize("form", ["vector", "sb3"])
def test_a_sub_envs_spec_is_the_single_envs_and_makes_an_equal_sub_env(form):
    """``get_attr("spec")`` as a ``SyncVectorEnv`` answers it: each sub-env's spec builds that sub-env."""
    kwargs = {"wall_stiffness": 2e4, "sensor_noise": True, "max_episode_steps": 300}
    if form == "vector":
        venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
        specs = venv.get_attr("spec")
    else:
        venv = PumaSB3VecEnv(2, **kwargs).venv
        specs = PumaSB3VecEnv(2, **kwargs).get_attr("spec", indices=[1])
    sync_spec = gym.make_vec(ENV_ID, num_envs=1, vectorization_mode="sync", **kwargs).get_attr("spec")[0]
    for spec in specs:
        assert spec.id == ENV_ID and spec.max_episode_steps == 300 == sync_spec.max_episode_steps
        assert spec.entry_point == sync_spec.entry_point
        single = gym.make(spec)
        assert single.unwrapped.config == venv.config
        obs, _ = single.reset(seed=5)
        vobs, _ = venv.reset(seed=[5, 6])
        np.testing.assert_array_equal(obs, vobs[0])
        rng = np.random.default_rng(1)
        for _ in range(30):
            a = rng.uniform(-20, 20, 6).astype(np.float32)
            obs = single.step(a)[0]
            vobs = venv.step(np.stack([a, a]))[0]
        np.testing.assert_array_equal(obs, vobs[0])


def test_get_attr_and_call_answer_for_the_sub_envs_as_a_sync_vector_env_does():
    kwargs = {"randomization": True}
    env = PumaImpedanceVectorEnv(2, **kwargs)
    sync = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", **kwargs)
    env.reset(seed=3)
    sync.reset(seed=3)
    for name in ("observation_space", "action_space", "dt", "render_mode", "np_random_seed", "metadata"):
        assert env.get_attr(name) == sync.get_attr(name), name
        assert env.call(name) == sync.call(name), name
    assert [repr(p) for p in env.get_attr("plant_parameters")] == [repr(p) for p in sync.get_attr("plant_parameters")]
    # the sub-envs' states, one per sub-env, and set_state of all from one
    states = env.call("get_state")
    sync_states = sync.call("get_state")
    for mine, theirs in zip(states, sync_states):
        np.testing.assert_array_equal(mine.plant, theirs.plant)
    env.call("set_state", sync_states[1])
    assert [repr(p) for p in env.get_attr("plant_parameters")] == [repr(sync_states[1].plant_parameters)] * 2
    # what a sub-env does not have, or the batch cannot give per sub-env: refused, never the batch's value
    for name in ("num_envs", "single_observation_space", "autoreset_mode", "unwrapped", "plant", "simulator"):
        with pytest.raises(AttributeError, match=name):
            env.get_attr(name)
    for name in ("reset", "step", "close", "advance"):
        with pytest.raises(AttributeError):
            env.call(name)
    env.close()
    sync.close()


def test_per_env_models_only_when_dynamics_are_randomized():
    assert not PumaImpedanceVectorEnv(2).plant.per_env_models
    wall_only = {"resistance": None, "inductance": None, "motor_constant": None, "link_mass": None}
    assert not PumaImpedanceVectorEnv(2, randomization=wall_only).plant.per_env_models
    assert PumaImpedanceVectorEnv(2, randomization=True).plant.per_env_models


def test_rgb_array_render_one_frame_per_sub_env():
    env = PumaImpedanceVectorEnv(2, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.full((2, 6), 20.0))
    frames = env.render()
    assert len(frames) == 2 and frames[0].dtype == np.uint8 and frames[0].ndim == 3
    env.close()


# --- Stable-Baselines3 adaptor ------------------------------------------------------------------
def test_sb3_adaptor_matches_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    kwargs = dict(randomization=True, sensor_noise=True, wall_position=0.5, max_penetration=0.021)
    ours = PumaSB3VecEnv(3, seed=5, max_episode_steps=150, **kwargs)
    dummy = DummyVecEnv([lambda: gym.make(ENV_ID, max_episode_steps=150, **kwargs) for _ in range(3)])
    dummy.seed(5)
    np.testing.assert_array_equal(ours.reset(), dummy.reset())
    assert [set(i) for i in ours.reset_infos] == [set(i) for i in dummy.reset_infos]
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(330):
        actions = rng.uniform(-10, 10, (3, 6)).astype(np.float32) + np.float32([40, 0, 0, 0, 0, 0])
        obs_a, rew_a, done_a, infos_a = ours.step(actions)
        obs_b, rew_b, done_b, infos_b = dummy.step(actions)
        np.testing.assert_allclose(obs_a, obs_b, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(rew_a, rew_b, rtol=1e-6)
        assert rew_a.dtype == rew_b.dtype and done_a.dtype == done_b.dtype
        np.testing.assert_array_equal(done_a, done_b)
        for i in range(3):
            assert set(infos_a[i]) == set(infos_b[i])
            assert infos_a[i]["TimeLimit.truncated"] == infos_b[i]["TimeLimit.truncated"]
            if done_b[i]:
                ended += 1
                final_a, final_b = infos_a[i]["terminal_observation"], infos_b[i]["terminal_observation"]
                np.testing.assert_allclose(final_a, final_b, rtol=1e-6)
                assert infos_a[i]["termination_reason"] == infos_b[i]["termination_reason"]
                assert set(ours.reset_infos[i]) == set(dummy.reset_infos[i])
    assert ended >= 3


def test_sb3_adaptor_interface_and_short_ppo_run():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor

    env = PumaSB3VecEnv(4, seed=0, max_episode_steps=64, info_keys=())
    assert env.num_envs == 4 and env.observation_space.shape == (OBS_SIZE,)
    assert env.get_attr("dt") == [1e-3] * 4 and env.get_attr("render_mode", indices=[1]) == [None]
    assert env.env_is_wrapped(gym.wrappers.TimeLimit) == [True] * 4
    assert env.env_is_wrapped(gym.wrappers.RecordEpisodeStatistics) == [False] * 4
    assert env.env_method("get_wrapper_attr", "dt", indices=0) == [1e-3]
    with pytest.raises(ValueError):
        env.set_attr("reward_weights", {"position": 1.0}, indices=[0])
    with pytest.raises(AttributeError):
        env.env_method("no_such_method")
    checked = VecMonitor(VecCheckNan(env, raise_exception=True))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = PPO("MlpPolicy", checked, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
        model.learn(256)
    assert model.num_timesteps >= 256
    obs = checked.reset()
    _, _, dones, infos = checked.step(np.zeros((4, 6), dtype=np.float32))
    assert obs.shape == (4, OBS_SIZE) and infos[0] == {"TimeLimit.truncated": False}
    env.close()


# --- sub-env snapshots: the last applied voltage, the seed, the time limit; step_info after set_state -----
def test_a_sub_envs_snapshot_carries_the_voltage_it_applied_last():
    """EnvState.voltage is the last step's applied voltage; a single env set from the snapshot takes its
    voltage-rate term from it: -w_r mean|u(k) - u(k-1)| / v_max (the module doc's formula), as the sub-env does."""
    from puma_impedance_env import set_state

    kwargs = dict(reward_weights={"voltage_rate": 5.0})
    venv = PumaImpedanceVectorEnv(2, **kwargs)
    venv.reset(seed=0)
    venv.step(np.full((2, 6), 10.0))
    last = np.array([[20.0, -15.0, 5.0, 0.0, 30.0, -40.0], [-25.0, 12.0, 0.0, 7.0, -3.0, 45.0]])
    info = venv.step(last)[4]
    snapshot = venv.get_state(1)
    np.testing.assert_array_equal(snapshot.voltage, info["voltage"][1])
    np.testing.assert_array_equal(snapshot.voltage, last[1])
    single = gym.make(ENV_ID, **kwargs)
    set_state(single, snapshot)
    u = np.full(6, -20.0)
    _, reward_single, _, _, info_single = single.step(u)
    _, reward_vec, _, _, info_vec = venv.step(np.stack([u, u]))
    expected = -5.0 * np.abs(u - last[1]).mean() / 60.0
    assert info_single["reward_voltage_rate"] == pytest.approx(expected, rel=1e-12)
    assert info_vec["reward_voltage_rate"][1] == pytest.approx(expected, rel=1e-12)
    assert reward_single == pytest.approx(reward_vec[1], rel=1e-12)


def test_a_sub_env_set_from_a_snapshot_reports_its_seed_as_a_single_env_does():
    from puma_impedance_env import set_state

    single = gym.make(ENV_ID)
    single.reset(seed=7)
    single.step(np.zeros(6))
    snapshot = single.unwrapped.get_state()
    venv = PumaImpedanceVectorEnv(2)
    venv.reset(seed=100)
    venv.set_state(snapshot, 1)
    other = gym.make(ENV_ID)
    other.reset(seed=1)
    set_state(other, snapshot)
    assert venv.np_random_seed == (100, other.unwrapped.np_random_seed) == (100, 7)
    assert venv.get_attr("np_random_seed") == (100, 7) and venv.get_state(1).rng_seed == 7
    copy = PumaImpedanceVectorEnv(2)
    copy.reset(seed=0)
    copy.set_state(venv.get_state())
    assert copy.np_random_seed == (100, 7)


def test_a_single_envs_snapshot_at_its_time_limit_is_autoreset_in_a_sub_env():
    """A snapshot of a single env at its TimeLimit's last step (truncated, not terminated) makes a NEXT_STEP sub-env
    reset at its next step, as a sub-env that ran those steps itself does."""
    from puma_impedance_env import get_state

    limit = 5
    single = gym.make(ENV_ID, max_episode_steps=limit)
    single.reset(seed=2)
    ran = PumaImpedanceVectorEnv(2, max_episode_steps=limit)
    ran.reset(seed=2)  # sub-env 0 gets seed 2
    for _ in range(limit):
        truncated_single = single.step(np.full(6, 5.0))[3]
        truncated_ran = ran.step(np.full((2, 6), 5.0))[3]
    assert truncated_single and truncated_ran.all()
    snapshot = get_state(single)
    assert snapshot.steps == limit and not snapshot.ended
    target = PumaImpedanceVectorEnv(2, max_episode_steps=limit)
    target.reset(seed=9)
    target.set_state(snapshot, 0)
    obs_ran, reward_ran, terminated_ran, truncated_ran, _ = ran.step(np.full((2, 6), 5.0))
    obs, reward, terminated, truncated, _ = target.step(np.full((2, 6), 5.0))
    np.testing.assert_array_equal(obs[0], obs_ran[0])
    assert obs[0, 0] == 0.0 and reward[0] == reward_ran[0] == 0.0 and not terminated[0] and not truncated[0]
    assert target.elapsed_steps[0] == ran.elapsed_steps[0] == 0
    disabled = PumaImpedanceVectorEnv(2, max_episode_steps=limit, autoreset_mode="Disabled")
    disabled.reset(seed=9)
    disabled.set_state(snapshot, 0)
    with pytest.raises(RuntimeError, match="DISABLED"):
        disabled.step(np.zeros((2, 6)))


def test_step_info_after_set_state_is_refused_as_after_a_reset():
    """A whole-env set_state starts from the snapshot: step_info() has no step to report (not the one before)."""
    venv = PumaImpedanceVectorEnv(2)
    venv.reset(seed=0)
    with pytest.raises(RuntimeError, match="no step since"):
        venv.step_info()
    venv.step(np.zeros((2, 6)))
    assert venv.step_info()["voltage"].shape == (2, 6)
    venv.set_state(venv.get_state())
    with pytest.raises(RuntimeError, match="no step since"):
        venv.step_info()


# --- Stable-Baselines3 adaptor: DummyVecEnv's conventions at the edges ---------------------------------
def test_sb3_adaptor_terminated_on_the_limits_step_and_new_episodes_reset_infos_as_dummy_vec_env():
    """A termination on the time limit's step is not a truncation (TimeLimit.truncated False, as DummyVecEnv says),
    and reset_infos hold each new episode's reset info (its randomized plant)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    kwargs = dict(randomization=True, wall_position=0.25)  # a penetration beyond max_penetration at the first step
    ours = PumaSB3VecEnv(2, seed=3, max_episode_steps=1, **kwargs)
    dummy = DummyVecEnv([lambda: gym.make(ENV_ID, max_episode_steps=1, **kwargs) for _ in range(2)])
    dummy.seed(3)
    ours.reset()
    dummy.reset()
    plants = []
    for _ in range(3):
        obs_a, _, done_a, infos_a = ours.step(np.zeros((2, 6), dtype=np.float32))
        obs_b, _, done_b, infos_b = dummy.step(np.zeros((2, 6), dtype=np.float32))
        assert done_a.all() and done_b.all()
        np.testing.assert_allclose(obs_a, obs_b, rtol=1e-6, atol=1e-6)
        for i in range(2):
            assert infos_b[i]["TimeLimit.truncated"] is False
            assert infos_a[i]["TimeLimit.truncated"] is False
            np.testing.assert_equal(ours.reset_infos[i]["plant_parameters"], dummy.reset_infos[i]["plant_parameters"])
            np.testing.assert_allclose(ours.reset_infos[i]["f_ext"], dummy.reset_infos[i]["f_ext"], rtol=1e-9)
        plants.append(ours.reset_infos[0]["plant_parameters"]["wall"]["position"])
    assert len(set(plants)) == 3  # a new plant every episode


def test_sb3_adaptor_seeds_only_the_next_reset_as_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    ours = PumaSB3VecEnv(2, randomization=True)
    dummy = DummyVecEnv([lambda: gym.make(ENV_ID, randomization=True) for _ in range(2)])
    ours.seed(5)
    dummy.seed(5)
    for _ in range(2):
        ours.reset()
        dummy.reset()
        for i in range(2):
            np.testing.assert_equal(ours.reset_infos[i]["plant_parameters"], dummy.reset_infos[i]["plant_parameters"])
    first = PumaSB3VecEnv(2, seed=5, randomization=True)
    first.reset()  # the second reset above drew a new plant, not the seeded one again
    assert first.reset_infos[0]["plant_parameters"]["wall"] != ours.reset_infos[0]["plant_parameters"]["wall"]


def test_sb3_adaptor_is_time_limit_wrapped_only_with_a_limit_as_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from puma_impedance_env import PumaImpedanceEnv

    for ours, dummy in (
        (PumaSB3VecEnv(2, max_episode_steps=None), DummyVecEnv([lambda: PumaImpedanceEnv()] * 2)),
        (PumaSB3VecEnv(2), DummyVecEnv([lambda: gym.make(ENV_ID)] * 2)),
    ):
        expected = dummy.env_is_wrapped(gym.wrappers.TimeLimit)
        assert ours.env_is_wrapped(gym.wrappers.TimeLimit) == expected == [expected[0]] * 2


def test_sb3_adaptor_set_state_on_several_indices_sets_each_as_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    ours = PumaSB3VecEnv(3, seed=0)
    dummy = DummyVecEnv([lambda: gym.make(ENV_ID) for _ in range(3)])
    dummy.seed(0)
    for venv in (ours, dummy):
        venv.reset()
        for _ in range(4):
            venv.step(np.full((3, 6), 5.0, dtype=np.float32))
    single = gym.make(ENV_ID)
    single.reset(seed=11)
    single.step(np.full(6, -8.0))
    snapshot = single.unwrapped.get_state()
    for venv in (ours, dummy):
        assert venv.env_method("set_state", snapshot, indices=[0, 2]) == [None, None]
        assert [s.steps for s in venv.env_method("get_state")] == [1, 4, 1]
    obs_a = ours.step(np.full((3, 6), 3.0, dtype=np.float32))[0]
    obs_b = dummy.step(np.full((3, 6), 3.0, dtype=np.float32))[0]
    np.testing.assert_allclose(obs_a, obs_b, rtol=1e-6, atol=1e-6)
