"""Install the project and run its test suite on every supported Python found here (3.11 to 3.13).

For each interpreter (``python3.11``, ``python3.12``, ``python3.13`` on the ``PATH`` or from
pyenv, or those given), in a fresh virtual environment in a temporary folder: ``pip install ".[test]"`` and
``python -m pytest -q -n auto``, as the README's quick start says.  Records the interpreter's version,
whether the install succeeded, whether the suite passed, and its failures and errors; no
timings and no test counts, so the record regenerates identically while the suite passes.

    python benchmarks/python_versions.py [--json docs/python_versions.json] [--overwrite] [python3.12 ...]

Each interpreter takes an install and a run of the test suite.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from controllers.experiments.options import check_writable_file, run_script, write_file

ROOT = Path(__file__).resolve().parents[1]
SUPPORTED = ("python3.11", "python3.12", "python3.13")


def _summary_counts(output: str) -> dict[str, int]:
    """The counts of pytest's last summary line (``5 passed, 1 skipped in 3.2s``)."""
    lines = [line for line in output.splitlines() if re.search(r"\b(passed|failed|error|errors)\b", line)]
    counts = {"passed": 0, "skipped": 0, "failed": 0, "errors": 0}
    if lines:
        for number, word in re.findall(r"(\d+) (passed|skipped|failed|errors?)\b", lines[-1]):
            counts["errors" if word.startswith("error") else word] = int(number)
    return counts


def find(name: str) -> str | None:
    """An interpreter that runs: ``name`` on the PATH, else pyenv's build of that version (``~/.pyenv/versions``)."""
    candidates = [shutil.which(name)] if shutil.which(name) else []
    candidates += sorted(str(p) for p in Path.home().glob(f".pyenv/versions/{name[len('python'):]}.*/bin/{name}"))
    for candidate in candidates:
        if subprocess.run([candidate, "-c", "import venv"], capture_output=True).returncode == 0:
            return candidate
    return None


def check(interpreter: str) -> dict[str, Any]:
    """Install the project with ``interpreter`` in a fresh venv and run the test suite there."""
    with tempfile.TemporaryDirectory(prefix="puma_py_") as folder:
        clone = Path(folder) / "src"
        shutil.copytree(ROOT, clone, ignore=shutil.ignore_patterns(".git", "__pycache__", "*.egg-info", "build"))
        venv = Path(folder) / "venv"
        subprocess.run([interpreter, "-m", "venv", str(venv)], check=True)
        python = str(venv / "bin" / "python")
        version = subprocess.run([python, "-c", "import platform; print(platform.python_version())"],
                                 check=True, capture_output=True, text=True).stdout.strip()  # fmt: skip
        install = subprocess.run([python, "-m", "pip", "install", "-q", ".[test]"], cwd=clone, capture_output=True, text=True)
        record: dict[str, Any] = {"python": version, "installed": install.returncode == 0}
        if install.returncode != 0:
            record["install_error"] = install.stderr.strip().splitlines()[-1:] or ["?"]
            return record
        tests = subprocess.run([python, "-m", "pytest", "-q", "-n", "auto", "-p", "no:cacheprovider"], cwd=clone,
                               capture_output=True, text=True)  # fmt: skip
        counts = _summary_counts(tests.stdout)  # (failures only: the number of tests grows with the suite)
        record.update(failed=counts["failed"], errors=counts["errors"], tests_passed=tests.returncode == 0)
        return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("interpreters", nargs="*", help=f"interpreters to check (default: those of {SUPPORTED} found)")
    parser.add_argument("--json", type=Path, default=ROOT / "docs" / "python_versions.json")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    args = parser.parse_args(argv)
    check_writable_file(args.json, "--json", args.overwrite)  # (before half an hour of installs)
    interpreters = args.interpreters or [path for path in map(find, SUPPORTED) if path is not None]
    if not interpreters:
        print(f"none of {SUPPORTED} found", file=sys.stderr)
        return 2
    results = []
    for interpreter in interpreters:
        print(f"{interpreter} ...", flush=True)
        results.append(check(interpreter))
        print(f"  {results[-1]}", flush=True)
    write_file(args.json, json.dumps({"checks": results}, indent=2) + "\n", "--json", overwrite=True)
    return 0 if all(r.get("tests_passed") for r in results) else 1


if __name__ == "__main__":
    run_script(main)
