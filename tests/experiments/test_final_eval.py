"""`samarl eval`: the final evaluation of a run and of the baselines (eval_final.json, trajectories.npz)."""

import json

import numpy as np
import pytest

from samarl.algos.core.seeding import derive_seed
from samarl.cli import main
from samarl.env.config import ConfigError
from samarl.env.tracking_env import TrackingEnv
from samarl.experiments.final_eval import (
    FINAL_EVAL_SEED_OFFSET,
    check_eval_seed,
    evaluate_baseline,
    evaluate_run,
    final_eval_seed,
)
from samarl.experiments.runs import read_scenario
from samarl.experiments.train import EVAL_SEED_OFFSET

RECORDER_KEYS = {"auv_pos", "target_pos", "assignment", "alive", "ring_points", "scene", "topology", "reward", "roles"}


def read(path):
    return json.loads(path.read_text())


def test_eval_writes_the_documented_files_and_fields(trained_run, capsys):
    (trained_run / "eval_final.json").unlink()
    (trained_run / "trajectories.npz").unlink()
    assert main(["eval", str(trained_run), "--episodes", "3"]) == 0
    record = read(trained_run / "eval_final.json")
    assert set(record) == {
        "policy",
        "scenario",
        "episodes",
        "seed",
        "checkpoint_env_steps",
        "trajectories",
        "metrics",
        "summary",
    }
    assert (record["policy"], record["scenario"], record["episodes"]) == ("mappo", "4v2-calm", 3)
    assert record["checkpoint_env_steps"] == 200 and record["trajectories"] is True
    assert {
        "accuracy",
        "coverage",
        "distance_error_m",
        "min_spacing_m",
        "collisions",
        "delivery_ratio",
        "bits_per_auv_s",
    } <= set(record["metrics"])
    for name, values in record["metrics"].items():
        assert len(values) == 3
        s = record["summary"][name]
        assert set(s) == {"mean", "lo", "hi", "n"} and s["n"] == 3
        assert s["mean"] == pytest.approx(np.mean(values))
        assert s["lo"] <= s["mean"] <= s["hi"]
    with np.load(trained_run / "trajectories.npz") as traj:
        assert set(traj.files) == RECORDER_KEYS
        assert traj["auv_pos"].shape == (21, 3, 4, 3)  # [T+1, episodes, AUVs, xyz]
    out = capsys.readouterr().out
    assert "mappo policy on 4v2-calm, 3 episodes, seed 2000000" in out and "accuracy" in out


def test_final_evaluation_worlds_differ_from_training_and_in_training_evaluation(trained_run):
    record = read(trained_run / "eval_final.json")
    assert record["seed"] == final_eval_seed(0) == FINAL_EVAL_SEED_OFFSET
    cfg = read_scenario(trained_run)
    final = np.load(trained_run / "trajectories.npz")["auv_pos"][0]  # [episodes, N, 3] launch positions
    training = TrackingEnv(cfg, num_envs=2, seed=0)  # as train() builds and resets it
    training.reset(seed=derive_seed(0, 3))
    in_training = TrackingEnv(cfg, num_envs=2, seed=EVAL_SEED_OFFSET)
    in_training.reset(seed=EVAL_SEED_OFFSET)
    for other in (training, in_training):
        launch = other.worlds.auv.pos.numpy()
        assert not any(np.allclose(f, o) for f in final for o in launch)


@pytest.mark.parametrize("seed", [0, derive_seed(0, 3), EVAL_SEED_OFFSET])
def test_an_evaluation_seed_the_run_used_itself_is_refused(seed):
    with pytest.raises(ConfigError, match=f"evaluation seed {seed} is .* of this run"):
        check_eval_seed(seed, 0)


def test_evaluation_is_deterministic_and_a_seed_changes_the_worlds(trained_run):
    first = evaluate_run(trained_run, episodes=2, trajectories=False, progress=False)
    again = evaluate_run(trained_run, episodes=2, trajectories=False, progress=False)
    other = evaluate_run(trained_run, episodes=2, seed=7, trajectories=False, progress=False)
    assert first["metrics"] == again["metrics"]
    assert first["metrics"]["distance_error_m"] != other["metrics"]["distance_error_m"]


def test_no_trajectories_removes_the_recording_of_an_earlier_evaluation(trained_run):
    assert (trained_run / "trajectories.npz").exists()
    assert main(["eval", str(trained_run), "--episodes", "2", "--no-trajectories"]) == 0
    assert not (trained_run / "trajectories.npz").exists()
    assert read(trained_run / "eval_final.json")["trajectories"] is False


def test_the_scripted_baseline_is_written_in_the_same_format(tmp_path, trained_run):
    out = tmp_path / "scripted"
    assert (
        main(
            [
                "eval",
                "--policy",
                "scripted",
                "--preset",
                "4v2-calm",
                "--set",
                "episode.max_steps=20",
                "--episodes",
                "2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    record = read(out / "eval_final.json")
    learned = read(trained_run / "eval_final.json")
    assert set(record) == set(learned) and set(record["metrics"]) == set(learned["metrics"])
    assert (record["policy"], record["checkpoint_env_steps"], record["seed"]) == ("scripted", 0, FINAL_EVAL_SEED_OFFSET)
    assert read_scenario(out) == read_scenario(trained_run)
    assert (out / "trajectories.npz").exists()


def test_a_baseline_on_a_run_uses_its_scenario_and_its_final_evaluation_worlds(tmp_path, trained_run):
    cfg = read_scenario(trained_run)
    random_eval = evaluate_baseline(
        "random", tmp_path / "random", cfg, episodes=2, seed=final_eval_seed(0), progress=False
    )
    assert (
        main(["eval", str(trained_run), "--policy", "random", "--episodes", "2", "--out", str(tmp_path / "cli")]) == 0
    )
    assert read(tmp_path / "cli" / "eval_final.json")["metrics"] == random_eval["metrics"]
    learned = np.load(trained_run / "trajectories.npz")["auv_pos"][0]
    assert np.array_equal(np.load(tmp_path / "random" / "trajectories.npz")["auv_pos"][0], learned)


def test_a_baseline_is_never_written_over_a_training_run(trained_run, capsys):
    assert main(["eval", "--policy", "scripted", "--out", str(trained_run), "--episodes", "2"]) == 2
    assert "is a training run" in capsys.readouterr().err


def test_eval_of_a_directory_without_a_checkpoint_names_what_is_missing(tmp_path, trained_run, capsys):
    (trained_run / "checkpoint.pt").unlink()
    assert main(["eval", str(trained_run)]) == 2
    assert "checkpoint.pt does not exist" in capsys.readouterr().err
    assert main(["eval", str(tmp_path / "nothing")]) == 2
    assert "run.json does not exist" in capsys.readouterr().err


def test_unknown_baseline_policy_is_refused(capsys):
    with pytest.raises(SystemExit):
        main(["eval", "--policy", "greedy", "--out", "x"])
    assert "invalid choice: 'greedy'" in capsys.readouterr().err
