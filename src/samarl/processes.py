"""Child processes that do not outlive their parent.

The sweep's runs and MA-A3C's workers are processes of their own. When their parent ends
normally it stops them; when it is killed (SIGKILL, out of memory) nothing would, and they would
go on using the CPUs. `exit_with_parent()`, called first in such a child, ends it as soon as the
parent is gone. Nothing is lost: run directories are written atomically and resume from their
last checkpoint.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading

PARENT_GONE_EXIT_CODE = 70


def exit_with_parent() -> None:
    """In a multiprocessing child: a daemon thread that ends this process when its parent ends."""
    parent = mp.parent_process()
    if parent is None:  # not a multiprocessing child
        return

    def watch() -> None:
        parent.join()  # returns when the parent's sentinel closes, i.e. when the parent has ended
        os._exit(PARENT_GONE_EXIT_CODE)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
