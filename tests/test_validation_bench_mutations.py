"""Mutation-hardening tests: the argument rule, the config's canonical forms, the registry, the hyperparameter
checks and the bench's ratios/verdicts.

Every expectation is written by hand: the messages and bounds as ``docs/parameters.md`` and the docstrings state
them, the medians and ratios computed by hand from scripted (synthetic) timings -- nothing here times real code.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import pytest

from puma_impedance_env.config import EnvConfig, canonical
from puma_impedance_env.validation import integer, range_text, real_array, real_number, real_pair


def _refusal(**kwargs) -> str:  # noqa: ANN003
    with pytest.raises(ValueError) as info:
        EnvConfig.from_kwargs(**kwargs)
    return str(info.value)


# --- validation: the one rule --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"wall_position": True}, "wall_position must be a real number in [-2, 2] m; got True (bool)"),
        ({"max_joint_velocity": True}, "max_joint_velocity must be a real number in (0, 1000] rad/s; got True (bool)"),
        ({"motor": {"v_max": False}}, "motor.v_max must be a real number in [0.01, 1000] V; got False (bool)"),
        ({"reward_weights": {"voltage": True}}, "reward_weights.voltage must be a real number in [0, 1e+06]; got True (bool)"),
    ],
)
def test_a_bool_is_never_a_real_number(kwargs, message) -> None:
    assert _refusal(**kwargs) == message


def test_real_number_refuses_bools_and_takes_numpy_scalars() -> None:
    for value in (True, False, np.bool_(True)):
        with pytest.raises(ValueError, match=r"^x must be a real number finite; got .* \((bool|bool_)\)$"):
            real_number(value, "x")
    assert real_number(np.float32(0.5), "x") == 0.5 and real_number(np.int64(3), "x") == 3.0
    assert real_number(np.array(2.5), "x") == 2.5


def test_range_text_writes_every_kind_of_interval() -> None:
    assert range_text() == "finite"
    assert range_text(unit="m") == "finite m"
    assert range_text(1.0) == ">= 1"
    assert range_text(positive=True) == "> 0"
    assert range_text(2.0, positive=True, unit="s") == "> 2 s"
    assert range_text(maximum=5.0, unit="m") == "<= 5 m"
    assert range_text(0.0, maximum=1.0) == "in [0, 1]"
    assert range_text(positive=True, maximum=1.0, unit="m") == "in (0, 1] m"
    assert range_text(-2 * np.pi, maximum=2 * np.pi, unit="rad") == "in [-2 pi, 2 pi] rad"


def test_one_sided_ranges_hold_at_their_bound_and_say_so() -> None:
    assert real_number(1.0, "n", minimum=1.0) == 1.0
    with pytest.raises(ValueError) as info:
        real_number(0.5, "n", minimum=1.0)
    assert str(info.value) == "n must be a real number >= 1; got 0.5"
    with pytest.raises(ValueError) as info:
        real_number(0.0, "p", positive=True)
    assert str(info.value) == "p must be a real number > 0; got 0.0"
    assert real_number(5e-324, "p", positive=True) == 5e-324
    with pytest.raises(ValueError) as info:
        real_number(2.0, "p", minimum=2.0, positive=True)  # positive with a minimum: the minimum is exclusive
    assert str(info.value) == "p must be a real number > 2; got 2.0"


def test_a_positive_bound_is_exclusive_and_the_maximum_inclusive_at_construction() -> None:
    assert _refusal(max_penetration=0.0) == "max_penetration must be a real number in (0, 1] m; got 0.0"
    assert _refusal(max_joint_velocity=-1.0) == "max_joint_velocity must be a real number in (0, 1000] rad/s; got -1.0"
    config = EnvConfig.from_kwargs(max_penetration=5e-324, max_joint_velocity=1000.0)
    assert (config.max_penetration, config.max_joint_velocity) == (5e-324, 1000.0)


def test_integer_bounds_are_inclusive_and_bools_are_refused() -> None:
    assert EnvConfig.from_kwargs(substeps=1).substeps == 1
    assert EnvConfig.from_kwargs(substeps=np.int32(4096)).substeps == 4096
    assert _refusal(substeps=0) == "substeps must be an integer in [1, 4096]; got 0"
    assert _refusal(substeps=4097) == "substeps must be an integer in [1, 4096]; got 4097"
    assert _refusal(substeps=True) == "substeps must be an integer in [1, 4096]; got True (bool)"
    assert _refusal(substeps=2.0) == "substeps must be an integer in [1, 4096]; got 2.0 (float)"
    with pytest.raises(ValueError) as info:
        integer(0, "count", minimum=1)
    assert str(info.value) == "count must be an integer >= 1; got 0"


def test_integer_bounds_of_five_digits_and_more_have_thousands_separators() -> None:
    assert integer(10_000, "n", minimum=1, maximum=10_000) == 10_000
    with pytest.raises(ValueError) as info:
        integer(10_001, "n", minimum=1, maximum=10_000)
    assert str(info.value) == "n must be an integer in [1, 10,000]; got 10001"
    with pytest.raises(ValueError) as info:
        integer(10_000, "n", minimum=1, maximum=9999)  # four digits: none
    assert str(info.value) == "n must be an integer in [1, 9999]; got 10000"
    with pytest.raises(ValueError) as info:
        integer(5, "n", minimum=10_000)
    assert str(info.value) == "n must be an integer >= 10,000; got 5"


def test_per_motor_values_hold_at_both_bounds_and_the_message_names_the_field() -> None:
    motor = EnvConfig.from_kwargs(motor={"R": 1000.0, "Bm": 0.0, "r": 1e-4}).motor
    assert motor.R.tolist() == [1000.0] * 6 and motor.Bm.tolist() == [0.0] * 6 and motor.r.tolist() == [1e-4] * 6
    message = _refusal(motor={"R": (2.0,) * 5 + (1000.5,)})
    assert message.startswith("motor.R must be a real number or 6 real numbers (one per motor), each in [0.0001, 1000] ohm; got ")
    message = _refusal(motor={"Bm": -1e-12})
    assert message.startswith("motor.Bm must be a real number or 6 real numbers (one per motor), each in [0, 10] N m s/rad; got ")


def test_real_array_positive_is_exclusive_and_non_finite_values_are_refused() -> None:
    assert real_array([5e-324, 1.0], "a", 2, positive=True).tolist() == [5e-324, 1.0]
    with pytest.raises(ValueError) as info:
        real_array([0.0, 1.0], "a", 2, positive=True)
    assert str(info.value) == "a must be a real number or 2 real numbers (values), each > 0; got [0.0, 1.0]"
    with pytest.raises(ValueError, match=r"^a must be a real number or 2 real numbers \(values\), each finite; got"):
        real_array([np.inf, 1.0], "a", 2)
    assert real_array(3, "a", 2, maximum=3.0).tolist() == [3.0, 3.0]  # a scalar is broadcast; the maximum inclusive


def test_joint_angles_are_six_values_never_one_and_the_message_says_six() -> None:
    assert _refusal(initial_joint_positions=(0.0,) * 5) == (
        "initial_joint_positions must be 6 real numbers (joint angles), each in [-2 pi, 2 pi] rad; got shape (5,)"
    )
    assert _refusal(initial_joint_positions=0.0) == (
        "initial_joint_positions must be 6 real numbers (joint angles), each in [-2 pi, 2 pi] rad; got shape ()"
    )


def test_a_pair_may_have_equal_ends_and_its_message_names_the_field_and_range() -> None:
    config = EnvConfig.from_kwargs(randomization={"resistance": (1.0, 1.0)})
    assert config.randomization.resistance == (1.0, 1.0)
    assert _refusal(randomization={"resistance": (1.2, 0.8)}) == (
        "randomization.resistance must be a (low, high) pair of real numbers in (0, 10] with low <= high, or None; "
        "got low > high: (1.2, 0.8)"
    )
    assert _refusal(randomization={"wall_position": (0.0, 0.6)}) == (
        "randomization.wall_position must be a (low, high) pair of real numbers in [-0.5, 0.5] m with low <= high, "
        "or None; got (0.0, 0.6)"
    )
    assert real_pair((0.0, 0.0), "w", minimum=0.0) == (0.0, 0.0)


def test_numpy_bools_switch_the_optional_groups_and_flags() -> None:
    from puma_impedance_env import DomainRandomization, SensorNoise

    off = EnvConfig.from_kwargs(randomization=np.bool_(False), sensor_noise=np.bool_(False))
    assert off.randomization is None and off.sensor_noise is None
    on = EnvConfig.from_kwargs(randomization=np.bool_(True), sensor_noise=np.bool_(True))
    assert on.randomization == DomainRandomization() and on.sensor_noise == SensorNoise()
    flagged = EnvConfig.from_kwargs(track_energy=np.bool_(True))
    assert flagged.track_energy is True
    assert _refusal(track_energy=1) == "track_energy must be True or False; got 1 (int)"


# --- config: canonical forms, fingerprints, keyword arguments -------------------------------------------------
def test_canonical_forms_ignore_mapping_order_and_keep_shapes_and_types() -> None:
    assert canonical({"a": 1.0, "b": [1, 2]}) == canonical({"b": [1, 2], "a": 1.0})
    assert canonical(np.zeros((2, 3))) != canonical(np.zeros((3, 2)))
    assert canonical(np.arange(3.0)) == canonical(np.array([0, 1, 2]))

    @dataclass
    class A:
        x: float = 1.0

    @dataclass
    class B:
        x: float = 1.0

    assert canonical(A()) == canonical(A()) and canonical(A()) != canonical(B())
    assert canonical(0.1) != canonical(0.1 + 2**-56) and canonical(0.1) == canonical(0.1)


def test_the_state_fingerprint_leaves_out_only_the_reward_weights() -> None:
    base = EnvConfig.from_kwargs()
    weighted = EnvConfig.from_kwargs(reward_weights={"position": 1.0})
    assert weighted.state_fingerprint == base.state_fingerprint and weighted.fingerprint != base.fingerprint
    damped = EnvConfig.from_kwargs(wall_damping=1.0)
    assert damped.state_fingerprint != base.state_fingerprint and damped.fingerprint != base.fingerprint
    assert EnvConfig.from_kwargs().fingerprint == base.fingerprint


def test_kwargs_give_back_every_value_and_differences_are_named() -> None:
    config = EnvConfig.from_kwargs(wall_position=0.5, wall_stiffness=1234.0, wall_damping=7.0, substeps=3)
    kw = config.kwargs()
    assert (kw["wall_position"], kw["wall_stiffness"], kw["wall_damping"], kw["substeps"]) == (0.5, 1234.0, 7.0, 3)
    assert EnvConfig.from_kwargs(**kw) == config
    base = EnvConfig.from_kwargs()
    assert base.describe_difference(EnvConfig.from_kwargs()) == "none"
    assert base.describe_difference(EnvConfig.from_kwargs(wall_stiffness=6000.0)) == "wall"
    other = EnvConfig.from_kwargs(substeps=2, reward_weights={"voltage": 1.0})
    assert base.describe_difference(other) == "substeps, reward_weights"


def test_a_lap_of_exactly_one_hundred_control_periods_is_allowed() -> None:
    config = EnvConfig.from_kwargs(control_period=0.01, trajectory={"period": 1.0})
    assert config.trajectory.period == 1.0
    assert _refusal(control_period=0.01, trajectory={"period": 0.99}) == (
        "trajectory.period must be at least 100 control periods (>= 1 s at control_period = 0.01 s); got 0.99 s"
    )


# --- the controllers' registry ---------------------------------------------------------------------------------
def test_overrides_win_over_a_names_fixed_arguments_and_unknown_ones_are_refused() -> None:
    from controllers import make_controller

    config = EnvConfig.from_kwargs()
    assert make_controller("fs_no_corrective", config).corrective is False
    assert make_controller("fs_no_corrective", config, corrective=True).corrective is True
    assert make_controller("fs_transpose", config, mapping="inverse").mapping == "inverse"
    with pytest.raises(ValueError, match=r"^fs: unknown controller argument\(s\) \['bogus'\]; allowed: \["):
        make_controller("fs", config, bogus=1)


def test_labels_are_the_registered_ones_or_the_name(monkeypatch) -> None:
    from controllers import registry

    assert registry.CONTROLLERS["voltage"].label == "voltage law (9)"
    assert registry.CONTROLLERS["fs_transpose"].label == "FS with J^T mapping"
    monkeypatch.setattr(registry, "CONTROLLERS", {})
    registry.register_controller("mine", object)
    assert registry.CONTROLLERS["mine"].label == "mine" and registry.CONTROLLERS["mine"].tracks == "reference"


# --- hyperparameters -------------------------------------------------------------------------------------------
def _hp_refusal(key: str, value) -> str:  # noqa: ANN001
    from agents.hyperparams import check_hyperparameters

    with pytest.raises(ValueError) as info:
        check_hyperparameters({key: value})
    return str(info.value)


def _hp(key: str, value):  # noqa: ANN001, ANN202
    from agents.hyperparams import check_hyperparameters

    return check_hyperparameters({key: value})[key]


def test_an_open_lower_bound_refuses_it_a_closed_one_takes_it_and_both_take_the_upper() -> None:
    assert _hp_refusal("gamma", 0.0) == "hyperparameter gamma must be a number in (0, 1], got 0.0"
    assert _hp_refusal("tau", 0) == "hyperparameter tau must be a number in (0, 1], got 0"
    assert _hp_refusal("max_grad_norm", 0.0) == "hyperparameter max_grad_norm must be a number in (0, 1e+12], got 0.0"
    assert _hp("gamma", 1.0) == 1.0 and _hp("gamma", 1e-9) == 1e-9 and _hp("tau", 1) == 1.0
    assert _hp("gae_lambda", 0.0) == 0.0 and _hp("gae_lambda", 1.0) == 1.0
    assert _hp_refusal("gae_lambda", 1.5) == "hyperparameter gae_lambda must be a number in [0, 1], got 1.5"
    assert _hp("batch_size", 10**7) == 10**7 and _hp("n_epochs", 10**4) == 10**4


def test_integer_hyperparameters_refuse_bools_and_fractions_and_come_back_as_ints() -> None:
    assert _hp_refusal("batch_size", True) == "hyperparameter batch_size must be an integer in [1, 1e+07], got True"
    assert _hp_refusal("batch_size", 2.5) == "hyperparameter batch_size must be an integer in [1, 1e+07], got 2.5"
    value = _hp("batch_size", 64.0)
    assert value == 64 and type(value) is int
    assert _hp_refusal("gamma", True) == "hyperparameter gamma must be a number in (0, 1], got True"


def test_an_extra_value_is_taken_only_as_the_type_it_is_written_in() -> None:
    value = _hp("gradient_steps", -1)
    assert value == -1 and type(value) is int
    assert _hp_refusal("gradient_steps", -1.0) == (
        "hyperparameter gradient_steps must be an integer in [1, 10000] or one of [-1], got -1.0"
    )


def test_schedules_are_positive_and_lin_decreases_linearly_to_zero() -> None:
    for value in (0, 0.0, "lin_0", "lin_-1", True, "abc"):
        assert _hp_refusal("learning_rate", value) == (
            f"learning_rate must be a positive number or 'lin_<positive number>', got {value!r}"
        )
    schedule = _hp("learning_rate", "lin_3e-4")
    assert schedule(1.0) == pytest.approx(3e-4) and schedule(0.5) == pytest.approx(1.5e-4) and schedule(0.0) == 0.0
    assert _hp("clip_range", "1e-3") == 0.001 and _hp("learning_rate", 5e-324) == 5e-324


def test_the_entropy_coefficient_auto_takes_only_a_positive_initial_value() -> None:
    assert _hp("ent_coef", "auto") == "auto" and _hp("ent_coef", "auto_0.1") == "auto_0.1"
    assert _hp("ent_coef", 0) == 0.0
    with pytest.raises(ValueError, match="ent_coef"):
        _hp("ent_coef", "auto_0")
    with pytest.raises(ValueError, match="ent_coef"):
        _hp("ent_coef", "auto_-0.5")


def test_an_entry_gets_its_defaults_and_reads_its_wrapper_among_others() -> None:
    import torch

    torch.set_num_threads(1)
    from agents.hyperparams import ZooHyperparams

    hp = ZooHyperparams.from_dict("td3", {"n_timesteps": "1e4", "policy": "MlpPolicy", "noise_type": "normal"})
    assert hp.n_timesteps == 10_000 and hp.n_envs == 1 and hp.wrapper_kwargs == {} and hp.monitor_kwargs == {}
    noise = hp.algo_kwargs["action_noise"]
    assert type(noise).__name__ == "NormalActionNoise"
    assert np.allclose(noise._sigma, 0.1) and noise._sigma.shape == (6,) and np.allclose(noise._mu, 0.0)
    wrappers = [{"gymnasium.wrappers.TimeLimit": {"max_episode_steps": 10}}, {"agents.ResidualWrapper": {"scale": 2.0}}]
    hp = ZooHyperparams.from_dict("sac", {"n_timesteps": 10, "policy": "MlpPolicy", "env_wrapper": wrappers})
    assert hp.wrapper_kwargs == {"scale": 2.0}
    with pytest.raises(ValueError, match=r"^env_wrapper must include agents\.ResidualWrapper"):
        ZooHyperparams.from_dict("sac", {"n_timesteps": 10, "policy": "MlpPolicy", "env_wrapper": wrappers[:1]})


# --- bench: ratios, medians, verdicts -----------------------------------------------------------------------------
def _result(num_envs=(1, 256), quick=False, chunk=200, **us):  # noqa: ANN001, ANN003, ANN202
    """A bench result with the costs (us per env-step) and rates given; the defaults are round numbers."""
    c = {"single": 50.0, "batched": 10.0, "sync": 60.0, "floor": 8.0, "reacher": 100.0, "pin": 20.0, "episode": 0.4,
         "fs": 25.0, "fs_b": 2.0, "nc": 10.0, "nc_b": 1.0, "v": 60.0, "v_b": 6.0,
         "rob_b": 30.0, "rob_s": 5.0, "ppo_r": 400.0, "ppo_p": 1000.0, "sac_r": 600.0, "sac_p": 1000.0, **us}  # fmt: skip
    n = str(num_envs[-1])
    cost = lambda x: {"us_per_env_step": x, "env_steps_per_s": 1e6 / x, "repeats": 3}  # noqa: E731
    return {
        "settings": {"repeats": 3, "block_seconds": 0.1, "threads": 1, "quick": quick, "num_envs": list(num_envs)},
        "single_env": cost(c["single"]),
        "batched": {n: cost(c["batched"])},
        "sync": {n: cost(c["sync"])},
        "peers": {"Reacher-v5": cost(c["reacher"]), "Pusher-v5": cost(1.0)},
        "pinocchio": {"single_step_us": c["pin"], "batched_aba_us_per_env_step": c["floor"], "batched_n": int(n)},
        "controllers": {
            "fs": {"single_us_per_predict": c["fs"], "batched_us_per_env": c["fs_b"], "batched_n": int(n)},
            "fs_no_corrective": {"single_us_per_predict": c["nc"], "batched_us_per_env": c["nc_b"], "batched_n": int(n)},
            "voltage": {"single_us_per_predict": c["v"], "batched_us_per_env": c["v_b"], "batched_n": int(n)},
        },
        "fs_episode": {"seconds": c["episode"], "steps": 4000},
        "robustness": {"batched_episodes_per_s": c["rob_b"], "single_episodes_per_s": c["rob_s"], "chunk": chunk},
        "rl": {"ppo": {"residual_fs_agent_steps_per_s": c["ppo_r"], "pendulum_agent_steps_per_s": c["ppo_p"], "n_envs": 8},
               "sac": {"residual_fs_agent_steps_per_s": c["sac_r"], "pendulum_agent_steps_per_s": c["sac_p"], "n_envs": 8}},
    }  # fmt: skip


def test_a_target_exactly_at_its_bound_is_met_in_either_direction() -> None:
    from agents.bench import _targets

    at = _targets(_result(batched=14.0, floor=10.0, sync=56.0, reacher=50.0, single=50.0, pin=50.0 / 3, episode=0.5,
                          fs=50.0, fs_b=7.0, rob_b=25.0, rob_s=5.0, ppo_r=500.0, ppo_p=1000.0))  # fmt: skip
    expected = {
        "batched_over_floor": 1.4,  # 14 / 10, "<= 1.4"
        "batched_over_sync": 4.0,  # sync cost 56 / batched cost 14, ">= 4"
        "single_over_reacher": 1.0,  # 50 / 50, ">= 1"
        "single_over_pinocchio": 3.0,  # 50 / (50/3), "<= 3"
        "fs_episode_seconds": 0.5,  # "<= 0.5"
        "fs_single_over_env": 1.0,  # 50 / 50, "<= 1"
        "fs_batched_over_env": 0.5,  # 7 / 14, "<= 0.5"
        "robustness_over_single": 5.0,  # ">= 5"
        "ppo_over_pendulum": 0.5,  # ">= 0.5"
    }
    for name, value in expected.items():
        assert at[name]["value"] == pytest.approx(value, rel=1e-12), name
        assert at[name]["met"] is True, name
    beyond = _targets(_result(batched=14.1, floor=10.0, sync=39.9, reacher=49.0, single=50.0, episode=0.51,
                              rob_b=24.0, rob_s=5.0, ppo_r=499.0))  # fmt: skip
    for name in ("batched_over_floor", "batched_over_sync", "single_over_reacher", "fs_episode_seconds",
                 "robustness_over_single", "ppo_over_pendulum"):  # fmt: skip
        assert beyond[name]["met"] is False, name


def test_each_target_is_defined_at_its_own_size_and_labelled_so() -> None:
    from agents.bench import _size_label, _targets

    t = _targets(_result())
    sizes = {name: entry["defined_at"] for name, entry in t.items()}
    assert sizes == {
        "batched_over_floor": 256, "batched_over_sync": 256, "single_over_reacher": 1, "single_over_pinocchio": 1,
        "fs_episode_seconds": 1, "fs_single_over_env": 1, "fs_batched_over_env": 256,
        "fs_no_corrective_single_over_env": 1, "fs_no_corrective_batched_over_env": 256,
        "voltage_single_over_env": 1, "voltage_batched_over_env": 256,
        "robustness_over_single": 200, "ppo_over_pendulum": 8, "sac_over_pendulum": 8,
    }  # fmt: skip
    assert all(entry["n"] == entry["defined_at"] for entry in t.values())
    assert _size_label("robustness_over_single") == "episodes per chunk" and _size_label("batched_over_floor") == "N"
    small = _targets(_result(chunk=4))  # a 4-episode chunk: the robustness target does not apply
    assert small["robustness_over_single"]["met"] is None and small["robustness_over_single"]["n"] == 4
    assert small["ppo_over_pendulum"]["met"] is False  # 400 / 1000 < 0.5, still judged


def _scripted_bench(monkeypatch, num_envs=(1, 256), **kwargs):  # noqa: ANN001, ANN003, ANN202
    """``run_bench`` with every case, the episode and the workloads scripted (us per env-step for 3 repeats)."""
    import gymnasium

    from agents import bench

    made = []

    class Dummy:
        num_envs = 1
        action_space = gymnasium.spaces.Box(-1.0, 1.0, (2,))

    def make(*args, **kw):  # noqa: ANN002, ANN003, ANN202
        made.append(args)
        return Dummy()

    monkeypatch.setattr(gymnasium, "make", make)
    monkeypatch.setattr(gymnasium, "make_vec", make)
    big = num_envs[-1]
    us = {  # name: (env-steps per unit, the three samples in us per env-step); medians in the comments
        "single": (1, [1.0, 2.0, 9.0]),  # 2
        f"batched/{big}": (big, [1.0, 1.2, 5.0]),  # 1.2
        f"sync/{big}": (big, [4.8, 9.0, 2.0]),  # 4.8
        f"batched_randomized/{big}": (big, [2.0, 2.0, 2.0]),
        "Reacher-v5": (1, [4.0, 1.0, 3.0]),  # 3
        "Pusher-v5": (1, [10.0, 10.0, 10.0]),
        "pinocchio/single": (1, [1.0, 0.8, 0.5]),  # 0.8
        f"pinocchio/batched/{big}": (big, [1.0, 0.5, 0.9]),  # 0.9
        "fs/predict": (1, [1.0, 0.5, 3.0]),  # 1
        f"fs/predict/{big}": (big, [0.6, 0.3, 0.1]),  # 0.3
        "fs_no_corrective/predict": (1, [2.5, 2.5, 2.5]),
        f"fs_no_corrective/predict/{big}": (big, [0.6, 0.6, 0.6]),
        "voltage/predict": (1, [2.0, 2.0, 2.0]),
        f"voltage/predict/{big}": (big, [0.7, 0.7, 0.7]),
    }
    for n in num_envs[:-1]:
        us[f"batched/{n}"] = (n, [5.0, 3.0, 4.0])
        us[f"sync/{n}"] = (n, [6.0, 6.0, 6.0])

    def case(name: str) -> bench._Case:
        steps, samples = us.get(name, (1, [1.0, 1.0, 1.0]))
        seconds = iter([s * 1e-6 * steps for s in samples])
        return bench._Case(name, lambda k: next(seconds) * k, env_steps=steps)

    monkeypatch.setattr(bench._Case, "calibrate", lambda self, block_seconds: None)  # (units stay 1)
    monkeypatch.setattr(bench, "_stepping_case", lambda name, env, actions, vector=False: case(name))
    monkeypatch.setattr(bench, "_pinocchio_single_case", lambda: case("pinocchio/single"))
    monkeypatch.setattr(bench, "_pinocchio_batched_case", lambda n, threads: case(f"pinocchio/batched/{n}"))
    monkeypatch.setattr(bench, "_controller_predict_case",
                        lambda name, n=None: case(f"{name}/predict" if n is None else f"{name}/predict/{n}"))  # fmt: skip
    episodes = iter([9.0, 0.6, 0.2, 0.5])  # warm-up, then the repeats: median 0.5 (mean 0.43)
    monkeypatch.setattr(bench, "_fs_episode", lambda: lambda: (next(episodes), 4000))
    runs = {"robustness/batched": [(1.0, 30), (2.0, 20), (1.0, 100)],  # 30, 10, 100 episodes/s: median 30 (mean 46.7)
            "robustness/single": [(1.0, 5), (1.0, 6), (1.0, 1)],  # median 5
            "ppo/residual_fs": [(1.0, 400)] * 3, "ppo/pendulum": [(2.0, 1600), (1.0, 800), (1.0, 100)],  # 800, 800, 100
            "sac/residual_fs": [(1.0, 300)] * 3, "sac/pendulum": [(1.0, 1000)] * 3}  # fmt: skip
    workloads = lambda names: [bench._Workload(n, iter(runs[n]).__next__) for n in names]  # noqa: E731
    monkeypatch.setattr(bench, "_robustness_workloads", lambda quick: workloads(["robustness/batched", "robustness/single"]))
    monkeypatch.setattr(bench, "_rl_workloads",
                        lambda quick: workloads(["ppo/residual_fs", "ppo/pendulum", "sac/residual_fs", "sac/pendulum"]))  # fmt: skip
    monkeypatch.setattr(bench, "_machine", lambda: {"processor": "x", "cpus": 2, "python": "3", "numpy": "2",
                                                     "pinocchio": "3", "mujoco": None})  # fmt: skip
    options = {"num_envs": num_envs, "repeats": 3, "block_seconds": 0.1, "log": lambda s: None, "workload_repeats": 3}
    return bench.run_bench(**{**options, **kwargs}), made


def test_run_bench_reports_medians_per_env_step_and_their_ratios(monkeypatch) -> None:
    r, _ = _scripted_bench(monkeypatch)
    assert r["single_env"]["us_per_env_step"] == pytest.approx(2.0)  # median of 1, 2, 9 (mean 4)
    assert r["single_env"]["env_steps_per_s"] == pytest.approx(5e5) and r["single_env"]["repeats"] == 3
    assert r["batched"]["256"]["us_per_env_step"] == pytest.approx(1.2)
    assert r["batched"]["1"]["us_per_env_step"] == pytest.approx(4.0)
    assert r["sync"]["256"]["env_steps_per_s"] == pytest.approx(1e6 / 4.8)
    assert r["pinocchio"] == {"single_step_us": pytest.approx(0.8), "batched_aba_us_per_env_step": pytest.approx(0.9),
                              "batched_n": 256}  # fmt: skip
    assert r["fs_episode"] == {"seconds": 0.5, "steps": 4000}
    assert r["robustness"]["batched_episodes_per_s"] == 30.0 and r["robustness"]["single_episodes_per_s"] == 5.0
    assert r["rl"]["ppo"]["pendulum_agent_steps_per_s"] == 800.0
    t = r["targets"]
    expected = {  # value, met: by hand from the medians above
        "batched_over_floor": (1.2 / 0.9, True),  # 1.33 <= 1.4
        "batched_over_sync": (4.8 / 1.2, True),  # 4 >= 4
        "single_over_reacher": (3.0 / 2.0, True),
        "single_over_pinocchio": (2.0 / 0.8, True),  # 2.5 <= 3
        "fs_episode_seconds": (0.5, True),
        "fs_single_over_env": (0.5, True),  # 1 / 2
        "fs_batched_over_env": (0.25, True),  # 0.3 / 1.2
        "fs_no_corrective_single_over_env": (1.25, False),
        "fs_no_corrective_batched_over_env": (0.5, True),
        "voltage_single_over_env": (1.0, True),
        "voltage_batched_over_env": (0.7 / 1.2, False),
        "robustness_over_single": (6.0, True),  # 30 / 5
        "ppo_over_pendulum": (0.5, True),  # 400 / 800
        "sac_over_pendulum": (0.3, False),
    }
    for name, (value, met) in expected.items():
        assert t[name]["value"] == pytest.approx(value), name
        assert t[name]["met"] is met, name


@pytest.mark.parametrize("kwargs", [{"num_envs": (0, 4)}, {"block_seconds": 0.0}, {"repeats": 0}, {"threads": 0}])
def test_run_bench_refuses_bad_settings_before_making_anything(monkeypatch, kwargs) -> None:
    with pytest.raises(ValueError, match="must be"):
        _scripted_bench(monkeypatch, **kwargs)


def test_run_bench_makes_nothing_before_refusing(monkeypatch) -> None:
    import gymnasium

    from agents import bench

    made = []
    monkeypatch.setattr(gymnasium, "make", lambda *a, **k: made.append(a))
    monkeypatch.setattr(gymnasium, "make_vec", lambda *a, **k: made.append(a))
    for kwargs in ({"num_envs": (0,)}, {"block_seconds": 0.0}, {"block_seconds": float("nan")}):
        with pytest.raises(ValueError):
            bench.run_bench(**{"repeats": 1, "log": lambda s: None, **kwargs})
    assert made == []


def test_calibration_sizes_a_block_to_the_nearest_whole_unit() -> None:
    from agents.bench import _Case

    case = _Case("x", lambda k: 0.0035 * k)  # 3.5 ms per unit
    case.calibrate(1.0)
    assert case.units == 286  # 1 s / 3.5 ms = 285.7 units
    fast = _Case("y", lambda k: 0.0)  # (a clock that does not move: no division by zero, the probe's cap)
    fast.calibrate(1e-3)
    assert fast.units >= 1


def test_the_table_prints_each_targets_size_and_the_quick_note_only_where_it_applies() -> None:
    from agents.bench import _targets, format_table

    r = _result(num_envs=(1, 4), quick=True, chunk=4)
    r["machine"] = {"processor": "x", "cpus": 2, "python": "3", "numpy": "2", "pinocchio": "3", "mujoco": None}
    r["batched_randomized"] = {"4": r["batched"]["4"]}
    r["fs_controller"] = {"us_per_predict": 25.0}
    r["targets"] = _targets(r)
    rows = {line.split()[0]: line for line in format_table(r).splitlines() if line.split()}
    assert rows["robustness_over_single"].endswith("target at episodes per chunk = 200, measured at 4)")
    assert rows["sac_over_pendulum"].endswith("target at N = 8, measured at 8, with --quick's shortened job)")
    assert rows["batched_over_sync"].endswith("target at N = 256, measured at 4)")
    assert re.search(r" yes  +\(", rows["single_over_pinocchio"]) and " NO " in rows["voltage_single_over_env"]
