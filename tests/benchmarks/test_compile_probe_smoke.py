"""The torch.compile probe still runs (the substep mode at B = 4); nothing asserts a timing."""

import shutil
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import compile_probe  # noqa: E402


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("g++") is None, reason="torch.compile needs a C++ compiler")
@pytest.mark.parametrize("probe", ["substep", "observation"])
def test_the_compiled_piece_gives_the_eager_result(probe):
    threads = torch.get_num_threads()
    try:
        diff, ratios = getattr(compile_probe, probe)(num_envs=4, rounds=1)
    finally:
        torch.set_num_threads(threads)
    assert diff < 1e-3 and len(ratios) == 1 and ratios[0] > 0
