"""Property: every draw of constructor keywords and actions is refused by name, or simulates finite.

Hypothesis draws keyword arguments of the env -- plausible values around the defaults and
absurd ones (NaN, inf, huge and tiny floats, huge integers, numeric and other strings,
None, bools, lists, mappings with unknown keys, complex numbers) -- and a sequence of
actions.  Each draw is either refused at construction with a ``ValueError`` naming one of
the drawn keywords, or the env runs: every observation and reward is finite, an episode
that ends early has a reason, and an action that is not six finite real numbers is refused
(``ValueError``) with the state untouched.
"""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from puma_impedance_env.motors import MOTOR_LIMITS
from puma_impedance_env import (
    PUMA560_LINKS,
    CircleTrajectory,
    DHLink,
    DomainRandomization,
    MotorParameters,
    PumaImpedanceEnv,
    PumaImpedanceVectorEnv,
    RewardWeights,
    SensorNoise,
    TargetImpedance,
)

ABSURD_NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 5e-324, 1e-300, 1e-12, -1.0, 1e300, -1e300, 1e8, 1.5e8, 2.0**63, 1e6, 1e-5]),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.just(10**400),
)
OTHER_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.sampled_from(["1", "0.5", "nan", "xy", "", "1e300"]),
    st.text(max_size=4).filter(lambda s: s not in ("human", "rgb_array")),
    st.complex_numbers(max_magnitude=10, allow_nan=False),
    st.lists(st.floats(-10, 10), max_size=7),
    st.dictionaries(st.sampled_from(["bogus", "x", "R"]), st.integers(-3, 3), max_size=2),
)
ANY_VALUE = st.one_of(ABSURD_NUMBERS, OTHER_VALUES)


def _positive(maximum: float) -> st.SearchStrategy:
    return st.floats(0.0, maximum, exclude_min=True)


def _per_axis(values: st.SearchStrategy, size: int = 6) -> st.SearchStrategy:
    return st.one_of(values, st.tuples(*[values] * size))


def _pair(values: st.SearchStrategy) -> st.SearchStrategy:
    return st.one_of(st.none(), st.tuples(values, values).map(lambda p: tuple(sorted(p))))


#: values inside the documented ranges (their extremes included): an env made of them must simulate finite
VALID_FIELDS = {
    MotorParameters: {
        name: (st.floats(low, high) if name == "v_max" else _per_axis(st.floats(low, high)))
        for name, (low, high, _) in MOTOR_LIMITS.items()
    },
    CircleTrajectory: {
        "center": st.tuples(*[st.floats(-2.0, 2.0)] * 3), "radius": st.floats(0.0, 1.0), "period": st.floats(0.1, 1e6),
        "plane": st.sampled_from(["xy", "xz", "yz"]), "orientation": st.tuples(*[st.floats(-6.28, 6.28)] * 3),
        "phase": st.floats(-6.28, 6.28),
    },
    TargetImpedance: {
        "mass": _per_axis(st.floats(0.0, 1e4)), "damping": _per_axis(st.floats(1e-3, 1e6)),
        "stiffness": _per_axis(st.floats(0.0, 1e8)),
    },
    RewardWeights: {f.name: st.floats(0.0, 1e6) for f in fields(RewardWeights)},
    DomainRandomization: {
        "resistance": _pair(_positive(10.0)), "inductance": _pair(_positive(10.0)),
        "motor_constant": _pair(_positive(10.0)), "link_mass": _pair(_positive(10.0)),
        "wall_stiffness": _pair(st.floats(0.0, 1e3)), "wall_position": _pair(st.floats(-0.5, 0.5)),
    },
    SensorNoise: {"current_std": st.floats(0.0, 100.0), "force_std": st.floats(0.0, 1e5)},
}  # fmt: skip


def _group(cls, absurd: bool, allow_bool: bool = False) -> st.SearchStrategy:
    """A parameter group: None, (True/False), a mapping of some of its fields, or (absurd) anything."""
    optional = {name: (st.one_of(values, ANY_VALUE) if absurd else values) for name, values in VALID_FIELDS[cls].items()}
    choices = [st.none(), st.fixed_dictionaries({}, optional=optional)]
    if allow_bool:
        choices.insert(0, st.booleans())
    if absurd:
        choices += [ANY_VALUE, st.fixed_dictionaries({"bogus_field": st.integers(0, 1)})]
    return st.one_of(*choices)


LINKS = st.one_of(
    st.just(PUMA560_LINKS),
    st.builds(
        lambda mass, a, inertia: PUMA560_LINKS[:5] + (DHLink(0.0, a, 0.0, mass, (0.0, 0.0, 0.03), (inertia,) * 3),),
        st.floats(0.0, 1e3),
        st.floats(-2.0, 2.0),
        st.floats(0.0, 1e3),
    ),
)


def _keywords(absurd: bool) -> st.SearchStrategy:
    """Env keywords: all inside their ranges, or (absurd) each one possibly anything."""
    valid = {
        "motor": _group(MotorParameters, absurd),
        "wall_position": st.floats(-2.0, 2.0),
        "wall_stiffness": st.floats(0.0, 1e8),
        "wall_damping": st.floats(0.0, 3e3),
        "trajectory": _group(CircleTrajectory, absurd),
        "target_impedance": _group(TargetImpedance, absurd),
        "control_period": st.floats(1e-5, 0.1),
        "substeps": st.integers(1, 8),  # (up to 4096 is allowed; kept small for the test's time)
        "initial_joint_positions": st.tuples(*[st.floats(-6.28, 6.28)] * 6),
        "links": LINKS,
        "reward_weights": _group(RewardWeights, absurd),
        "randomization": _group(DomainRandomization, absurd, allow_bool=True),
        "sensor_noise": _group(SensorNoise, absurd, allow_bool=True),
        "max_penetration": st.floats(0.0, 1.0, exclude_min=True),
        "max_joint_velocity": st.floats(0.0, 1e3, exclude_min=True),
        "track_energy": st.booleans(),
        "render_mode": st.sampled_from([None, "rgb_array"]),
    }
    if absurd:
        valid = {k: (v if k in ("motor", "trajectory", "target_impedance", "reward_weights", "randomization",
                               "sensor_noise") else st.one_of(v, ANY_VALUE)) for k, v in valid.items()}  # fmt: skip
    return st.fixed_dictionaries({}, optional=valid)


#: half the draws inside the ranges (they must simulate), half with absurd values mixed in (refused by name)
KWARGS = st.one_of(_keywords(absurd=False), _keywords(absurd=True))

VOLTAGES = st.lists(st.floats(-200.0, 200.0), min_size=6, max_size=6)
BAD_ACTIONS = st.one_of(
    st.tuples(VOLTAGES, st.integers(0, 5), st.sampled_from([math.nan, math.inf, -math.inf])).map(
        lambda t: t[0][: t[1]] + [t[2]] + t[0][t[1] + 1 :]
    ),
    st.lists(st.floats(-1, 1), min_size=0, max_size=5),
    st.sampled_from([None, "1", ["1"] * 6, [1j] * 6, np.array(["2020-01-01"] * 6, dtype="datetime64[D]"), [None] * 6]),
)
ACTIONS = st.lists(st.one_of(VOLTAGES, VOLTAGES, VOLTAGES, VOLTAGES, BAD_ACTIONS), min_size=1, max_size=25)


def _check_refusal(exc: ValueError, kwargs: dict) -> None:
    message = str(exc)
    assert any(name in message for name in kwargs), f"{message!r} names none of {sorted(kwargs)}"


def _finite_info(info: dict) -> bool:
    return all(np.isfinite(info[k]).all() for k in ("q", "dq", "current", "x", "dx", "f_ext", "x_d", "x_t", "dx_t"))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # (a diverging draw overflows before it is caught)
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(kwargs=KWARGS, actions=ACTIONS)
def test_single_env_refuses_by_name_or_simulates_finite(kwargs: dict, actions: list) -> None:
    try:
        env = PumaImpedanceEnv(**kwargs)
    except ValueError as exc:
        _check_refusal(exc, kwargs)
        return
    obs, info = env.reset(seed=0)
    assert np.isfinite(obs).all() and _finite_info(info)
    for action in actions:
        if isinstance(action, list) and len(action) == 6 and all(isinstance(v, float) and math.isfinite(v) for v in action):
            obs, reward, terminated, truncated, info = env.step(np.array(action))
            assert np.isfinite(obs).all() and np.isfinite(np.float32(reward)) and _finite_info(info)
            assert not truncated
            if terminated:
                assert info["termination_reason"]
                break
        else:
            before = env.get_state()
            with pytest.raises(ValueError, match="action"):
                env.step(action)
            after = env.get_state()
            assert after.steps == before.steps
            np.testing.assert_array_equal(after.plant, before.plant)
    env.close()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(kwargs=KWARGS, voltages=st.lists(st.lists(VOLTAGES, min_size=2, max_size=2), min_size=1, max_size=15))
def test_vector_env_refuses_by_name_or_simulates_finite(kwargs: dict, voltages: list) -> None:
    try:
        venv = PumaImpedanceVectorEnv(2, **kwargs)
    except ValueError as exc:
        _check_refusal(exc, kwargs)
        return
    obs, _ = venv.reset(seed=[0, 1])
    assert np.isfinite(obs).all()
    for action in voltages:
        obs, reward, terminated, _, info = venv.step(np.array(action))
        assert np.isfinite(obs).all() and np.isfinite(reward.astype(np.float32)).all()
        for i in np.flatnonzero(terminated):
            assert info["termination_reason"][i]
    venv.close()


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    motor=st.tuples(st.floats(0.5, 1.0), st.floats(1.0, 2.0)),
    wall=st.tuples(st.floats(0.1, 1.0), st.floats(1.0, 5.0)),
    offset=st.tuples(st.floats(-0.05, 0.0), st.floats(0.0, 0.05)),
)
def test_randomized_plant_is_the_documented_draws_applied_to_the_nominal(seed, motor, wall, offset) -> None:
    """The seeding contract: ``Km = Kb`` (one factor on both), ``R``, ``L`` (six independent factors each), the link
    masses, the wall stiffness (a factor) and the wall position (an offset added), drawn uniformly in this order."""
    from puma_impedance_env.plant import PlantParameters

    randomization = DomainRandomization(resistance=(0.6, 1.4), inductance=(0.8, 1.1), motor_constant=motor,
                                        link_mass=(0.7, 1.3), wall_stiffness=wall, wall_position=offset)  # fmt: skip
    nominal = PlantParameters()
    drawn = randomization.sample(np.random.default_rng(seed), nominal)
    twin = np.random.default_rng(seed)
    k, R, L, mass = twin.uniform(*motor, 6), twin.uniform(0.6, 1.4, 6), twin.uniform(0.8, 1.1, 6), twin.uniform(0.7, 1.3, 6)
    stiffness, position = twin.uniform(*wall), twin.uniform(*offset)
    m = nominal.motor
    for name, expected in (("Km", m.Km * k), ("Kb", m.Kb * k), ("R", m.R * R), ("L", m.L * L)):
        np.testing.assert_allclose(getattr(drawn.motor, name), expected, rtol=1e-15, err_msg=name)
    for name in ("Jm", "Bm", "r", "v_max"):
        np.testing.assert_array_equal(getattr(drawn.motor, name), getattr(m, name))
    np.testing.assert_allclose(drawn.link_mass_scale, mass, rtol=1e-15)
    assert drawn.wall.stiffness == nominal.wall.stiffness * stiffness
    assert drawn.wall.position == nominal.wall.position + position
    assert drawn.wall.damping == nominal.wall.damping


@settings(max_examples=60, deadline=None)
@given(v=st.lists(st.floats(-1e4, 1e4), min_size=6, max_size=6), v_max=st.floats(0.01, 1e3))
def test_amplifier_saturation_is_eq_4(v: list, v_max: float) -> None:
    """``u = sat(v)``: ``v`` within ``[-v_max, v_max]``, ``+-v_max`` beyond, per motor."""
    v = np.array(v)
    u = MotorParameters(v_max=v_max).saturate(v)
    inside = np.abs(v) <= v_max
    np.testing.assert_array_equal(u[inside], v[inside])
    np.testing.assert_array_equal(u[~inside], np.sign(v[~inside]) * v_max)


def test_env_applies_the_motors_saturation() -> None:
    env = PumaImpedanceEnv(motor={"v_max": 20.0})
    env.reset(seed=0)
    action = np.array([-50.0, -20.0, -5.0, 0.0, 19.9, 80.0])
    info = env.step(action)[4]
    np.testing.assert_array_equal(info["voltage"], [-20.0, -20.0, -5.0, 0.0, 19.9, 20.0])
    np.testing.assert_array_equal(info["voltage"], env.motor.saturate(action))
    np.testing.assert_array_equal(info["saturated"], [True, False, False, False, False, True])
    env.close()
