"""The env's parameters from any form the env takes, with the wrappers that would falsify its observation refused.

The classical controllers and the residual agents read the observation by its layout
(:data:`~puma_impedance_env.core.OBS_INDEX`) and command volts; they need the env's
nominal parameters (control period, trajectory, motors), nothing else.
:func:`config_of` returns them (an :class:`~puma_impedance_env.config.EnvConfig`) from

* a single env, wrapped or not (``gym.make("PumaImpedance-v0")``, ``PumaImpedanceEnv()``);
* a Gymnasium vector env: the batched ``PumaImpedanceVectorEnv`` (``gym.make_vec``),
  ``SyncVectorEnv`` or ``AsyncVectorEnv`` of single envs, under vector wrappers;
* a Stable-Baselines3 ``VecEnv``: ``DummyVecEnv``, ``SubprocVecEnv``, ``PumaSB3VecEnv``,
  under ``VecEnvWrapper`` s;
* an ``EnvConfig`` itself.

A wrapper that changes what a controller reads or commands is refused with a
``ValueError`` that names it: observation wrappers (``NormalizeObservation``,
``TransformObservation``, ...; ``FlattenObservation`` only where it changes the layout),
action wrappers other than ``ClipAction``, wrappers that skip or repeat steps
(``MaxAndSkipObservation``, ``RepeatAction``), ``VecNormalize`` with ``norm_obs``,
``VecFrameStack``, and any wrapper whose observation or action space differs from the
env's.  A custom wrapper that rewrites observations inside ``step`` while keeping the
spaces, without being an ``ObservationWrapper``, cannot be detected.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

import gymnasium as gym

from .config import EnvConfig
from .core import action_space, observation_space

__all__ = ["config_of"]

#: wrappers that change the stepping (one controller period would not be one env period)
_STEPPING = ("MaxAndSkipObservation", "RepeatAction", "AtariPreprocessing")
#: Gymnasium wrappers that change the observations without being ``ObservationWrapper``\ s
_OBSERVATION = ("FrameStackObservation",)
#: SB3 vector wrappers that change the observations
_SB3_OBSERVATION = ("VecFrameStack", "VecExtractDictObs", "VecTransposeImage")


def _refusal(cls: type, layer: Any = None) -> str | None:
    """Why a Gymnasium wrapper class (with its instance ``layer`` if at hand) is refused, or ``None``."""
    name = cls.__name__
    if name in _STEPPING:
        return f"{name} changes the stepping (a controller acts once per control period)"
    if name in _OBSERVATION:
        return f"{name} changes the observations the controller reads (it stacks several)"
    if issubclass(cls, gym.ObservationWrapper):
        if name == "FlattenObservation":
            if layer is None or layer.observation_space == layer.env.observation_space:
                return None  # the observation is already a flat Box: the identity
        return f"{name} changes the observations the controller reads by their layout"
    if issubclass(cls, gym.ActionWrapper) and name != "ClipAction":  # (ClipAction clips as the amplifier does)
        return f"{name} changes the actions (the controller commands volts)"
    return None


def _check_single(env: Any) -> EnvConfig:
    """Walk a single env's wrappers; its config."""
    layer = env
    base = env.unwrapped
    config = getattr(base, "config", None)
    if not isinstance(config, EnvConfig):
        raise ValueError(f"not a PumaImpedance-v0 env: {type(base).__name__} has no EnvConfig (.config)")
    while isinstance(layer, gym.Wrapper):
        why = _refusal(type(layer), layer)
        inner = layer.env
        if why is None and (
            layer.observation_space != inner.observation_space
            or (layer.action_space != inner.action_space and type(layer).__name__ != "ClipAction")
        ):
            why = f"{type(layer).__name__} changes the observation or action space"
        if why is not None:
            raise ValueError(f"the env is wrapped in {type(layer).__name__}, which cannot be used here: {why}")
        layer = layer.env
    return config


def _check_out_of_process(layer: Any, where: str, single_spaces: tuple[Any, Any]) -> EnvConfig:
    """The config of sub-envs in other processes: the wrapper stacks their Gymnasium specs record checked, and the
    sub-envs' spaces (``single_spaces``: observation, action), as the vector env reports them, compared with the env's."""
    specs = _check_specs(layer, where)
    config = _same(layer.get_attr("config"), where)
    observations, actions = single_spaces
    wrappers = list(dict.fromkeys(w.name for spec in specs for w in spec.additional_wrappers))
    clipped = "ClipAction" in wrappers
    expected = action_space(config.motor.v_max)
    if observations != observation_space() or not (
        actions == expected or (clipped and isinstance(actions, gym.spaces.Box) and actions.shape == expected.shape)
    ):  # (ClipAction widens the action space to all reals by design and clips to the env's)
        raise ValueError(
            f"{where}: a wrapper of the sub-envs ({', '.join(wrappers) or 'none recorded'}) changes the observation or "
            f"action space (observations {observations}, actions {actions}; the env's: {observation_space()}, {expected})"
        )
    return config


def _check_specs(layer: Any, where: str) -> list[Any]:
    """Check the wrapper stacks recorded in the Gymnasium specs of sub-envs in other processes; the specs."""
    try:
        specs = layer.get_attr("spec")
    except Exception as exc:  # (a spec holding a lambda cannot travel back from its worker)
        raise ValueError(
            f"{where}: the sub-envs' specs cannot be read from their processes ({type(exc).__name__}: {exc}); their "
            "wrappers cannot be checked: make the sub-envs with gym.make and importable wrappers, or use a "
            "DummyVecEnv / SyncVectorEnv"
        ) from None
    for spec in specs:
        if spec is None:
            raise ValueError(
                f"{where}: the sub-envs run in other processes and were not made by gym.make, so their wrappers "
                "cannot be checked; make them with gym.make (or use a DummyVecEnv / SyncVectorEnv)"
            )
        for wrapper in spec.additional_wrappers:
            module, _, attr = wrapper.entry_point.partition(":")
            try:
                cls = getattr(importlib.import_module(module), attr)
            except (ImportError, AttributeError):
                raise ValueError(f"{where}: cannot check the sub-envs' wrapper {wrapper.name} ({wrapper.entry_point})") from None
            why = _refusal(cls)
            if why is not None:
                raise ValueError(f"the sub-envs are wrapped in {wrapper.name}, which cannot be used here: {why}")
    return specs


def _same(configs: Any, where: str) -> EnvConfig:
    configs = list(configs)
    for c in configs:
        if not isinstance(c, EnvConfig):
            raise ValueError(f"{where}: the sub-envs are not PumaImpedance-v0 envs (no EnvConfig)")
    first = configs[0]
    for i, c in enumerate(configs[1:], start=1):
        if c != first:
            raise ValueError(
                f"{where}: sub-env {i} has other parameters than sub-env 0 ({first.describe_difference(c)}); "
                "build one controller per sub-env"
            )
    return first


def _is_sb3_vec_env(env: Any) -> bool:
    sb3 = sys.modules.get("stable_baselines3.common.vec_env")
    return sb3 is not None and isinstance(env, sb3.VecEnv)


def _sb3_config(venv: Any) -> EnvConfig:
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnvWrapper, VecNormalize

    layer = venv
    while isinstance(layer, VecEnvWrapper):
        name = type(layer).__name__
        why = None
        if isinstance(layer, VecNormalize) and layer.norm_obs:
            why = "it normalizes the observations (norm_obs=True)"
        elif name in _SB3_OBSERVATION:
            why = "it changes the observations"
        elif layer.observation_space != layer.venv.observation_space or layer.action_space != layer.venv.action_space:
            why = "it changes the observation or action space"
        if why is not None:
            raise ValueError(f"the VecEnv is wrapped in {name}, which cannot be used here: {why}")
        layer = layer.venv
    if isinstance(layer, DummyVecEnv):
        return _same((_check_single(env) for env in layer.envs), "DummyVecEnv")
    if isinstance(layer, SubprocVecEnv):
        return _check_out_of_process(layer, "SubprocVecEnv", (layer.observation_space, layer.action_space))
    venv_inner = getattr(layer, "venv", None)
    config = getattr(venv_inner, "config", None)
    if isinstance(config, EnvConfig) and layer.observation_space == venv_inner.single_observation_space:
        return config  # PumaSB3VecEnv
    raise ValueError(
        f"{type(layer).__name__} does not present PumaImpedance-v0's observation "
        f"(observation space {layer.observation_space})"
    )


def _gym_vector_config(venv: gym.vector.VectorEnv) -> EnvConfig:
    from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv, VectorActionWrapper, VectorObservationWrapper, VectorWrapper

    layer: Any = venv
    while isinstance(layer, VectorWrapper):
        name = type(layer).__name__
        why = None
        if isinstance(layer, VectorObservationWrapper) and not (
            name == "FlattenObservation" and layer.single_observation_space == layer.env.single_observation_space
        ):  # (FlattenObservation of the flat Box is the identity, as on a single env)
            why = "it changes the observations"
        elif isinstance(layer, VectorActionWrapper) and name != "ClipAction":
            why = "it changes the actions"
        elif layer.single_observation_space != layer.env.single_observation_space or (
            layer.single_action_space != layer.env.single_action_space and name != "ClipAction"
        ):  # (ClipAction widens the action space to all reals by design and clips to the env's)
            why = "it changes the observation or action space"
        if why is not None:
            raise ValueError(f"the vector env is wrapped in {name}, which cannot be used here: {why}")
        layer = layer.env
    if isinstance(layer, SyncVectorEnv):
        return _same((_check_single(env) for env in layer.envs), "SyncVectorEnv")
    if isinstance(layer, AsyncVectorEnv):
        return _check_out_of_process(layer, "AsyncVectorEnv", (layer.single_observation_space, layer.single_action_space))
    config = getattr(layer, "config", None)
    if isinstance(config, EnvConfig):
        return config  # PumaImpedanceVectorEnv
    raise ValueError(f"{type(layer).__name__} is not a vector env of PumaImpedance-v0 (no EnvConfig)")


def config_of(env: Any) -> EnvConfig:
    """The :class:`~.config.EnvConfig` of ``env`` in any of its forms (see the module doc).

    :raises ValueError: for an env that is not ``PumaImpedance-v0``, sub-envs with different
        parameters, or a wrapper that changes the observations or actions (named).
    """
    if isinstance(env, EnvConfig):
        return env
    if _is_sb3_vec_env(env):
        return _sb3_config(env)
    if isinstance(env, gym.vector.VectorEnv):
        return _gym_vector_config(env)
    if isinstance(env, gym.Env):
        return _check_single(env)
    raise ValueError(f"expected a PumaImpedance-v0 env (single, vector or SB3 VecEnv) or an EnvConfig, got {type(env).__name__}")
