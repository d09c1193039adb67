"""The grid-cost benchmark runs end to end on a tiny grid and works the cost out from its own
measurements; nothing here asserts a speed."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import grid_cost  # noqa: E402

TINY = """
algos = ["mappo", "matd3"]
presets = ["4v2-calm", "4v2-interfered"]
seeds = [0, 1, 2]
steps = 1000
num_envs = 4
eval_episodes = 2
[set]
"episode.max_steps" = 10
[trainer_set]
eval_interval = 500
[per_algo.matd3]
algo_set = { batch_size = 8, buffer_size = 256 }
trainer_set = { warmup_steps = 8, updates_per_step = 1 }
"""


def test_grid_cost_measures_each_algorithm_and_sums_the_cells(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(TINY)
    out = tmp_path / "cost.json"
    assert grid_cost.main(["--grid", str(grid), "--presets", "4v2-calm", "--measure", "16", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    assert set(record["measured"]) == {"mappo", "matd3"}
    assert record["measured"]["matd3"]["4v2-calm"]["warmup_steps"] == 8
    cells = {(c["algo"], c["preset"]): c for c in record["cells"]}
    assert cells[("mappo", "4v2-interfered")]["how"] == "as 4v2-calm"
    assert cells[("mappo", "4v2-calm")]["seeds"] == 5 and cells[("mappo", "4v2-interfered")]["seeds"] == 3
    for c in record["cells"]:
        m = record["measured"][c["algo"]]["4v2-calm"]
        evals = 1000 // 500
        expected = c["seeds"] * (1000 / m["sps"] + evals * m["eval_s"]) / 3600
        assert c["core_hours"] == pytest.approx(expected)
    assert record["core_hours"] == pytest.approx(sum(c["core_hours"] for c in record["cells"]))
