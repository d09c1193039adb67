"""The contact count behind docs/performance.md's late-episode note runs; nothing asserts a timing."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import contact_load  # noqa: E402


def test_rows_count_worlds_and_vehicles_in_contact():
    rows = contact_load.contact_counts("4v2-calm", num_envs=3, steps=5, every=2)
    assert [r["step"] for r in rows] == [0, 2, 4]
    for r in rows:
        assert max(r[k] for k in contact_load.KINDS) <= r["any"] <= 3  # worlds
        assert r["any"] <= r["vehicles"] <= 3 * 4


def test_the_command_line_prints_one_line_per_sampled_step(capsys):
    assert contact_load.main(["--preset", "4v2-calm", "--num-envs", "2", "--steps", "3", "--every", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("4v2-calm, B = 2") and len(lines) == 2 + 3
