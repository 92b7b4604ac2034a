"""Statistics and tables shared by the reproduction, robustness, evaluation and comparison reports."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

__all__ = ["Estimate", "mean_ci", "summary_statistics", "format_value", "markdown_table", "write_json"]


@dataclass(frozen=True)
class Estimate:
    """A sample mean with its 95 % confidence half-width.

    :param mean: sample mean.
    :param half_width: half-width of the two-sided 95 % Student-t interval (``nan`` for n < 2).
    :param n: sample size.
    :param std: sample standard deviation (ddof = 1; ``nan`` for n < 2).
    """

    mean: float
    half_width: float
    n: int
    std: float

    @property
    def low(self) -> float:
        return self.mean - self.half_width

    @property
    def high(self) -> float:
        return self.mean + self.half_width

    def as_dict(self) -> dict[str, float | int | None]:
        """JSON-friendly (``nan`` becomes ``None``)."""

        def clean(v: float) -> float | None:
            return None if math.isnan(v) else float(v)

        return {"mean": clean(self.mean), "ci95": clean(self.half_width), "n": self.n, "std": clean(self.std)}

    def format(self, scale: float = 1.0, digits: int = 2) -> str:
        """``"mean ± half_width"`` (values times ``scale``)."""
        if math.isnan(self.mean):
            return "–"
        if math.isnan(self.half_width):
            return f"{self.mean * scale:.{digits}f}"
        return f"{self.mean * scale:.{digits}f} ± {self.half_width * scale:.{digits}f}"


def mean_ci(values: Iterable[float], confidence: float = 0.95) -> Estimate:
    """Mean and two-sided Student-t confidence interval of a sample.

    :param values: the sample (non-finite values are an error).
    :param confidence: coverage of the interval, in (0, 1).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    x = np.asarray(list(values), dtype=float)
    if x.size == 0:
        return Estimate(math.nan, math.nan, 0, math.nan)
    if not np.all(np.isfinite(x)):
        raise ValueError("mean_ci: the sample contains NaN or inf")
    mean = float(x.mean())
    if x.size < 2:
        return Estimate(mean, math.nan, 1, math.nan)
    from scipy.stats import t

    std = float(x.std(ddof=1))
    half = float(t.ppf(0.5 + confidence / 2.0, x.size - 1) * std / math.sqrt(x.size))
    return Estimate(mean, half, int(x.size), std)


def summary_statistics(values: Iterable[float | None]) -> dict[str, float]:
    """``n``, mean, standard deviation, min, max and the 95 % half-width of the mean (``None`` entries skipped).

    With one value the standard deviation is 0 and the half-width ``nan``.
    """
    a = np.asarray([v for v in values if v is not None], dtype=float)
    if a.size == 0:
        return {"n": 0, "mean": math.nan, "std": math.nan, "min": math.nan, "max": math.nan, "ci95": math.nan}
    est = mean_ci(a)
    std = est.std if a.size > 1 else 0.0
    return {"n": est.n, "mean": est.mean, "std": std, "min": float(a.min()), "max": float(a.max()), "ci95": est.half_width}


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
