"""Commands never overwrite a user's results unasked: ``write_outputs`` replaces only identical files, or with --overwrite."""

from __future__ import annotations

import pytest

from controllers.experiments.options import CommandError, write_outputs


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
    with pytest.raises(CommandError, match=r"already holds different results \(a.txt\).*--overwrite"):
        write_outputs(out, _producer("two"))
    assert (out / "a.txt").read_text() == "one"  # nothing written
    assert write_outputs(out, _producer("two"), overwrite=True) == "two"
    assert (out / "a.txt").read_text() == "two" and (out / "sub" / "b.txt").read_text() == "same"
    assert (out / "notes.md").read_text() == "mine"  # a file the command does not write is left alone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]  # (no staging folder left behind)


def test_a_file_in_place_of_the_folder_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(CommandError, match="is a file"):
        write_outputs(tmp_path / "f", _producer("one"))
