"""Helper processes that end with the process that started them.

A worker of the segmentation pool or the temporary Prefect server would outlive a parent that
was killed (SIGKILL leaves no chance to stop them) and keep its memory for good. Each such
process watches its parent's pid from a thread and ends itself once the parent is gone. A
polling thread, not ``prctl(PR_SET_PDEATHSIG)``: the death signal fires when the *thread* that
started the child ends, and a pool's workers are started from short-lived threads.
"""

from __future__ import annotations

import os
import signal
import threading
import time

POLL_S = 0.5
"""How often the parent is looked for: a child ends within about this long of its parent."""
GRACE_S = 3.0
"""After SIGTERM to itself, how long a child may take to stop before it exits at once."""


def end_with_parent(parent_pid: int | None = None, *, graceful: bool = False) -> None:
    """Start a daemon thread that ends this process when process ``parent_pid`` is gone.

    Parameters
    ----------
    parent_pid : int, optional
        The process to outlive no longer than :data:`POLL_S` (default: the parent now).
    graceful : bool
        Send SIGTERM to this process first (a server shuts down cleanly) and exit after
        :data:`GRACE_S` if it is still running; otherwise exit at once.
    """
    parent = os.getppid() if parent_pid is None else int(parent_pid)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(POLL_S)
        if graceful:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(GRACE_S)
        os._exit(0)

    threading.Thread(target=watch, name="end-with-parent", daemon=True).start()
