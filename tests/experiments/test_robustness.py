"""`samarl robustness`: the conditions as valid configuration, the LC-AUV recovery time, the table
over seeds with bounded intervals, and a stopped command continuing where it stopped."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from samarl.cli import main
from samarl.env.config import ConfigError, load_config
from samarl.experiments import robustness as rb
from samarl.perception.sonar import detection_probability


@pytest.mark.parametrize("preset", ["4v2-calm", "12v4-interfered"])
def test_every_condition_is_a_valid_scenario_and_changes_it(preset):
    cfg = load_config(preset)
    conds = rb.conditions(cfg)
    assert conds[0].key == rb.NOMINAL_KEY and len({c.key for c in conds}) == len(conds)
    for cond in conds[1:]:
        changed = load_config(cfg, cond.overrides)
        assert changed.model_dump() != cfg.model_dump() or cond.level == cfg.name.split("-")[1], cond.key
    followers = next(c for c in conds if c.group == "a follower dies")
    assert followers.overrides["episode.failed_followers"] == cfg.episode.n_auvs // 4


def test_the_halved_detection_range_halves_the_range_of_even_odds():
    cfg = load_config("4v2-calm")
    cond = next(c for c in rb.conditions(cfg) if c.level == "detection range halved")
    weak = load_config(cfg, cond.overrides).perception.active
    r = torch.linspace(1.0, 400.0, 40_000, dtype=torch.float64)
    half_range = lambda active: float(r[(detection_probability(r, active) >= 0.5).nonzero().max()])  # noqa: E731
    assert half_range(weak) == pytest.approx(0.5 * half_range(cfg.perception.active), rel=0.01)


def test_head_recovery_counts_cycles_until_every_cluster_with_a_live_member_has_a_live_head():
    # 2 clusters of 2 (AUVs 0, 1 and 2, 3), 1 s steps, 4 s cycles; the fault kills head 0 after frame 2.
    T, cluster = 12, np.array([0, 0, 1, 1])
    roles = np.zeros((T, 2, 4), dtype=np.int64)
    alive = np.ones((T, 2, 4), dtype=bool)
    roles[:, :, 0] = roles[:, :, 2] = 1
    alive[3:, :, 0] = False
    roles[9:, 0, 1] = 1  # world 0: AUV 1 takes over at frame 9, six steps after the fault
    roles[3:, 1, 0] = 0  # world 1: never
    out = rb.head_recovery_cycles(roles, alive, cluster, fault_frame=3, dt_s=1.0, cycle_s=4.0)
    assert out[0] == pytest.approx(1.5) and np.isnan(out[1])
    alive[3:, 1, 1] = False  # world 1's cluster 0 has no live member left: nothing to recover
    assert rb.head_recovery_cycles(roles, alive, cluster, 3, 1.0, 4.0)[1] == 0.0


ALL_CONDITIONS = rb.conditions


def _table_subset(cfg):
    keep = ("nominal", "packet loss, uniform: 30%", "the LC-AUV dies")
    return [c for c in ALL_CONDITIONS(cfg) if c.key.startswith(keep)]


def test_the_command_writes_the_table_and_continues_where_it_stopped(sweep_copy, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(rb, "conditions", _table_subset)
    runs = [str(sweep_copy / "mappo" / "4v2-calm" / f"seed{s}") for s in (0, 1)]
    out = tmp_path / "robust"
    assert main(["robustness", *runs, "--out", str(out), "--episodes", "2"]) == 0
    printed = capsys.readouterr().out
    assert "mappo on 4v2-calm (2 seeds)" in printed and "scripted on 4v2-calm (2 seeds)" in printed
    result = json.loads((out / "robustness.json").read_text())
    assert [b["label"] for b in result["policies"]] == ["mappo", "scripted"]
    for block in result["policies"]:
        assert block["seeds"] == [0, 1] and len(block["goals"]) == 2
        nominal = block["rows"][rb.NOMINAL_KEY]
        assert nominal["accuracy_drop"]["mean"] == 0.0 and nominal["accuracy"]["seeds"] == 2
        for row in block["rows"].values():
            acc = row["accuracy"]
            assert 0.0 <= acc["low"] <= acc["mean"] <= acc["high"] <= 1.0
        head = next(v for k, v in block["rows"].items() if k.startswith("the LC-AUV dies"))
        assert head["head_recovery_cycles"]["mean"] >= 0.0 and head["live_accuracy"]["mean"] >= head["accuracy"]["mean"]
    table = (out / "robustness.md").read_text()
    assert "| packet loss, uniform | 30% |" in table and "samarl robustness" in table
    assert len(list((out / "robustness").glob("*.json"))) == 12

    def refuse(job):
        raise AssertionError(f"evaluated again: {job['key']}")

    monkeypatch.setattr(rb, "evaluate_condition", refuse)
    (out / "robustness.md").unlink()
    assert main(["robustness", *runs, "--out", str(out), "--episodes", "2"]) == 0  # every evaluation on disk
    assert (out / "robustness.md").read_text() == table


def test_two_runs_of_one_seed_are_refused(sweep_copy, tmp_path):
    run = str(sweep_copy / "mappo" / "4v2-calm" / "seed0")
    with pytest.raises(ConfigError, match="both mappo seed 0"):
        rb.robustness([run, run], tmp_path / "x")


def test_a_run_trained_under_faults_is_its_own_policy_evaluated_without_them(sweep_copy, tmp_path):
    import shutil

    plain = sweep_copy / "mappo" / "4v2-calm" / "seed0"
    faulty = tmp_path / "faulty" / "seed0"
    shutil.copytree(plain, faulty)
    scenario = json.loads((faulty / "scenario.json").read_text())
    scenario["episode"].update(failed_followers=1, fail_at_step=10, fault_share=0.5)
    (faulty / "scenario.json").write_text(json.dumps(scenario))
    groups = rb._policy_groups([str(plain), str(faulty)])
    assert [g["label"] for g in groups] == ["mappo", "mappo trained under faults", "scripted"]
    assert groups[1]["scenario"] == groups[0]["scenario"]  # the same nominal world: one scripted reference
    assert groups[1]["scenario"].episode.failed_followers == 0 and groups[1]["scenario"].episode.fault_share == 1.0
