"""``puma-impedance compare``: the residual-RL study (algorithms x bases x seeds x training conditions) through Ray."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agents.compare import DEFAULT, GRID_ALGOS, GRID_BASES, QUICK, VARIANTS, CompareConfig
from agents.envs import CONDITIONS, HELD_OUT_CONDITIONS, TRAINING_CONDITIONS
from controllers.experiments.jobs import PARTIAL
from controllers.experiments.options import CommandError, episode_count, output_path, positive_int

from ._common import parse_overrides, parse_seeds


def _names(values: Any) -> str:
    return ",".join(str(v) for v in values)


def _per_algo(table: dict[str, int]) -> str:
    return ",".join(f"{algo}={value}" for algo, value in table.items())


def _budget(preset: dict) -> str:
    """A preset in words."""
    return (
        f"algorithms {_names(preset['algos'])}, bases {_names(preset['bases'])}, trained {_names(preset['trainings'])}, "
        f"seeds {_names(preset['seeds'])}, agent steps per run {_per_algo(preset['timesteps'])}, "
        f"{preset['n_envs']} batched training envs, {preset['episodes']} evaluation episodes of the randomized condition, "
        f"a learning-curve point every {_per_algo(preset['eval_freq'])} agent steps, smooth variant on "
        f"{_names(preset['smooth_bases']) or 'none'}"
    )


def _both(key: str, show=str) -> str:
    """``(default: D; --quick: Q)`` for one entry of the presets."""
    return f"(default: {show(DEFAULT[key])}; --quick: {show(QUICK[key])})"


def _names_of(allowed: tuple[str, ...], option: str):
    def parse(text: str) -> tuple[str, ...]:
        values = tuple(v.strip() for v in text.split(",") if v.strip())
        bad = [v for v in values if v not in allowed]
        if bad:
            raise argparse.ArgumentTypeError(f"{option}: {bad} not among {', '.join(allowed)}")
        return values

    return parse


def _algo_numbers(text: str) -> dict[str, int] | int:
    """``"60000"`` (every algorithm) or ``"sac=60000,ppo=150000"``."""
    if "=" not in text:
        return positive_int(text)
    out: dict[str, int] = {}
    for item in text.split(","):
        algo, _, value = item.partition("=")
        if algo.strip() not in GRID_ALGOS:
            raise argparse.ArgumentTypeError(f"{algo.strip()!r} is not an algorithm ({', '.join(GRID_ALGOS)})")
        out[algo.strip()] = positive_int(value)
    return out


def add_parser(sub: argparse._SubParsersAction) -> None:
    smooth = VARIANTS["smooth"]
    overrides = "; ".join(f"{a}: " + (", ".join(f"{k}={v}" for k, v in o.items()) or "none")
                          for a, o in DEFAULT["overrides"].items())  # fmt: skip
    quick_overrides = "; ".join(f"{a}: " + ", ".join(f"{k}={v}" for k, v in o.items()) for a, o in QUICK["overrides"].items())
    p = sub.add_parser(
        "compare",
        help="the residual-RL study: SAC, TD3, PPO on every base, nominal and randomized training, held-out tests",
        description="Every run is an independent Ray job (a local cluster by default, --address for an existing one): "
        "train on the batched env, then evaluate on every condition "
        f"({', '.join(CONDITIONS)}; held out from training: {', '.join(HELD_OUT_CONDITIONS)}), beside the classical "
        "controllers alone. Writes OUT/table.md (verdicts, tables), OUT/details.md, OUT/results.json, "
        "OUT/learning_curves.png, OUT/timings/ (the wall-clock record) and OUT/runs/; refuses an OUT that holds a "
        f"study unless --overwrite. Each finished job is kept in OUT/{PARTIAL}/ until the study is written: rerunning "
        "an interrupted study (same options) runs only the jobs that had not finished. "
        f"Default: {_budget(DEFAULT)}; hyperparameter overrides {overrides}. "
        f"--quick: {_budget(QUICK)}; overrides {quick_overrides}. The smooth variant trains nominal with the agent at "
        f"action_repeat {smooth.action_repeat} and the reward's voltage_rate term at weight {smooth.voltage_rate:g}. "
        "Explicit options override the preset.",
    )
    p.add_argument("--out", type=output_path, default=Path("compare"), help="output folder (default: %(default)s)")
    p.add_argument("--overwrite", action="store_true", help="replace the study already in --out (once the new one is done)")
    p.add_argument("--quick", action="store_true", help=f"the short preset: {_budget(QUICK)}")
    p.add_argument("--algos", type=_names_of(GRID_ALGOS, "--algos"), default=None,
                   help=f"algorithms, comma-separated {_both('algos', _names)}")
    p.add_argument("--bases", type=_names_of(GRID_BASES, "--bases"), default=None,
                   help=f"bases trained on, comma-separated, none: pure RL; empty: the smooth variant only "
                        f"{_both('bases', _names)}")
    p.add_argument("--trainings", type=_names_of(TRAINING_CONDITIONS, "--trainings"), default=None,
                   help=f"training conditions {_both('trainings', _names)}")
    p.add_argument("--smooth-bases", type=_names_of(GRID_BASES, "--smooth-bases"), default=None,
                   help=f"bases that also get the smooth variant; empty: none {_both('smooth_bases', _names)}")
    p.add_argument("--seeds", type=parse_seeds, default=None, help=f"training seeds {_both('seeds', _names)}")
    p.add_argument("--timesteps", type=_algo_numbers, default=None,
                   help=f"agent steps per run, N (every algorithm) or ALGO=N,... (the others keep the preset's) "
                        f"{_both('timesteps', _per_algo)}")
    p.add_argument("--eval-freq", type=_algo_numbers, default=None,
                   help=f"agent steps between learning-curve points, N or ALGO=N,... (the others keep the preset's) "
                        f"{_both('eval_freq', _per_algo)}")
    p.add_argument("--episodes", type=episode_count, default=None,
                   help=f"evaluation episodes of the randomized condition {_both('episodes')}")
    p.add_argument("--n-envs", type=positive_int, default=None, help=f"batched training envs {_both('n_envs')}")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="[ALGO:]KEY=VALUE",
                   help="hyperparameter override, for one algorithm (sac:learning_rate=1e-3) or every one; repeatable")
    p.add_argument("--executor", choices=("ray", "serial"), default=CompareConfig.executor,
                   help="ray jobs or one run after the other in process (default: %(default)s)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local cluster)")
    p.add_argument("--num-cpus", type=positive_int, default=None, help="CPUs of the local Ray cluster (default: all)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from agents.compare import run_compare

    preset = {k: (dict(v) if isinstance(v, dict) else v) for k, v in (QUICK if args.quick else DEFAULT).items()}
    overrides = {algo: dict(values) for algo, values in preset.pop("overrides").items()}
    for key in ("algos", "bases", "trainings", "smooth_bases", "seeds", "timesteps", "eval_freq", "episodes", "n_envs"):
        value = getattr(args, key)
        if isinstance(value, dict):  # ALGO=N for some algorithms: the others keep the preset's value
            strays = [a for a in value if a not in preset["algos"]]
            if strays:
                raise CommandError(f"--{key.replace('_', '-')} {', '.join(strays)}: not among the study's algorithms "
                                   f"({', '.join(preset['algos'])}); add it with --algos")  # fmt: skip
            preset[key] = {**preset[key], **value}
        elif value is not None:
            preset[key] = value
    for item in args.overrides:  # ALGO:KEY=VALUE for one algorithm, KEY=VALUE for every algorithm of the study
        head, sep, rest = item.partition(":")
        one = bool(sep) and "=" not in head
        if one and head not in GRID_ALGOS:
            raise ValueError(f"--set {item}: {head!r} is not an algorithm ({', '.join(GRID_ALGOS)})")
        if one and head not in preset["algos"]:
            raise CommandError(f"--set {item}: {head} is not among the study's algorithms ({', '.join(preset['algos'])}); "
                               "add it with --algos")  # fmt: skip
        for algo in [head] if one else list(preset["algos"]):
            overrides.setdefault(algo, {}).update(parse_overrides([rest if one else item]))
    if args.executor == "serial" and args.num_cpus is not None:
        raise CommandError("--num-cpus sizes a local Ray cluster: not with --executor serial (which runs in process)")
    config = CompareConfig(
        out=args.out, overrides=overrides, executor=args.executor, address=args.address, num_cpus=args.num_cpus, **preset
    )
    run_compare(config, overwrite=args.overwrite)
    return 0
