"""Comparisons at the strength of their evidence: the paired difference by seed, with its 95 % interval.

Two conditions learned on the same seeds differ, seed by seed, by d_s; the mean of the d_s and its
Student-t interval (n - 1 degrees of freedom) say how large the difference is and how sure we are of
it. The ratio's interval is the difference's interval over the control's mean (the control's own
spread left out, so it is a little narrow)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["Paired", "mean_interval", "paired", "t_quantile"]

_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
         2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
         2.045, 2.042)
"""The 0.975 quantile of Student's t for 1 to 30 degrees of freedom."""


def t_quantile(df: int) -> float:
    """t_{0.975, df}; past 30 degrees of freedom, the normal quantile with a 1/df correction."""
    if df < 1:
        return math.nan
    return _T975[df - 1] if df <= len(_T975) else 1.95996 + 2.4 / df


@dataclass(frozen=True)
class Paired:
    """A condition minus its control over the seeds both have: n, mean difference, 95 % interval."""

    n: int
    mean: float
    low: float
    high: float
    control_mean: float

    @property
    def ratio(self) -> tuple[float, float, float]:
        """(ratio, low, high): the condition's mean over the control's, with the interval."""
        c = self.control_mean
        return (1 + self.mean / c, 1 + self.low / c, 1 + self.high / c) if c else (math.nan,) * 3

    def words(self, digits: int = 2) -> str:
        """'−0.55 (−2.70 to +1.60), n = 10' and whether the interval holds 0."""
        if self.n < 2:
            return f"{self.mean:+.{digits}f} (n = {self.n}: no interval)" if self.n else "—"
        verdict = "indistinguishable" if self.low <= 0 <= self.high else ("higher" if self.low > 0 else "lower")
        return f"{self.mean:+.{digits}f} ({self.low:+.{digits}f} to {self.high:+.{digits}f}), {verdict} at n = {self.n}"


def paired(values: Mapping[int, float], control: Mapping[int, float]) -> Paired:
    """``values`` minus ``control`` (each seed -> value) over the seeds both have."""
    seeds = sorted(values.keys() & control.keys())
    d = np.array([values[s] - control[s] for s in seeds], dtype=np.float64)
    c = float(np.mean([control[s] for s in seeds])) if seeds else math.nan
    if d.size == 0:
        return Paired(0, math.nan, math.nan, math.nan, c)
    if d.size == 1:
        return Paired(1, float(d[0]), math.nan, math.nan, c)
    mean, half = mean_interval(d)
    return Paired(int(d.size), mean, mean - half, mean + half, c)


def mean_interval(values) -> tuple[float, float]:
    """The mean and the half-width of its 95 % t-interval (0 for a single value)."""
    x = np.asarray(values, dtype=np.float64)
    half = t_quantile(x.size - 1) * float(x.std(ddof=1)) / math.sqrt(x.size) if x.size > 1 else 0.0
    return float(x.mean()), half
