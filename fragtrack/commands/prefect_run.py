"""Starting a flow on Prefect from a command: the ephemeral server's start-up on a busy
machine, and a message that says what to do when it cannot start."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from fragtrack.errors import FragtrackError

STARTUP_TIMEOUT_ENV = "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS"
STARTUP_TIMEOUT_S = "120"
"""Prefect waits 20 s by default: too short for a loaded 2-core machine."""
_STARTUP_ERROR = "ephemeral Prefect API server"


def call_flow(start: Callable[[], Any]) -> Any:
    """Call ``start`` (a flow call); when the temporary server does not come up, try once
    more, then raise an error that says how to run without it.

    Raises
    ------
    FragtrackError
        The ephemeral server did not start twice.
    """
    os.environ.setdefault(STARTUP_TIMEOUT_ENV, STARTUP_TIMEOUT_S)
    for attempt in range(2):
        try:
            return start()
        except RuntimeError as exc:
            if _STARTUP_ERROR not in str(exc):
                raise
            if attempt == 1:
                raise FragtrackError(
                    f"the temporary Prefect server did not start within "
                    f"{os.environ[STARTUP_TIMEOUT_ENV]} s, twice ({exc}). The machine may be "
                    f"busy: raise {STARTUP_TIMEOUT_ENV}, start a server (`prefect server "
                    "start`, then export PREFECT_API_URL=http://127.0.0.1:4200/api), or run "
                    "with --in-process"
                ) from exc
    raise AssertionError("unreachable")
