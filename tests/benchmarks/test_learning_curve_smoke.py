"""The learning-curve benchmark runs end to end at a tiny size, resumes, and summarises curves with
intervals inside [0, 1]; nothing here asserts a timing or a learning result."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import learning_curve  # noqa: E402

TINY = [
    "--preset",
    "4v2-calm",
    "--seeds",
    "0",
    "--steps",
    "256",
    "--num-envs",
    "4",
    "--eval-every",
    "128",
    "--eval-episodes",
    "2",
    "--set",
    "episode.max_steps=20",
    "--algo-set",
    "rollout_length=8",
    "--algo-set",
    "hidden=[16,16]",
]


def test_runs_every_algorithm_and_writes_the_curves_with_the_scripted_reference(tmp_path, capsys):
    out = tmp_path / "lc"
    result = learning_curve.main(
        [*TINY, "--algos", "samarl", "mappo", "--out", str(out), "--plot", str(tmp_path / "c.png")]
    )
    assert (tmp_path / "c.png").stat().st_size > 0
    for algo in ("samarl", "mappo"):
        curve = result["algorithms"][algo]["curve"]
        assert [p["env_step"] for p in curve] == [128, 256]
        assert all(0.0 <= p["accuracy"] <= 1.0 and p["wall_s"] > 0 for p in curve)
        assert (out / algo / "seed0" / "summary.json").exists()
    assert 0.0 <= result["scripted"][0] <= 1.0
    assert json.loads((out / "learning_curve.json").read_text())["steps"] == 256
    printed = capsys.readouterr().out
    assert "| env steps | episodes | wall min | seeds | accuracy |" in printed and "scripted controller" in printed
    # a second call keeps the finished runs
    mtime = (out / "samarl" / "seed0" / "eval.jsonl").stat().st_mtime
    learning_curve.main([*TINY, "--algos", "samarl", "--out", str(out)])
    assert (out / "samarl" / "seed0" / "eval.jsonl").stat().st_mtime == mtime


def test_summary_reports_the_first_evaluation_at_the_threshold_and_bounded_intervals():
    curves = {
        "a": {
            0: [
                {"env_step": 100, "wall_s": 60.0, "accuracy": 0.5},
                {"env_step": 200, "wall_s": 120.0, "accuracy": 0.9},
            ],
            1: [
                {"env_step": 100, "wall_s": 30.0, "accuracy": 0.95},
                {"env_step": 200, "wall_s": 90.0, "accuracy": 1.0},
            ],
        }
    }
    summary = learning_curve.summarise(curves, 0.85, episode_steps=100)["a"]
    assert summary["reach"][0] == {"env_steps": 200, "episodes": 2.0, "minutes": 2.0}
    assert summary["reach"][1]["env_steps"] == 100
    last = summary["curve"][-1]
    assert last["accuracy"] == 0.95 and 0.9 <= last["low"] <= last["high"] <= 1.0 and last["seeds"] == 2
    assert learning_curve.first_reach(curves["a"][0], 0.99, 100) is None
