"""Mean over seeds [95 % bootstrap interval over seeds] of final evaluations, for the tables of
docs/results/README.md that no sweep report holds (policies evaluated on another scenario, and
runs of one algorithm with another reward).

    python scripts/eval_table.py "docs/results/scale/records/scale/_reference/samarl@12v4-calm/48v16-calm/seed*/eval_final.json"
    python scripts/eval_table.py --versus "A/seed*/eval_final.json" "B/seed*/eval_final.json"

Each eval_final.json is one seed's evaluation; a seed's value is the mean over its episodes
(`report_cells.finite_mean`, as the report takes it), the interval the percentile bootstrap over
seeds that the report uses (samarl.experiments.stats).
`--versus A B` compares two sets of seeds on one scenario: the accuracy of A minus that of B
(the bootstrap interval of the difference, the seeds of each resampled independently) and the
probability that a seed of A is more accurate than a seed of B (rliable's probability of
improvement, with its stratified bootstrap interval); `--metric collisions` compares another
metric the same way (then "higher" is worse).
"""

from __future__ import annotations

import argparse
import glob
import json
import signal
import sys

import numpy as np

from samarl.experiments.report_cells import finite_mean
from samarl.experiments.report_markdown import format_interval
from samarl.experiments.stats import (
    difference_ci,
    interval,
    metric_bounds,
    probability_of_improvement,
    stratified_bootstrap,
)

METRICS = ("accuracy", "collisions", "distance_error_m", "bits_per_auv_s", "load_share", "delivery_ratio")


def load(pattern: str) -> list[dict]:
    """The metrics of every eval_final.json matching `pattern`, one per seed, read once."""
    files = sorted(glob.glob(pattern))
    if not files:
        sys.exit(f"no file matches {pattern}")
    metrics = []
    for path in files:
        with open(path) as f:
            metrics.append(json.load(f)["metrics"])
    return metrics


def seed_values(records: list[dict], metric: str) -> list[float]:
    """One value per seed: the mean over its episodes with a value, as the report's cells take it."""
    return [finite_mean(r[metric]) for r in records]


def _seeds(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"


def table(patterns: list[str]) -> None:
    for pattern in patterns:
        records = load(pattern)
        print(f"{pattern}: {_seeds(len(records))}")
        for metric in METRICS:
            values = seed_values(records, metric)
            s = interval(values, metric)
            print(f"  {metric:18s} {s.mean:.3f} {format_interval(s, 3)}  ({', '.join(f'{v:.3f}' for v in values)})")


def versus(a_pattern: str, b_pattern: str, metric: str = "accuracy") -> None:
    a, b = seed_values(load(a_pattern), metric), seed_values(load(b_pattern), metric)
    d = difference_ci(b, a, *metric_bounds(metric))
    point, low, high = stratified_bootstrap(probability_of_improvement, np.array(a)[:, None], np.array(b)[:, None])
    print(f"A: {a_pattern} ({_seeds(len(a))})\nB: {b_pattern} ({_seeds(len(b))})")
    print(f"  {metric}, A - B".ljust(26) + f"{d.mean:+.3f} {format_interval(d, 3, signed=True)}")
    print(f"  P(A higher {metric})".ljust(26) + f"{float(point):.3f} [{float(low):.3f}, {float(high):.3f}]")


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("patterns", nargs="+", help="globs of eval_final.json files, one set of seeds each")
    parser.add_argument("--versus", action="store_true", help="compare the two sets given (A B)")
    parser.add_argument(
        "--metric", choices=METRICS, default="accuracy", help="what --versus compares (default accuracy)"
    )
    args = parser.parse_args(argv)
    if args.versus:
        if len(args.patterns) != 2:
            parser.error(f"--versus compares two sets of seeds, A and B; got {len(args.patterns)} patterns")
        versus(*args.patterns, metric=args.metric)
    else:
        table(args.patterns)


if __name__ == "__main__":
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `| head` ends the table quietly, as a Unix tool does
    main(sys.argv[1:])
