"""What every ``puma-impedance`` command shares: its user errors and the types of its numeric options.

A command signals a user error (a bad option, a missing or foreign file, an output folder it
must not overwrite) with :class:`CommandError` or ``ValueError``; the dispatcher
(:func:`agents.cli.main`) prints it as one line, ``puma-impedance <command>: error: ...``,
and exits with status 2.  The option types below refuse a bad number while the command line
is parsed, before anything is computed or written, with a message naming the option.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path
from typing import Callable, TypeVar

_T = TypeVar("_T")

__all__ = [
    "CommandError",
    "OneLineParser",
    "positive_int",
    "episode_count",
    "MAX_EPISODES",
    "nonnegative_int",
    "positive_float",
    "nonnegative_float",
    "check_writable_file",
    "write_outputs",
]


class CommandError(ValueError):
    """A user error of a command (printed as one line; exit status 2)."""


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr (exit status 2), without the usage block."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def positive_int(text: str) -> int:
    """An integer >= 1 (argparse type)."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


#: the most episodes a command runs per condition (a million 4 s episodes take days here; more is a typo)
MAX_EPISODES = 1_000_000


def episode_count(text: str) -> int:
    """A number of episodes: an integer in [1, :data:`MAX_EPISODES`] (argparse type)."""
    value = _integer(text)
    if not 1 <= value <= MAX_EPISODES:
        raise argparse.ArgumentTypeError(f"must be an integer in [1, {MAX_EPISODES:,}], got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (argparse type)."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def _finite_float(text: str, zero_allowed: bool) -> float:
    """A finite number > 0 (or >= 0 if ``zero_allowed``), or an ``ArgumentTypeError``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (math.isfinite(value) and (value >= 0 if zero_allowed else value > 0)):
        raise argparse.ArgumentTypeError(f"must be a finite number {'>=' if zero_allowed else '>'} 0, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (argparse type)."""
    return _finite_float(text, zero_allowed=False)


def nonnegative_float(text: str) -> float:
    """A finite number >= 0 (argparse type)."""
    return _finite_float(text, zero_allowed=True)


def check_writable_file(path: str | Path | None, option: str) -> None:
    """Refuse an output file whose folder does not exist (before a long computation would fail to write it)."""
    if path is None:
        return
    folder = Path(path).expanduser().resolve().parent
    if not folder.is_dir():
        raise CommandError(f"{option}: the folder {folder} does not exist")
    if Path(path).is_dir():
        raise CommandError(f"{option}: {path} is a folder, not a file")


def write_outputs(out: str | Path, produce: Callable[[Path], _T], overwrite: bool = False) -> _T:
    """Run ``produce(folder)`` into a fresh folder beside ``out``, then move its files into ``out``.

    A file already in ``out`` is replaced only if the new one has the same bytes (regenerating a
    committed result loses nothing) or with ``overwrite``; otherwise nothing is written and
    :class:`CommandError` names the files that would change.  Files of ``out`` that ``produce``
    does not write are left alone.

    :param out: the output folder (created).
    :param produce: writes the outputs into the folder it is given; its result is returned.
    :param overwrite: replace files that differ.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {out} is a file, not a folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=f".{out.name}-") as tmp:
        staging = Path(tmp)
        result = produce(staging)
        files = sorted(p.relative_to(staging) for p in staging.rglob("*") if p.is_file())
        changed = [rel for rel in files if (out / rel).is_file() and (out / rel).read_bytes() != (staging / rel).read_bytes()]
        if changed and not overwrite:
            shown = ", ".join(str(rel) for rel in changed[:5]) + (" ..." if len(changed) > 5 else "")
            raise CommandError(
                f"{out} already holds different results ({shown}): nothing written; use --out elsewhere, or --overwrite"
            )
        for rel in files:
            target = out / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(staging / rel, target)
    return result
