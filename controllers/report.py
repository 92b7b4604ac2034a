"""Tables and statistics shared by the reproduction and robustness commands."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["format_value", "markdown_table", "write_json", "summary_statistics", "t_quantile_975"]


def format_value(value: Any, scale: float = 1.0, digits: int = 3) -> str:
    """Compact text of a scalar, ``None`` or a per-joint list (joined by ' / ')."""
    if value is None:
        return "-"
    if isinstance(value, str):
        return value or "-"
    if isinstance(value, (list, tuple, np.ndarray)):
        return " / ".join(format_value(v, scale, digits) for v in value)
    v = float(value) * scale
    if v == 0:
        return "0"
    if abs(v) >= 1000 or abs(v) < 10 ** -(digits - 1):
        return f"{v:.{digits - 1}e}"
    return f"{v:.{digits}g}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def write_json(path: Path, payload: Any) -> None:
    path.write_text(json.dumps(payload, indent=2, sort_keys=False) + "\n")


def t_quantile_975(dof: int) -> float:
    """Two-sided 95 % Student-t quantile for ``dof`` degrees of freedom."""
    from scipy.stats import t

    return float(t.ppf(0.975, dof)) if dof > 0 else math.nan


def summary_statistics(values: Sequence[float]) -> dict[str, float]:
    """Mean, standard deviation, min, max and the 95 % confidence half-width of the mean."""
    a = np.asarray([v for v in values if v is not None], dtype=float)
    if a.size == 0:
        return {"n": 0, "mean": math.nan, "std": math.nan, "min": math.nan, "max": math.nan, "ci95": math.nan}
    std = float(a.std(ddof=1)) if a.size > 1 else 0.0
    half = t_quantile_975(a.size - 1) * std / math.sqrt(a.size) if a.size > 1 else math.nan
    return {"n": int(a.size), "mean": float(a.mean()), "std": std, "min": float(a.min()), "max": float(a.max()), "ci95": half}
