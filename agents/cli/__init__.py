"""The ``puma-impedance`` command line: ``puma-impedance <command> [options]``.

It stands on top of every package it dispatches to: the commands over the classical
controllers live in :mod:`controllers.experiments` (``demo``, ``reproduce``,
``robustness``), those of the residual agents here (``train``, ``evaluate``,
``compare``) and the benchmark in :mod:`agents.bench`.  Each module exposes
``add_parser(subparsers)``, which sets ``func`` on its parser; they are imported when
the parser is built and keep their heavy imports (torch, Ray) inside ``func``.

User errors -- a bad option (refused while parsing), a :class:`CommandError` or
``ValueError`` raised by a command, a missing or unreadable file -- are printed as one
line, ``puma-impedance <command>: error: <what>``, on stderr, with exit status 2; ``--debug``
shows the traceback instead.  An interrupted command (Ctrl-C) exits with status 130, a
terminated one (SIGTERM) with 143, each after cleaning up (``train`` first saves its model and
``run.json``).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from typing import Any

from controllers.experiments.options import CommandError, OneLineParser

__all__ = ["COMMANDS", "CommandError", "USER_ERRORS", "build_parser", "main"]

#: command -> module path of its implementation
COMMANDS: dict[str, str] = {
    "demo": "controllers.experiments.demo",
    "bench": "agents.bench",
    "reproduce": "controllers.experiments.reproduce",
    "robustness": "controllers.experiments.robustness",
    "train": "agents.cli.train",
    "evaluate": "agents.cli.evaluate",
    "compare": "agents.cli.compare",
}

#: the exceptions a command raises for a user's mistake (printed as one line, exit status 2)
USER_ERRORS: tuple[type[BaseException], ...] = (CommandError, ValueError, OSError)

_DEBUG_HELP = "show the full traceback of an error"


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command (its errors are one line, exit status 2)."""
    parser = OneLineParser(
        prog="puma-impedance",
        description="Electrically driven PUMA 560 impedance-control simulator (PumaImpedance-v0).",
    )
    parser.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS.values():
        importlib.import_module(module).add_parser(sub)
    for command in sub.choices.values():  # (--debug also after the command)
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=_DEBUG_HELP)
    return parser


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        text = f"{exc.strerror}: {exc.filename}"
    return " ".join(text.split())


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns its exit status (0, 2 for a user error, 130 when interrupted, 143 when terminated).

    SIGTERM (``kill``, ``timeout``) stops a command as Ctrl-C does, so that it cleans up and ``train`` saves its run.
    """
    terminated = []

    def on_sigterm(signum: int, frame: Any) -> None:
        terminated.append(signum)
        raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_sigterm) if main_thread else None
    name, debug = "puma-impedance", False
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        name, debug = f"{parser.prog} {args.command}", args.debug
        result = args.func(args)
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"{name}: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
        return 128 + signal.SIGTERM if terminated else 130
    except USER_ERRORS as exc:
        if debug:
            raise
        print(f"{name}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
