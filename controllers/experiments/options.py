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
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable, NoReturn, TypeVar

_T = TypeVar("_T")

__all__ = [
    "CommandError",
    "OneLineParser",
    "positive_int",
    "seed_int",
    "integer_in",
    "output_path",
    "OVERWRITE_HELP",
    "input_path",
    "MAX_COUNT",
    "MAX_SEED",
    "episode_count",
    "MAX_EPISODES",
    "nonnegative_int",
    "positive_float",
    "nonnegative_float",
    "check_writable_file",
    "check_image_file",
    "check_writable_folder",
    "write_outputs",
    "write_file",
    "run_script",
]


class CommandError(ValueError):
    """A user error of a command (printed as one line; exit status 2)."""


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr (exit status 2), without the usage block."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _integer(text: str, low: int, high: int) -> int:
    """An integer in ``[low, high]``, or an ``ArgumentTypeError`` naming the range."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"must be an integer in [{low:,}, {high:,}], got {text!r}")
    return value


#: the largest count an option takes (agent steps, envs, repeats, ...): beyond it a value is a typo
MAX_COUNT = 10**10
#: seeds are those NumPy and SB3 take
MAX_SEED = 2**32 - 1
#: the most episodes a command runs per condition (a million 4 s episodes take days here; more is a typo)
MAX_EPISODES = 1_000_000


def positive_int(text: str) -> int:
    """An integer in [1, :data:`MAX_COUNT`] (argparse type)."""
    return _integer(text, 1, MAX_COUNT)


def nonnegative_int(text: str) -> int:
    """An integer in [0, :data:`MAX_COUNT`] (argparse type)."""
    return _integer(text, 0, MAX_COUNT)


def seed_int(text: str) -> int:
    """A seed: an integer in [0, :data:`MAX_SEED`] (argparse type)."""
    return _integer(text, 0, MAX_SEED)


def integer_in(low: int, high: int) -> Callable[[str], int]:
    """The argparse type of an integer in ``[low, high]`` (an option whose range is its own)."""

    def parse(text: str) -> int:
        return _integer(text, low, high)

    parse.__name__ = f"integer in [{low:,}, {high:,}]"
    return parse


def episode_count(text: str) -> int:
    """A number of episodes: an integer in [1, :data:`MAX_EPISODES`] (argparse type)."""
    return _integer(text, 1, MAX_EPISODES)


def output_path(text: str) -> Path:
    """A path to write to: not empty (an empty ``--out ""`` would silently mean the current folder); a leading ``~``
    the shell left alone (``--out=~/study``) is the home folder, as the shell would have made it."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must be a path, got {text!r}")
    return Path(text).expanduser()


def input_path(text: str) -> Path:
    """A path to read from: not empty; a leading ``~`` the shell left alone (``--hyperparams=~/hp.yml``) is the
    home folder, as for :func:`output_path`."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must be a path, got {text!r}")
    return Path(text).expanduser()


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


def _probe(folder: Path, option: str) -> None:
    """Refuse a folder where no file can be made (tried with a temporary one, removed at once)."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise CommandError(f"{option}: cannot write in {folder} ({exc.strerror or exc})") from None


def check_writable_file(path: str | Path | None, option: str, overwrite: bool = False) -> None:
    """Refuse an output file whose folder does not exist or cannot be written, a folder, or (unless ``overwrite``)
    an existing file: before a long computation would fail to write it, or replace a user's file."""
    if path is None:
        return
    path = Path(path).expanduser()  # (~ as the shell would, where it left it: --json=~/r.json)
    folder = path.resolve().parent
    if not folder.is_dir():
        raise CommandError(f"{option}: the folder {folder} does not exist")
    if path.is_dir():
        raise CommandError(f"{option}: {path} is a folder, not a file")
    if path.exists() and not overwrite:
        raise CommandError(f"{option}: {path} exists: choose another path, or --overwrite")
    _probe(folder, option)


def check_image_file(path: str | Path | None, option: str) -> None:
    """Refuse an image file name whose extension Matplotlib cannot write (or that has none: Matplotlib would add
    ``.png`` to it), before the computation that draws it."""
    if path is None:
        return
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    formats = sorted(FigureCanvasAgg(Figure()).get_supported_filetypes())
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in formats:
        raise CommandError(f"{option} {path}: the file name must end in an image format's extension "
                           f"({', '.join('.' + f for f in formats)})")  # fmt: skip


def check_writable_folder(path: str | Path, option: str = "--out") -> None:
    """Refuse an output folder that is a file, or whose nearest existing ancestor cannot be written (before
    anything is computed; the folder itself is created only when the results are written)."""
    path = Path(path).expanduser()
    if path.exists() and not path.is_dir():
        raise CommandError(f"{option} {path} is a file, not a folder")
    anchor = path.resolve()
    while not anchor.exists():
        anchor = anchor.parent
    if not anchor.is_dir():
        raise CommandError(f"{option} {path}: {anchor} is a file, not a folder")
    _probe(anchor, option)


#: ``--overwrite``'s help for the commands that write through :func:`write_outputs`
OVERWRITE_HELP = ("replace results in --out that differ from the new ones (by default an --out whose files would change "
                  "is refused: nothing is written there, and the new results are kept in OUT-new; identical files are "
                  "rewritten)")


def write_outputs(out: str | Path, produce: Callable[[Path], _T], overwrite: bool = False) -> _T:
    """Run ``produce(folder)`` into a fresh folder beside ``out``, then move its files into ``out``.

    A file already in ``out`` is replaced only if the new one has the same bytes (regenerating a
    committed result loses nothing) or with ``overwrite``; otherwise nothing is written into ``out``,
    the new results are kept in a new folder beside it (``OUT-new``, ``OUT-new-2``, ...: a long run
    is not lost) and :class:`CommandError` names both.  Files of ``out`` that ``produce`` does not
    write are left alone.  If ``produce`` fails, nothing is written or kept.

    :param out: the output folder (created).
    :param produce: writes the outputs into the folder it is given; its result is returned.
    :param overwrite: replace files that differ.
    """
    out = Path(out).expanduser()
    check_writable_folder(out)
    anchor = out.resolve().parent  # (the staging folder beside out, or in its nearest existing ancestor)
    while not anchor.exists():
        anchor = anchor.parent
    staging = Path(tempfile.mkdtemp(dir=anchor, prefix=f".{out.name}-"))
    try:
        result = produce(staging)
        files = sorted(p.relative_to(staging) for p in staging.rglob("*") if p.is_file())
        changed = [rel for rel in files if (out / rel).is_file() and (out / rel).read_bytes() != (staging / rel).read_bytes()]
        if changed and not overwrite:
            shown = ", ".join(str(rel) for rel in changed[:5]) + (" ..." if len(changed) > 5 else "")
            kept = _kept_folder(out)
            os.replace(staging, kept)
            os.chmod(kept, 0o777 & ~_umask())  # (mkdtemp's folder is private: the kept one is an ordinary folder)
            raise CommandError(
                f"{out} already holds different results ({shown}): nothing written there; the new results are in "
                f"{kept} (compare, then move them in), or rerun with --overwrite"
            )
        for rel in files:
            target = out / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(staging / rel, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return result


def _kept_folder(out: Path) -> Path:
    """The first of ``OUT-new``, ``OUT-new-2``, ... that does not exist, beside ``out``."""
    out = out.resolve()  # (``--out .`` has no name of its own)
    candidate, k = out.with_name(f"{out.name}-new"), 1
    while candidate.exists():
        k += 1
        candidate = out.with_name(f"{out.name}-new-{k}")
    return candidate


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def write_file(path: str | Path, text: str, option: str, overwrite: bool = False) -> None:
    """Write ``text`` to the file ``path``, atomically. An existing file is replaced only if it holds the same text
    (regenerating a committed output loses nothing) or with ``overwrite``; otherwise :class:`CommandError` names it
    and nothing is written.

    :param path: the file (its folder must exist).
    :param text: its new content.
    :param option: the option that named the file, for the message.
    :param overwrite: replace a file that differs.
    """
    path = Path(path).expanduser()
    check_writable_file(path, option, overwrite=True)
    if path.is_file() and not overwrite and path.read_text() != text:
        raise CommandError(f"{option}: {path} exists with different content: nothing written; choose another path, or --overwrite")
    with tempfile.NamedTemporaryFile("w", dir=path.resolve().parent, prefix=f".{path.name}-", delete=False) as fh:
        fh.write(text)
    os.chmod(fh.name, 0o666 & ~_umask())  # (a temporary file is private: the output gets the mode of any new file)
    os.replace(fh.name, path)


def run_script(main: Callable[[], Any]) -> NoReturn:
    """Run a benchmark script's ``main()`` and exit: a user error (:class:`CommandError`, e.g. an output file it
    must not replace) as one line on stderr and status 2, not a traceback; else ``main``'s integer status (0 for
    any other return)."""
    try:
        status = main()
    except CommandError as exc:
        print(f"{Path(sys.argv[0]).name}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    raise SystemExit(status if isinstance(status, int) else 0)
