"""A damaged file of a run directory (run.json, scenario.json, eval_final.json, eval.jsonl,
trajectories.npz) ends `samarl eval`, `view`, `export` and `train --resume` in one line that names
the file, says what is wrong and what to do; no traceback, and the run's other files untouched."""

from __future__ import annotations

import json

import pytest

from samarl.cli import main
from samarl.experiments.files import read_jsonl


def _cut(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _without(key):
    def change(path):
        data = json.loads(path.read_text())
        del data[key]
        path.write_text(json.dumps(data))

    return change


DAMAGES = {
    "empty": lambda path: path.write_bytes(b""),
    "cut in half": _cut,
    "a JSON list": lambda path: path.write_text("[1, 2]"),
    "text": lambda path: path.write_text("not what samarl wrote\n"),
}

CASES = [
    ("run.json", "empty", ["eval", "{run}", "--no-trajectories"], "not valid JSON"),
    ("run.json", "a JSON list", ["export", "{run}", "--out", "{tmp}/p"], "a JSON list where an object belongs"),
    ("run.json", "no trainer", ["train", "--resume", "--run-dir", "{run}"], "'trainer' is missing"),
    ("run.json", "no algorithm", ["eval", "{run}", "--no-trajectories"], "'algorithm' is missing"),
    ("scenario.json", "cut in half", ["eval", "{run}", "--no-trajectories"], "not valid JSON"),
    ("scenario.json", "no network", ["eval", "{run}", "--no-trajectories"], "it lacks network"),
    ("eval_final.json", "text", ["view", "{run}"], "not valid JSON"),
    ("trajectories.npz", "cut in half", ["view", "{run}"], "not a readable .npz archive"),
    ("trajectories.npz", "empty", ["view", "{run}"], "not a readable .npz archive"),
    ("trajectories.npz", "text", ["view", "{run}"], "not a readable .npz archive"),
    ("eval.jsonl", "a bad line", ["export", "{run}", "--out", "{tmp}/p"], "line 1 is not a JSON object"),
]


@pytest.mark.parametrize("name, how, command, what", CASES, ids=[f"{c[0]} {c[1]} ({c[2][0]})" for c in CASES])
def test_a_damaged_run_file_is_one_line_naming_it_and_what_to_do(
    trained_run, tmp_path, capsys, name, how, command, what
):
    path = trained_run / name
    if how == "a bad line":
        path.write_text("garbage\n" + path.read_text())
    elif how.startswith("no "):
        _without(how[3:])(path)
    else:
        DAMAGES[how](path)
    before = {p.name: p.read_bytes() for p in trained_run.iterdir() if p.is_file()}
    argv = [part.format(run=trained_run, tmp=tmp_path) for part in command]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("samarl: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert f"{path} is damaged: {what}" in err and ("restore it from a copy" in err), err
    assert {p.name: p.read_bytes() for p in trained_run.iterdir() if p.is_file()} == before  # nothing lost


def test_an_unterminated_last_log_line_is_a_write_in_progress_not_damage(tmp_path):
    path = tmp_path / "eval.jsonl"
    path.write_text('{"env_step": 1}\n{"env_step": 2}\n{"env_st')
    assert [r["env_step"] for r in read_jsonl(path, required=("env_step",))] == [1, 2]
    assert read_jsonl(tmp_path / "missing.jsonl") == []
