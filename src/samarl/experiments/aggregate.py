"""Across scenarios: how the algorithms compare over the whole grid, as rliable measures it.

A cell of the report is one algorithm on one scenario; here the final tracking accuracy of every
seed on every scenario forms one [seeds, scenarios] score matrix per algorithm, and
`samarl.experiments.stats` turns them into

- the interquartile mean (IQM) and the mean over seeds × scenarios, each with a 95 %
  stratified-bootstrap interval (seeds resampled within each scenario);
- the probability of improvement of SA-MARL over each baseline, P(X > Y): the chance that a
  seed of SA-MARL beats a seed of the baseline on a scenario, averaged over scenarios;
- performance profiles: the share of seeds × scenarios above each accuracy threshold.

Which runs take part (written beside the table): the scenarios on which every algorithm has a
complete seed, and for each algorithm the seeds complete on all of them, so that every column of
a matrix holds the same seeds (rliable's layout). Accuracy needs no normalisation: it is already
a share in [0, 1] on every scenario.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from samarl.experiments.stats import (
    iqm,
    performance_profile,
    probability_of_improvement,
    score_matrix,
    stratified_bootstrap,
)
from samarl.experiments.report_cells import seed_values
from samarl.experiments.sweep_reader import Sweep

PROFILE_THRESHOLDS = np.linspace(0.0, 1.0, 101)
REFERENCE_ALGORITHM = "samarl"

Estimate = tuple[float, float, float]
"""(point, low, high) of a 95 % interval; infinite bounds where nothing can be resampled."""


@dataclasses.dataclass(frozen=True)
class Aggregate:
    metric: str
    scenarios: list[str]
    seeds: dict[str, list[int]]  # algorithm -> the seeds complete on every scenario
    iqm: dict[str, Estimate]
    mean: dict[str, Estimate]
    improvement: dict[str, Estimate]  # baseline -> P(SA-MARL > baseline)
    profiles: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # algorithm -> point, low, high [thresholds]


def _estimate(point, low, high) -> Estimate:
    return float(point), float(low), float(high)


def across_scenarios(sweep: Sweep, metric: str = "accuracy") -> Aggregate | None:
    """The aggregates of `metric` over the scenarios every algorithm has finished; None when no
    scenario has a complete seed of every algorithm."""
    algos = sweep.algorithms()
    scores = {a: {p: seed_values(sweep.cell(a, p), metric) for p in sweep.presets()} for a in algos}
    scenarios = [p for p in sweep.presets() if all(scores[a][p] for a in algos)]
    if not algos or not scenarios:
        return None
    matrices, seeds = {}, {}
    for a in algos:
        matrix, common = score_matrix(scores[a], scenarios)
        if common:
            matrices[a], seeds[a] = matrix, common
    if not matrices:
        return None
    iqms = {a: _estimate(*stratified_bootstrap(iqm, m)) for a, m in matrices.items()}
    means = {a: _estimate(*stratified_bootstrap(lambda s: s.mean(), m)) for a, m in matrices.items()}
    improvement = {}
    if REFERENCE_ALGORITHM in matrices:
        x = matrices[REFERENCE_ALGORITHM]
        for a, y in matrices.items():
            if a != REFERENCE_ALGORITHM:
                improvement[a] = _estimate(*stratified_bootstrap(probability_of_improvement, x, y, resamples=2_000))
    profiles = {
        a: stratified_bootstrap(lambda s: performance_profile(s, PROFILE_THRESHOLDS), m, resamples=2_000)
        for a, m in matrices.items()
    }
    return Aggregate(metric, scenarios, seeds, iqms, means, improvement, profiles)


def _fmt(e: Estimate, decimals: int = 3) -> str:
    point, low, high = e
    if not (math.isfinite(low) and math.isfinite(high)):
        return f"{point:.{decimals}f}"
    return f"{point:.{decimals}f} [{low:.{decimals}f}, {high:.{decimals}f}]"


def markdown(agg: Aggregate, label) -> list[str]:
    """The section of results.md: which runs, the table, what it means."""
    rows = []
    for a in agg.iqm:
        rows.append(
            "| "
            + " | ".join(
                [
                    label(a),
                    f"{len(agg.seeds[a])} × {len(agg.scenarios)}",
                    _fmt(agg.iqm[a]),
                    _fmt(agg.mean[a]),
                    _fmt(agg.improvement[a]) if a in agg.improvement else "—",
                ]
            )
            + " |"
        )
    return [
        f"Over the scenarios every algorithm has finished ({', '.join(agg.scenarios)}), each algorithm's "
        "seeds complete on all of them. IQM: the mean of the middle half of the seeds × scenarios "
        "accuracies; P(SA-MARL > X): the chance that a seed of SA-MARL is more accurate than a seed of X "
        "on a scenario, averaged over scenarios (0.5: no difference; ties count half). Intervals: 95 % "
        "stratified bootstrap (seeds resampled within each scenario; Agarwal et al., NeurIPS 2021); with one "
        "seed there is nothing to resample and no interval is given.",
        "",
        "| algorithm | seeds × scenarios | IQM accuracy | mean accuracy | P(SA-MARL > algorithm) |",
        "|---|---|---|---|---|",
        *rows,
    ]


__all__ = ["Aggregate", "across_scenarios", "markdown", "PROFILE_THRESHOLDS"]
