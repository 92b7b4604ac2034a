"""Controllers built from every form of the env act the same; wrappers that change the observations are refused."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor, VecNormalize

from agents import AgentObservation, ResidualWrapper
from controllers import make_controller
from puma_impedance_env import ENV_ID, EnvConfig, PumaImpedanceEnv, config_of
from puma_impedance_env.sb3_vec_env import PumaSB3VecEnv

KW = dict(wall_stiffness=8000.0, motor={"v_max": 50.0})


def _observations() -> np.ndarray:
    """A closed-loop observation sequence of the FS controller (with contact)."""
    env = gym.make(ENV_ID, **KW)
    controller = make_controller("fs", env)
    obs, _ = env.reset(seed=0)
    out = []
    for _ in range(400):
        obs, *_ = env.step(controller.predict(obs)[0])
        out.append(obs)
    return np.array(out)


def _forms():
    yield "bare", lambda: PumaImpedanceEnv(**KW)
    yield "gym.make", lambda: gym.make(ENV_ID, **KW)
    yield "wrapped", lambda: gym.wrappers.RecordEpisodeStatistics(gym.wrappers.ClipAction(gym.make(ENV_ID, **KW)))
    yield "flatten (same layout)", lambda: gym.wrappers.FlattenObservation(gym.make(ENV_ID, **KW))
    yield "make_vec", lambda: gym.make_vec(ENV_ID, num_envs=2, **KW)
    yield "vector ClipAction", lambda: gym.wrappers.vector.ClipAction(gym.make_vec(ENV_ID, num_envs=2, **KW))
    yield "vector flatten (same layout)", lambda: gym.wrappers.vector.FlattenObservation(gym.make_vec(ENV_ID, num_envs=2, **KW))
    yield "SyncVectorEnv", lambda: SyncVectorEnv([lambda: gym.make(ENV_ID, **KW)] * 2)
    yield "DummyVecEnv", lambda: DummyVecEnv([lambda: gym.make(ENV_ID, **KW)] * 2)
    yield "VecMonitor(PumaSB3VecEnv)", lambda: VecMonitor(PumaSB3VecEnv(2, **KW))
    yield "VecNormalize(reward only)", lambda: VecNormalize(PumaSB3VecEnv(2, **KW), norm_obs=False)
    yield "EnvConfig", lambda: EnvConfig.from_kwargs(**KW)


@pytest.mark.parametrize("name", ["fs", "voltage"])
def test_controllers_from_every_env_form_act_the_same(name: str) -> None:
    observations = _observations()
    reference = make_controller(name, PumaImpedanceEnv(**KW))
    expected = np.array([reference.predict(o)[0] for o in observations])
    assert np.abs(expected).max() > 1.0
    for label, make in _forms():
        env = make()
        controller = make_controller(name, env)
        assert controller.config == EnvConfig.from_kwargs(**KW), label
        got = np.array([controller.predict(o)[0] for o in observations])
        np.testing.assert_array_equal(got, expected, err_msg=label)
        assert controller.action_space.high[0] == 50.0
        if hasattr(env, "close"):
            env.close()


def test_subprocess_vec_env_form() -> None:
    venv = SubprocVecEnv([lambda: gym.make(ENV_ID, **KW)] * 2)
    try:
        assert config_of(venv) == EnvConfig.from_kwargs(**KW)
        bad = SubprocVecEnv([lambda: gym.wrappers.NormalizeObservation(gym.make(ENV_ID))] * 2)
        try:
            with pytest.raises(ValueError, match="NormalizeObservation"):
                make_controller("fs", bad)
        finally:
            bad.close()
    finally:
        venv.close()


def _double(env: gym.Env) -> gym.Env:
    return gym.wrappers.TransformObservation(env, lambda o: 2 * o, env.observation_space)


def test_async_sub_envs_whose_wrappers_cannot_be_read_back_are_refused_clearly() -> None:
    """A sub-env spec holding a lambda cannot leave its worker: a named refusal, not a pickling traceback."""
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="async", wrappers=[_double])
    try:
        with pytest.raises(ValueError, match="AsyncVectorEnv: the sub-envs' specs cannot be read"):
            make_controller("fs", venv)
    finally:
        venv.close()


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: gym.wrappers.NormalizeObservation(gym.make(ENV_ID)), "NormalizeObservation"),
        (lambda: gym.wrappers.TransformObservation(gym.make(ENV_ID), lambda o: 2 * o, None), "TransformObservation"),
        (lambda: gym.wrappers.FlattenObservation(gym.wrappers.FrameStackObservation(gym.make(ENV_ID), 2)), "Flatten"),
        (lambda: gym.wrappers.RescaleAction(gym.make(ENV_ID), -1.0, 1.0), "RescaleAction"),
        (lambda: gym.wrappers.MaxAndSkipObservation(gym.make(ENV_ID), 2), "MaxAndSkipObservation"),
        (lambda: ResidualWrapper(gym.make(ENV_ID)), "ResidualWrapper"),
        (lambda: VecNormalize(PumaSB3VecEnv(2)), "VecNormalize"),
        (lambda: DummyVecEnv([lambda: gym.wrappers.DtypeObservation(gym.make(ENV_ID), np.float64)]), "DtypeObservation"),
        (lambda: gym.wrappers.vector.NormalizeObservation(gym.make_vec(ENV_ID, 2)), "NormalizeObservation"),
        (lambda: gym.make(ENV_ID, **{}).unwrapped.__class__ and gym.make("CartPole-v1"), "not a PumaImpedance-v0"),
    ],
)
def test_observation_changing_wrappers_are_refused_by_name(make, name: str) -> None:
    env = make()
    for build in (lambda e: make_controller("fs", e), lambda e: make_controller("voltage", e), AgentObservation):
        with pytest.raises(ValueError, match=name):
            build(env)


def test_sub_envs_with_other_parameters_are_refused() -> None:
    venv = SyncVectorEnv([lambda: gym.make(ENV_ID), lambda: gym.make(ENV_ID, wall_stiffness=1e4)])
    with pytest.raises(ValueError, match="wall"):
        make_controller("fs", venv)


# --- refusals of wrappers that are neither observation nor action wrappers -----------------------------
class _WiderObservation(gym.Wrapper):
    """A plain wrapper that declares another observation space (bounds the env does not have)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-1e3, 1e3, env.observation_space.shape, np.float32)


def _vec_wider(venv):
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class _VecWiderObservation(VecEnvWrapper):
        def __init__(self, venv) -> None:
            space = gym.spaces.Box(-1e3, 1e3, venv.observation_space.shape, np.float32)
            super().__init__(venv, observation_space=space)

        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            return self.venv.step_wait()

    return _VecWiderObservation(venv)


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: gym.wrappers.RepeatAction(gym.make(ENV_ID), 2), "RepeatAction"),  # (same spaces: refused by name)
        (lambda: _WiderObservation(gym.make(ENV_ID)), "_WiderObservation"),
        (lambda: _vec_wider(PumaSB3VecEnv(2)), "_VecWiderObservation"),
        (lambda: _vec_wider(DummyVecEnv([lambda: gym.make(ENV_ID)] * 2)), "_VecWiderObservation"),
    ],
)
def test_wrappers_that_step_otherwise_or_declare_other_spaces_are_refused_by_name(make, name: str) -> None:
    env = make()
    assert env.observation_space.shape == (67,)
    with pytest.raises(ValueError, match=name):
        config_of(env)
    with pytest.raises(ValueError, match=name):
        make_controller("fs", env)
