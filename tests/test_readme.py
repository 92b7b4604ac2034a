"""The README's Python snippets run as written, in order, in one namespace (as a reader pastes them)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parent.parent / "README.md"


def _snippets() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", README.read_text(), flags=re.S | re.M)


def test_the_readme_snippets_run_and_say_what_they_print(tmp_path, monkeypatch, capsys) -> None:
    pytest.importorskip("moviepy")  # (RecordVideo's snippet needs the video extra)
    snippets = _snippets()
    assert len(snippets) >= 4
    monkeypatch.chdir(tmp_path)  # (RecordVideo's folder)
    namespace: dict = {}
    for k, code in enumerate(snippets):
        exec(compile(code, f"README.md python block {k + 1}", "exec"), namespace)
        if k == 0:  # the quick start: at t = 0.5 s the arm is in contact, near its target impedance
            force, *error = (float(v) for v in re.findall(r"-?\d+\.?\d*(?:e-?\d+)?", capsys.readouterr().out))
            assert force > 10.0, force
            assert np.linalg.norm(error) < 0.02, error
    assert (tmp_path / "videos").is_dir()
    namespace["video_env"].close()
    namespace["env"].close()
