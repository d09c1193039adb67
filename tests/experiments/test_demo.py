"""`samarl demo`, the README's first command, at a tiny budget: it trains, evaluates, draws, and a
second call continues instead of starting over."""

from samarl.cli import main
from samarl.experiments.demo import run_demo
from samarl.experiments.report_cells import reference_cell
from samarl.experiments.runs import read_json
from samarl.experiments.sweep_reader import load_sweep

TINY = {"episode.max_steps": 20}


def test_demo_trains_evaluates_against_the_references_and_writes_figures_and_replays(tmp_path):
    lines: list[str] = []
    out = tmp_path / "demo"
    result = run_demo(
        out, steps=64, seeds=(0, 1), num_envs=4, episodes=2, scenario_overrides=TINY, progress=False, log=lines.append
    )

    for seed in (0, 1):
        record = read_json(out / "samarl" / "4v2-calm" / f"seed{seed}" / "eval_final.json")
        assert record["checkpoint_env_steps"] >= 64 and record["episodes"] == 2
    for policy in ("scripted", "random"):
        for seed in (0, 1):  # each reference on each training seed's final-evaluation worlds
            record = read_json(out / "_reference" / policy / "4v2-calm" / f"seed{seed}" / "eval_final.json")
            assert record["policy"] == policy and record["seed"] == 2_000_000 + seed
    table = result["table"].splitlines()
    assert table[0] == "| metric | SA-MARL | scripted | random |"
    assert len(table) == 2 + 5
    # the same cells as the report: a mean over the two seeds, with the report's interval
    sweep = load_sweep(out, skip=out / "report")
    accuracy = reference_cell(sweep, "scripted", "4v2-calm", "accuracy")
    assert accuracy.over == "seeds" and len(accuracy.values) == 2
    row = next(line for line in table if line.startswith("| tracking accuracy"))
    assert row.split("|")[3].strip().startswith(f"{accuracy.summary.mean:.3f}")
    for name in (
        "replay.html",
        "replay_scripted.html",
        "convergence.png",
        "convergence.pdf",
        "report/results.md",
        "report/accuracy_polar.png",
        "report/snapshot_4v2.png",
    ):
        assert (out / name).stat().st_size > 0, name
    assert "<html" in (out / "replay.html").read_text()[:2000].lower()

    again: list[str] = []
    run_demo(
        out, steps=64, seeds=(0, 1), num_envs=4, episodes=2, scenario_overrides=TINY, progress=False, log=again.append
    )
    assert sum(line.startswith("skip samarl/4v2-calm/seed") for line in again) == 2, again


def test_demo_refuses_a_budget_below_one_batched_step(capsys):
    assert main(["demo", "--steps", "3", "--num-envs", "4", "--out", "unused"]) == 2
    assert "--steps 3 is less than one batched step" in capsys.readouterr().err


def test_the_shipped_policy_serves_exactly_the_scenario_it_was_trained_on():
    from samarl.env.factory import resolve_config
    from samarl.experiments.demo import shipped_policy
    from samarl.experiments.runs import load_policy

    path = shipped_policy(resolve_config("4v2-calm"))
    assert path is not None and (path / "checkpoint.pt").stat().st_size < 1_000_000
    algo, steps = load_policy(path)  # weights-only
    assert algo.name == "samarl" and steps == 5_242_880  # the run README names
    assert shipped_policy(resolve_config("4v2-calm", TINY)) is None
    assert shipped_policy(resolve_config("12v4-calm")) is None
