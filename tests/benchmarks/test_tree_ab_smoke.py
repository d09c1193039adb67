import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks import tree_ab  # noqa: E402


def test_both_trees_are_timed_block_by_block_and_the_worktree_is_removed(tmp_path, capsys):
    inside = tree_ab.subprocess.run(["git", "-C", str(tree_ab.REPO), "rev-parse", "HEAD"], capture_output=True)
    if inside.returncode != 0:
        pytest.skip("not a git checkout: nothing to compare with")
    out = tmp_path / "ab.json"
    result = tree_ab.main(
        [
            "--before",
            "HEAD",
            "--preset",
            "4v2-calm",
            "--num-envs",
            "2",
            "--rounds",
            "1",
            "--skip",
            "1",
            "--blocks",
            "2",
            "--markdown",
            "--json",
            str(out),
        ]
    )
    assert [len(result["times_ms"][k]) for k in ("before", "after")] == [2, 2]
    assert all(ms > 0 for v in result["times_ms"].values() for ms in v)
    assert "| after / before |" in capsys.readouterr().out
    assert json.loads(out.read_text())["summary"]["after"]["n"] == 2
    worktrees = tree_ab.subprocess.run(
        ["git", "-C", str(tree_ab.REPO), "worktree", "list"], capture_output=True, text=True
    )
    assert "before" not in worktrees.stdout


def test_summary_percentiles_of_hand_values():
    s = tree_ab.summary([5.0, 1.0, 4.0, 2.0, 3.0, 10.0, 9.0, 8.0, 7.0, 6.0])
    assert (s["min"], s["p10"], s["p25"], s["median"], s["n"]) == (1.0, 2.0, 3.0, 5.5, 10)


def test_bad_sizes_are_refused():
    with pytest.raises(SystemExit):
        tree_ab.parse_args(["--before", "HEAD", "--rounds", "0"])
