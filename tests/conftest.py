"""Shared fixtures of the test suite."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def recorded_voltages() -> np.ndarray:
    """A fixed 4 s sequence of applied voltages (4000, 6) recorded in closed loop on the paper's scenario.

    Produced by ``tests/data/make_recorded_voltages.py``; replayed open loop by the
    integration and energy tests.
    """
    return np.load(DATA / "recorded_voltages.npy")
