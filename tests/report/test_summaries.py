"""`samarl summarize`: the summaries are small, and the report of the summaries is the report of
the sweep, number for number."""

import json

import numpy as np

from samarl.cli import main


def test_the_report_of_the_summaries_is_the_report_of_the_sweep(sweep_dir, report_dir, tmp_path, capsys):
    out = tmp_path / "summaries"
    assert main(["summarize", str(sweep_dir), "--out", str(out)]) == 0
    assert "8 runs summarised" in capsys.readouterr().out
    run = out / "maddpg" / "4v2-calm" / "seed0"
    kept = {"run.json", "scenario.json", "eval.jsonl", "eval_final.json", "returns.npz"}
    assert {p.name for p in run.iterdir()} - {"trajectories.npz"} == kept
    meta = json.loads((run / "run.json").read_text())
    assert meta["trainer"]["run_dir"] == "maddpg/4v2-calm/seed0"  # no path of the machine
    assert str(sweep_dir) not in "".join(p.read_text() for p in out.rglob("*.json"))
    assert not list(out.rglob("episodes.jsonl")) and not list(out.rglob("checkpoint.pt")) and not list(out.rglob("tb"))
    lines = [
        json.loads(x) for x in (sweep_dir / "maddpg" / "4v2-calm" / "seed0" / "episodes.jsonl").read_text().splitlines()
    ]
    np.testing.assert_array_equal(np.load(run / "returns.npz")["returns"], [x["return"] for x in lines])
    # one run per scale keeps its trajectories, for the report's 3-D snapshot
    assert len(list(out.rglob("trajectories.npz"))) == 1
    assert (out / "_reference" / "scripted" / "4v2-calm" / "eval_final.json").is_file()

    assert main(["report", str(out), "--out", str(tmp_path / "report")]) == 0
    ours = json.loads((tmp_path / "report" / "results.json").read_text())
    theirs = json.loads((report_dir / "results.json").read_text())
    assert ours == theirs
    # all but the title, which names the folder
    ours_md, theirs_md = ((d / "results.md").read_text().split("\n", 1) for d in (tmp_path / "report", report_dir))
    assert ours_md[0] == "# Results: sweep `summaries`" and ours_md[1] == theirs_md[1]


def test_summaries_must_go_elsewhere_than_the_sweep(sweep_dir, capsys):
    assert main(["summarize", str(sweep_dir), "--out", str(sweep_dir)]) == 2
    assert "another folder than the sweep itself" in capsys.readouterr().err


def test_complete_only_leaves_out_the_runs_still_training(sweep_dir, tmp_path, capsys):
    import shutil

    copy = tmp_path / "sweep"
    shutil.copytree(sweep_dir, copy, ignore=shutil.ignore_patterns("report", "tb", "checkpoint.pt"))
    (copy / "mappo" / "4v2-calm" / "seed1" / "eval_final.json").unlink()
    out = tmp_path / "summaries"
    assert main(["summarize", str(copy), "--out", str(out), "--complete-only"]) == 0
    assert "7 runs summarised" in capsys.readouterr().out
    assert not (out / "mappo" / "4v2-calm" / "seed1").exists() and (out / "mappo" / "4v2-calm" / "seed0").is_dir()
