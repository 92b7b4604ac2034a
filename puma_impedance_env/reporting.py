"""Statistics and tables shared by the reproduction, robustness, evaluation and comparison reports."""

from __future__ import annotations

import json
import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from .validation import integer

__all__ = [
    "Estimate",
    "mean_ci",
    "summary_statistics",
    "format_value",
    "markdown_table",
    "write_json",
    "percentiles",
    "Proportion",
    "clopper_pearson",
    "rank_correlation",
]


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


def _strict(value: Any, significant: int | None = None) -> Any:
    """``value`` with every non-finite float (an undefined statistic: the spread of one sample, say) as ``None``,
    and the finite ones to ``significant`` digits if given."""
    if isinstance(value, float):
        if not math.isfinite(value):
            return None
        return value if significant is None else float(f"{value:.{significant}g}")
    if isinstance(value, dict):
        return {k: _strict(v, significant) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v, significant) for v in value]
    return value


def write_json(path: Path, payload: Any, significant: int | None = None) -> None:
    """``payload`` as strict JSON (``NaN`` and infinities written as ``null``), indented.

    :param significant: round every float to this many significant digits (``None``: all of them).
        Ten keep a deterministic run's file the same on CPUs whose floating-point kernels (BLAS,
        SIMD trigonometry) round differently (the reproduction's 4 s episodes move in later digits).
    """
    if significant is not None:
        significant = integer(significant, "significant (or None)", minimum=1, maximum=17)
    path.write_text(json.dumps(_strict(payload, significant), indent=2, sort_keys=False, allow_nan=False) + "\n")


def percentiles(values: Iterable[float], qs: Sequence[float] = (5.0, 50.0, 95.0, 99.0)) -> dict[str, float]:
    """``{"p5": ..., "p50": ...}``: the sample's percentiles (linear interpolation; ``nan`` for an empty sample;
    non-finite values are an error)."""
    x = np.asarray(list(values), dtype=float)
    if x.size == 0:
        return {f"p{q:g}": math.nan for q in qs}
    if not np.all(np.isfinite(x)):
        raise ValueError("percentiles: the sample contains NaN or inf")
    return {f"p{q:g}": float(v) for q, v in zip(qs, np.percentile(x, qs))}


@dataclass(frozen=True)
class Proportion:
    """A failure probability: ``k`` of ``n`` trials, with its exact (Clopper-Pearson) confidence interval.

    :param k: failures.
    :param n: trials.
    :param low: lower end of the interval.
    :param high: upper end.
    :param confidence: coverage of the interval.
    """

    k: int
    n: int
    low: float
    high: float
    confidence: float = 0.95

    @property
    def estimate(self) -> float:
        return self.k / self.n if self.n else math.nan

    def as_dict(self) -> dict[str, float | int]:
        return {"k": self.k, "n": self.n, "p": self.estimate, "ci_low": self.low, "ci_high": self.high,
                "confidence": self.confidence}  # fmt: skip

    def format(self, scale: float = 100.0, digits: int = 1) -> str:
        """``"p [low, high]"`` in percent by default."""
        return f"{self.estimate * scale:.{digits}f} [{self.low * scale:.{digits}f}, {self.high * scale:.{digits}f}]"


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> Proportion:
    """The exact binomial confidence interval of ``k`` successes in ``n`` trials (Clopper & Pearson 1934).

    ``low = B^-1(a/2; k, n - k + 1)``, ``high = B^-1(1 - a/2; k + 1, n - k)`` with ``B^-1`` the
    beta quantile and ``a = 1 - confidence``; ``low = 0`` for ``k = 0``, ``high = 1`` for ``k = n``.
    """
    from scipy.stats import beta

    integral = all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in (k, n))
    if not integral or not (0 <= k <= n) or n < 1:
        raise ValueError(f"clopper_pearson needs integers 0 <= k <= n and n >= 1, got k={k!r}, n={n!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    a = 1.0 - confidence
    low = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    high = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return Proportion(int(k), int(n), low, high, confidence)


def rank_correlation(x: Iterable[float], y: Iterable[float]) -> dict[str, float]:
    """Spearman's rank correlation of two samples, with its two-sided p-value (``nan`` for a constant sample;
    non-finite values are an error)."""
    from scipy.stats import spearmanr

    a = np.asarray(list(x), dtype=float)
    b = np.asarray(list(y), dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"rank_correlation needs two samples of one length, got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("rank_correlation: a sample contains NaN or inf")
    if a.size < 3 or np.all(a == a[0]) or np.all(b == b[0]):
        return {"rho": math.nan, "p_value": math.nan, "n": int(a.size)}
    result = spearmanr(a, b)
    return {"rho": float(result.statistic), "p_value": float(result.pvalue), "n": int(a.size)}
