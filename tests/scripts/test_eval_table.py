"""scripts/eval_table.py, the tables of docs/results/README.md that no sweep report holds: its
numbers against the eval_final.json files it reads."""

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "eval_table.py"


@pytest.fixture(scope="module")
def eval_table():
    spec = importlib.util.spec_from_file_location("eval_table", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _write_seeds(root: Path, accuracy: list[list[float]], collisions: list[list[float]]) -> str:
    """One eval_final.json per seed (its episodes' values); returns the glob that finds them."""
    for s, (acc, col) in enumerate(zip(accuracy, collisions)):
        d = root / f"seed{s}"
        d.mkdir(parents=True)
        metrics = {m: [1.0] * len(acc) for m in ("distance_error_m", "bits_per_auv_s", "load_share", "delivery_ratio")}
        metrics.update(accuracy=acc, collisions=col)
        (d / "eval_final.json").write_text(json.dumps({"metrics": metrics}))
    return str(root / "seed*" / "eval_final.json")


def _line(out: str, start: str) -> list[float]:
    """The numbers of the output line that starts (after spaces) with `start`."""
    line = next(x.strip() for x in out.splitlines() if x.strip().startswith(start))
    return [float(t) for t in re.findall(r"[-+]?\d+(?:\.\d+)?", line[len(start) :])]


def test_table_gives_the_mean_over_seeds_of_each_seeds_episode_mean(eval_table, tmp_path, capsys):
    # NaN episodes are dropped, as the report's cells drop them
    pattern = _write_seeds(tmp_path / "a", [[0.8, 1.0], [0.5, float("nan")], [0.7, 0.7]], [[2, 4], [0, 0], [9, 9]])
    eval_table.main([pattern])
    out = capsys.readouterr().out
    assert "3 seeds" in out
    mean, low, high, *seeds = _line(out, "accuracy")
    assert seeds == pytest.approx([0.9, 0.5, 0.7])
    assert mean == pytest.approx(0.7, abs=5e-4)
    assert 0.5 <= low <= mean <= high <= 0.9  # a percentile bootstrap over seeds stays among them
    assert _line(out, "collisions")[3:] == pytest.approx([3.0, 0.0, 9.0])


def test_versus_gives_the_difference_and_the_probability_of_improvement(eval_table, tmp_path, capsys):
    a = _write_seeds(tmp_path / "a", [[0.9], [0.8], [0.85]], [[10], [12], [11]])
    b = _write_seeds(tmp_path / "b", [[0.6], [0.7]], [[20], [30]])
    eval_table.main(["--versus", a, b])
    out = capsys.readouterr().out
    diff, low, high = _line(out, "accuracy, A - B")
    assert diff == pytest.approx(np.mean([0.9, 0.8, 0.85]) - 0.65, abs=5e-4)
    assert 0 < low <= diff <= high
    assert _line(out, "P(A higher accuracy)")[0] == 1.0  # every seed of A above every seed of B
    eval_table.main(["--versus", "--metric", "collisions", a, b])
    out = capsys.readouterr().out
    diff, low, high = _line(out, "collisions, A - B")
    assert diff == pytest.approx(11.0 - 25.0, abs=5e-3) and high < 0
    assert _line(out, "P(A higher collisions)")[0] == 0.0


def test_versus_wants_two_sets_and_a_missing_set_is_named(eval_table, tmp_path):
    with pytest.raises(SystemExit):
        eval_table.main(["--versus", "one"])
    with pytest.raises(SystemExit, match="no file matches"):
        eval_table.main([str(tmp_path / "none" / "*.json")])


def test_one_seed_has_no_interval(eval_table, tmp_path, capsys):
    pattern = _write_seeds(tmp_path / "a", [[0.8, 0.9]], [[3, 5]])
    eval_table.main([pattern])
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.strip().startswith("accuracy"))
    assert "1 seed\n" in out and "—" in line and "inf" not in line
    assert _line(out, "accuracy") == pytest.approx([0.85, 0.85])  # the mean, then the one seed
