import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks import core_scaling  # noqa: E402


def test_one_process_and_a_pair_are_timed_and_written(tmp_path, capsys):
    out = tmp_path / "scaling.json"
    rounds = core_scaling.main(
        [
            "--preset",
            "4v2-calm",
            "--num-envs",
            "2",
            "--seconds",
            "0.2",
            "--rounds",
            "1",
            "--markdown",
            "--json",
            str(out),
        ]
    )
    (r,) = rounds
    assert r["alone_ms"] > 0 and len(r["pair_ms"]) == 2 and all(ms > 0 for ms in r["pair_ms"])
    assert r["speedup"] == sum(r["alone_ms"] / ms for ms in r["pair_ms"])
    assert "| pair throughput / one |" in capsys.readouterr().out
    payload = json.loads(out.read_text())
    assert payload["rounds"] == rounds and "--rounds 1" in payload["command"]


def test_bad_sizes_are_refused_with_the_values():
    import pytest

    with pytest.raises(SystemExit):
        core_scaling.parse_args(["--rounds", "0"])
