"""The soak benchmark still runs end to end at a tiny size; nothing here asserts a memory figure."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import soak  # noqa: E402


def test_soak_samples_memory_and_writes_its_verdict(tmp_path, capsys):
    path = tmp_path / "soak.json"
    code = soak.main(
        [
            "--preset",
            "4v2-calm",
            "--num-envs",
            "2",
            "--steps",
            "30",
            "--sample-every",
            "10",
            "--warmup",
            "10",
            "--limit",
            "10",
            "--json",
            str(path),
        ]
    )
    assert code == 0 and "growth" in capsys.readouterr().out
    record = json.loads(path.read_text())
    assert [s["step"] for s in record["samples"]] == [10, 20, 30]
    assert record["rss_after_warmup_mib"] > 0 and record["within_limit"] is True
    assert record["growth"] == record["rss_end_mib"] / record["rss_after_warmup_mib"] - 1.0
