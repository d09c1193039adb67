"""Children that call exit_with_parent() end when their parent is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

SCRIPT = """
import multiprocessing as mp, sys, time
from samarl.processes import exit_with_parent

def child(watch, ready):
    if watch:
        exit_with_parent()
    ready.set()
    time.sleep(600)

if __name__ == "__main__":
    ctx = mp.get_context(sys.argv[1])
    ready = ctx.Event()
    p = ctx.Process(target=child, args=(sys.argv[2] == "1", ready))
    p.start()
    ready.wait(300)  # the child is running (and watching): a loaded machine may take a while to start it
    print(p.pid, flush=True)
    time.sleep(600)
"""


def kill_parent_and_wait(running, tmp_path, method: str, watch: bool, wait_s: float) -> tuple[int, bool]:
    script = tmp_path / "parent.py"
    script.write_text(SCRIPT)
    proc = subprocess.Popen(
        [sys.executable, str(script), method, "1" if watch else "0"], stdout=subprocess.PIPE, text=True
    )
    try:
        pid = int(proc.stdout.readline())
        assert running(pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + wait_s
        while running(pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        return pid, running(pid)
    finally:
        proc.kill()


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads process states from /proc")
@pytest.mark.parametrize("method", ["forkserver", "spawn"])
def test_a_watching_child_ends_with_its_killed_parent(process_running, tmp_path, method):
    _, alive = kill_parent_and_wait(process_running, tmp_path, method, watch=True, wait_s=10.0)
    assert not alive


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads process states from /proc")
def test_without_it_the_child_outlives_the_parent(process_running, tmp_path):
    pid, alive = kill_parent_and_wait(process_running, tmp_path, "spawn", watch=False, wait_s=1.0)
    try:
        assert alive  # what exit_with_parent prevents
    finally:
        if alive:
            os.kill(pid, signal.SIGKILL)
