"""`samarl export`: a run's policy alone, small, loaded weights-only, acting as the run did."""

import pickle

import pytest
import torch

from samarl.checkpoint import CheckpointError
from samarl.cli import main
from samarl.experiments.final_eval import evaluate_run
from samarl.experiments.runs import RunError, export_policy, load_policy


def test_the_exported_policy_acts_as_the_run_and_evaluates_alike(trained_run, tmp_path):
    out = export_policy(trained_run, tmp_path / "policy")
    payload = torch.load(out / "checkpoint.pt", weights_only=True)  # tensors and plain data only
    assert set(payload) == {"format", "counters", "algo"}
    assert (out / "checkpoint.pt").stat().st_size < (trained_run / "checkpoint.pt").stat().st_size
    run_algo, steps = load_policy(trained_run)
    policy_algo, policy_steps = load_policy(out)
    obs = torch.randn(3, 4, run_algo.spec.obs_dim)
    assert policy_steps == steps
    assert torch.equal(run_algo.act(obs, None, deterministic=True), policy_algo.act(obs, None, deterministic=True))
    a = evaluate_run(trained_run, episodes=2, trajectories=False, progress=False)
    b = evaluate_run(out, episodes=2, trajectories=False, progress=False)
    assert a["metrics"]["accuracy"] == b["metrics"]["accuracy"] and b["checkpoint_env_steps"] == steps


def test_a_policy_checkpoint_that_would_run_code_is_refused(trained_run, tmp_path):
    out = export_policy(trained_run, tmp_path / "policy")

    class Boom:
        def __reduce__(self):
            return (print, ("this ran",))

    with open(out / "checkpoint.pt", "wb") as fh:
        pickle.dump({"format": "samarl-policy-1", "algo": Boom()}, fh, protocol=2)  # what torch.load reads
    with pytest.raises(CheckpointError, match="code to run on load"):
        load_policy(out)


def test_export_from_the_command_line(trained_run, tmp_path, capsys):
    assert main(["export", str(trained_run), "--out", str(tmp_path / "p")]) == 0
    assert "loads weights-only" in capsys.readouterr().out
    with pytest.raises(RunError, match="a run directory"):
        export_policy(tmp_path / "p" / "missing", tmp_path / "q")
