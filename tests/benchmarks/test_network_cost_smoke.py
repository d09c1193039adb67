"""The network cost benchmark still runs end to end (B = 1, a few steps); nothing asserts a timing."""

import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import network_cost  # noqa: E402


def test_both_network_kinds_are_built_and_stepped():
    envs = {kind: network_cost.stepper("4v2-calm", kind, num_envs=1, seed=0) for kind in network_cost.KINDS}
    for kind, (env, step) in envs.items():
        step()
        assert env.cfg.network.kind == kind and int(env.worlds.step_count[0]) == 1


def test_cli_prints_the_side_by_side_table_and_writes_json(tmp_path, capsys):
    threads = torch.get_num_threads()
    out = tmp_path / "network_cost.json"
    try:
        network_cost.main(
            [
                "--presets",
                "4v2-calm",
                "--batch-sizes",
                "1",
                "--repeats",
                "1",
                "--warmup",
                "1",
                "--target-s",
                "0.01",
                "--max-s",
                "1",
                "--min-steps",
                "2",
                "--markdown",
                "--json",
                str(out),
            ]
        )
    finally:
        torch.set_num_threads(threads)
    assert "acoustic / ideal |" in capsys.readouterr().out
    result = json.loads(out.read_text())["results"][0]
    assert result["num_envs"] == 1 and result["steps"] >= 2 and result["ratio"] > 0
