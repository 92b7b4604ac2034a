"""Command line: ``puma-impedance <command> [options]``.

Commands are registered by the modules that implement them; each module exposes
``add_parser(subparsers)`` which sets ``func`` on its parser.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: module path of each command's implementation (imported lazily: torch and Ray only when needed)
COMMANDS: dict[str, str] = {
    "demo": "puma_impedance_env.demo",
    "bench": "puma_impedance_env.bench",
    "reproduce": "controllers.reproduce",
    "robustness": "controllers.robustness",
    "train": "agents.cli.train",
    "evaluate": "agents.cli.evaluate",
    "compare": "agents.cli.compare",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="puma-impedance",
        description="Electrically driven PUMA 560 impedance-control simulator (PumaImpedance-v0).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        importlib.import_module(module).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    result = args.func(args)
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
