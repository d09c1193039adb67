"""The byte count behind docs/performance.md's traffic table runs and counts what it says; nothing asserts a timing."""

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import step_traffic  # noqa: E402


def test_an_elementwise_product_moves_its_operands_and_result_and_a_view_moves_nothing():
    a, b, rows = torch.ones(10, 4), torch.ones(4), torch.tensor([1, 2])
    with step_traffic.TrafficCounter() as counter:
        a.t()  # a view
        a * b  # reads 40 + 4 floats (b broadcast: its storage once), writes 40
        a.expand(3, 10, 4).contiguous()  # reads the 40 floats of the storage, writes 120
        a.index_select(0, rows)  # reads the 8 picked floats and the 2 indices, writes 8
    assert sum(counter.ops.values()) == 3  # the product, the copy and the selection
    assert sum(counter.bytes.values()) == 4 * (40 + 4 + 40) + 4 * (40 + 120) + (4 * 8 + 8 * 2 + 4 * 8)


def test_the_counts_of_a_step_are_the_same_on_every_run(capsys):
    runs = [step_traffic.measure("4v2-calm", num_envs=2, network=None, start=1, steps=2) for _ in range(2)]
    assert runs[0].bytes == runs[1].bytes and runs[0].ops == runs[1].ops
    assert any(stage.startswith("env/tracking_env:") for stage in runs[0].bytes)
    step_traffic.main(
        ["--preset", "4v2-calm", "--num-envs", "2", "--from", "0", "--steps", "1", "--top", "3", "--lines"]
    )
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("samarl `4v2-calm` over the acoustic network, B = 2") and "whole step" in lines[4]


def test_the_bandwidth_table_has_a_row_per_size(capsys):
    rows = step_traffic.bandwidth(sizes=(16, 64), calls=2)
    assert [r[0] for r in rows] == [16, 64] and all(x > 0 for r in rows for x in r[1:])
    step_traffic.main(["--bandwidth"])
    assert "floats per operand" in capsys.readouterr().out
