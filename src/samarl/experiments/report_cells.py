"""The numbers of the report: one value per seed, cells with their intervals, convergence curves.

A cell is one policy on one scenario. An algorithm's cell holds one value per complete seed (the
mean over that seed's final-evaluation episodes) and the interval over seeds; so does a reference
(scripted, random) evaluated on the worlds of each training seed, while a reference evaluated once
has its cell over the episodes of that evaluation. Intervals are
`samarl.experiments.stats.interval`: the percentile bootstrap of the mean, inside the metric's
range. A convergence curve bins and smooths each seed's training returns, then takes the mean
and the same interval over seeds per bin.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from samarl.experiments.stats import METRIC_BOUNDS, Summary, difference_ci, interval
from samarl.experiments.sweep_reader import Run, Sweep
from samarl.viz import figures
from samarl.viz.figures import Bar, Curve

TARGET_BINS = 100  # the convergence grid has about this many bins over the longest run of a panel
SMOOTH_BINS = 5  # centred moving average over this many bins
MIN_SEEDS = 2  # a convergence curve with an interval needs at least this many seeds in a bin
LAST_SHARE = 0.1  # "final training return": the mean over each seed's last 10 % of episodes
SEED_GOAL = 3  # complete seeds every cell should have ...
HEADLINE_SEEDS = 5  # ... and the headline scenarios, where the paper's claims are tested
HEADLINE_SCENARIOS = ("4v2-calm", "12v4-calm", "12v4-interfered")

# (key in MetricTracker.summarize, column title, decimals in the tables)
METRICS = (
    ("accuracy", "tracking accuracy", 3),
    ("coverage", "target coverage", 3),
    ("distance_error_m", "distance error [m]", 1),
    ("min_spacing_m", "min spacing [m]", 1),
    ("collisions", "collisions / episode", 2),
    ("delivery_ratio", "beacon delivery ratio", 3),
    ("bits_per_auv_s", "bits / AUV / s", 1),
)
DECIMALS = {key: d for key, _, d in METRICS} | {"return": 2}


def finite_mean(values) -> float:
    """The mean of a metric's finite episode values (None and NaN left out): one seed's value."""
    x = np.asarray([np.nan if v is None else v for v in values], dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else float("nan")


def seed_values(runs: list[Run], metric: str) -> dict[int, float]:
    """{seed: the mean over its final-evaluation episodes} for every complete seed with a value."""
    values = {
        r.seed: finite_mean(r.final["metrics"][metric])
        for r in runs
        if r.final is not None and metric in r.final["metrics"]
    }
    return {seed: v for seed, v in values.items() if math.isfinite(v)}


def per_seed(runs: list[Run], metric: str) -> list[float]:
    """One value per complete seed: the mean over its final-evaluation episodes."""
    return [
        finite_mean(r.final["metrics"][metric]) for r in runs if r.final is not None and metric in r.final["metrics"]
    ]


@dataclasses.dataclass(frozen=True)
class Cell:
    """A metric of one policy on one scenario: mean and 95 % interval (stats.interval) over `over`."""

    summary: Summary
    over: str  # "seeds" (algorithms) or "episodes" (references: a single evaluation)
    values: list[float]  # the per-seed (or per-episode) values the summary is of

    @property
    def bar(self) -> Bar:
        return Bar(self.summary.mean, self.summary.low, self.summary.high)


def algorithm_cell(sweep: Sweep, algorithm: str, preset: str, metric: str) -> Cell | None:
    values = per_seed(sweep.cell(algorithm, preset), metric)
    return Cell(interval(values, metric), "seeds", values) if values else None


def reference_cell(sweep: Sweep, policy: str, preset: str, metric: str) -> Cell | None:
    """Over seeds where the reference ran on the worlds of each training seed (seedS folders),
    like an algorithm; else over the episodes of its single evaluation."""
    refs = [r for r in sweep.references if r.policy == policy and r.preset == preset and metric in r.final["metrics"]]
    per_seed = sorted((r.seed, finite_mean(r.final["metrics"][metric])) for r in refs if r.seed is not None)
    if per_seed:
        values = [v for _, v in per_seed]
        return Cell(interval(values, metric), "seeds", values)
    if refs:
        values = [float("nan") if v is None else float(v) for v in refs[0].final["metrics"][metric]]
        return Cell(interval(values, metric), "episodes", values)
    return None


def reference_order(sweep: Sweep) -> list[str]:
    """scripted, random, then any other reference policy by name."""
    names = {r.policy for r in sweep.references}
    known = [n for n in figures.REFERENCE_LABELS if n in names]
    return known + sorted(names - set(known))


def table_rows(sweep: Sweep, metric: str) -> list[tuple[str, str, Cell]]:
    """(scenario, policy, cell) for every algorithm and reference with a value, in report order."""
    policies = reference_order(sweep)
    rows = []
    for preset in sweep.presets():
        for algo in sweep.algorithms():
            cell = algorithm_cell(sweep, algo, preset, metric)
            if cell is not None:
                rows.append((preset, algo, cell))
        for policy in policies:
            cell = reference_cell(sweep, policy, preset, metric)
            if cell is not None:
                rows.append((preset, policy, cell))
    return rows


def bin_width(max_episodes: int) -> int:
    return max(1, math.ceil(max_episodes / TARGET_BINS))


def binned(returns: np.ndarray, width: int) -> np.ndarray:
    """Mean return of each full bin of `width` consecutive episodes ([len // width])."""
    k = len(returns) // width
    return returns[: k * width].reshape(k, width).mean(axis=1)


def smoothed(y: np.ndarray, window: int = SMOOTH_BINS) -> np.ndarray:
    """Centred moving average; near the ends the window shrinks to the bins that exist."""
    if len(y) == 0:
        return y
    h = window // 2
    c = np.concatenate([[0.0], np.cumsum(y)])
    k = np.arange(len(y))
    lo, hi = np.maximum(k - h, 0), np.minimum(k + h + 1, len(y))
    return (c[hi] - c[lo]) / (hi - lo)


def convergence_curve(seed_returns: list[np.ndarray], width: int) -> Curve | None:
    """Bin and smooth each seed, then mean and 95 % bootstrap interval over seeds per bin. The curve ends
    at the last bin that at least MIN_SEEDS seeds reach; a single seed gives its own line, no band."""
    per = [smoothed(binned(r, width)) for r in seed_returns]
    per = [p for p in per if len(p)]
    if not per:
        return None
    if len(per) == 1:
        x = (np.arange(len(per[0])) + 0.5) * width
        return Curve(x, per[0], per[0], per[0], 1)
    n_bins = sorted((len(p) for p in per), reverse=True)[MIN_SEEDS - 1]
    summaries = [interval([p[k] for p in per if len(p) > k], "return") for k in range(n_bins)]
    x = (np.arange(n_bins) + 0.5) * width
    return Curve(
        x,
        np.array([s.mean for s in summaries]),
        np.array([s.low for s in summaries]),
        np.array([s.high for s in summaries]),
        len(per),
    )


def seed_goal(preset: str) -> int:
    """The seeds a cell should have: SEED_GOAL, HEADLINE_SEEDS on the headline scenarios."""
    return HEADLINE_SEEDS if preset in HEADLINE_SCENARIOS else SEED_GOAL


def seed_shortfalls(sweep: Sweep) -> list[str]:
    """'PRESET ALGO: k of n seeds' for every cell with fewer complete seeds than its goal."""
    out = []
    for preset, algo, runs in sweep.cells():
        complete = sum(r.final is not None for r in runs)
        if complete < seed_goal(preset):
            out.append(f"{preset} {figures.label(algo)}: {complete} of {seed_goal(preset)}")
    return out


CONVERGED_SHARE = 0.8
"""A run has converged when its in-training accuracy first reaches this share of its last one."""


def convergence_point(run: Run) -> tuple[float, float] | None:
    """(env steps, episodes) at which the run's in-training accuracy (eval.jsonl) first reaches
    CONVERGED_SHARE of its last evaluation's; an episode is one world's episode of
    `episode.max_steps` steps, so episodes = env steps / max_steps. None without evaluations or
    when the last accuracy is 0 (nothing to converge to)."""
    if len(run.curve) == 0 or run.curve[-1, 1] <= 0.0:
        return None
    steps, accuracy = run.curve[:, 0], run.curve[:, 1]
    first = steps[np.argmax(accuracy >= CONVERGED_SHARE * accuracy[-1])]
    max_steps = run.scenario.get("episode", {}).get("max_steps") or math.nan
    return float(first), float(first / max_steps)


def convergence_cells(sweep: Sweep) -> list[tuple[str, str, Cell, Cell, Cell]]:
    """(scenario, algorithm, env steps, episodes, final in-training accuracy) over seeds, for
    every cell with a run that has evaluations."""
    rows = []
    for preset, algo, runs in sweep.cells():
        points = [(convergence_point(r), r) for r in runs]
        points = [(p, r) for p, r in points if p is not None]
        if not points:
            continue
        steps = [p[0] for p, _ in points]
        episodes = [p[1] for p, _ in points]
        final = [float(r.curve[-1, 1]) for _, r in points]
        rows.append(
            (
                preset,
                algo,
                Cell(interval(steps, "env_steps"), "seeds", steps),
                Cell(interval(episodes, "episodes"), "seeds", episodes),
                Cell(interval(final, "accuracy"), "seeds", final),
            )
        )
    return rows


def interference_cells(sweep: Sweep) -> list[tuple[str, str, Cell, Cell, Summary]]:
    """(scale, algorithm, calm accuracy, interfered accuracy, interfered - calm) for every
    algorithm with final evaluations on both conditions of a scale; the change's interval is
    `difference_ci` over the two cells' seeds (independent runs)."""
    rows = []
    scales = dict.fromkeys(preset.partition("-")[0] for preset in sweep.presets())
    for scale in scales:
        for algo in sweep.algorithms():
            calm = algorithm_cell(sweep, algo, f"{scale}-calm", "accuracy")
            interfered = algorithm_cell(sweep, algo, f"{scale}-interfered", "accuracy")
            if calm is None or interfered is None:
                continue
            change = difference_ci(calm.values, interfered.values, *METRIC_BOUNDS["accuracy"])
            rows.append((scale, algo, calm, interfered, change))
    return rows
