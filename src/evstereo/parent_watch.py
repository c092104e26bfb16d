"""Worker processes that end when the process that started them dies (even by SIGKILL).

A pool worker busy with a long task does not notice that its parent is gone: it finishes the task and
may write into a folder that nobody will ever clean, or wait forever on a queue that the dead parent
owned. :func:`exit_when_parent_dies`, called in the worker (as a pool initializer), starts a daemon
thread that ends the worker as soon as it is handed to another parent.
"""

from __future__ import annotations

import os
import threading
import time

#: How often a worker checks that its parent is alive, seconds.
POLL_INTERVAL_S = 0.5


def exit_when_parent_dies(parent_pid: int, interval_s: float = POLL_INTERVAL_S) -> threading.Thread:
    """End this process (``os._exit(1)``) once its parent is no longer ``parent_pid``.

    Args:
        parent_pid: the PID of the process that started this one (``os.getpid()`` there).
        interval_s: seconds between checks.
    """

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(interval_s)

    thread = threading.Thread(target=watch, name="evstereo-parent-watch", daemon=True)
    thread.start()
    return thread
