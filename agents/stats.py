"""Summary statistics: mean with a Student-t 95 % confidence interval."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

__all__ = ["Estimate", "mean_ci"]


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
