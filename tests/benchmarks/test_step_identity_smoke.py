"""The bit-identity check of the step runs and notices a changed output; nothing asserts a timing."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

import samarl.env.scenario as scenario  # noqa: E402
from benchmarks import step_identity  # noqa: E402


def test_the_same_code_gives_the_same_fingerprints_and_a_change_is_named(monkeypatch):
    cases = step_identity.CASES["quick"]
    before = step_identity.record(cases)
    assert step_identity.differences(before, step_identity.record(cases)) == {cases[0].name: []}
    pick = scenario.smallest_k  # the teammates' order in the observation

    def reversed_pick(values, k):
        low, index = pick(values, k)
        return low.flip(0), index.flip(0)

    monkeypatch.setattr(scenario, "smallest_k", reversed_pick)
    changed = step_identity.differences(before, step_identity.record(cases))[cases[0].name]
    assert "reset.obs" in changed and changed[0] == "reset.obs"  # named, in step order
    assert not any(name.startswith("reset.state") for name in changed)  # the global state has no teammate order


def test_the_command_line_records_compares_and_refuses_a_mismatch(tmp_path, capsys):
    path = tmp_path / "fingerprints.json"
    assert step_identity.main(["record", str(path), "--cases", "quick"]) == 0
    assert json.loads(path.read_text())["cases"] == "quick"
    assert step_identity.main(["compare", str(path), "--cases", "quick"]) == 0
    assert "0 differ" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        step_identity.main(["compare", str(path)])  # recorded with other cases
    with pytest.raises(SystemExit):
        step_identity.main(["compare", str(tmp_path / "missing.json"), "--cases", "quick"])
