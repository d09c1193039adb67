"""The iteration-time benchmark runs at a tiny size and times every part; nothing asserts a speed."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import train_iteration  # noqa: E402


def test_every_part_of_an_iteration_is_timed():
    rows = train_iteration.measure(
        "samarl",
        "4v2-calm",
        2,
        2,
        overrides={"rollout_length": 4, "hidden": [16, 16]},
        scenario={"episode.max_steps": 20},
    )
    assert len(rows) == 2 and all(set(row) == set(train_iteration.PARTS) for row in rows)
    assert all(value > 0 for row in rows for value in row.values())
