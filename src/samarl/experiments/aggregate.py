"""Across scenarios: how the algorithms compare over the whole grid, as rliable measures it.

A cell of the report is one algorithm on one scenario; here the final tracking accuracy of every
seed on every scenario forms one [seeds, scenarios] score matrix per algorithm, and
`samarl.experiments.stats` turns them into

- the interquartile mean (IQM) and the mean over seeds × scenarios, each with a 95 %
  stratified-bootstrap interval (seeds resampled within each scenario);
- the probability of improvement of SA-MARL over each baseline, P(X > Y): the chance that a
  seed of SA-MARL beats a seed of the baseline on a scenario, averaged over scenarios;
- performance profiles: the share of seeds × scenarios above each accuracy threshold.

Which runs take part (written beside the table): the scenarios SA-MARL has finished, and the
algorithms with a complete seed on every one of them, each with its seeds complete on all of them,
so that every column of a matrix holds the same seeds (rliable's layout). An algorithm that has not
finished all of those scenarios is compared apart, beside SA-MARL, over the scenarios both have
finished (`Aggregate.partial`), so that a baseline part-way through the grid neither shrinks the
comparison of the others nor is averaged over other scenarios than SA-MARL. Without SA-MARL in the
sweep, the scenarios are those every algorithm has finished. Accuracy needs no normalisation: it is
already a share in [0, 1] on every scenario.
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
    partial: dict[str, Aggregate] = dataclasses.field(default_factory=dict)
    """Algorithm -> its aggregate beside SA-MARL's over the scenarios both have finished, for the
    algorithms that have not finished every scenario of `scenarios`."""


def _estimate(point, low, high) -> Estimate:
    return float(point), float(low), float(high)


def _aggregate(
    metric: str, scores: dict[str, dict[str, list[float]]], algos: list[str], scenarios: list[str]
) -> Aggregate | None:
    """rliable's aggregates of `algos` over `scenarios` (None when no algorithm has a seed complete on all)."""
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


def across_scenarios(sweep: Sweep, metric: str = "accuracy") -> Aggregate | None:
    """The aggregates of `metric` over the scenarios SA-MARL has finished (every algorithm's, without
    SA-MARL), with the algorithms short of them compared apart; None when there is no such scenario."""
    algos = sweep.algorithms()
    scores = {a: {p: seed_values(sweep.cell(a, p), metric) for p in sweep.presets()} for a in algos}
    finished = {a: [p for p in sweep.presets() if scores[a][p]] for a in algos}
    if REFERENCE_ALGORITHM in algos:
        scenarios = finished[REFERENCE_ALGORITHM]
    else:
        scenarios = [p for p in sweep.presets() if all(p in finished[a] for a in algos)]
    if not algos or not scenarios:
        return None
    members = [a for a in algos if set(scenarios) <= set(finished[a])]
    agg = _aggregate(metric, scores, members, scenarios)
    if agg is None:
        return None
    for a in algos:
        shared = [p for p in scenarios if p in finished[a]]
        if a not in members and shared:
            pair = _aggregate(metric, scores, [REFERENCE_ALGORITHM, a], shared)
            if pair is not None and a in pair.seeds:
                agg.partial[a] = pair
    return agg


def _fmt(e: Estimate, decimals: int = 3) -> str:
    point, low, high = e
    if not (math.isfinite(low) and math.isfinite(high)):
        return f"{point:.{decimals}f}"
    return f"{point:.{decimals}f} [{low:.{decimals}f}, {high:.{decimals}f}]"


def _row(agg: Aggregate, a: str, label) -> str:
    cells = [
        label(a),
        f"{len(agg.seeds[a])} × {len(agg.scenarios)}",
        _fmt(agg.iqm[a]),
        _fmt(agg.mean[a]),
        _fmt(agg.improvement[a]) if a in agg.improvement else "—",
    ]
    return "| " + " | ".join(cells) + " |"


HEADER = [
    "| algorithm | seeds × scenarios | IQM accuracy | mean accuracy | P(SA-MARL > algorithm) |",
    "|---|---|---|---|---|",
]


def markdown(agg: Aggregate, label) -> list[str]:
    """The section of results.md: which runs, the table, what it means; then the algorithms short
    of those scenarios, each beside SA-MARL over the scenarios both have finished."""
    whose = "SA-MARL has" if REFERENCE_ALGORITHM in agg.seeds else "every algorithm has"
    lines = [
        f"Over the scenarios {whose} finished ({', '.join(agg.scenarios)}), the algorithms that have "
        "finished all of them, each with its seeds complete on all of them. IQM: the mean of the middle half "
        "of the seeds × scenarios accuracies; P(SA-MARL > X): the chance that a seed of SA-MARL is more "
        "accurate than a seed of X on a scenario, averaged over scenarios (0.5: no difference; ties count "
        "half). Intervals: 95 % stratified bootstrap (seeds resampled within each scenario; Agarwal et al., "
        "NeurIPS 2021); with one seed there is nothing to resample and no interval is given.",
        "",
        *HEADER,
        *(_row(agg, a, label) for a in agg.iqm),
    ]
    if agg.partial:
        lines += [
            "",
            "Algorithms that have not finished every one of those scenarios, each beside SA-MARL over the "
            "scenarios both have finished:",
            "",
            "| scenarios | " + HEADER[0].removeprefix("| "),
            "|---" + HEADER[1],
        ]
        for a, pair in agg.partial.items():
            where = ", ".join(pair.scenarios)
            lines += [f"| {where} " + _row(pair, b, label) for b in (REFERENCE_ALGORITHM, a)]
    return lines


__all__ = ["Aggregate", "across_scenarios", "markdown", "PROFILE_THRESHOLDS"]
