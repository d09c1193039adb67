"""Honest summaries: a mean with a 95 % interval that stays inside the quantity's range, and the
aggregates across scenarios that rliable defines (Agarwal et al., NeurIPS 2021).

Per cell (one policy on one scenario) the unit is the seed: each seed's value is the mean over its
final-evaluation episodes, and `interval(values, metric)` is the percentile bootstrap of the mean
over those values, checked against the metric's bounds (`METRIC_BOUNDS`). The same function serves
episodes where a single evaluation is all there is (the references), and says so where it is
printed.

Across scenarios (`aggregate`): scores form a matrix [runs, tasks]; the interquartile mean, the
performance profile and the probability of improvement are rliable's definitions, with intervals
from the stratified bootstrap (runs resampled within each task). They are written here rather
than taken from the `rliable` package: rliable 1.2.0 would add pandas, statsmodels, arch and
seaborn to the install for about a hundred lines of numpy, and its bootstrap module does not
import with the current pandas (arch 7.2 fails at import). Tests pin these functions to their
definitions and to values rliable's own `metrics` module gives on recorded scores.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Mapping, Sequence

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
RESAMPLES = 10_000  # bootstrap resamples (rliable's default is 50,000)

METRIC_BOUNDS: dict[str, tuple[float, float]] = {
    "accuracy": (0.0, 1.0),
    "live_accuracy": (0.0, 1.0),
    "coverage": (0.0, 1.0),
    "delivery_ratio": (0.0, 1.0),
    "distance_error_m": (0.0, math.inf),
    "min_spacing_m": (0.0, math.inf),
    "collisions": (0.0, math.inf),
    "bits_per_auv_s": (0.0, math.inf),
    "load_share": (0.0, math.inf),
    "head_recovery_cycles": (0.0, math.inf),
    "env_steps": (0.0, math.inf),
    "episodes": (0.0, math.inf),
}
"""The range of each metric; a metric not listed (the return) is unbounded."""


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
        return f"{self.mean:.3f} [{self.low:.3f}, {self.high:.3f}] (95 %, n={self.n})"


def mean_ci(values, confidence: float = CONFIDENCE) -> Summary:
    """Mean and the Student-t interval of the mean; a single value gets an infinitely wide interval.
    Unbounded: kept for comparison (tests) and for quantities without a range."""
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


def _finite_within(values, low: float, high: float) -> np.ndarray:
    """The finite values as floats; a ValueError where one lies outside [low, high] (checked, not clipped)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) and (x.min() < low or x.max() > high):
        raise ValueError(f"values outside [{low}, {high}]: min {x.min()}, max {x.max()}")
    return x


def _resampled_means(x: np.ndarray, rng: np.random.Generator, resamples: int) -> np.ndarray:
    """[resamples]: the means of `resamples` draws of len(x) values from x, with replacement."""
    return x[rng.integers(0, len(x), size=(resamples, len(x)))].mean(axis=1)


def bootstrap_ci(
    values,
    low: float = -math.inf,
    high: float = math.inf,
    confidence: float = CONFIDENCE,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> Summary:
    """Mean and the percentile-bootstrap interval of the mean (Efron & Tibshirani 1993, §13.3).

    Every resampled mean is a mean of observed values, so the interval never leaves the range the
    values lie in, and never leaves [low, high] (accuracy in [0, 1], distances >= 0): the bounds
    are checked, not clipped. One value gets an infinitely wide interval, as in `mean_ci`; values
    that are all equal get a zero-width one. With few seeds (3-5) the percentile interval is
    narrower than the true 95 % (it ignores that the sample's spread is itself uncertain); it is
    what rliable and most RL papers report, and the seed count is always printed beside it."""
    x = _finite_within(values, low, high)
    n = len(x)
    if n == 0:
        return Summary(float("nan"), float("nan"), float("nan"), 0)
    mean = float(x.mean())
    if n == 1:
        return Summary(mean, -math.inf, math.inf, 1)
    rng = np.random.default_rng(seed)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(_resampled_means(x, rng, resamples), [alpha, 1.0 - alpha])
    return Summary(mean, float(max(lo, x.min())), float(min(hi, x.max())), n)


def difference_ci(
    before,
    after,
    low: float = -math.inf,
    high: float = math.inf,
    confidence: float = CONFIDENCE,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> Summary:
    """mean(after) - mean(before) with the percentile-bootstrap interval of that difference, the
    two samples resampled independently (different runs: the seeds of two scenarios are not
    paired). Each resampled difference is a difference of means of observed values, so the interval
    stays inside [min(after) - max(before), max(after) - min(before)], and so inside
    [low - high, high - low] for values in [low, high] (checked, as in `bootstrap_ci`). n is the
    smaller sample; with a single value on either side the interval is infinitely wide."""
    a, b = _finite_within(before, low, high), _finite_within(after, low, high)
    n = min(len(a), len(b))
    if n == 0:
        return Summary(float("nan"), float("nan"), float("nan"), 0)
    diff = float(b.mean() - a.mean())
    if n == 1:
        return Summary(diff, -math.inf, math.inf, 1)
    rng = np.random.default_rng(seed)
    means_a, means_b = _resampled_means(a, rng, resamples), _resampled_means(b, rng, resamples)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(means_b - means_a, [alpha, 1.0 - alpha])
    return Summary(diff, float(max(lo, b.min() - a.max())), float(min(hi, b.max() - a.min())), n)


def metric_bounds(metric: str) -> tuple[float, float]:
    """The range of `metric` (METRIC_BOUNDS); unbounded for a metric not listed."""
    return METRIC_BOUNDS.get(metric, (-math.inf, math.inf))


def interval(values, metric: str, confidence: float = CONFIDENCE) -> Summary:
    """The interval of the project: `bootstrap_ci` inside the bounds of `metric` (METRIC_BOUNDS)."""
    return bootstrap_ci(values, *metric_bounds(metric), confidence)


INTERVAL_NOTE = (
    "95 % percentile-bootstrap interval of the mean (10,000 resamples); it stays inside the "
    "quantity's range (accuracy, coverage and delivery in [0, 1], distances and counts >= 0)"
)
"""How `interval` is computed, in the words the tables and figures print."""


# ---------------------------------------------------------------------- across scenarios (rliable)

Scores = np.ndarray
"""[runs, tasks]: one score per run (seed) and task (scenario)."""


def _matrix(scores) -> np.ndarray:
    x = np.asarray(scores, dtype=float)
    if x.ndim != 2 or 0 in x.shape:
        raise ValueError(f"scores must be a non-empty [runs, tasks] matrix, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError("scores must be finite: drop the runs without a final evaluation first")
    return x


def iqm(scores: Scores) -> float:
    """Interquartile mean: the mean of the middle 50 % of all runs × tasks scores (the 25 %
    trimmed mean, rliable's `aggregate_iqm`)."""
    return float(stats.trim_mean(_matrix(scores), 0.25, axis=None))


def performance_profile(scores: Scores, taus: Sequence[float]) -> np.ndarray:
    """The score distribution of rliable: for each threshold tau, the fraction of runs × tasks
    scoring above it ([len(taus)], non-increasing in tau)."""
    x = _matrix(scores)
    return (x[:, :, None] > np.asarray(taus, dtype=float)).mean(axis=(0, 1))


def probability_of_improvement(x: Scores, y: Scores) -> float:
    """P(X > Y) of rliable: on each task, the chance that a run of X scores above a run of Y (ties
    count one half; the Mann-Whitney U statistic over n_x n_y), averaged over tasks. X and Y may
    have different run counts; their task counts must agree."""
    x, y = _matrix(x), _matrix(y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"X has {x.shape[1]} tasks and Y {y.shape[1]}: compare on the same scenarios")
    per_task = []
    for t in range(x.shape[1]):
        a, b = x[:, t][:, None], y[:, t][None, :]
        per_task.append(float((a > b).mean() + 0.5 * (a == b).mean()))
    return float(np.mean(per_task))


def _stratified_resample(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Runs resampled with replacement within each task: each column keeps its run count."""
    rows = rng.integers(0, x.shape[0], size=x.shape)
    return np.take_along_axis(x, rows, axis=0)


def stratified_bootstrap(
    statistic: Callable[..., float | np.ndarray],
    *scores: Scores,
    confidence: float = CONFIDENCE,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point estimate and percentile interval of `statistic(*scores)` under the stratified
    bootstrap (each score matrix resampled on its own, runs within tasks; rliable's
    `get_interval_estimates`). Returns (point, low, high) as arrays of the statistic's shape.
    With one run per task there is nothing to resample: the interval is infinitely wide."""
    mats = [_matrix(s) for s in scores]
    point = np.asarray(statistic(*mats), dtype=float)
    if all(m.shape[0] == 1 for m in mats):
        return point, np.full_like(point, -math.inf), np.full_like(point, math.inf)
    rng = np.random.default_rng(seed)
    draws = np.stack(
        [np.asarray(statistic(*[_stratified_resample(m, rng) for m in mats]), dtype=float) for _ in range(resamples)]
    )
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(draws, [alpha, 1.0 - alpha], axis=0)
    return point, low, high


def score_matrix(per_task: Mapping[str, Mapping[int, float]], tasks: Sequence[str]) -> tuple[np.ndarray, list[int]]:
    """[runs, tasks] from {task: {seed: score}}: the seeds present in every task, in order (a
    seed missing from one task is left out everywhere, so every column has the same runs)."""
    common = sorted(set.intersection(*(set(per_task.get(t, {})) for t in tasks))) if tasks else []
    return np.array([[per_task[t][s] for t in tasks] for s in common], dtype=float).reshape(
        len(common), len(tasks)
    ), common
