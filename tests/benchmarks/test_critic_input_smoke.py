"""The critic-input benchmark times an update both ways at a tiny size and puts the factored form
back; nothing asserts a speed."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import critic_input  # noqa: E402
from samarl.algos.core.networks import MLP  # noqa: E402


def test_both_forms_are_timed_and_the_factored_one_is_restored(capsys):
    factored = MLP.forward_agents
    rows = critic_input.main(
        ["--algo", "mappo", "--preset", "4v2-calm", "--num-envs", "2", "--rollout", "2", "--rounds", "1"]
    )
    assert len(rows) == 1 and rows[0]["factored"] > 0 and rows[0]["concatenated"] > 0
    assert MLP.forward_agents is factored
    assert "concatenated / factored" in capsys.readouterr().out
