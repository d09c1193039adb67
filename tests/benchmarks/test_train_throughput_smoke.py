"""The training-throughput benchmark still runs end to end: collection and updates of an
off-policy and an on-policy algorithm beside the scripted controller, the table, the JSON.
Tiny sizes (B = 2, one step, one update); nothing here asserts a timing."""

import json
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import train_throughput  # noqa: E402

TINY = train_throughput.Settings(
    num_envs=2, batch_size=8, buffer_size=64, fill=8, repeats=1, warmup=1, steps=1, updates=1
)


def test_each_algorithm_is_timed_collecting_and_updating_beside_the_scripted_controller():
    case = train_throughput.measure_case("4v2-calm", ["maddpg", "mappo"], TINY, log=lambda line: None)
    assert list(case.results) == ["scripted", "maddpg", "mappo"]
    assert (case.n_agents, case.num_envs) == (4, 2)
    for result in case.results.values():
        assert [(r.count, r.transitions) for r in result.collect.runs] == [(1, 2)]
        assert result.collect.runs[0].cpu_seconds is not None  # in-process work is timed on both clocks
    assert not case.results["scripted"].update.runs
    maddpg, mappo = case.results["maddpg"], case.results["mappo"]
    assert [(r.count, r.transitions) for r in maddpg.update.runs] == [(1, TINY.batch_size)]
    rollout = 32 * TINY.num_envs  # MAPPO's configured rollout_length x B
    assert [(r.count, r.transitions) for r in mappo.update.runs] == [(1, rollout)]
    rows = train_throughput.table([case]).splitlines()[2:]
    assert [row.split()[1] for row in rows] == ["scripted", "maddpg", "mappo"]
    assert rows[1].split()[6] == "1.00×"  # MADDPG's update time over its own


def test_off_policy_updates_learn_from_a_buffer_of_the_algorithms_own_transitions_at_the_given_capacity():
    shared = train_throughput.Shared("4v2-calm", TINY)
    trainee = train_throughput.make_trainee("masac", "4v2-calm", shared, TINY)
    trainee.prepare(TINY)
    assert len(trainee.algo.buffer) >= TINY.fill and trainee.algo.buffer.capacity == TINY.buffer_size


def test_cli_writes_the_markdown_table_and_json(tmp_path, capsys):
    out = tmp_path / "train_throughput.json"
    threads = torch.get_num_threads()  # passed on, so the test leaves the process's thread count as it was
    train_throughput.main(
        [
            "--quick",
            "--algorithms",
            "maddpg",
            "--num-envs",
            "2",
            "--threads",
            str(threads),
            "--markdown",
            "--json",
            str(out),
        ]
    )
    assert "| preset " in capsys.readouterr().out
    payload = json.loads(out.read_text())
    assert payload["machine"]["threads"] == threads and "--quick" in payload["command"]
    algorithms = payload["cases"][0]["algorithms"]
    assert set(algorithms) == {"scripted", "maddpg"}
    assert algorithms["maddpg"]["update"][0]["count"] == 1
    again = train_throughput.main(["--from-json", str(out), "--clock", "wall"])  # the saved run, re-read
    assert again[0].results["maddpg"].update.runs[0].count == 1


def test_unknown_algorithm_is_refused():
    with pytest.raises(SystemExit):
        train_throughput.parse_args(["--algorithms", "nope"])


@pytest.mark.slow
def test_ma_a3c_is_timed_through_its_workers():
    case = train_throughput.measure_case("4v2-calm", ["maa3c"], TINY, log=lambda line: None)
    run = case.results["maa3c"].update.runs[0]
    assert run.count >= 1 and run.transitions > 0
    assert run.cpu_seconds is None  # the workers' time is not this process's: wall clock only
