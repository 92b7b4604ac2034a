"""Training residual (or pure RL) agents with Stable-Baselines3.

A run directory holds:

* ``run.json`` (what :func:`load_run` needs to rebuild the 1 kHz policy: algorithm, base,
  scale, action repeat, env kwargs, seed, budget, cost), written first with ``"status":
  "running"``, then ``"complete"``, ``"interrupted"`` (Ctrl-C: the model trained so far is
  saved, ``timesteps`` is its agent steps) or ``"failed"``;
* ``model.zip`` (final model, or the model at the interruption);
* ``checkpoints/model_<steps>_steps.zip``; ``best/best_model.zip`` (best evaluation);
* ``eval/evaluations.npz`` (the ``EvalCallback`` log: the learning curve on held-out
  seeds, including a point at step 0, i.e. the untrained agent = the base alone);
* ``monitor/*.monitor.csv`` (training episodes with the reward terms: one file per env with
  ``vec_env="dummy"``/``"subproc"``, one ``batched.monitor.csv`` for all envs with ``"batched"``);
* ``tb/`` with ``tensorboard=True``.

:func:`train` checks every setting before it writes anything, and refuses a non-empty run
directory unless ``overwrite`` and it holds a previous run (its ``run.json``): the previous
run's outputs are set aside and removed once the new run has started (so no old checkpoint
is left beside the new ones), or put back if the new run is refused.
"""

from __future__ import annotations

import inspect
import json
import multiprocessing
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
import warnings
import zipfile
from dataclasses import asdict, dataclass, field, fields
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from controllers.experiments.options import MAX_COUNT
from puma_impedance_env.config import EnvConfig
from puma_impedance_env.validation import integer

from .envs import EVAL_CALLBACK_SEED, MAX_EVAL_CALLBACK_EPISODES, MAX_TRAINING_SEED, SeedCycle, condition_kwargs, make_residual_env
from .hyperparams import ALGORITHMS, check_hyperparameters, load_hyperparams
from .residual import BASE_NAMES, MAX_ACTION_REPEAT, REWARD_TERMS

__all__ = [
    "RUN_OUTPUTS",
    "TrainConfig",
    "TrainResult",
    "RunInfo",
    "train",
    "load_run",
    "algorithm_class",
    "make_training_env",
    "DEFAULT_INFO_KEYWORDS",
    "VEC_ENVS",
    "MAX_ACTION_REPEAT",
]

#: what a run directory holds (replaced by ``overwrite`` once a new run has started)
RUN_OUTPUTS: tuple[str, ...] = ("run.json", "model.zip", "checkpoints", "best", "eval", "monitor", "tb")

#: bounds of a run's counts (beyond them a value is a typo; agent steps up to MAX_COUNT, 1e10: years here)
MAX_ENVS = 4096
MAX_THREADS = 1024

#: ways to run several training envs (``TrainConfig.vec_env``).
VEC_ENVS: tuple[str, ...] = ("batched", "dummy", "subproc")

#: ``Monitor`` columns when the hyperparameters give no ``monitor_kwargs``.
DEFAULT_INFO_KEYWORDS: tuple[str, ...] = (*(f"episode_{k}" for k in REWARD_TERMS), "episode_mean_position_error")


def algorithm_class(algo: str) -> Any:
    """The SB3 class of ``"sac"``, ``"td3"`` or ``"ppo"``."""
    from stable_baselines3 import PPO, SAC, TD3

    classes = {"sac": SAC, "td3": TD3, "ppo": PPO}
    if algo not in classes:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    return classes[algo]


@dataclass
class TrainConfig:
    """One training run.

    :param out: run directory (created).
    :param algo: ``"sac"``, ``"td3"`` or ``"ppo"``.
    :param base: ``"fs"``, ``"voltage"`` or ``"none"`` (pure RL).
    :param timesteps: budget in agent steps; ``None``: the hyperparameters' ``n_timesteps``.
    :param seed: seed of the model and of the training envs (``seed + i`` for env ``i``).
    :param n_envs: training envs; ``None``: the hyperparameters' ``n_envs``.
    :param vec_env: ``"batched"`` (:class:`~agents.residual_vec.ResidualVecEnv`: all envs in one batched
        env and one batched base, in process), ``"dummy"`` (SB3's ``DummyVecEnv`` of wrappers, in process)
        or ``"subproc"`` (one process per env); ``None``: ``"batched"`` with more than one env, else ``"dummy"``.
        They train on the same envs (same seeds, same transitions).
    :param randomize: train (and run the ``EvalCallback``) under domain randomization and sensor noise.
    :param scale: residual authority (V); ``None``: the hyperparameters' for a base, ``v_max`` for pure RL.
    :param action_repeat: env steps per agent step, 1 (the agent at 1 kHz) to :data:`MAX_ACTION_REPEAT`;
        ``None``: the hyperparameters' (default 10, 100 Hz).
    :param voltage_rate: weight of the opt-in smoothness term of the reward (``reward_weights={"voltage_rate": w}``:
        ``-w * mean_j |u_j(k) - u_j(k-1)| / v_max`` per env step), in training and in the ``EvalCallback``; 0 (the
        default) leaves the env's reward unchanged.
    :param hyperparams: RL Zoo YAML file; ``None``: ``agents/hyperparams/<algo>.yml``.
    :param overrides: hyperparameters replacing the file's (algorithm constructor keywords).
    :param eval_freq: agent steps between evaluations (``EvalCallback``).
    :param eval_episodes: episodes per evaluation under randomization (1 on the deterministic nominal env).
    :param checkpoint_freq: agent steps between checkpoints (0: none).
    :param tensorboard: log to ``out/tb``.
    :param progress_bar: show SB3's progress bar.
    :param torch_threads: ``torch.set_num_threads`` (1 is fastest for these small networks; another
        count changes the trained weights by rounding, so ``run.json`` records it).
    :param verbose: SB3 verbosity.
    :param overwrite: train into the non-empty ``out`` of a previous run (with its ``run.json``), replacing its
        :data:`RUN_OUTPUTS` once the new run has started; otherwise a non-empty ``out`` is refused.
    """

    out: Path
    algo: str = "sac"
    base: str = "fs"
    timesteps: int | None = None
    seed: int = 0
    n_envs: int | None = None
    vec_env: str | None = None
    randomize: bool = False
    scale: float | None = None
    action_repeat: int | None = None
    voltage_rate: float = 0.0
    hyperparams: Path | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    eval_freq: int = 2000
    eval_episodes: int = 5
    checkpoint_freq: int = 10000
    tensorboard: bool = False
    progress_bar: bool = True
    torch_threads: int = 1
    verbose: int = 0
    overwrite: bool = False

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        if self.algo not in ALGORITHMS:
            raise ValueError(f"algo must be one of {ALGORITHMS}, got {self.algo!r}")
        if self.base not in BASE_NAMES:
            raise ValueError(f"base must be one of {BASE_NAMES}, got {self.base!r}")
        if self.vec_env is not None and self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS} or None, got {self.vec_env!r}")
        for name, maximum in (("timesteps", MAX_COUNT), ("n_envs", MAX_ENVS), ("action_repeat", MAX_ACTION_REPEAT)):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, integer(value, name, minimum=1, maximum=maximum))
        rate = self.voltage_rate
        if isinstance(rate, bool) or not isinstance(rate, (int, float, np.floating, np.integer)) or not 0 <= rate < np.inf:
            raise ValueError(f"voltage_rate must be a finite number >= 0 (reward weight), got {rate!r}")
        self.voltage_rate = float(rate)
        for name, maximum in (("eval_freq", MAX_COUNT), ("eval_episodes", MAX_EVAL_CALLBACK_EPISODES), ("torch_threads", MAX_THREADS)):
            setattr(self, name, integer(getattr(self, name), name, minimum=1, maximum=maximum))
        for name, maximum in (("checkpoint_freq", MAX_COUNT), ("seed", MAX_TRAINING_SEED), ("verbose", 2)):
            setattr(self, name, integer(getattr(self, name), name, minimum=0, maximum=maximum))
        if self.scale is not None:
            from .residual import ResidualAction

            ResidualAction(EnvConfig.from_kwargs(**condition_kwargs("nominal")).motor.v_max, self.scale)
        if not isinstance(self.overrides, dict) or not all(isinstance(k, str) for k in self.overrides):
            raise ValueError(f"overrides must be a dict of hyperparameter names to values, got {self.overrides!r}")



@dataclass
class RunInfo:
    """What a run directory's ``run.json`` records (enough to rebuild the policy).

    :param algo: SB3 algorithm.
    :param base: base controller name.
    :param scale: residual authority (V), ``None`` for the wrapper's default.
    :param action_repeat: env steps per agent step.
    :param env_kwargs: the training env's ``gym.make`` keywords.
    :param seed: training seed.
    :param timesteps: agent steps trained (those of ``model.zip``; 0 while running).
    :param wall_clock: training time (s).
    :param n_envs: training envs.
    :param status: ``"running"``, ``"complete"``, ``"interrupted"`` (Ctrl-C) or ``"failed"``.
    :param budget: agent steps asked for.
    :param torch_threads: torch's threads in training (another count changes the trained weights by
        rounding: the same seed gives the same model only with the same count).
    """

    algo: str
    base: str
    scale: float | None
    action_repeat: int
    env_kwargs: dict[str, Any]
    seed: int
    timesteps: int
    wall_clock: float = 0.0
    n_envs: int = 1
    status: str = "complete"
    budget: int | None = None
    torch_threads: int = 1

    def wrapper_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of the residual wrapper / policy."""
        return {"base": self.base, "scale": self.scale, "action_repeat": self.action_repeat}

    def save(self, path: Path) -> None:
        """Write the record (through a temporary file: a reader never sees half a record)."""
        path = Path(path)
        partial_path = path.with_name(path.name + ".tmp")
        partial_path.write_text(json.dumps(asdict(self), indent=2) + "\n")
        partial_path.replace(path)

    @classmethod
    def read(cls, path: Path) -> "RunInfo":
        """The record of a ``run.json``; a file that is not one raises ``ValueError`` naming it."""
        try:
            data = json.loads(Path(path).read_text())
            known = {f.name for f in fields(cls)}
            return cls(**{k: v for k, v in data.items() if k in known})
        except (ValueError, TypeError, AttributeError) as exc:
            raise ValueError(f"{path} is not a run record of puma-impedance train ({exc})") from None


@dataclass
class TrainResult:
    """Outcome of :func:`train`.

    :param run_dir: the run directory.
    :param model_path: the final model.
    :param info: the run's record.
    :param eval_timesteps: agent steps of each ``EvalCallback`` evaluation.
    :param eval_returns: mean return (per episode) of each evaluation.
    :param model: the trained SB3 model (in memory).
    :param eval_train_seconds: the training's wall clock at each evaluation, the evaluations' own time
        excluded (s; a timing, recorded in memory only).
    """

    run_dir: Path
    model_path: Path
    info: RunInfo
    eval_timesteps: np.ndarray
    eval_returns: np.ndarray
    model: Any = None
    eval_train_seconds: np.ndarray | None = None


def make_training_env(
    vec_env: str,
    n_envs: int,
    seed: int,
    wrapper_kwargs: dict[str, Any],
    env_kwargs: dict[str, Any],
    monitor_dir: Path,
    monitor_kwargs: dict[str, Any],
) -> Any:
    """The training ``VecEnv``: ``n_envs`` residual envs seeded ``seed + i``, with episode logging in ``monitor_dir``.

    ``"batched"``: :class:`~agents.residual_vec.ResidualVecEnv` under a ``VecMonitor``
    (one ``batched.monitor.csv``, the same columns as the per-env files); ``"dummy"`` /
    ``"subproc"``: SB3's ``make_vec_env`` of :class:`~agents.residual.ResidualWrapper` s,
    each under a ``Monitor`` (``<i>.monitor.csv``).  The batched env's per-env infos hold only
    the monitor's ``info_keywords`` (and SB3's ``terminal_observation`` and ``TimeLimit.truncated``):
    nothing in training reads the others.

    :param vec_env: one of :data:`VEC_ENVS`.
    :param monitor_kwargs: keyword arguments of SB3's ``Monitor`` (``"batched"``: only ``info_keywords``).
    """
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if vec_env == "batched":
        from .residual_vec import ResidualVecEnv

        unsupported = sorted(set(monitor_kwargs) - {"info_keywords", "allow_early_resets"})
        if unsupported:
            raise ValueError(f"vec_env='batched' logs through VecMonitor, which has no {unsupported}: use 'dummy'")
        monitor_dir.mkdir(parents=True, exist_ok=True)
        keywords = tuple(monitor_kwargs.get("info_keywords", ()))
        # the learner reads no info key but the monitor's (and SB3's own, always kept): build no other
        batched = ResidualVecEnv(n_envs, seed=seed, info_keys=keywords, **wrapper_kwargs, **env_kwargs)
        return VecMonitor(batched, str(monitor_dir / "batched"), keywords)
    if vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {vec_env!r}")
    subproc = vec_env == "subproc" and n_envs > 1
    return make_vec_env(
        partial(_worker_env if subproc else make_residual_env, wrapper_kwargs, env_kwargs),
        n_envs=n_envs,
        seed=seed,
        vec_env_cls=SubprocVecEnv if subproc else DummyVecEnv,
        monitor_dir=str(monitor_dir),
        monitor_kwargs=monitor_kwargs,
    )


def _worker_env(wrapper_kwargs: dict[str, Any], env_kwargs: dict[str, Any]) -> Any:
    """:func:`make_residual_env`; in a worker process (``vec_env="subproc"``) Ctrl-C is left to the main process.

    (A Ctrl-C at the terminal reaches every process of the group: the workers ignore it, and the
    main process stops the training cleanly, see :func:`train`.)
    """
    if multiprocessing.parent_process() is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return make_residual_env(wrapper_kwargs, env_kwargs)


def _eval_env(wrapper_kwargs: dict[str, Any], env_kwargs: dict[str, Any], seeds: list[int]) -> Any:
    from stable_baselines3.common.monitor import Monitor

    return Monitor(SeedCycle(make_residual_env(wrapper_kwargs, env_kwargs), seeds))


def _initial_eval_callback() -> type:
    from stable_baselines3.common.callbacks import EvalCallback

    class InitialEvalCallback(EvalCallback):
        """``EvalCallback`` that also evaluates before the first step (the untrained agent).

        It also records, at each evaluation, the training's wall clock so far without the
        evaluations' own time (``train_seconds``, s).
        """

        def _on_training_start(self) -> None:
            super()._on_training_start()
            self.train_seconds: list[float] = []
            self._start = time.perf_counter()
            self._evaluating = 0.0
            self._on_step()

        def _on_step(self) -> bool:
            before = len(self.evaluations_timesteps)
            t0 = time.perf_counter()
            result = super()._on_step()
            if len(self.evaluations_timesteps) > before:
                self.train_seconds.append(t0 - self._start - self._evaluating)
                self._evaluating += time.perf_counter() - t0
            return result

    return InitialEvalCallback


class _Interrupt:
    """Turns the first Ctrl-C (SIGINT) during a run into a request to stop after the current step.

    Installed from the start of :func:`train` (in the main thread only); a second Ctrl-C raises
    ``KeyboardInterrupt`` at once.  :meth:`callback` is the SB3 callback that ends ``learn``
    cleanly when a stop was requested.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None
        self._installed = False

    def __enter__(self) -> "_Interrupt":
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("interrupted: stopping after the current step and saving the model (Ctrl-C again to stop now)",
              file=sys.stderr)  # fmt: skip

    def callback(self) -> Any:
        from stable_baselines3.common.callbacks import BaseCallback

        interrupt = self

        class StopOnInterrupt(BaseCallback):
            """Ends ``learn`` after the step during which Ctrl-C was pressed."""

            def _on_step(self) -> bool:
                return not interrupt.requested

        return StopOnInterrupt()


@dataclass
class _Plan:
    """Everything :func:`train` derives from its config before it writes anything."""

    hp: Any
    wrapper_kwargs: dict[str, Any]
    env_kwargs: dict[str, Any]
    n_envs: int
    timesteps: int
    vec_env: str
    monitor_kwargs: dict[str, Any]
    algo_kwargs: dict[str, Any]


def check_overrides(algo: str, overrides: dict[str, Any]) -> None:
    """Refuse ``--set`` keys that are not hyperparameters of ``algo`` (or that ``train`` fixes), and bad values.

    :raises ValueError: naming the keys and the known ones, or the value and its range.
    """
    accepted = {
        name for name in inspect.signature(algorithm_class(algo).__init__).parameters
        if not name.startswith("_") and name not in ("self", "policy", "env")
    }  # fmt: skip
    fixed = {"seed", "verbose", "tensorboard_log", "device"}
    unknown = sorted(k for k in overrides if k not in accepted or k in fixed)
    if unknown:
        raise ValueError(
            f"--set {', '.join(unknown)}: not a hyperparameter of {algo.upper()} that --set can change "
            f"(known: {', '.join(sorted(accepted - fixed))})"
        )
    check_hyperparameters(overrides)


def _plan(config: TrainConfig) -> _Plan:
    """Check every setting of ``config`` (hyperparameter file and overrides included) without writing anything."""
    hp = load_hyperparams(config.algo, config.hyperparams)
    wrapper_kwargs = dict(hp.wrapper_kwargs)
    wrapper_kwargs["base"] = config.base
    if config.base == "none":
        wrapper_kwargs.pop("scale", None)  # pure RL: the whole voltage range unless --scale
    if config.scale is not None:
        wrapper_kwargs["scale"] = float(config.scale)
    if config.action_repeat is not None:
        wrapper_kwargs["action_repeat"] = int(config.action_repeat)
    wrapper_kwargs.setdefault("action_repeat", 10)
    # (the hyperparameter file's value too, checked before --out is made)
    wrapper_kwargs["action_repeat"] = integer(wrapper_kwargs["action_repeat"], "action_repeat", minimum=1, maximum=MAX_ACTION_REPEAT)
    env_kwargs = condition_kwargs("randomized" if config.randomize else "nominal")
    if config.voltage_rate > 0.0:
        env_kwargs["reward_weights"] = {"voltage_rate": config.voltage_rate}
    n_envs = int(config.n_envs or hp.n_envs)
    timesteps = int(config.timesteps or hp.n_timesteps)
    vec_env = config.vec_env or ("batched" if n_envs > 1 else "dummy")
    monitor_kwargs = hp.monitor_kwargs or {"info_keywords": DEFAULT_INFO_KEYWORDS}
    if vec_env == "batched":
        unsupported = sorted(set(monitor_kwargs) - {"info_keywords", "allow_early_resets"})
        if unsupported:
            raise ValueError(f"vec_env='batched' logs through VecMonitor, which has no {unsupported}: use 'dummy'")
    check_overrides(config.algo, config.overrides)
    algo_kwargs = check_hyperparameters({**hp.algo_kwargs, **config.overrides})
    frequency = algo_kwargs.get("train_freq")
    if isinstance(frequency, tuple) and frequency[1] == "episode" and n_envs > 1:
        raise ValueError(f"hyperparameter train_freq {list(frequency)} counts episodes, which SB3 supports with one "
                         f"training env only, got n_envs {n_envs}: use [n, 'step']")  # fmt: skip
    if config.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError as exc:
            raise ValueError("--tensorboard needs the tensorboard package: pip install 'puma-impedance[rl]'") from exc
    return _Plan(hp, wrapper_kwargs, env_kwargs, n_envs, timesteps, vec_env, monitor_kwargs, algo_kwargs)


def _prepare_run_dir(out: Path, overwrite: bool) -> tuple[bool, Path | None]:
    """Make ``out`` ready for a new run; returns whether it was created here, and where the previous run's
    outputs were set aside (``overwrite``: inside ``out``, restored by :func:`_discard` if the new run cannot
    start, removed by :func:`_settle` once it has).

    :raises ValueError: if ``out`` is a file, or a non-empty folder and not ``overwrite``, or (with
        ``overwrite``) a non-empty folder without a previous run's ``run.json``.
    """
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a run directory")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise ValueError(f"--out {out} is not empty (a previous run?): choose another folder, or --overwrite")
        if not (out / "run.json").is_file():
            raise ValueError(f"--out {out} is not empty and holds no run.json: --overwrite replaces only a previous "
                             "run; choose another folder")  # fmt: skip
        previous = Path(tempfile.mkdtemp(dir=out, prefix=".previous-run-"))
        for name in RUN_OUTPUTS:
            if (out / name).exists():
                os.replace(out / name, previous / name)
        return False, previous
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    return created, None


def _discard(out: Path, created: bool, previous: Path | None) -> None:
    """Remove what a run that failed before training wrote (the whole folder if the run created it), and put the
    previous run's outputs back."""
    if created:
        shutil.rmtree(out, ignore_errors=True)
        return
    for name in RUN_OUTPUTS:
        target = out / name
        if target.is_dir():
            shutil.rmtree(target, ignore_errors=True)
        elif target.exists():
            target.unlink()
    if previous is not None:
        for item in previous.iterdir():
            os.replace(item, out / item.name)
        previous.rmdir()


def _close(*envs: Any) -> None:
    """Close the envs a run made so far (``None``: not made yet)."""
    for env in envs:
        if env is not None:
            env.close()


def _settle(previous: Path | None) -> None:
    """The new run has started: the previous run's outputs go."""
    if previous is not None:
        shutil.rmtree(previous, ignore_errors=True)


def train(config: TrainConfig) -> TrainResult:
    """Train one agent; see the module docstring for the run directory's layout.

    Every setting is checked before ``config.out`` is created or written.  The first Ctrl-C
    (SIGINT, main thread) stops the training after the current step: the model trained so far is
    saved as ``model.zip`` and ``run.json`` records ``"status": "interrupted"`` with its agent
    steps (``TrainResult.info.status`` tells the caller).

    :param config: the run.
    :raises ValueError: for a bad setting or a non-empty ``out`` without ``overwrite`` (nothing written).
    """
    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    plan = _plan(config)
    out = config.out
    created, previous = _prepare_run_dir(out, config.overwrite)
    torch.set_num_threads(config.torch_threads)
    wrapper_kwargs, env_kwargs, n_envs = plan.wrapper_kwargs, plan.env_kwargs, plan.n_envs
    info = RunInfo(
        algo=config.algo,
        base=config.base,
        scale=wrapper_kwargs.get("scale"),
        action_repeat=int(wrapper_kwargs["action_repeat"]),
        env_kwargs=env_kwargs,
        seed=config.seed,
        timesteps=0,
        n_envs=n_envs,
        status="running",
        budget=plan.timesteps,
        torch_threads=config.torch_threads,
    )
    model: Any = None
    env: Any = None
    eval_env: Any = None
    evaluation: Any = None
    with _Interrupt() as interrupt:
        info.save(out / "run.json")
        try:
            env = make_training_env(plan.vec_env, n_envs, config.seed, wrapper_kwargs, env_kwargs, out / "monitor",
                                    plan.monitor_kwargs)  # fmt: skip
            n_eval = config.eval_episodes if config.randomize else 1
            eval_seeds = [EVAL_CALLBACK_SEED + j for j in range(n_eval)]
            eval_env = DummyVecEnv([partial(_eval_env, wrapper_kwargs, env_kwargs, eval_seeds)])
            # SB3 warns when the training env is a SubprocVecEnv and the (single) eval env a DummyVecEnv: harmless here
            warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
            evaluation = _initial_eval_callback()(
                eval_env,
                n_eval_episodes=n_eval,
                eval_freq=max(config.eval_freq // n_envs, 1),
                log_path=str(out / "eval"),
                best_model_save_path=str(out / "best"),
                deterministic=True,
                verbose=config.verbose,
            )
            callbacks: list[Any] = [evaluation, interrupt.callback()]
            if config.checkpoint_freq > 0:
                callbacks.append(
                    CheckpointCallback(max(config.checkpoint_freq // n_envs, 1), str(out / "checkpoints"), name_prefix="model")
                )
            model = algorithm_class(config.algo)(
                plan.hp.policy,
                env,
                seed=config.seed,
                verbose=config.verbose,
                tensorboard_log=str(out / "tb") if config.tensorboard else None,
                device="cpu",
                **plan.algo_kwargs,
            )
        except (ValueError, TypeError, AssertionError, RuntimeError) as exc:  # a value SB3 or torch refuses: leave nothing behind
            _close(env, eval_env)
            _discard(out, created, previous)
            raise ValueError(f"{config.algo.upper()} refused the hyperparameters: {exc}") from exc
        except KeyboardInterrupt:  # a second Ctrl-C before training started: nothing trained to save
            _close(env, eval_env)
            if previous is not None:  # (the previous run stays, as it was)
                _discard(out, created, previous)
            else:
                info.status = "interrupted"
                info.save(out / "run.json")
            raise
        if interrupt.requested and previous is not None:  # Ctrl-C before training started: the previous run stays
            _close(env, eval_env)
            _discard(out, created, previous)
            raise KeyboardInterrupt
        _settle(previous)
        start = time.perf_counter()
        try:
            if not interrupt.requested:
                model.learn(
                    total_timesteps=plan.timesteps,
                    callback=callbacks,
                    progress_bar=config.progress_bar,
                    tb_log_name=f"{config.algo}_{config.base}_s{config.seed}",
                )
        except KeyboardInterrupt:  # a second Ctrl-C: stop now, still save what was trained
            interrupt.requested = True
        except BaseException:
            info.status = "failed"
            info.timesteps = int(model.num_timesteps)
            info.wall_clock = time.perf_counter() - start
            info.save(out / "run.json")
            raise
        info.wall_clock = time.perf_counter() - start
        model_path = out / "model.zip"
        model.save(model_path)
        info.timesteps = int(model.num_timesteps)
        info.status = "interrupted" if interrupt.requested else "complete"
        info.save(out / "run.json")
        env.close()
        eval_env.close()
    log_file = out / "eval" / "evaluations.npz"
    if log_file.is_file():
        log = np.load(log_file)
        eval_timesteps, eval_returns = log["timesteps"], log["results"].mean(axis=1)
    else:  # (interrupted before the first evaluation)
        eval_timesteps, eval_returns = np.zeros(0, dtype=int), np.zeros(0)
    seconds = np.asarray(getattr(evaluation, "train_seconds", []), dtype=float)[: len(eval_timesteps)]
    return TrainResult(out, model_path, info, eval_timesteps, eval_returns, model, seconds)


def _check_model_file(path: Path) -> None:
    """Refuse a file that is not a Stable-Baselines3 model archive, with its own message."""
    if path.is_dir():
        raise ValueError(f"{path} is a folder, not a model file (give the .zip inside, e.g. {path / 'model.zip'})")
    if not path.is_file():
        raise ValueError(f"model file not found: {path}")
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            damaged = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise ValueError(f"{path} is not a Stable-Baselines3 model: not a readable zip archive ({exc}); truncated or "
                         "corrupt?") from None  # fmt: skip
    if damaged is not None:
        raise ValueError(f"{path} is a damaged zip archive ({damaged} fails its check): truncated or corrupt")
    if "data" not in names or "policy.pth" not in names:
        raise ValueError(
            f"{path} is not a Stable-Baselines3 model: the archive has no 'data' and 'policy.pth' "
            f"(it holds {', '.join(sorted(names)[:5]) or 'nothing'})"
        )


def load_run(model_path: str | Path, algo: str | None = None) -> tuple[Any, RunInfo]:
    """A trained model and its run record (``run.json`` beside ``model.zip``, or in the parent of a checkpoint).

    A model trained elsewhere (e.g. by ``rl_zoo3.train`` with the shipped hyperparameters) has
    no ``run.json``: give ``algo``, and the record is the wrapper's defaults (base ``"fs"``,
    default scale, action repeat 10).

    :param model_path: a ``.zip`` saved by :func:`train` (final, best or checkpoint), or by the RL Zoo.
    :param algo: the algorithm, for a model without ``run.json``.
    """
    path = Path(model_path)
    _check_model_file(path)
    for folder in (path.parent, path.parent.parent):
        record = folder / "run.json"
        if record.is_file():
            info = RunInfo.read(record)
            if algo is not None and algo != info.algo:
                raise ValueError(f"--algo {algo}: {record} records a {info.algo.upper()} run (--algo is for a model "
                                 "without run.json)")  # fmt: skip
            break
    else:
        if algo is None:
            raise ValueError(
                f"no run.json beside {path} or in its parent folder: not a run directory of puma-impedance train "
                "(give the algorithm, --algo, to load a model trained elsewhere)"
            )
        info = RunInfo(algo=algo, base="fs", scale=None, action_repeat=10, env_kwargs={}, seed=0, timesteps=0)
    try:
        model = algorithm_class(info.algo).load(str(path), device="cpu")
    except Exception as exc:  # a corrupt archive, or one of another algorithm
        raise ValueError(f"{path} could not be loaded as a {info.algo.upper()} model: {type(exc).__name__}: {exc}") from None
    from .observation import AGENT_OBSERVATION_SIZE

    expected = ((AGENT_OBSERVATION_SIZE,), (6,))
    got = (getattr(model.observation_space, "shape", None), getattr(model.action_space, "shape", None))
    if got != expected:
        raise ValueError(f"{path} is a model of another env: it takes observations {got[0]} and gives actions {got[1]}, "
                         f"the residual interface's are {expected[0]} and {expected[1]}")  # fmt: skip
    return model, info
