"""The throughput benchmark still runs end to end: every simulator, the table, the JSON, the
profile. Tiny sizes (B = 1, 2 steps); nothing here asserts a timing."""

import json
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import env_throughput, step_profile  # noqa: E402
from benchmarks.common import format_table, steps_for  # noqa: E402

TINY = env_throughput.Settings(steps=2, repeats=1, warmup=1, mpe_batch_sizes=(1,))


def test_samarl_stepper_steps_its_batch():
    stepper, episode_steps = env_throughput.samarl_stepper("4v2-calm", num_envs=2)
    stepper.step()
    assert (stepper.n_agents, stepper.num_envs) == (4, 2)
    assert episode_steps > 0 and stepper.period >= 1


def test_every_simulator_is_measured_at_the_same_agents_and_batch():
    pytest.importorskip("vmas")
    pytest.importorskip("mpe2")
    case = env_throughput.measure_case("4v2-calm", 1, TINY)
    assert set(case.measurements) == {"samarl", "samarl-ideal", "vmas", "mpe2"}
    for m in case.measurements.values():
        assert (m.n_agents, m.num_envs, m.steps, len(m.seconds)) == (4, 1, 2, 1)
        assert m.rate > 0
    row = env_throughput.table([case]).splitlines()[-1].split()
    assert row[:2] == ["4", "1"] and row[-1].endswith("×")
    cost = env_throughput.network_table([case]).splitlines()[-1].split()
    assert cost[:2] == ["4v2-calm", "1"] and cost[-1].endswith("×")


def test_the_samarl_steppers_run_the_acoustic_network_and_the_ideal_one():
    acoustic, _ = env_throughput.samarl_stepper("4v2-calm", num_envs=1)
    ideal, _ = env_throughput.samarl_stepper("4v2-calm", num_envs=1, network="ideal")
    assert (acoustic.name, ideal.name) == ("samarl", "samarl-ideal")
    assert acoustic.period == ideal.period == 20  # whole allocation periods (20 steps) and 4 s beacon cycles


def test_worker_processes_add_a_sharded_samarl_over_both_networks_and_their_table():
    pytest.importorskip("vmas")
    settings = env_throughput.Settings(steps=2, repeats=1, warmup=1, mpe_batch_sizes=(), workers=2)
    case = env_throughput.measure_case("4v2-calm", 2, settings)
    assert set(case.measurements) == {"samarl", "samarl-ideal", "vmas", "samarl-w2", "samarl-ideal-w2"}
    assert len({m.steps for name, m in case.measurements.items() if name.startswith("samarl")}) == 1  # the same steps
    row = env_throughput.workers_table([case], 2).splitlines()[-1].split()
    assert row[:2] == ["4v2-calm", "2"] and row[-1].endswith("×")
    one = env_throughput.measure_case("4v2-calm", 1, settings)  # fewer worlds than workers: left out
    assert "samarl-w2" not in one.measurements and env_throughput.workers_table([one], 2).count("\n") == 1


def test_mpe_is_left_out_beyond_its_batch_sizes():
    pytest.importorskip("vmas")
    case = env_throughput.measure_case("4v2-calm", 2, TINY)
    assert "mpe2" not in case.measurements
    assert case.ratio("mpe2") == "—"


def test_round_ratios_pair_each_round_and_the_table_counts_the_faster_rounds():
    M = env_throughput.Measurement
    case = env_throughput.Case(
        "12v4-calm",
        12,
        4,
        {
            "samarl": M("samarl", 12, 4, steps=10, seconds=[1.0, 2.0, 1.0]),  # 480, 240, 480 agent-steps/s
            "vmas": M("vmas", 12, 4, steps=5, seconds=[0.25, 0.5, 1.0]),  # 960, 480, 240
        },
    )
    assert env_throughput.round_ratios(case, "vmas", of="samarl") == pytest.approx([0.5, 0.5, 2.0])
    row = env_throughput.paired_table([case]).splitlines()[-1]
    assert "samarl" in row and "1.00×" in row and "1 of 3" in row  # mean of 0.5, 0.5, 2.0


@pytest.fixture
def keep_threads():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def test_cli_writes_the_markdown_table_and_json(tmp_path, capsys, keep_threads):
    pytest.importorskip("vmas")
    pytest.importorskip("mpe2")
    out = tmp_path / "throughput.json"
    env_throughput.main(
        ["--quick", "--batch-sizes", "1", "--steps", "2", "--threads", "1", "--markdown", "--json", str(out)]
    )
    printed = capsys.readouterr().out
    assert "| agents |" in printed and "| acoustic/ideal |" in printed and "rounds faster" in printed
    payload = json.loads(out.read_text())
    assert len(payload["cases"][0]["samarl-ideal"]["ratio_to_vmas_by_round"]) == 1
    assert payload["machine"]["threads"] == 1 and payload["machine"]["versions"]["vmas"]
    assert payload["cases"][0]["samarl"]["steps"] == 2
    assert "--quick" in payload["command"]


@pytest.mark.parametrize("network", [None, "ideal"])
def test_profile_lists_samarl_stages_python_functions_and_torch_operators(network):
    report = step_profile.profile("4v2-calm", num_envs=1, steps=2, top=5, network=network, start=4)
    assert f"over the {network or 'acoustic'} network" in report.splitlines()[0]
    assert "(2 steps from step 4)" in report.splitlines()[0]
    headings = ("samarl function (by cumulative time)", "function (by own time)", "torch operator (by self CPU time)")
    for heading in headings:
        assert f"| {heading}" in report
    stages = report.split("\n\n")[1]
    assert ("acoustic.py" in stages) == (network is None)  # the profiled step ran over that network


def test_timed_steps_cover_whole_periods_within_the_time_cap():
    assert steps_for(0.01, target_s=1.0, min_steps=1, max_s=6.0) == 100
    assert steps_for(0.16, target_s=1.0, min_steps=1, max_s=6.0, multiple_of=20) == 20
    assert steps_for(0.5, target_s=1.0, min_steps=1, max_s=6.0, multiple_of=20) == 12
    assert steps_for(30.0, target_s=1.0, min_steps=1, max_s=6.0) == 1


def test_table_right_aligns_numbers_in_markdown():
    text = format_table(["name", "rate"], [["a", "1,000"], ["bb", "5"]], markdown=True)
    assert text.splitlines()[1] == "|------|------:|"
    assert text.splitlines()[3] == "| bb   |     5 |"
