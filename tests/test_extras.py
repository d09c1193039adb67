"""Without the optional extras: training runs (its logs in JSONL only, and it says so), and the
commands that draw say in one line which extra they need."""

import json
import subprocess
import sys
import textwrap

from samarl.extras import MissingExtra, available, require

# A fresh interpreter in which matplotlib, plotly and tensorboard cannot be imported, as in an
# install of samarl without [viz] and [train].
WITHOUT_EXTRAS = """
import sys
for name in ("matplotlib", "plotly", "tensorboard"):
    sys.modules[name] = None
from samarl import cli
"""


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", WITHOUT_EXTRAS + textwrap.dedent(code)], capture_output=True, text=True, timeout=300
    )


def test_require_names_the_package_and_the_extra():
    assert require("json", "viz", "reading") is json
    assert available("json") and not available("no_such_package_here")
    try:
        require("no_such_package_here.sub", "viz", "drawing figures")
    except MissingExtra as exc:
        assert (
            str(exc) == "drawing figures needs no_such_package_here, which is not installed: pip install 'samarl[viz]'"
        )
    else:
        raise AssertionError("require did not raise")


def test_training_runs_without_the_extras_and_the_drawing_commands_name_theirs(tmp_path):
    run = tmp_path / "run"
    result = _run(
        f"""
        argv = ["--algo", "mappo", "--preset", "4v2-calm", "--steps", "40", "--num-envs", "2",
                "--eval-episodes", "1", "--set", "episode.max_steps=20", "--algo-set", "rollout_length=10",
                "--run-dir", {str(run)!r}]
        print("train", cli.main(["train", *argv]))
        print("report", cli.main(["report", {str(tmp_path)!r}, "--out", {str(tmp_path / "report")!r}]))
        print("view", cli.main(["view", {str(run)!r}]))
        """
    )
    out, err = result.stdout, result.stderr
    assert "train 0" in out, err
    assert "no TensorBoard curves (tensorboard is not installed: pip install 'samarl[train]')" in err
    assert (run / "eval_final.json").is_file() and (run / "eval.jsonl").is_file()
    assert not (run / "tb").exists()
    assert "report 2" in out and "view 2" in out
    assert "needs matplotlib, which is not installed: pip install 'samarl[viz]'" in err
    assert "Traceback" not in err
