"""`samarl sweep`: the grid, the results layout, skipping complete runs, resuming killed ones, failures."""

import json
import os

import pytest

from samarl.cli import main
from samarl.env.config import ConfigError
from samarl.experiments.sweep import execute_run, load_grid, parse_seeds, plan_runs, sweep
from samarl.experiments.train import train

from tiny_runs import TINY, run_files, tiny_grid

RUN_FILES = [
    "checkpoint.pt",
    "episodes.jsonl",
    "eval.jsonl",
    "eval_final.json",
    "progress.json",
    "run.json",
    "scenario.json",
    "tb/<events>",
    "trajectories.npz",
]
LEAVES = ["mappo/4v2-calm/seed0", "mappo/4v2-calm/seed1"]


def read(path):
    return json.loads(path.read_text())


def leaves(sweep_dir):
    return sorted(str(p.parent.relative_to(sweep_dir)) for p in sweep_dir.rglob("run.json"))


def sweep_quietly(grid, out, **kw):
    lines: list[str] = []
    return sweep(grid, out, workers=2, progress=False, log=lines.append, **kw), lines


def test_a_sweep_trains_and_evaluates_every_run_of_the_grid(local_sweep):
    out, result, _ = local_sweep
    assert [(o.run, o.status, o.env_steps) for o in result.outcomes] == [
        ("mappo/4v2-calm/seed0", "trained", 200),
        ("mappo/4v2-calm/seed1", "trained", 200),
    ]
    assert leaves(out) == LEAVES
    for leaf in LEAVES:
        assert run_files(out / leaf) == RUN_FILES
        run = read(out / leaf / "run.json")
        assert (run["algorithm"], run["preset"], run["trainer"]["total_env_steps"]) == ("mappo", "4v2-calm", 200)
        assert run["algorithm_config"]["rollout_length"] == 10
        assert read(out / leaf / "scenario.json")["episode"]["max_steps"] == 20
        final = read(out / leaf / "eval_final.json")
        assert (final["checkpoint_env_steps"], final["episodes"]) == (200, 2)
    seeds = [read(out / leaf / "eval_final.json")["seed"] for leaf in LEAVES]
    assert seeds == [2_000_000, 2_000_001]
    record = read(out / "sweep.json")
    assert record["grid"]["algos"] == ["mappo"] and record["grid"]["set"] == {"episode": {"max_steps": 20}}
    assert [(r["path"], r["status"]) for r in record["runs"]] == [(leaf, "trained") for leaf in LEAVES]


def test_a_second_invocation_skips_the_complete_runs(sweep_copy):
    mtimes = {leaf: os.stat(sweep_copy / leaf / "checkpoint.pt").st_mtime_ns for leaf in LEAVES}
    result, lines = sweep_quietly(tiny_grid(), sweep_copy)
    assert [o.status for o in result.outcomes] == ["skipped", "skipped"]
    assert "skip mappo/4v2-calm/seed0: complete (200 env steps)" in lines
    assert "2 runs in" in lines[-1] and "2 complete, 0 to run" in lines[-1]
    assert {leaf: os.stat(sweep_copy / leaf / "checkpoint.pt").st_mtime_ns for leaf in LEAVES} == mtimes


def test_sweep_json_keeps_the_wall_times_and_the_runs_of_earlier_invocations(sweep_copy):
    trained = {r["path"]: r["seconds"] for r in read(sweep_copy / "sweep.json")["runs"]}
    assert all(isinstance(s, float) and s > 0 for s in trained.values()), trained
    sweep_quietly(tiny_grid(seeds=[1]), sweep_copy)  # seed 1 only: skipped; seed 0 not in this grid
    after = {r["path"]: (r["status"], r["seconds"]) for r in read(sweep_copy / "sweep.json")["runs"]}
    assert after == {LEAVES[0]: ("trained", trained[LEAVES[0]]), LEAVES[1]: ("skipped", trained[LEAVES[1]])}


def test_a_run_killed_midway_is_resumed_to_the_same_result(sweep_copy, local_sweep):
    leaf = sweep_copy / LEAVES[0]
    for p in leaf.rglob("*"):
        if p.is_file():
            p.unlink()
    # The run as a kill after its checkpoint at 100 env steps leaves it (plus a half-written line).
    train(
        "mappo",
        "4v2-calm",
        seed=0,
        run_dir=leaf,
        total_env_steps=100,
        num_envs=2,
        eval_episodes=2,
        scenario_overrides=TINY["scenario_set"],
        algo_overrides=TINY["algo_set"],
        trainer_overrides=TINY["trainer_set"],
        progress=False,
    )
    with open(leaf / "episodes.jsonl", "a") as fh:
        fh.write('{"env_step": 150, "epis')
    before = (leaf / "episodes.jsonl").read_text().splitlines()[:-1]
    (first_events,) = (leaf / "tb").iterdir()
    result, _ = sweep_quietly(tiny_grid(), sweep_copy)
    assert [o.status for o in result.outcomes] == ["resumed", "skipped"]
    final = read(leaf / "eval_final.json")
    assert final["checkpoint_env_steps"] == 200
    lines = (leaf / "episodes.jsonl").read_text().splitlines()
    assert lines[: len(before)] == before and all(json.loads(line) for line in lines)  # the torn line is gone
    assert first_events.exists()  # continued in place, not started over
    uninterrupted = read(local_sweep[0] / LEAVES[0] / "eval_final.json")
    assert final["metrics"] == uninterrupted["metrics"]


def test_a_run_without_its_final_evaluation_is_evaluated_again(sweep_copy):
    (sweep_copy / LEAVES[1] / "eval_final.json").unlink()
    result, _ = sweep_quietly(tiny_grid(), sweep_copy)
    assert [o.status for o in result.outcomes] == ["skipped", "resumed"]
    assert read(sweep_copy / LEAVES[1] / "eval_final.json")["checkpoint_env_steps"] == 200


def test_a_run_killed_before_its_first_checkpoint_starts_afresh(sweep_copy):
    leaf = sweep_copy / LEAVES[0]
    (leaf / "checkpoint.pt").unlink()
    (leaf / "eval_final.json").unlink()
    (leaf / "episodes.jsonl").write_text('{"env_step": 999999, "stale": true}\n')
    result, _ = sweep_quietly(tiny_grid(), sweep_copy)
    assert [o.status for o in result.outcomes] == ["trained", "skipped"]
    assert "stale" not in (leaf / "episodes.jsonl").read_text()


def test_a_larger_budget_extends_the_runs(sweep_copy):
    result, _ = sweep_quietly(tiny_grid(steps=240, seeds=[0]), sweep_copy)
    assert [(o.status, o.env_steps) for o in result.outcomes] == [("resumed", 240)]
    assert read(sweep_copy / "sweep.json")["grid"]["steps"] == 240


def test_a_failed_run_is_reported_and_the_sweep_goes_on(sweep_copy, capsys):
    for leaf in LEAVES:
        (sweep_copy / leaf / "eval_final.json").unlink()
    (sweep_copy / LEAVES[0] / "checkpoint.pt").write_bytes(b"not a checkpoint")
    args = [
        "sweep",
        "--out",
        str(sweep_copy),
        "--algos",
        "mappo",
        "--presets",
        "4v2-calm",
        "--seeds",
        "0,1",
        "--steps",
        "200",
        "--num-envs",
        "2",
        "--eval-episodes",
        "2",
        "--set",
        "episode.max_steps=20",
        "--algo-set",
        "rollout_length=10",
        "--algo-set",
        "ppo_epochs=2",
        "--trainer-set",
        "eval_interval=0",
        "--trainer-set",
        "checkpoint_interval=0",
        "--workers",
        "2",
        "--no-progress",
    ]
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "FAILED mappo/4v2-calm/seed0" in out and "Traceback" in out
    assert "resumed mappo/4v2-calm/seed1: 200 env steps" in out
    assert "1 of 2 runs failed: mappo/4v2-calm/seed0" in out
    runs = read(sweep_copy / "sweep.json")["runs"]
    assert [r["status"] for r in runs] == ["failed", "resumed"] and runs[0]["error"]
    assert (sweep_copy / LEAVES[1] / "eval_final.json").exists()


def test_execute_run_reports_an_error_as_an_outcome(tmp_path):
    (spec,) = plan_runs(tiny_grid(seeds=[0]), tmp_path)
    (tmp_path / spec.algo / spec.preset / "seed0").mkdir(parents=True)
    (tmp_path / spec.algo / spec.preset / "seed0" / "checkpoint.pt").write_text("garbage")
    outcome = execute_run(spec)
    assert outcome.status == "failed" and "Traceback" in outcome.error


# ------------------------------------------------------------------ bad grids fail before any run


@pytest.mark.parametrize(
    "flags, message",
    [
        (
            ["--algos", "mappo,qmix"],
            "unknown algorithm 'qmix'; allowed: dsbm, maa3c, maac, maddpg, mappo, masac, matd3, samarl",
        ),
        (["--presets", "4v2-calm,5v5-calm"], "unknown preset '5v5-calm'; allowed: 4v2-calm"),
        (["--seeds", ""], "the grid has no seeds"),
        (["--seeds", "0,x"], "seed 'x' is not an integer"),
        (["--seeds", "0,0"], "seeds lists 0 more than once"),
        (["--seeds", "-1"], "seed -1 is outside 0 to 999999"),
        (["--algos", ""], "the grid has no algorithms"),
        (["--presets", "4v2,4v2-calm"], "presets '4v2' and '4v2-calm' are the same preset '4v2-calm'"),
        (["--algo-set", "batch_size=64"], "invalid mappo configuration"),
        (["--trainer-set", "warmup_steps=100"], "mappo learns on-policy and cannot start with random warm-up actions"),
        (["--trainer-set", "num_envs=4"], "trainer_set may not set num_envs"),
        (["--trainer-set", "eval_intervall=5"], "eval_intervall: unknown key"),
        (["--steps", "0"], "steps = 0: Input should be greater than or equal to 1"),
        (["--set", "episode.max_stepz=3"], "episode.max_stepz: unknown key"),
        (["--workers", "0"], "workers must be at least 1, got 0"),
        (["--address", "auto"], "--address 'auto' is for the ray backend"),
    ],
)
def test_a_bad_grid_fails_with_a_clear_message_before_any_run(tmp_path, capsys, flags, message):
    out = tmp_path / "sweep"
    base = {"--algos": "mappo", "--presets": "4v2-calm", "--seeds": "0", "--steps": "200"}
    for flag, value in zip(flags[::2], flags[1::2]):
        base[flag] = value
    args = ["sweep", "--out", str(out), "--no-progress"] + [x for kv in base.items() for x in kv]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_a_grid_file_gives_the_grid_and_flags_replace_its_values(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text(
        'algos = ["maddpg", "mappo"]\npresets = ["4v2-calm"]\nseeds = [0, 1, 2]\nsteps = 5000\n'
        '[set]\n"episode.max_steps" = 50\n'
        "[per_algo.maddpg.algo_set]\nbatch_size = 64\n"
        "[per_algo.maddpg.trainer_set]\nwarmup_steps = 100\n"
    )
    grid = load_grid(path, seeds=parse_seeds("4"), scenario_set={"reward.w_track": 2.0})
    runs = plan_runs(grid, tmp_path / "sweep")
    assert [r.name for r in runs] == ["maddpg/4v2-calm/seed4", "mappo/4v2-calm/seed4"]
    maddpg, mappo = runs
    assert maddpg.algo_set == {"batch_size": 64} and maddpg.trainer_set == {"warmup_steps": 100}
    assert mappo.algo_set == {} and mappo.trainer_set == {}
    assert maddpg.scenario_set == {"episode": {"max_steps": 50}, "reward": {"w_track": 2.0}}
    assert maddpg.steps == 5000 and maddpg.run_dir == str(
        (tmp_path / "sweep" / "maddpg" / "4v2-calm" / "seed4").resolve()
    )


def test_a_grid_file_with_an_unknown_key_names_it(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text('algos = ["mappo"]\npresets = ["4v2"]\nseeds = [0]\nepisodes = 3\n')
    with pytest.raises(ConfigError, match="episodes: unknown key; allowed keys here: algo_set, algos, eval_episodes"):
        load_grid(path)


def test_an_unknown_key_inside_an_algorithms_overrides_lists_the_keys_allowed_there(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text('algos = ["maddpg"]\npresets = ["4v2"]\nseeds = [0]\n[per_algo.maddpg]\nalgoset = {}\n')
    with pytest.raises(
        ConfigError, match=r"per_algo\.maddpg\.algoset: unknown key; allowed keys here: algo_set, trainer_set$"
    ):
        load_grid(path)


def test_the_paper_grid_is_valid_and_has_144_runs(tmp_path):
    paper = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "grids", "paper.toml")
    runs = plan_runs(load_grid(paper), tmp_path)
    assert len(runs) == 8 * 6 * 3
    assert {r.algo for r in runs} == {"samarl", "maddpg", "matd3", "masac", "maac", "dsbm", "mappo", "maa3c"}
    assert {r.preset for r in runs} == {f"{s}-{c}" for s in ("4v2", "6v3", "12v4") for c in ("calm", "interfered")}


def test_other_run_settings_on_an_existing_sweep_directory_are_refused(sweep_copy):
    with pytest.raises(ConfigError, match="num_envs: 2 then, 4 now"):
        sweep_quietly(tiny_grid(num_envs=4), sweep_copy)


def test_an_algorithms_own_settings_are_refused_only_where_it_has_runs(sweep_copy):
    from samarl.experiments.sweep import AlgoOverrides

    # MAPPO ran here: its settings define its run directories.
    changed = tiny_grid().model_copy(update={"per_algo": {"mappo": AlgoOverrides(algo_set={"value_clip_eps": 0.1})}})
    with pytest.raises(ConfigError, match="per_algo"):
        sweep_quietly(changed, sweep_copy)
    # MATD3 has no run here yet: its settings may change before its first run.
    grid = tiny_grid().model_copy(update={"per_algo": {"matd3": AlgoOverrides(algo_set={"gamma": 0.9})}})
    sweep_quietly(grid, sweep_copy)
    recorded = json.loads((sweep_copy / "sweep.json").read_text())["grid"]["per_algo"]
    assert recorded["matd3"]["algo_set"] == {"gamma": 0.9}


def test_a_run_in_progress_is_shown_with_its_steps_latest_accuracy_and_time_left(local_sweep, tmp_path):
    from samarl.experiments.sweep import progress_line

    out, _, _ = local_sweep
    spec = plan_runs(tiny_grid(), out)[0]
    progress = json.loads((out / "mappo" / "4v2-calm" / "seed0" / "progress.json").read_text())
    assert progress["env_steps"] == progress["total_env_steps"] == 200 and "accuracy_mean" in progress["last_eval"]
    line = progress_line(spec)
    assert (
        line.startswith("  mappo/4v2-calm/seed0: 200/200 env steps (100 %), accuracy ")
        and "min of training left" in line
    )
    fresh = plan_runs(tiny_grid(), tmp_path / "new")[0]
    assert progress_line(fresh).endswith(": starting")
