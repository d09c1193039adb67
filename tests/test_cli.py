"""The console command: its help, the preset list, and a reader that leaves early."""

from __future__ import annotations

import subprocess
import sys

import pytest

from samarl import cli
from samarl.env.config import preset_names


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    for command in ("scenarios", "demo", "evaluate", "train", "eval", "view", "sweep", "report"):
        assert f"\n    {command}" in out


def test_scenarios_lists_every_preset_with_its_team_and_network(capsys):
    assert cli.main(["scenarios"]) == 0
    table = capsys.readouterr().out.split("\n\n")[0].splitlines()[2:]  # below the header and its rule
    assert [line.split()[0] for line in table] == preset_names()
    lines = table
    row = next(line.split() for line in lines if line.startswith("12v4-calm "))
    assert row[1:3] == ["12", "4"] and row[-1] == "acoustic"


def test_a_reader_that_leaves_early_stops_the_command_quietly():
    # The read end is closed before the command (which imports torch first) writes anything.
    proc = subprocess.Popen(
        [sys.executable, "-m", "samarl.cli", "scenarios"], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141, err.decode()
    assert b"Traceback" not in err and b"Exception ignored" not in err, err.decode()


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--algo", "samarl", "--steps", "-5"],
        ["evaluate", "--episodes", "0"],
        ["demo", "--seeds", "two"],
        ["eval", "--episodes", "-1"],
    ],
)
def test_a_count_below_one_is_refused_before_anything_runs(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    assert stop.value.code == 2
    flag, value = argv[-2], argv[-1]
    assert f"argument {flag}: expected a whole number of at least 1, got {value}" in capsys.readouterr().err.replace(
        "'", ""
    )


def test_a_bad_trainer_setting_names_the_setting_and_leaves_no_run_directory(tmp_path, capsys):
    run_dir = tmp_path / "run"
    code = cli.main(
        [
            "train",
            "--algo",
            "samarl",
            "--preset",
            "4v2",
            "--steps",
            "5",
            "--num-envs",
            "2",
            "--eval-episodes",
            "1",
            "--run-dir",
            str(run_dir),
            "--trainer-set",
            "warmup_steps=-3",
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "invalid configuration (trainer settings)" in err and "warmup_steps = -3" in err
    assert not run_dir.exists()


@pytest.mark.parametrize(
    "setting, flag",
    [
        ("eval_episodes=2", "--eval-episodes"),
        ("num_envs=4", "--num-envs"),
        ("total_env_steps=9", "--steps"),
        ("seed=3", "--seed"),
    ],
)
def test_a_trainer_setting_that_an_argument_sets_is_refused_with_the_argument(setting, flag, tmp_path, capsys):
    # Before, the worlds were built for the argument's value and the run failed after training.
    run_dir = tmp_path / "run"
    code = cli.main(
        [
            "train",
            "--algo",
            "matd3",
            "--preset",
            "4v2",
            "--steps",
            "5",
            "--num-envs",
            "2",
            "--eval-episodes",
            "1",
            "--run-dir",
            str(run_dir),
            "--trainer-set",
            setting,
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert f"trainer setting(s) {setting.split('=')[0]} cannot be overridden" in err and flag in err
    assert not run_dir.exists()


def test_resume_without_a_checkpoint_says_it_starts_a_new_run(tmp_path, capsys, monkeypatch):
    import samarl.experiments.train as train_module

    calls = []
    monkeypatch.setattr(train_module, "train", lambda *args, **kwargs: calls.append(kwargs) or {})  # the message only
    run_dir = tmp_path / "fresh"
    assert cli.main(["train", "--algo", "samarl", "--run-dir", str(run_dir), "--resume"]) == 0
    assert f"no checkpoint in {run_dir} to resume from: starting a new run there" in capsys.readouterr().err
    assert calls[0]["resume"] and calls[0]["run_dir"] == str(run_dir)
    run_dir.mkdir()
    (run_dir / "checkpoint.pt").write_bytes(b"")
    assert cli.main(["train", "--algo", "samarl", "--run-dir", str(run_dir), "--resume"]) == 0
    assert "no checkpoint" not in capsys.readouterr().err
