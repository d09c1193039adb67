"""The checkpoint-size benchmark still runs end to end at a tiny size."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import checkpoint_size  # noqa: E402


def test_checkpoint_size_reports_three_files_and_a_exact_round_trip(tmp_path):
    result = checkpoint_size.main(["--rows", "64", "--capacity", "1000", "--json", str(tmp_path / "c.json")])
    assert result["rows"] == 64 and result["exact"] is True and len(result["mib"]) == 3
    assert (tmp_path / "c.json").exists()
