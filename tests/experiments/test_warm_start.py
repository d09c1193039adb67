"""A run that starts from another run's trained policy: `init_from` in train and in a sweep grid."""

import json

import pytest
import torch

from samarl.cli import main
from samarl.env.config import ConfigError
from samarl.experiments.runs import load_policy
from samarl.experiments.sweep import plan_runs
from samarl.experiments.train import train
from samarl.viz import figures

from tiny_runs import TINY, tiny_grid

TINY_TRAIN = dict(
    total_env_steps=20,
    num_envs=2,
    eval_episodes=2,
    scenario_overrides={"episode.max_steps": 20},
    progress=False,
)


def test_a_run_on_a_larger_team_starts_from_the_policy_and_records_where_from(trained_run, tmp_path):
    run_dir = tmp_path / "six"
    train(
        "mappo",
        "6v3-calm",
        run_dir=run_dir,
        algo_overrides={**TINY["algo_set"], "critic_warmup_updates": 5},  # the 2 updates hold the actor
        trainer_overrides={"init_from": str(trained_run), "eval_interval": 0, "checkpoint_interval": 0},
        **TINY_TRAIN,
    )
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["init_from"] == {"run": str(trained_run), "preset": "4v2-calm", "env_steps": 200}
    assert meta["trainer"]["init_from"] == str(trained_run)
    source, _ = load_policy(trained_run)
    algo, _ = load_policy(run_dir)
    assert algo.spec.n_agents == 6 and source.spec.n_agents == 4
    assert torch.equal(algo.actor.log_std, source.actor.log_std)
    obs_columns = [(k, v[..., : algo.spec.obs_dim]) for k, v in algo.actor.state_dict().items()]
    for (key, ours), theirs in zip(obs_columns, source.actor.state_dict().values()):
        assert torch.equal(ours, theirs[..., : algo.spec.obs_dim]), key


def test_an_off_policy_algorithm_cannot_start_from_a_policy(trained_run, tmp_path):
    with pytest.raises(ConfigError, match="init_from: maddpg cannot start from a trained policy; .*mappo"):
        train(
            "maddpg",
            "4v2-calm",
            run_dir=tmp_path / "m",
            trainer_overrides={"init_from": str(trained_run), "warmup_steps": 0},
            **TINY_TRAIN,
        )


def test_a_grid_names_each_seeds_source_run_and_refuses_unknown_placeholders(tmp_path):
    runs = plan_runs(tiny_grid(trainer_set={"init_from": "runs/learning/{algo}/{preset}/seed{seed}"}), tmp_path)
    assert [r.trainer_set["init_from"] for r in runs] == [
        "runs/learning/mappo/4v2-calm/seed0",
        "runs/learning/mappo/4v2-calm/seed1",
    ]
    with pytest.raises(ConfigError, match=r"it may name \{algo\}, \{preset\} and \{seed\}"):
        plan_runs(tiny_grid(trainer_set={"init_from": "runs/{scale}/seed{seed}"}), tmp_path)
    with pytest.raises(ConfigError, match="init_from: maddpg cannot start from a trained policy"):
        plan_runs(tiny_grid(algos=["maddpg"], algo_set={}, trainer_set={"init_from": "x"}), tmp_path)


def test_a_runs_policy_is_evaluated_on_a_larger_team_without_training(trained_run, tmp_path, capsys):
    out = tmp_path / "zero-shot"
    args = ["eval", str(trained_run), "--preset", "6v3-calm", "--set", "episode.max_steps=20", "--episodes", "2"]
    assert main(args) == 2
    assert "evaluates the run's policy on another scenario: give --out DIR" in capsys.readouterr().err
    assert main(args + ["--out", str(out), "--no-trajectories"]) == 0
    record = json.loads((out / "eval_final.json").read_text())
    assert (record["policy"], record["scenario"], record["episodes"]) == ("mappo@4v2-calm", "6v3-calm", 2)
    assert record["checkpoint_env_steps"] == 200 and record["seed"] == 2_000_000
    assert json.loads((out / "scenario.json").read_text())["name"] == "6v3-calm"
    assert figures.label("mappo@4v2-calm") == "MAPPO (4v2-calm policy)"
    assert main(["eval", str(trained_run), "--set", "episode.max_steps=20"]) == 2
    assert "--set and --out go with --preset" in capsys.readouterr().err
