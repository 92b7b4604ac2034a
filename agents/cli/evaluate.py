"""``puma-impedance evaluate``: reproduction-table metrics of a policy on held-out seeds, with 95 % CIs."""

from __future__ import annotations

import argparse

from agents.envs import CONDITION_SPECS, CONDITIONS, HELD_OUT_SEED
from agents.hyperparams import ALGORITHMS
from agents.residual import BASE_NAMES
from controllers import CONTROLLERS
from controllers.experiments.options import CommandError, check_writable_folder, episode_count, input_path, output_path, seed_int


def _conditions(text: str) -> tuple[str, ...]:
    values = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in values if v not in CONDITIONS]
    if bad or not values:
        raise argparse.ArgumentTypeError(f"conditions must be among {', '.join(CONDITIONS)}, got {text!r}")
    return values


def _policy(text: str) -> str:
    """A controller's name as given, or a model's path with a leading ``~`` made the home folder."""
    return text if text in CONTROLLERS else str(input_path(text))


def add_parser(sub: argparse._SubParsersAction) -> None:
    controllers = ", ".join(repr(name) for name in CONTROLLERS)
    p = sub.add_parser(
        "evaluate",
        help="evaluate a classical controller or a trained agent (metrics with 95 %% CI)",
        description=f"Run --episodes episodes on held-out seeds (episode j: seed {HELD_OUT_SEED:,} + SEED + j) on each "
        "condition of --conditions; report the reproduction table's metrics and the return as mean ± 95 % CI over "
        "episodes (JSON and Markdown). Conditions: "
        + "; ".join(f"{name}: {what}" for name, (_, what) in CONDITION_SPECS.items()) + ".",
    )
    p.add_argument("--policy", type=_policy, required=True, help=f"a controller ({controllers}) or the path of a model .zip from train")
    p.add_argument("--base", choices=BASE_NAMES, default=None,
                   help="for a model: replace the base recorded in its run.json")
    p.add_argument("--algo", choices=ALGORITHMS, default=None,
                   help="algorithm of a model without run.json (e.g. trained by rl_zoo3), whose record is then the "
                   "residual wrapper's defaults (--base replaces its base)")
    p.add_argument("--episodes", type=episode_count, default=10, help="episodes per condition (default: %(default)s)")
    p.add_argument("--seed", type=seed_int, default=0, help="held-out seed offset SEED (default: %(default)s)")
    p.add_argument("--conditions", type=_conditions, default=None,
                   help=f"conditions, comma-separated (default: {CONDITIONS[0]}; known: {', '.join(CONDITIONS)})")
    p.add_argument("--randomize", action="store_true", help="also evaluate under domain randomization (randomized)")
    p.add_argument("--only-randomized", action="store_true", help="evaluate under domain randomization only")
    p.add_argument("--out", type=output_path, default=None, help="folder for evaluation.json and evaluation.md")
    p.add_argument("--overwrite", action="store_true", help="replace an evaluation.json/evaluation.md already in --out")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from agents.evaluation import evaluate_to_files

    torch.set_num_threads(1)
    nominal, randomized = "nominal", "randomized"
    if args.out is not None:
        check_writable_folder(args.out)
        existing = [name for name in ("evaluation.json", "evaluation.md") if (args.out / name).exists()]
        if existing and not args.overwrite:
            raise CommandError(f"--out {args.out} already holds {' and '.join(existing)}: choose another folder, "
                               "or --overwrite")  # fmt: skip
    if args.only_randomized and (args.conditions is not None or args.randomize):
        raise CommandError("--only-randomized evaluates the randomized condition alone: not with "
                           f"{'--conditions' if args.conditions is not None else '--randomize'}")  # fmt: skip
    if args.conditions is not None:
        if len(set(args.conditions)) != len(args.conditions):
            raise CommandError(f"--conditions must be distinct, got {','.join(args.conditions)}")
        conditions = list(args.conditions)
        if args.randomize and randomized not in conditions:
            conditions.append(randomized)
    elif args.only_randomized:
        conditions = [randomized]
    else:
        conditions = [nominal, randomized] if args.randomize else [nominal]
    _, markdown = evaluate_to_files(
        args.policy, args.episodes, args.seed, conditions, args.out, args.base, args.algo
    )
    print(markdown)
    if args.out is not None:
        print(f"wrote {args.out / 'evaluation.json'} and {args.out / 'evaluation.md'}")
    return 0
