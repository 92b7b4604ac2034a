"""Hyperparameters in the RL Zoo format (``agents/hyperparams/<algo>.yml``, keyed by env id).

The same files drive ``puma-impedance train`` and ``python -m rl_zoo3.train``.  This
module reads the subset of the RL Zoo keys the project uses: ``n_timesteps``,
``policy`` (an SB3 alias or a dotted class path), ``n_envs``, ``env_wrapper`` (the
residual wrapper and its keyword arguments), ``monitor_kwargs``, ``policy_kwargs``
(a Python ``dict(...)`` string, as in the Zoo), ``noise_type``/``noise_std`` (action
noise of off-policy algorithms), learning rates given as numbers or ``lin_<value>``;
every other key is passed to the algorithm's constructor.  Keys this loader cannot
honour (``normalize``, ``frame_stack``, ``callback``, ...) raise ``ValueError``.
"""

from __future__ import annotations

import ast
import importlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import yaml

from puma_impedance_env.registration import ENV_ID

__all__ = ["ALGORITHMS", "HYPERPARAMS_DIR", "HYPERPARAMETER_CHECKS", "ZooHyperparams", "check_hyperparameters", "load_hyperparams", "import_by_name"]

#: algorithms supported by ``puma-impedance train``.
ALGORITHMS: tuple[str, ...] = ("sac", "td3", "ppo")
#: folder of the shipped hyperparameter files.
HYPERPARAMS_DIR = Path(__file__).parent / "hyperparams"
_WRAPPER = "agents.ResidualWrapper"
_UNSUPPORTED = ("normalize", "frame_stack", "callback", "vec_env_wrapper", "env_kwargs", "replay_buffer_class")


def import_by_name(name: str) -> Any:
    """The object ``module.attr`` named by a dotted path."""
    module, _, attr = name.rpartition(".")
    if not module:
        raise ValueError(f"expected a dotted path module.Name, got {name!r}")
    try:
        return getattr(importlib.import_module(module), attr)
    except ImportError as exc:
        raise ValueError(f"{name}: cannot import {module} ({exc})") from None
    except AttributeError:
        raise ValueError(f"{name}: {module} has no {attr!r}") from None


def _literal_call(text: str, what: str) -> Any:
    """Evaluate a ``dict(...)``/literal string of the Zoo format without ``eval`` (dicts, lists, numbers, strings)."""

    def convert(node: ast.AST) -> Any:
        if (
            isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args
            and all(kw.arg is not None for kw in node.keywords)  # (no **unpacking)
        ):  # fmt: skip
            return {kw.arg: convert(kw.value) for kw in node.keywords}
        if isinstance(node, ast.Dict) and all(k is not None for k in node.keys):  # (no **unpacking)
            return {convert(k): convert(v) for k, v in zip(node.keys, node.values)}
        if isinstance(node, (ast.List, ast.Tuple)):
            items = [convert(e) for e in node.elts]
            return items if isinstance(node, ast.List) else tuple(items)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -convert(node.operand)
        if isinstance(node, ast.Constant):
            return node.value
        raise ValueError(f"{what}: only dict(...), lists, tuples and literals are supported (no unpacking), got "
                         f"{ast.unparse(node)!r}")

    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"{what}: not a Python expression: {text!r}") from exc
    return convert(tree.body)


def _schedule(value: Any, name: str) -> float | Callable[[float], float]:
    """A number, or ``"lin_<start>"`` (linear from ``start`` to 0 over the training); positive and finite.

    A number may come as text (PyYAML reads ``1e-3``, without a dot, as the string ``"1e-3"``): it stays a constant.
    """
    if callable(value):
        return value
    linear = isinstance(value, str) and value.startswith("lin_")
    text = value[4:] if linear else value
    try:
        if isinstance(text, bool):
            raise TypeError
        start = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number or 'lin_<positive number>', got {value!r}") from None
    if not (math.isfinite(start) and start > 0.0):
        raise ValueError(f"{name} must be a positive number or 'lin_<positive number>', got {value!r}")
    if linear:
        return lambda progress_remaining: progress_remaining * start
    return start


def _number(low: float, high: float, integer: bool = False, low_open: bool = False, extra: tuple = ()) -> Callable:
    """A check of a hyperparameter in ``[low, high]`` (``(low, high]`` if ``low_open``), or one of ``extra``."""

    def check(name: str, value: Any) -> Any:
        if any(value == e and type(value) is type(e) for e in extra):
            return value
        kind = "an integer" if integer else "a number"
        bracket = "(" if low_open else "["
        allowed = f"{kind} in {bracket}{low:g}, {high:g}]" + (f" or one of {list(extra)}" if extra else "")
        ok = not isinstance(value, bool) and isinstance(value, (int, float)) and (not integer or float(value).is_integer())
        if ok:
            v = float(value)
            ok = math.isfinite(v) and (low < v if low_open else low <= v) and v <= high
        if not ok:
            raise ValueError(f"hyperparameter {name} must be {allowed}, got {value!r}")
        return int(value) if integer else float(value)

    return check


#: range checks of the numeric hyperparameters of SAC, TD3 and PPO that SB3 takes without checking
#: (the others go to the algorithm's constructor, whose errors ``train`` reports)
HYPERPARAMETER_CHECKS: dict[str, Callable[[str, Any], Any]] = {
    "gamma": _number(0.0, 1.0, low_open=True),
    "gae_lambda": _number(0.0, 1.0),
    "tau": _number(0.0, 1.0, low_open=True),
    "batch_size": _number(1, 10**7, integer=True),
    "n_steps": _number(1, 10**7, integer=True),
    "n_epochs": _number(1, 10**4, integer=True),
    "buffer_size": _number(1, 10**9, integer=True),
    "learning_starts": _number(0, 10**9, integer=True),
    "gradient_steps": _number(1, 10**4, integer=True, extra=(-1,)),
    "policy_delay": _number(1, 10**4, integer=True),
    "vf_coef": _number(0.0, 1e6),
    "max_grad_norm": _number(0.0, 1e12, low_open=True),
    "target_policy_noise": _number(0.0, 1e6),
    "target_noise_clip": _number(0.0, 1e6),
}


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"hyperparameter {name} must be true or false, got {value!r}")
    return value


def _train_freq(name: str, value: Any) -> Any:
    """An integer >= 1 (steps), or ``[n, "step"]`` / ``[n, "episode"]``."""
    if isinstance(value, (list, tuple)) and len(value) == 2 and value[1] in ("step", "episode"):
        return (_number(1, 10**7, integer=True)(name, value[0]), value[1])
    try:
        return _number(1, 10**7, integer=True)(name, value)
    except ValueError:
        raise ValueError(f"hyperparameter {name} must be an integer in [1, 1e7] or [n, 'step' | 'episode'], got {value!r}") from None


def _entropy_coefficient(name: str, value: Any) -> Any:
    """A number >= 0, ``"auto"`` or ``"auto_<initial value > 0>"`` (SAC's learned coefficient)."""
    if isinstance(value, str) and (value == "auto" or value.startswith("auto_")):
        if value != "auto":
            _schedule(value[5:], name)  # (a positive number)
        return value
    try:
        return _number(0.0, 1e6)(name, value)
    except ValueError:
        raise ValueError(f"hyperparameter {name} must be a number in [0, 1e6], 'auto' or 'auto_<positive number>', got {value!r}") from None


def _optional(check: Callable[[str, Any], Any]) -> Callable[[str, Any], Any]:
    return lambda name, value: None if value is None else check(name, value)


#: the flags, counts and choices of SAC, TD3 and PPO that SB3 takes without checking, or checks only while training
HYPERPARAMETER_CHECKS.update({
    "use_sde": _flag,
    "use_sde_at_warmup": _flag,
    "optimize_memory_usage": _flag,
    "normalize_advantage": _flag,
    "sde_sample_freq": _number(-1, 10**7, integer=True),
    "stats_window_size": _number(1, 10**7, integer=True),
    "target_update_interval": _number(1, 10**7, integer=True),
    "train_freq": _train_freq,
    "ent_coef": _entropy_coefficient,
    "target_kl": _optional(_number(0.0, 1e6, low_open=True)),
    "clip_range_vf": _optional(lambda name, value: _schedule(value, name)),
})  # fmt: skip


def check_hyperparameters(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` checked and parsed: ``learning_rate``/``clip_range`` as schedules, ``policy_kwargs`` from
    the RL Zoo's ``dict(...)`` text, every key of :data:`HYPERPARAMETER_CHECKS` in its range.

    :raises ValueError: naming the hyperparameter and its allowed values.
    """
    out = dict(kwargs)
    for key in ("learning_rate", "clip_range"):
        if key in out:
            out[key] = _schedule(out[key], key)
    if isinstance(out.get("policy_kwargs"), str):
        out["policy_kwargs"] = _literal_call(out["policy_kwargs"], "policy_kwargs")
    if "policy_kwargs" in out and not isinstance(out["policy_kwargs"], dict):
        raise ValueError(f"hyperparameter policy_kwargs must be a mapping or dict(...), got {out['policy_kwargs']!r}")
    for key, check in HYPERPARAMETER_CHECKS.items():
        if key in out:
            out[key] = check(key, out[key])
    if "action_noise" in out and out["action_noise"] is not None:
        from stable_baselines3.common.noise import ActionNoise

        if not isinstance(out["action_noise"], ActionNoise):
            raise ValueError(f"hyperparameter action_noise must be an SB3 ActionNoise, got {out['action_noise']!r}: in "
                             "a file give noise_type ('normal' or 'ornstein-uhlenbeck') and noise_std, as the RL Zoo does")  # fmt: skip
    return out


@dataclass
class ZooHyperparams:
    """One algorithm's hyperparameters for one env, parsed from an RL Zoo file.

    :param algo: ``"sac"``, ``"td3"`` or ``"ppo"``.
    :param n_timesteps: default training budget (agent steps).
    :param policy: SB3 policy alias or class.
    :param n_envs: number of training envs.
    :param wrapper_kwargs: keyword arguments of :class:`~agents.residual.ResidualWrapper`.
    :param monitor_kwargs: keyword arguments of SB3's ``Monitor``.
    :param algo_kwargs: everything else, for the algorithm's constructor (``policy_kwargs`` parsed).
    """

    algo: str
    n_timesteps: int
    policy: Any
    n_envs: int = 1
    wrapper_kwargs: dict[str, Any] = field(default_factory=dict)
    monitor_kwargs: dict[str, Any] = field(default_factory=dict)
    algo_kwargs: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, algo: str, raw: dict[str, Any]) -> "ZooHyperparams":
        """Parse one env's entry.

        :param algo: the algorithm the entry is for.
        :param raw: the entry (a YAML mapping).
        """
        if algo not in ALGORITHMS:
            raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
        if not isinstance(raw, dict):
            raise ValueError(f"the hyperparameters of an env must be a mapping, got {raw!r}")
        params = dict(raw)
        bad = [k for k in _UNSUPPORTED if k in params]
        if bad:
            raise ValueError(f"hyperparameter key(s) {bad} are not supported by puma-impedance train")
        if "n_timesteps" not in params or "policy" not in params:
            raise ValueError("hyperparameters must give n_timesteps and policy")
        n_timesteps = params.pop("n_timesteps")
        if isinstance(n_timesteps, str):  # (YAML reads 1e4 without a dot as a string; the Zoo writes !!float 2e5)
            try:
                n_timesteps = float(n_timesteps)
            except ValueError:
                pass
        n_timesteps = _number(1, 1e10, integer=True)("n_timesteps", n_timesteps)
        policy = params.pop("policy")
        if isinstance(policy, str) and "." in policy:
            policy = import_by_name(policy)
        n_envs = _number(1, 4096, integer=True)("n_envs", params.pop("n_envs", 1))
        wrapper_kwargs = cls._wrapper_kwargs(params.pop("env_wrapper", None))
        monitor = params.pop("monitor_kwargs", {})
        monitor_kwargs = _literal_call(monitor, "monitor_kwargs") if isinstance(monitor, str) else dict(monitor)
        params = check_hyperparameters(params)
        noise_type = params.pop("noise_type", None)
        noise_std = params.pop("noise_std", None)
        if noise_type is not None:
            params["action_noise"] = cls._action_noise(noise_type, noise_std)
        return cls(algo, n_timesteps, policy, n_envs, wrapper_kwargs, monitor_kwargs, params)

    @staticmethod
    def _wrapper_kwargs(value: Any) -> dict[str, Any]:
        if value is None:
            return {}
        items = value if isinstance(value, list) else [value]
        for item in items:
            name, kwargs = (next(iter(item.items())) if isinstance(item, dict) else (item, {}))
            if name == _WRAPPER:
                return dict(kwargs or {})
        raise ValueError(f"env_wrapper must include {_WRAPPER}, got {value!r}")

    @staticmethod
    def _action_noise(noise_type: str, noise_std: Any) -> Any:
        import numpy as np
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

        std = _number(0.0, 1e6)("noise_std", 0.1 if noise_std is None else noise_std)
        classes = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}
        if noise_type not in classes:
            raise ValueError(f"noise_type must be one of {sorted(classes)}, got {noise_type!r}")
        return classes[noise_type](mean=np.zeros(6), sigma=std * np.ones(6))


def load_hyperparams(algo: str, path: str | Path | None = None, env_id: str = ENV_ID) -> ZooHyperparams:
    """Read an algorithm's hyperparameters.

    :param algo: ``"sac"``, ``"td3"`` or ``"ppo"``.
    :param path: an RL Zoo YAML file; default ``agents/hyperparams/<algo>.yml``.
    :param env_id: the key to read in the file.
    """
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    file = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    if file.is_dir():
        raise ValueError(f"hyperparameter file {file} is a folder, not a YAML file")
    if not file.is_file():
        raise ValueError(f"hyperparameter file not found: {file}")
    try:
        with open(file) as fh:
            data = yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        raise ValueError(f"{file} is not valid YAML: {' '.join(str(exc).split())}") from None
    if not isinstance(data, dict):
        got = "nothing" if data is None else f"a {type(data).__name__}"
        raise ValueError(f"{file} must hold a mapping of env ids to hyperparameters, got {got}")
    if env_id not in data:
        raise ValueError(f"{file} has no entry for {env_id!r} (keys: [{', '.join(sorted(map(repr, data)))}])")
    return ZooHyperparams.from_dict(algo, data[env_id])
