"""Mean over seeds [95 % bootstrap interval over seeds] of final evaluations, for the tables of
docs/results/README.md that no sweep report holds (policies evaluated on another scenario).

    python scripts/eval_table.py "docs/results/scale/records/scale/_reference/samarl@12v4-calm/48v16-calm/seed*/eval_final.json"

Each eval_final.json is one seed's evaluation; a seed's value is the mean over its episodes, the
interval the percentile bootstrap over seeds that the report uses (samarl.experiments.stats).
"""

from __future__ import annotations

import glob
import json
import sys

import numpy as np

from samarl.experiments.stats import interval

METRICS = ("accuracy", "collisions", "distance_error_m", "bits_per_auv_s", "load_share", "delivery_ratio")


def main(patterns: list[str]) -> None:
    for pattern in patterns:
        files = sorted(glob.glob(pattern))
        if not files:
            sys.exit(f"no file matches {pattern}")
        print(f"{pattern}: {len(files)} seeds")
        for metric in METRICS:
            values = []
            for path in files:
                with open(path) as f:
                    episodes = [v for v in json.load(f)["metrics"][metric] if v is not None]
                values.append(float(np.mean(episodes)))
            s = interval(values, metric)
            print(f"  {metric:18s} {s.mean:.3f} [{s.low:.3f}, {s.high:.3f}]  ({', '.join(f'{v:.3f}' for v in values)})")


if __name__ == "__main__":
    main(sys.argv[1:])
