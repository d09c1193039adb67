"""The torch.compile probe still runs (the substep mode at B = 4); nothing asserts a timing."""

import shutil
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, for `benchmarks`

from benchmarks import compile_probe  # noqa: E402


@pytest.mark.skipif(
    shutil.which("cc") is None and shutil.which("g++") is None, reason="torch.compile needs a C++ compiler"
)
@pytest.mark.parametrize("probe", ["substep", "observation"])
def test_the_compiled_piece_gives_the_eager_result(probe):
    threads = torch.get_num_threads()
    try:
        diff, ratios = getattr(compile_probe, probe)(num_envs=4, rounds=1)
    finally:
        torch.set_num_threads(threads)
    assert diff < 1e-3 and len(ratios) == 1 and ratios[0] > 0


@pytest.mark.slow
@pytest.mark.skipif(
    shutil.which("cc") is None and shutil.which("g++") is None, reason="torch.compile needs a C++ compiler"
)
def test_the_pieces_mode_steps_compiled_and_puts_the_eager_pieces_back():
    eager = {
        (owner, name): owner.__dict__[name]
        for piece in compile_probe.DEFAULT_PIECES
        for owner, name in compile_probe.PIECES[piece]
    }
    threads = torch.get_num_threads()
    try:
        compile_s, ratios = compile_probe.pieces_in_step(
            num_envs=4, rounds=1, pieces=list(compile_probe.DEFAULT_PIECES), skip=2, block=2
        )
    finally:
        torch.set_num_threads(threads)
    assert compile_s > 0 and len(ratios) == 1 and ratios[0] > 0
    assert all(owner.__dict__[name] is f for (owner, name), f in eager.items())


def test_an_unknown_piece_is_named_with_the_choices():
    with pytest.raises(ValueError, match=r"unknown pieces \['filter'\]; choose from \[.*'substeps'"):
        compile_probe.pieces_in_step(num_envs=4, rounds=1, pieces=["substeps", "filter"])
