"""Commands never overwrite a user's results unasked: ``write_outputs`` replaces only identical files, or with --overwrite;
refused results are kept beside the folder, not lost."""

from __future__ import annotations

import os
import shutil

import pytest

from controllers.experiments.options import CommandError, write_outputs


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _producer(text: str):
    def produce(folder):
        (folder / "sub").mkdir()
        (folder / "a.txt").write_text(text)
        (folder / "sub" / "b.txt").write_text("same")
        return text

    return produce


def test_identical_results_are_rewritten_different_ones_refused(tmp_path):
    out = tmp_path / "results"
    assert write_outputs(out, _producer("one")) == "one"
    (out / "notes.md").write_text("mine")
    assert write_outputs(out, _producer("one")) == "one"  # the same bytes: nothing is lost
    with pytest.raises(CommandError, match=r"already holds different results \(a.txt\): nothing written there; the new "
                                           r"results are in .*results-new .*--overwrite"):
        write_outputs(out, _producer("two"))
    assert (out / "a.txt").read_text() == "one"  # nothing written
    kept = tmp_path / "results-new"  # (nor lost: the refused results are kept beside out, whole)
    assert (kept / "a.txt").read_text() == "two" and (kept / "sub" / "b.txt").read_text() == "same"
    assert sorted(p.relative_to(kept).as_posix() for p in kept.rglob("*")) == ["a.txt", "sub", "sub/b.txt"]
    assert (kept.stat().st_mode & 0o777) == (0o777 & ~_umask())  # (an ordinary folder, not mkdtemp's private one)
    with pytest.raises(CommandError, match="results-new-2 "):  # (a second refusal does not touch the first's)
        write_outputs(out, _producer("three"))
    assert (kept / "a.txt").read_text() == "two" and (tmp_path / "results-new-2" / "a.txt").read_text() == "three"
    shutil.rmtree(kept), shutil.rmtree(tmp_path / "results-new-2")
    assert write_outputs(out, _producer("two"), overwrite=True) == "two"
    assert (out / "a.txt").read_text() == "two" and (out / "sub" / "b.txt").read_text() == "same"
    assert (out / "notes.md").read_text() == "mine"  # a file the command does not write is left alone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]  # (no staging folder left behind)


def test_a_file_in_place_of_the_folder_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(CommandError, match="is a file"):
        write_outputs(tmp_path / "f", _producer("one"))
