"""Checkpoints are data: damaged files end in one line naming the file and what to do, a file whose
pickle would run code is refused, and a resumed run keeps its recorded settings."""

import os
import pickle

import pytest
import torch

from samarl import checkpoint
from samarl.cli import main
from samarl.experiments.train import train


class RunsCode:
    def __reduce__(self):
        return (os.system, ("echo this ran",))


def damage(path, how):
    data = path.read_bytes()
    blobs = {
        "empty": b"",
        "truncated": data[: len(data) // 2],
        "random bytes": os.urandom(4096),
        "text": b"not a checkpoint\n",
    }
    path.write_bytes(blobs[how])


@pytest.mark.parametrize("how", ["empty", "truncated", "random bytes", "text"])
def test_a_damaged_checkpoint_is_one_line_naming_the_file_and_what_to_do(trained_run, capsys, how):
    path = trained_run / "checkpoint.pt"
    damage(path, how)
    with pytest.raises(checkpoint.CheckpointError) as info:
        checkpoint.load(path)
    message = str(info.value)
    assert str(path) in message and "\n" not in message
    assert "empty" in message if how == "empty" else "damaged or truncated" in message
    assert main(["eval", str(trained_run), "--episodes", "20"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("samarl: ") and str(path) in err and "Traceback" not in err and err.count("\n") == 1


def test_a_checkpoint_whose_pickle_would_run_code_is_refused(trained_run, capsys):
    path = trained_run / "checkpoint.pt"
    torch.save({"format": 2, "algo": RunsCode()}, path)
    with pytest.raises(checkpoint.CheckpointError, match=r"code to run on load \(posix.system\)"):
        checkpoint.load(path)
    with open(path, "wb") as fh:  # a plain pickle, not PyTorch's zip
        pickle.dump({"format": 2, "algo": RunsCode()}, fh, protocol=2)  # the protocol torch.load reads
    assert main(["eval", str(trained_run), "--episodes", "20"]) == 2
    assert "code to run on load" in capsys.readouterr().err


def test_a_training_checkpoint_loads_weights_only_and_round_trips_numpy_state(tmp_path):
    payload = {"format": 2, "rng": ("MT19937", torch.arange(3).numpy(), 1, 0, 0.0), "n": torch.ones(2)}
    checkpoint.save(payload, tmp_path / "c.pt")
    assert not list(tmp_path.glob("*.tmp"))
    torch.load(tmp_path / "c.pt", weights_only=True)  # data only
    loaded = checkpoint.load(tmp_path / "c.pt")
    assert (
        loaded["rng"][0] == "MT19937"
        and (loaded["rng"][1] == [0, 1, 2]).all()
        and torch.equal(loaded["n"], torch.ones(2))
    )
    with pytest.raises(TypeError, match=r"checkpoint\['x'\] is a RunsCode"):
        checkpoint.save({"x": RunsCode()}, tmp_path / "d.pt")


def test_resume_keeps_the_recorded_settings_and_refuses_contradicting_ones(trained_run, tmp_path):
    run = tmp_path / "run"
    common = dict(run_dir=run, eval_episodes=1, progress=False, trainer_overrides={"eval_interval": 0})
    train("mappo", "4v2-calm", total_env_steps=64, num_envs=8, algo_overrides={"rollout_length": 4}, **common)
    # Neither the worlds nor the hyperparameters repeated: the run's own are used.
    summary = train("mappo", "4v2-calm", total_env_steps=128, resume=True, **common)
    assert summary["env_steps"] == 128
    with pytest.raises(checkpoint.ConfigError, match=r"algorithm \(--algo\): the run has 'mappo', given 'samarl'"):
        train("samarl", "4v2-calm", total_env_steps=192, resume=True, **common)
    with pytest.raises(checkpoint.ConfigError, match=r"num_envs \(--num-envs\): the run has 8, given 16"):
        train("mappo", "4v2-calm", total_env_steps=192, num_envs=16, resume=True, **common)
    with pytest.raises(checkpoint.ConfigError, match=r"rollout_length: the run has 4, given 8"):
        train("mappo", "4v2-calm", total_env_steps=192, resume=True, algo_overrides={"rollout_length": 8}, **common)
    with pytest.raises(checkpoint.ConfigError, match="scenario"):
        train(
            "mappo", "4v2-calm", total_env_steps=192, resume=True, scenario_overrides={"reward.w_track": 2.0}, **common
        )
    summary = train(
        "mappo", "4v2-calm", total_env_steps=192, resume=True, algo_overrides={"rollout_length": 4}, **common
    )
    assert summary["env_steps"] == 192


def test_train_resume_from_the_command_line_needs_only_the_run_directory(tmp_path, capsys):
    run = tmp_path / "run"
    assert (
        main(
            [
                "train",
                "--algo",
                "mappo",
                "--preset",
                "4v2-calm",
                "--set",
                "reward.w_track=2.0",
                "--seed",
                "3",
                "--steps",
                "64",
                "--num-envs",
                "8",
                "--eval-episodes",
                "1",
                "--run-dir",
                str(run),
                "--algo-set",
                "rollout_length=4",
                "--trainer-set",
                "eval_interval=0",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["train", "--resume", "--run-dir", str(run), "--steps", "128"]) == 0
    assert '"env_steps": 128' in capsys.readouterr().out
    assert main(["train", "--resume", "--run-dir", str(run), "--steps", "192", "--seed", "4"]) == 2
    assert "seed (--seed): the run has 3, given 4" in capsys.readouterr().err
    assert main(["train", "--steps", "64"]) == 2
    assert "--algo is required" in capsys.readouterr().err


def test_a_slice_is_saved_as_its_rows_not_its_whole_storage(tmp_path):
    big = torch.zeros(100_000, 8)  # 3.2 MB of storage
    checkpoint.save({"rows": big[:10], "whole": torch.ones(3)}, tmp_path / "c.pt")
    assert (tmp_path / "c.pt").stat().st_size < 20_000
    back = checkpoint.load(tmp_path / "c.pt")
    assert torch.equal(back["rows"], big[:10]) and torch.equal(back["whole"], torch.ones(3))
