"""Figures written twice from the same data are the same bytes (no creation date in the PDF)."""

import pytest

pytest.importorskip("matplotlib")

from samarl.viz import figures  # noqa: E402


def _draw(stem):
    fig = figures.plt.figure(figsize=(2, 2))
    fig.add_subplot().plot([0, 1, 2], [1, 0, 1])
    return figures.save_figure(fig, stem)


def test_a_figure_saved_twice_is_the_same_bytes(tmp_path):
    first = [p.read_bytes() for p in _draw(tmp_path / "a")]
    second = [p.read_bytes() for p in _draw(tmp_path / "a")]
    assert [p.suffix for p in _draw(tmp_path / "b")] == [".png", ".pdf"]
    assert first == second
    assert b"CreationDate" not in first[1]
