"""``puma-impedance train``: train a residual (or pure RL) agent with Stable-Baselines3."""

from __future__ import annotations

import argparse

from agents.hyperparams import ALGORITHMS, HYPERPARAMS_DIR
from agents.residual import BASE_NAMES
from agents.training import MAX_ACTION_REPEAT, VEC_ENVS, TrainConfig
from agents.envs import MAX_EVAL_CALLBACK_EPISODES, MAX_TRAINING_SEED
from controllers.experiments.options import (
    input_path,
    integer_in,
    nonnegative_float,
    nonnegative_int,
    output_path,
    positive_float,
    positive_int,
)

from ._common import parse_overrides


def add_parser(sub: argparse._SubParsersAction) -> None:
    algos = ", ".join(a.upper() for a in ALGORITHMS)
    hyper = HYPERPARAMS_DIR.relative_to(HYPERPARAMS_DIR.parent.parent).as_posix()
    p = sub.add_parser(
        "train",
        help="train a residual RL agent on top of a classical controller (SB3)",
        description=f"Train one of {algos} on the residual interface agents.ResidualWrapper: executed voltage = "
        "base(s) + scale * a, a in [-1, 1]^6 held for --action-repeat env steps. Hyperparameters come from the "
        f"RL Zoo file {hyper}/<algo>.yml (or --hyperparams). Writes run.json first (status running), then "
        "checkpoints/, best/, eval/evaluations.npz (learning curve), monitor/, with --tensorboard tb/, and at the end "
        "model.zip and run.json with status complete, under --out. Ctrl-C stops after the current step, saves the "
        "model and run.json (status interrupted) and exits with status 130. "
        "With --n-envs K > 1 the K training envs run batched by default (--vec-env).",
    )
    p.add_argument("--algo", choices=ALGORITHMS, default=TrainConfig.algo, help="algorithm (default: %(default)s)")
    p.add_argument("--base", choices=BASE_NAMES, default=TrainConfig.base,
                   help="base controller, none: pure RL (default: %(default)s)")
    p.add_argument("--timesteps", type=positive_int, default=None, help="agent steps (default: the file's n_timesteps)")
    p.add_argument("--seed", type=integer_in(0, MAX_TRAINING_SEED), default=TrainConfig.seed,
                   help=f"seed of the model and envs, 0 to {MAX_TRAINING_SEED:,} (larger seeds are the evaluations'; "
                   "default: %(default)s)")
    p.add_argument("--out", type=output_path, required=True, help="run directory (refused if not empty, unless --overwrite)")
    p.add_argument("--overwrite", action="store_true",
                   help="train into the folder of a previous run (one with run.json), replacing its outputs (model, "
                   "run.json, checkpoints, best, eval, monitor, tb) once the new run has started; a refused new run "
                   "leaves them as they were")
    p.add_argument("--n-envs", type=positive_int, default=None, help="parallel training envs (default: the file's n_envs)")
    p.add_argument("--vec-env", choices=VEC_ENVS, default=None,
                   help="how --n-envs K > 1 envs run: batched (default: one batched env and one batched base "
                   "controller for all K, agents.residual_vec.ResidualVecEnv, in process), dummy (SB3 DummyVecEnv of "
                   "K wrappers, in process) or subproc (one process per env); all train on the same transitions")
    p.add_argument("--randomize", action="store_true", help="train under domain randomization and sensor noise")
    p.add_argument("--scale", type=positive_float, default=None,
                   help="residual authority in volts (default: the file's scale with a base, v_max with --base none)")
    p.add_argument("--action-repeat", type=integer_in(1, MAX_ACTION_REPEAT), default=None,
                   help=f"env steps per agent step, 1 (agent at 1 kHz) to {MAX_ACTION_REPEAT} "
                   "(default: the file's action_repeat)")
    p.add_argument("--voltage-rate", type=nonnegative_float, default=TrainConfig.voltage_rate, metavar="W",
                   help="opt-in smoothness term of the reward, -W * mean |u(k) - u(k-1)| / v_max per env step "
                   "(reward_weights={'voltage_rate': W}; default: %(default)s, off)")
    p.add_argument("--hyperparams", type=input_path, default=None,
                   help=f"RL Zoo YAML file (default: {hyper}/<algo>.yml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a hyperparameter (YAML value), e.g. --set learning_rate=1e-3; repeatable")
    p.add_argument("--eval-freq", type=positive_int, default=TrainConfig.eval_freq,
                   help="agent steps between evaluations (default: %(default)s)")
    p.add_argument("--eval-episodes", type=integer_in(1, MAX_EVAL_CALLBACK_EPISODES), default=TrainConfig.eval_episodes,
                   help="episodes per evaluation under --randomize (default: %(default)s)")
    p.add_argument("--checkpoint-freq", type=nonnegative_int, default=TrainConfig.checkpoint_freq,
                   help="agent steps between checkpoints, 0: none (default: %(default)s)")
    p.add_argument("--tensorboard", action="store_true", help="log to OUT/tb")
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--torch-threads", type=positive_int, default=TrainConfig.torch_threads,
                   help="torch threads (default: %(default)s); another count changes the trained model by "
                        "rounding (run.json records it)")
    p.add_argument("--verbose", type=nonnegative_int, default=TrainConfig.verbose, help="SB3 verbosity (default: %(default)s)")
    p.set_defaults(func=run)


#: exit status of a run stopped by Ctrl-C (its model and run.json are saved)
INTERRUPTED = 130


def run(args: argparse.Namespace) -> int:
    from agents.training import TrainConfig, train

    config = TrainConfig(
        out=args.out,
        algo=args.algo,
        base=args.base,
        timesteps=args.timesteps,
        seed=args.seed,
        n_envs=args.n_envs,
        vec_env=args.vec_env,
        randomize=args.randomize,
        scale=args.scale,
        action_repeat=args.action_repeat,
        voltage_rate=args.voltage_rate,
        hyperparams=args.hyperparams,
        overrides=parse_overrides(args.overrides),
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        tensorboard=args.tensorboard,
        progress_bar=not args.no_progress_bar,
        torch_threads=args.torch_threads,
        verbose=args.verbose,
        overwrite=args.overwrite,
    )
    result = train(config)
    info = result.info
    print(f"trained {info.algo} on base {info.base}: {info.timesteps} agent steps in {info.wall_clock:.1f} s "
          f"({info.timesteps / max(info.wall_clock, 1e-9):.0f} steps/s)")
    if len(result.eval_timesteps):
        print("evaluation returns (agent step: return): "
              + ", ".join(f"{int(t)}: {r:.1f}" for t, r in zip(result.eval_timesteps, result.eval_returns)))
    print(f"wrote {result.model_path} and {result.run_dir / 'run.json'} (status {info.status})")
    return INTERRUPTED if info.status == "interrupted" else 0
