"""Fixtures shared by the whole suite."""

from __future__ import annotations

import pytest


def _running(pid: int) -> bool:
    """The process exists and has not ended (a zombie has ended); reads /proc."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.fixture
def process_running():
    """`process_running(pid)`: whether that process exists and has not ended."""
    return _running
