"""The tuning sweep: its decision rule, and that a finished cell is not run again."""

from __future__ import annotations

import dataclasses

import pytest

from samarl.diagnostics import tuning


def test_every_grid_holds_the_configured_value():
    for cell in tuning.GRID.values():
        assert tuning.configured_value(cell) in cell.values, cell.algorithm


@pytest.mark.parametrize(
    "finals, chosen",
    [
        # better in both seeds by more than the configured value's spread: replaces it
        ({3e-4: [-20.0, -21.0], 1e-3: [-18.0, -18.5], 3e-3: [-16.0, -16.2]}, 3e-3),
        # better on average but not in both seeds: the configured value stays
        ({3e-4: [-20.0, -21.0], 1e-3: [-18.0, -18.5], 3e-3: [-14.0, -19.0]}, 1e-3),
        # better in both seeds, but by less than the spread between the configured value's seeds
        ({3e-4: [-20.0, -21.0], 1e-3: [-17.0, -19.0], 3e-3: [-16.9, -18.9]}, 1e-3),
        # two values pass: the better one
        ({3e-4: [-15.0, -15.1], 1e-3: [-18.0, -18.5], 3e-3: [-16.0, -16.2]}, 3e-4),
    ],
)
def test_decision_rule(finals, chosen):
    assert tuning.verdict(tuning.GRID["maddpg"], finals) == chosen


def test_sweep_writes_each_run_and_skips_it_when_rerun(tmp_path, monkeypatch):
    tiny = {
        "env_steps": 200,
        "num_envs": 2,
        "warmup": 100,
        "updates_per_step": 1.0,
        "eval_interval": 200,
        "eval_episodes": 2,
    }
    cell = dataclasses.replace(tuning.GRID["maddpg"], protocol=tiny, fixed={"batch_size": 32})
    monkeypatch.setitem(tuning.GRID, "maddpg", cell)
    first = tuning.sweep(["maddpg"], (0,), tmp_path)["maddpg"]
    files = sorted(tmp_path.glob("maddpg/*/seed0.json"))
    assert [f.parent.name for f in files] == ["0.0003", "0.001", "0.003"]
    stamps = [f.stat().st_mtime_ns for f in files]

    calls = []
    monkeypatch.setattr(tuning, "run_seed", lambda *a, **k: calls.append(a))
    again = tuning.sweep(["maddpg"], (0,), tmp_path)["maddpg"]
    assert calls == [] and [f.stat().st_mtime_ns for f in files] == stamps
    assert again["final_returns"] == first["final_returns"]
    assert tuning.stored_summaries(tmp_path)["maddpg"]["chosen"] == first["chosen"]
    assert "| maddpg |" in tuning.markdown(tuning.stored_summaries(tmp_path))
