"""Honest summaries over seeds or episodes: mean and a 95 % Student-t confidence interval."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import stats


@dataclasses.dataclass(frozen=True)
class Summary:
    mean: float
    low: float
    high: float
    n: int

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2.0

    def __str__(self) -> str:
        return f"{self.mean:.3f} ± {self.half_width:.3f} (95 % CI, n={self.n})"


def mean_ci(values, confidence: float = 0.95) -> Summary:
    """Mean and the t-interval of the mean; a single value gets an infinitely wide interval."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return Summary(float("nan"), float("nan"), float("nan"), 0)
    mean = float(x.mean())
    if n == 1:
        return Summary(mean, -math.inf, math.inf, 1)
    sem = float(x.std(ddof=1) / math.sqrt(n))
    h = sem * float(stats.t.ppf(0.5 + confidence / 2.0, n - 1))
    return Summary(mean, mean - h, mean + h, n)


def bootstrap_ci(
    values,
    low: float = -math.inf,
    high: float = math.inf,
    confidence: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> Summary:
    """Mean and the percentile-bootstrap interval of the mean (Efron & Tibshirani 1993, §13.3).

    Every resampled mean is a mean of observed values, so the interval never leaves the range the
    values lie in, and never leaves [low, high] (accuracy in [0, 1], distances >= 0): the bounds
    are checked, not clipped. One value gets an infinitely wide interval, as in `mean_ci`; values
    that are all equal get a zero-width one. With few seeds (3-5) the percentile interval is
    narrower than the true 95 % (it ignores that the sample's spread is itself uncertain); it is
    what rliable and most RL papers report, and the seed count is always printed beside it."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n and (x.min() < low or x.max() > high):
        raise ValueError(f"values outside [{low}, {high}]: min {x.min()}, max {x.max()}")
    if n == 0:
        return Summary(float("nan"), float("nan"), float("nan"), 0)
    mean = float(x.mean())
    if n == 1:
        return Summary(mean, -math.inf, math.inf, 1)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, n, size=(resamples, n))].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return Summary(mean, float(max(lo, x.min())), float(min(hi, x.max())), n)
