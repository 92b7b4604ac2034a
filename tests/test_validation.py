"""Arguments are checked at construction by one rule, actions are real numbers, and every signal stays finite."""

from __future__ import annotations

import warnings
from dataclasses import fields, replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from puma_impedance_env import (
    CircleTrajectory,
    DomainRandomization,
    EnvConfig,
    MotorParameters,
    PUMA560_LINKS,
    PumaImpedanceEnv,
    PumaImpedanceVectorEnv,
    RewardWeights,
    SensorNoise,
    TargetImpedance,
)
from puma_impedance_env.core import (
    OBS_INDEX,
    TERMINATION_NONE,
    TERMINATION_NONFINITE,
    TERMINATION_NONFINITE_SIGNAL,
    TERMINATION_PENETRATION,
    termination_code,
    termination_codes,
)
from puma_impedance_env.parameters import parameter_table

DOCS = Path(__file__).resolve().parent.parent / "docs" / "parameters.md"


def _refused(kwargs: dict, name: str) -> str:
    """The message of the ValueError that ``EnvConfig.from_kwargs(**kwargs)`` raises; it must name ``name``."""
    with pytest.raises(ValueError) as info:
        EnvConfig.from_kwargs(**kwargs)
    message = str(info.value)
    assert name in message, message
    return message


# --- item 3: arguments ------------------------------------------------------------------------
ISSUE_CASES = [
    ({"target_impedance": {"mass": 1e-300}}, "target_impedance"),
    ({"target_impedance": {"stiffness": 1e300}}, "target_impedance.stiffness"),
    ({"target_impedance": {"damping": 1e300}}, "target_impedance.damping"),
    ({"trajectory": {"radius": 1e300}}, "trajectory.radius"),
    ({"trajectory": {"period": 1e-300}}, "trajectory.period"),
    ({"wall_position": -1e300}, "wall_position"),
    ({"sensor_noise": {"force_std": 1e300}}, "sensor_noise.force_std"),
    ({"reward_weights": [1, 2, 3]}, "reward_weights"),
    ({"reward_weights": "abc"}, "reward_weights"),
    ({"reward_weights": 0}, "reward_weights"),
    ({"substeps": 10**12}, "substeps"),
    ({"wall_position": "0.5"}, "wall_position"),
    ({"motor": {"R": "2.0"}}, "motor.R"),
    ({"control_period": "1e-3"}, "control_period"),
    ({"motor": {"v_max": 1e300}}, "motor.v_max"),
    ({"render_mode": 1}, "render_mode"),
    ({"trajectory": {"plane": [1]}}, "trajectory.plane"),
    ({"max_penetration": 10**400}, "max_penetration"),
    ({"initial_joint_positions": ["1"] * 6}, "initial_joint_positions"),
    ({"links": 5}, "links"),
    ({"track_energy": "yes"}, "track_energy"),
    ({"randomization": {"wall_position": "12"}}, "randomization.wall_position"),
    ({"randomization": 0}, "randomization"),
    ({"sensor_noise": {"bogus": 1.0}}, "bogus"),
]


@pytest.mark.parametrize("kwargs, name", ISSUE_CASES, ids=[c[1] for c in ISSUE_CASES])
def test_the_issues_examples_are_refused_at_construction_naming_the_parameter(kwargs, name) -> None:
    for make in (lambda: gym.make("PumaImpedance-v0", **kwargs), lambda: PumaImpedanceVectorEnv(2, **kwargs)):
        with pytest.raises(ValueError) as info:
            make()
        assert name in str(info.value)


def _numeric_keywords() -> list[tuple[dict, str]]:
    """Every numeric argument and parameter field, with a value built from a numeric string."""
    cases = [({k: "1"}, k) for k in ("wall_position", "wall_stiffness", "wall_damping", "control_period", "substeps",
                                     "max_penetration", "max_joint_velocity")]  # fmt: skip
    for keyword, cls in (("motor", MotorParameters), ("trajectory", CircleTrajectory),
                         ("target_impedance", TargetImpedance), ("reward_weights", RewardWeights),
                         ("sensor_noise", SensorNoise)):  # fmt: skip
        cases += [({keyword: {f.name: "1"}}, f"{keyword}.{f.name}") for f in fields(cls) if f.name != "plane"]
    cases += [({"randomization": {f.name: ("1", "2")}}, f"randomization.{f.name}") for f in fields(DomainRandomization)]
    cases.append(({"initial_joint_positions": ("0",) * 6}, "initial_joint_positions"))
    return cases


@pytest.mark.parametrize("kwargs, name", _numeric_keywords(), ids=[c[1] for c in _numeric_keywords()])
def test_numbers_are_real_numbers_everywhere_never_strings(kwargs, name) -> None:
    message = _refused(kwargs, name)
    assert "real number" in message or "integer" in message


@pytest.mark.parametrize(
    "at_bound, beyond, name",
    [
        ({"motor": {"v_max": 1000.0}}, {"motor": {"v_max": 1000.5}}, "motor.v_max"),
        ({"motor": {"v_max": 0.01}}, {"motor": {"v_max": 5e-324}}, "motor.v_max"),
        ({"motor": {"R": 1e3}}, {"motor": {"R": 0.0}}, "motor.R"),
        ({"motor": {"r": 1.0}}, {"motor": {"r": 62.6}}, "motor.r"),
        ({"wall_position": -2.0}, {"wall_position": 2.01}, "wall_position"),
        ({"wall_stiffness": 1e8}, {"wall_stiffness": 1.01e8}, "wall_stiffness"),
        ({"wall_damping": 3e3}, {"wall_damping": -1e-9}, "wall_damping"),
        ({"wall_damping": 0.0}, {"wall_damping": 3001.0}, "wall_damping"),
        ({"trajectory": {"radius": 1.0}}, {"trajectory": {"radius": 1.01}}, "trajectory.radius"),
        ({"trajectory": {"center": (2, -2, 2)}}, {"trajectory": {"center": (2.5, 0, 0)}}, "trajectory.center"),
        ({"trajectory": {"period": 0.1}}, {"trajectory": {"period": 0.099}}, "trajectory.period"),
        ({"trajectory": {"phase": -2 * np.pi}}, {"trajectory": {"phase": 7.0}}, "trajectory.phase"),
        ({"target_impedance": {"mass": 0.0}}, {"target_impedance": {"mass": -0.1}}, "target_impedance.mass"),
        ({"target_impedance": {"damping": 1e-3}}, {"target_impedance": {"damping": 0.0}}, "target_impedance.damping"),
        ({"control_period": 1e-5}, {"control_period": 0.9e-5}, "control_period"),
        ({"control_period": 0.1, "trajectory": {"period": 10.0}}, {"control_period": 0.11}, "control_period"),
        ({"substeps": 4096}, {"substeps": 4097}, "substeps"),
        ({"max_penetration": 1.0}, {"max_penetration": 1.5}, "max_penetration"),
        ({"max_joint_velocity": 1e3}, {"max_joint_velocity": 0.0}, "max_joint_velocity"),
        ({"reward_weights": {"position": 1e6}}, {"reward_weights": {"position": -1.0}}, "reward_weights.position"),
        ({"sensor_noise": {"force_std": 1e5}}, {"sensor_noise": {"force_std": 2e5}}, "sensor_noise.force_std"),
        ({"sensor_noise": {"current_std": 0.0}}, {"sensor_noise": {"current_std": np.nan}}, "sensor_noise.current_std"),
        ({"randomization": {"link_mass": (10.0, 10.0)}}, {"randomization": {"link_mass": (1.2, 0.8)}},
         "randomization.link_mass"),  # fmt: skip
        ({"initial_joint_positions": (6.28,) * 6}, {"initial_joint_positions": (0.0,) * 5 + (7.0,)},
         "initial_joint_positions"),  # fmt: skip
    ],
)
def test_ranges_hold_at_their_bounds_and_the_messages_state_them(at_bound, beyond, name) -> None:
    EnvConfig.from_kwargs(**at_bound)
    message = _refused(beyond, name)
    assert any(mark in message for mark in ("in [", "in (", "at least", "<=", ">=")), message


@pytest.mark.parametrize("keyword", ["motor", "trajectory", "target_impedance", "reward_weights", "randomization",
                                     "sensor_noise"])  # fmt: skip
@pytest.mark.parametrize("value", [0, 1.5, "abc", [1, 2, 3], (0.1, 0.2)], ids=repr)
def test_parameter_groups_take_their_class_a_mapping_or_none(keyword, value) -> None:
    message = _refused({keyword: value}, keyword)
    assert "mapping" in message and "None" in message


def test_group_values_that_are_accepted() -> None:
    from types import MappingProxyType

    config = EnvConfig.from_kwargs(motor=MappingProxyType({"v_max": 40}), reward_weights=RewardWeights(position=5),
                                   randomization=np.bool_(True), sensor_noise=False)  # fmt: skip
    assert config.motor.v_max == 40.0 and config.reward_weights.position == 5.0
    assert config.randomization == DomainRandomization() and config.sensor_noise is None
    message = _refused({"motor": {"resistance": 1.0}}, "motor")
    assert "'resistance'" in message and "v_max" in message  # the allowed fields are listed


def test_randomization_that_can_draw_a_plant_out_of_range_is_refused() -> None:
    message = _refused({"wall_stiffness": 1e6, "randomization": {"wall_stiffness": (0.5, 1000.0)}},
                       "randomization.wall_stiffness")  # fmt: skip
    assert "wall_stiffness" in message.split(":", 1)[1]  # ... and the parameter it takes out of range
    _refused({"wall_position": 1.9, "randomization": {"wall_position": (-0.1, 0.2)}}, "randomization.wall_position")
    _refused({"motor": {"R": 500.0}, "randomization": {"resistance": (0.5, 3.0)}}, "randomization.resistance")
    EnvConfig.from_kwargs(wall_stiffness=1e5, randomization={"wall_stiffness": (0.0, 1000.0)})  # 1e8 at most: fine
    # link masses and moments: the scaled link must stay within the link limits (1,000 kg, 1,000 kg m^2)
    heavy = [replace(link, mass=500.0) for link in PUMA560_LINKS]
    message = _refused({"links": heavy, "randomization": {"link_mass": (1.0, 10.0)}}, "randomization.link_mass")
    assert "DHLink.mass" in message and "link 1" in message
    wide = [replace(link, inertia=(0.0, 200.0, 0.0)) if i == 0 else link for i, link in enumerate(PUMA560_LINKS)]
    assert "DHLink.inertia" in _refused({"links": wide, "randomization": {"link_mass": (0.5, 6.0)}}, "randomization.link_mass")
    EnvConfig.from_kwargs(links=heavy, randomization={"link_mass": (0.5, 2.0)})  # 1,000 kg at most: fine


def test_reward_weights_set_at_run_time_follow_the_same_rule() -> None:
    env = PumaImpedanceEnv()
    env.reward_weights = {"voltage_rate": 0.5}
    assert env.reward_weights.voltage_rate == 0.5 and env.reward_weights.position == 100.0
    for value, name in (({"bogus": 1.0}, "bogus"), ({"position": "1"}, "reward_weights.position"), (0, "reward_weights")):
        with pytest.raises(ValueError, match=name):
            env.reward_weights = value
    assert env.reward_weights.voltage_rate == 0.5


def test_render_mode_is_refused_by_name_through_gym_make() -> None:
    for value in (1, ["human"], "ascii"):
        with pytest.raises(ValueError, match="render_mode"):
            gym.make("PumaImpedance-v0", render_mode=value)
        with pytest.raises(ValueError, match="render_mode"):
            gym.make_vec("PumaImpedance-v0", num_envs=2, vectorization_mode="vector_entry_point", render_mode=value)
    assert gym.make("PumaImpedance-v0", render_mode="rgb_array").render_mode == "rgb_array"


def test_vector_env_arguments_are_bounded() -> None:
    for kwargs, name in (({"num_envs": 0}, "num_envs"), ({"num_envs": 10**6}, "num_envs"), ({"num_envs": "2"}, "num_envs"),
                         ({"num_envs": True}, "num_envs"), ({"num_threads": 0}, "num_threads"),
                         ({"num_threads": 10**4}, "num_threads"), ({"max_episode_steps": 0}, "max_episode_steps"),
                         ({"max_episode_steps": 2.5}, "max_episode_steps")):  # fmt: skip
        kwargs = {"num_envs": 2, **kwargs}
        with pytest.raises(ValueError, match=name):
            PumaImpedanceVectorEnv(kwargs.pop("num_envs"), **kwargs)
    venv = PumaImpedanceVectorEnv(2, max_episode_steps=10**12)  # a huge limit does not allocate a huge table
    venv.reset(seed=0)
    venv.step(np.zeros((2, 6)))
    assert len(venv.simulator.desired.table) <= 2 * 4096 + 1


NOT_REAL = [
    ([1 + 2j] * 6, "real numbers"),
    (["1"] * 6, "real numbers"),
    (np.array(["2020-01-01"] * 6, dtype="datetime64[D]"), "real numbers"),
    (None, "real numbers"),
    ([None] * 6, "real numbers"),
    ([10**400] * 6, "real numbers"),
    (np.array([object()] * 6), "real numbers"),
    ([0.0] * 5, "shape"),
    ([0.0, 0.0, np.inf, 0.0, 0.0, 0.0], "finite"),
]


@pytest.mark.parametrize("action, message", NOT_REAL, ids=[f"{i}-{m}" for i, (_, m) in enumerate(NOT_REAL)])
def test_actions_that_are_not_six_finite_real_numbers_raise_and_leave_the_state_untouched(action, message) -> None:
    env = gym.make("PumaImpedance-v0")
    env.reset(seed=0)
    env.step(np.full(6, 10.0))
    before = env.unwrapped.get_state()
    with pytest.raises(ValueError, match=message):
        env.step(action)
    after = env.unwrapped.get_state()
    np.testing.assert_array_equal(after.plant, before.plant)
    np.testing.assert_array_equal(after.signals, before.signals)
    assert after.steps == before.steps
    venv = PumaImpedanceVectorEnv(2)
    venv.reset(seed=0)
    state = venv.get_state()
    with pytest.raises(ValueError, match=message):
        venv.step([action, action])
    for i in range(2):
        np.testing.assert_array_equal(venv.get_state(i).plant, state.envs[i].plant)
    assert venv.elapsed_steps.tolist() == [0, 0]


def test_step_before_reset_is_refused_by_both_faces() -> None:
    with pytest.raises(gym.error.ResetNeeded):
        PumaImpedanceEnv().step(np.zeros(6))
    with pytest.raises(gym.error.ResetNeeded):
        PumaImpedanceVectorEnv(2).step(np.zeros((2, 6)))


def test_the_documented_parameter_table_is_the_enforced_one() -> None:
    table = parameter_table()
    assert table in DOCS.read_text(), "docs/parameters.md is out of date: python -m puma_impedance_env.parameters"
    for f in fields(MotorParameters):
        assert f"`motor.{f.name}`" in table
    assert "[0.01, 1000] V" in table and "[0, 1e+08] N/m" in table


# --- item 2: finite everywhere ----------------------------------------------------------------
def test_termination_kernels_agree_on_the_non_finite_signal_code() -> None:
    finite = np.array([True, True, False, True, True])
    signals = np.array([True, False, False, False, True])
    penetration = np.array([0.0, 0.2, 0.0, 0.0, 0.2])
    speed2 = np.ones(5)
    codes = termination_codes(finite, penetration, speed2, 0.1, 2500.0, signals)
    expected = [TERMINATION_NONE, TERMINATION_NONFINITE_SIGNAL, TERMINATION_NONFINITE, TERMINATION_NONFINITE_SIGNAL,
                TERMINATION_PENETRATION]  # fmt: skip
    assert codes.tolist() == expected
    assert [termination_code(bool(f), float(p), float(s), 0.1, 2500.0, bool(g))
            for f, p, s, g in zip(finite, penetration, speed2, signals)] == expected  # fmt: skip


def _inject_target(impedance, row, value, index: int = 0) -> None:
    """Make the target impedance's state ``value`` at ``index`` (0: x_t's first axis) after its next step (row of a
    batch): that step's signals hold it at that entry alone.

    The single kernel steps it with its normal force only (``step_normal_force``), the batched one with ``step``.
    """
    name = "step_normal_force" if row is None else "step"
    original = getattr(impedance, name)

    def step(force):
        out = original(force)
        if row is None:
            impedance.state[index] = value
        else:
            impedance.state[row, index] = value
        setattr(impedance, name, original)
        return out

    setattr(impedance, name, step)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # (the overflow of the injected value)
@pytest.mark.parametrize(
    "value, named", [(np.nan, "x_t"), (np.inf, "x_t"), (1e200, "reward_position"), (1e39, "reward_position")]
)
def test_a_non_finite_signal_or_reward_ends_the_episode_with_the_last_finite_observation(value, named) -> None:
    env = gym.make("PumaImpedance-v0", sensor_noise=True)
    env.reset(seed=3)
    obs, *_, info = env.step(np.full(6, 5.0))
    _inject_target(env.unwrapped.simulator.impedance, None, value)
    obs2, reward, terminated, truncated, info2 = env.step(np.full(6, 5.0))
    assert terminated and not truncated
    assert named in info2["termination_reason"] and "non-finite" in info2["termination_reason"]
    np.testing.assert_array_equal(obs2, obs)  # the last finite observation, bit for bit
    np.testing.assert_array_equal(info2["x_t"], info["x_t"])
    assert np.isfinite(reward) and all(np.isfinite(info2[k]).all() for k in ("x", "x_t", "dx_t", "f_ext", "q"))
    state = env.unwrapped.get_state()
    assert np.isfinite(state.plant).all() and np.isfinite(state.impedance).all()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # (the NaN's arithmetic)
@pytest.mark.parametrize("vector", [False, True])
def test_every_state_entry_gone_non_finite_ends_the_episode_with_a_finite_observation(vector) -> None:
    """Each of the 18 plant and 12 target-impedance state entries made NaN in the kernel (so every signal of the
    observation goes non-finite through an entry of its own, the last of x_t' too): the next step ends the episode
    with a finite observation and reward; in a vector env that sub-env alone.  (A snapshot with a NaN is refused, so
    the NaN is written into the kernel's state after restoring a genuine one.)"""
    env = PumaImpedanceVectorEnv(2, wall_position=0.5) if vector else PumaImpedanceEnv(wall_position=0.5)
    env.reset(seed=3)
    action = np.full((2, 6) if vector else (6,), 5.0)
    for _ in range(300):  # (in contact: the force and its target are non-zero)
        env.step(action)
    snapshot = env.get_state(1) if vector else env.get_state()
    sim = env.simulator
    for field, size in (("plant", 18), ("impedance", 12)):
        for k in range(size):
            if vector:
                env.set_state(env.get_state(0), 0)  # (sub-env 0 continues from where it stands)
                env.set_state(snapshot, 1)
                if field == "plant":
                    sim.plant.state[k // 6, 1, k % 6] = np.nan
                else:
                    sim.impedance.state[1, k] = np.nan
            else:
                env.set_state(snapshot)
                (sim.plant.state if field == "plant" else sim.impedance.state)[k] = np.nan
            obs, reward, terminated, truncated, info = env.step(action)
            where = f"{field}[{k}]"
            assert np.isfinite(obs).all() and np.isfinite(reward).all(), where
            if vector:
                assert terminated.tolist() == [False, True], where
            else:
                assert terminated and "non-finite" in info["termination_reason"], where


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("vector", [False, True])
def test_each_target_signal_alone_gone_non_finite_ends_the_episode(vector) -> None:
    """NaN in one entry of x_t or x_t' alone (put into the target impedance's state right after its step, so that
    step's signals hold it at that entry only, the observation's last entry included): the episode ends with the
    last finite observation, in a vector env that sub-env alone."""
    from puma_impedance_env import OBS_INDEX

    for index in range(12):
        name = "x_t" if index < 6 else "dx_t"
        env = PumaImpedanceVectorEnv(2) if vector else PumaImpedanceEnv()
        env.reset(seed=3)
        action = np.full((2, 6) if vector else (6,), 5.0)
        obs = env.step(action)[0]
        _inject_target(env.simulator.impedance, 1 if vector else None, np.nan, index)
        obs2, reward, terminated, _, info = env.step(action)
        where = f"{name}[{index % 6}] (observation entry {OBS_INDEX[name].start + index % 6})"
        assert np.isfinite(obs2).all() and np.isfinite(reward).all(), where
        if vector:
            assert terminated.tolist() == [False, True] and name in info["termination_reason"][1], where
            np.testing.assert_array_equal(obs2[1], obs[1], err_msg=where)
        else:
            assert terminated and name in info["termination_reason"], where
            np.testing.assert_array_equal(obs2, obs, err_msg=where)


@pytest.mark.parametrize("vector", [False, True])
def test_a_reward_beyond_the_float32_range_ends_the_episode_though_the_signals_are_finite(vector) -> None:
    """A target 1e35 m away (finite in float32) with the position weight at its largest, 1e6: every signal is within
    1e38, the reward is not (about -1e41); the episode ends naming the reward term, with a finite reward."""
    from dataclasses import replace

    kwargs = dict(reward_weights={"position": 1e6})
    env = PumaImpedanceVectorEnv(2, **kwargs) if vector else PumaImpedanceEnv(**kwargs)
    env.reset(seed=3)
    action = np.full((2, 6) if vector else (6,), 5.0)
    env.step(action)
    snapshot = env.get_state(1) if vector else env.get_state()
    far = np.array(snapshot.impedance)
    far[0] = 1e35
    if vector:
        env.set_state(replace(snapshot, impedance=far), 1)
    else:
        env.set_state(replace(snapshot, impedance=far))
    obs, reward, terminated, _, info = env.step(action)
    reason = info["termination_reason"][1] if vector else info["termination_reason"]
    assert (terminated.tolist() == [False, True]) if vector else terminated
    assert "reward_position" in reason and np.isfinite(reward).all() and np.abs(reward).max() < 1e38


def test_a_non_finite_force_measurement_ends_the_episode_naming_f_ext() -> None:
    env = gym.make("PumaImpedance-v0", sensor_noise=True)
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(6))
    noise = env.unwrapped.simulator.noise
    original = noise.add_one

    def add_one(current, force):
        original(current, force)
        force[2] = np.inf

    noise.add_one = add_one
    obs2, reward, terminated, _, info = env.step(np.zeros(6))
    assert terminated and "f_ext" in info["termination_reason"] and "x_t" not in info["termination_reason"]
    np.testing.assert_array_equal(obs2, obs)


def test_both_kernels_end_a_non_finite_sub_env_with_the_same_code_and_reason() -> None:
    env = PumaImpedanceEnv()
    venv = PumaImpedanceVectorEnv(3)
    env.reset(seed=1)
    venv.reset(seed=[0, 1, 2])
    action = np.full(6, 8.0)
    for _ in range(5):
        env.step(action)
        venv.step(np.tile(action, (3, 1)))
    _inject_target(env.simulator.impedance, None, np.nan)
    _inject_target(venv.simulator.impedance, 1, np.nan)
    obs, _, terminated, _, info = env.step(action)
    vobs, vreward, vterminated, _, vinfo = venv.step(np.tile(action, (3, 1)))
    assert vterminated.tolist() == [False, True, False] and terminated
    assert vinfo["termination_reason"][1] == info["termination_reason"]
    assert vinfo["termination_reason"][0] == ""
    np.testing.assert_allclose(vobs[1], obs, rtol=1e-6)
    assert np.isfinite(vobs).all() and np.isfinite(vreward).all()
    # the codes themselves, from the kernels
    env.reset(seed=1)
    venv.reset(seed=[0, 1, 2])
    _inject_target(env.simulator.impedance, None, np.nan)
    _inject_target(venv.simulator.impedance, 2, np.nan)
    _, _, code = env.simulator.step(action.copy())
    _, _, codes = venv.simulator.step(np.tile(action, (3, 1)))
    assert code == codes[2] == TERMINATION_NONFINITE_SIGNAL and codes[0] == codes[1] == TERMINATION_NONE


def test_a_non_finite_plant_state_in_the_batch_keeps_the_last_finite_observation() -> None:
    venv = PumaImpedanceVectorEnv(2)
    obs0, _ = venv.reset(seed=0)
    obs1, *_ = venv.step(np.zeros((2, 6)))
    plant = venv.simulator.plant
    original = plant.step

    def diverge(u):
        original(u)
        plant.state[0, 0, 3] = np.nan  # (q of sub-env 0: the state is (3, N, 6), [q, q', Ia])

    plant.step = diverge
    obs2, reward, terminated, _, info = venv.step(np.zeros((2, 6)))
    assert terminated.tolist() == [True, False]
    assert "non-finite state" in info["termination_reason"][0]
    np.testing.assert_array_equal(obs2[0], obs1[0])
    assert np.isfinite(obs2).all() and np.isfinite(reward).all()
    assert venv.simulator.reason_texts(np.array([TERMINATION_NONFINITE, 0]))[0].startswith("non-finite state")
    assert OBS_INDEX["q"].start == 1


#: motors within their documented ranges that a full-voltage step drives to overflow in a few periods
_DIVERGING = dict(
    motor={"v_max": 1000, "R": 1e-4, "L": 1e-7, "Km": 100, "Kb": 100, "Jm": 1e-10, "Bm": 0, "r": 1},
    max_joint_velocity=1000, max_penetration=1, track_energy=True,
)  # fmt: skip


def _diverge(step, action):
    for _ in range(20):
        obs, reward, terminated, _, info = step(action)
        if np.any(terminated):
            return obs, reward, info
    raise AssertionError("the plant did not diverge")


def test_a_real_divergence_reports_finite_values_and_the_next_episode_is_clean() -> None:
    """A plant that overflows: finite observation, reward, ``f_ext_mean`` and energy account; then a clean reset.

    (The integrator's work vector kept the diverged period's NaN in slots that the next
    period multiplies by zero: every later episode ended at its first step.)
    """
    env = gym.make("PumaImpedance-v0", **_DIVERGING)
    fresh = gym.make("PumaImpedance-v0", **_DIVERGING)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        obs, reward, info = _diverge(env.step, np.full(6, 1000.0))
    assert info["termination_reason"].startswith("non-finite state")
    assert np.isfinite(obs).all() and np.isfinite(reward) and np.isfinite(info["f_ext_mean"])
    assert all(np.isfinite(v) for v in info["energy"].values())
    for e in (env, fresh):
        e.reset(seed=1)
    for k in range(10):  # (this plant is stiff enough to leave its speed bound at zero volts too, later)
        a, b = env.step(np.zeros(6)), fresh.step(np.zeros(6))
        assert not a[2] and not b[2]
        np.testing.assert_array_equal(a[0], b[0])
    venv = PumaImpedanceVectorEnv(2, **_DIVERGING)
    venv.reset(seed=0)
    obs, reward, info = _diverge(venv.step, np.full((2, 6), 1000.0))
    assert np.isfinite(obs).all() and np.isfinite(reward).all() and np.isfinite(info["f_ext_mean"]).all()
    assert np.isfinite(info["energy"]["residual"]).all()


def test_an_unknown_keyword_is_a_value_error_naming_it() -> None:
    """``gym.make(..., bogus=1)`` is refused like every other bad argument (not Python's ``TypeError``)."""
    with pytest.raises(ValueError, match=r"unknown env argument\(s\) \['bogus'\]; allowed: .*render_mode"):
        gym.make("PumaImpedance-v0", bogus=1)
    with pytest.raises(ValueError, match=r"unknown env argument\(s\) \['bogus'\]"):
        PumaImpedanceVectorEnv(2, bogus=1)


# --- actions at the edges of the rule; flags and per-axis values refuse what is not their type ---------
@pytest.mark.parametrize("vector", [False, True])
def test_huge_finite_voltages_are_saturated_and_boolean_actions_are_volts(vector) -> None:
    """Finite voltages of any size are saturated at the rail (only NaN and inf are refused), also where their sum
    overflows; bool actions are real numbers (True: 1 V).  Each is stepped as the equal voltages on a fresh env."""
    shape = (2, 6) if vector else (6,)
    cases = [
        (np.full(shape, 1e308), np.full(shape, 60.0)),
        (
            np.resize([1e308, 1e308, -2.0, 0.0, -1e308, 1e300], shape),
            np.resize([60.0, 60.0, -2.0, 0.0, -60.0, 60.0], shape),
        ),
        (np.resize([True, False, True, True, False, False], shape), np.resize([1.0, 0.0, 1.0, 1.0, 0.0, 0.0], shape)),
    ]
    for action, volts in cases:
        env, reference = [PumaImpedanceVectorEnv(2) if vector else gym.make("PumaImpedance-v0") for _ in range(2)]
        env.reset(seed=0)
        reference.reset(seed=0)
        obs, reward, _, _, info = env.step(action)
        obs_ref, reward_ref, _, _, info_ref = reference.step(volts)
        np.testing.assert_array_equal(info["voltage"], volts)
        np.testing.assert_array_equal(obs, obs_ref)
        np.testing.assert_array_equal(reward, reward_ref)


def test_flags_and_per_axis_values_refuse_integers_and_booleans_by_name() -> None:
    for kwargs, name in (
        ({"track_energy": 1}, "track_energy"),
        ({"track_energy": 0}, "track_energy"),
        ({"target_impedance": {"stiffness": True}}, "target_impedance.stiffness"),
        ({"target_impedance": {"damping": np.bool_(True)}}, "target_impedance.damping"),
        ({"motor": {"R": True}}, "motor.R"),
    ):
        message = _refused(kwargs, name)
        assert "got" in message, message
    assert EnvConfig.from_kwargs(track_energy=np.bool_(True)).track_energy is True


def test_a_signal_reason_names_every_signal_beyond_the_float32_range() -> None:
    """Finite values beyond float32's range (3.4e38) in two signals: the reason names both, not only the largest."""
    from puma_impedance_env.core import OBS_SIZE, REWARD_TERMS, nonfinite_signal_reason

    signals = np.zeros(OBS_SIZE)
    signals[OBS_INDEX["x"].start] = 1e39
    signals[OBS_INDEX["dx"].start + 2] = -5e38
    reason = nonfinite_signal_reason(signals, dict.fromkeys(REWARD_TERMS, 0.0))
    named = reason.split(": ", 1)[1].split(" (")[0].split(", ")
    assert named == ["x", "dx"], reason


def _refusal(call):
    with pytest.raises(ValueError) as raised:
        call()
    return str(raised.value)


@pytest.mark.parametrize("value", [2.0, True, "2", -1])
def test_every_integer_setting_follows_one_rule(tmp_path, value):
    """Integral floats, bools, numeric strings and values below range are refused in the same words everywhere: the
    env's and the vector env's keywords, the renderer, the JSON writer, the evaluation, the robustness study, a
    training run and a compare study (each message names its parameter and its range)."""
    from agents.compare import CompareConfig
    from agents.evaluation import evaluate_episodes, policy_factory
    from agents.training import TrainConfig
    from controllers.experiments.robustness import run_robustness
    from puma_impedance_env.integration import check_period
    from puma_impedance_env.rendering import check_render_every
    from puma_impedance_env.reporting import write_json
    from puma_impedance_env.vector_env import PumaImpedanceVectorEnv

    _, fs = policy_factory("fs")
    cases = {
        "substeps": lambda: check_period(1e-3, value),
        "num_envs": lambda: PumaImpedanceVectorEnv(num_envs=value),
        "render_every (or None)": lambda: check_render_every(value, 1e-3),
        "significant (or None)": lambda: write_json(tmp_path / "x.json", {}, significant=value),
        "episodes": lambda: evaluate_episodes(fs, value, 0, "nominal"),
        "chunk_size": lambda: run_robustness(tmp_path / "r", episodes=1, chunk_size=value),
        "range_bins": lambda: run_robustness(tmp_path / "r", episodes=1, range_bins=value),
        "seed": lambda: TrainConfig(out=tmp_path / "t", algo="sac", base="fs", seed=value),
        "seeds": lambda: CompareConfig(out=tmp_path / "c", seeds=(value,)),
    }
    for name, call in cases.items():
        message = _refusal(call)
        assert message.startswith(f"{name} must be an integer "), (name, message)
        assert f"got {value!r}" in message, (name, message)
    assert not (tmp_path / "r").exists() and not (tmp_path / "t").exists() and not (tmp_path / "c").exists()


@pytest.mark.parametrize(
    "kwargs, named",
    [({"link_mass_scale": "2"}, "link_mass_scale"), ({"link_mass_scale": True}, "link_mass_scale"),
     ({"link_mass_scale": [1.0, 2.0]}, "link_mass_scale"), ({"link_mass_scale": [1, 1, 1, 1, 1, 0]}, "link_mass_scale"),
     ({"link_mass_scale": [1, 1, 1, 1, 1, float("nan")]}, "link_mass_scale"), ({"motor": {}}, "motor must be a MotorParameters"),
     ({"wall": 5000.0}, "wall must be a WallParameters")],
)  # fmt: skip
def test_plant_parameters_take_real_factors_and_parameter_classes_only(kwargs, named):
    """The plant's parameters (a snapshot's, a randomized episode's) follow the env's one rule: real numbers, no text."""
    from puma_impedance_env import PlantParameters

    with pytest.raises(ValueError, match=named):
        PlantParameters(**kwargs)
    scale = PlantParameters(link_mass_scale=2).link_mass_scale
    np.testing.assert_array_equal(scale, np.full(6, 2.0))
    assert not scale.flags.writeable
