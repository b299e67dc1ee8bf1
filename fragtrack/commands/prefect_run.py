"""Running a command's work so that it always ends: on Prefect (a temporary server of its own
when no ``PREFECT_API_URL`` is set, a server that stops answering ends the run) and in this
process (a signal ends it at once).

The work runs in a thread; the main thread waits for it and owns the signals. SIGINT or
SIGTERM, or a Prefect API that has not answered for :func:`lost_after_s`, print one line and
end the process at once (a stuck Prefect call or a running experiment would otherwise hold
it). Nothing is lost by that: every write in the store is atomic, every finished step has its
manifest entry, and the next run continues from them. The segmentation pool's workers and the
temporary server watch this process and end with it (:mod:`fragtrack.lifeline`).
"""

from __future__ import annotations

import contextvars
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack, suppress
from typing import Any, TypeVar

from fragtrack.commands.prefect_server import (
    ServerStartError,
    TemporaryServer,
    api_answers,
    stop,
    temporary_server,
)
from fragtrack.errors import ConfigError, FragtrackError

T = TypeVar("T")

STARTUP_TIMEOUT_ENV = "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS"
STARTUP_TIMEOUT_S = "120"
"""Prefect waits 20 s by default: too short for a loaded 2-core machine."""
LOST_AFTER_S = 20.0
"""A Prefect API that has not answered a health check for this long is lost: the run stops."""
LOST_AFTER_ENV = "FRAGTRACK_API_LOST_AFTER_S"
"""Sets that time for a run (a slow network to a remote server may want more)."""
EXIT_API_LOST = 4
"""Exit code of a run whose Prefect API was lost (what finished is stored; run it again)."""
_POLL_S = 2.0
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


RUN_LOGGERS = ("prefect.flow_runs", "prefect.task_runs")
"""Prefect's loggers of flow and task runs: their records go to the API (the UI's logs)."""
CLIENT_LOGGERS = ("prefect._internal", "prefect.events")
"""Prefect's loggers of its background services: a lost API repeats an error there every few
seconds (the command says once that the API is lost)."""


def quiet_run_logs(*, verbose: bool = False) -> None:
    """Keep the flow and task run logs off the terminal (unless ``verbose``): a failure is
    one line of the command's summary, and its traceback is in the manifest and the UI's
    logs; the problems that steps log reach the terminal once, from fragtrack's logger."""
    for name in RUN_LOGGERS:
        logging.getLogger(name).propagate = verbose
    if not verbose:
        for name in CLIENT_LOGGERS:
            logging.getLogger(name).setLevel(logging.CRITICAL)


def call_flow(start: Callable[[], T], *, store: str = "") -> T:
    """Call ``start`` (a flow call) against a Prefect API that is watched while it runs.

    The API is ``PREFECT_API_URL`` when set, else a temporary server started here (tried
    twice; it ends with this process). ``store`` is named in the message of a lost API.

    Raises
    ------
    FragtrackError
        The temporary server did not start twice (the message says what to do instead).
    """
    os.environ.setdefault(STARTUP_TIMEOUT_ENV, STARTUP_TIMEOUT_S)
    from flows.api import api_url_set, configured_api_url  # Prefect only on this path

    configured = configured_api_url()
    with ExitStack() as stack:
        server = None if configured else _start_server(stack)
        api = configured or server.api_url
        stack.enter_context(api_url_set(api))
        cleanup = [] if server is None else [lambda: stop(server.process)]
        return run_guarded(start, api_url=api, store=store, cleanup=cleanup)


def _start_server(stack: ExitStack) -> TemporaryServer:
    """A temporary server, stopped when ``stack`` closes; tried twice."""
    timeout = float(os.environ[STARTUP_TIMEOUT_ENV])
    for attempt in range(2):
        try:
            return stack.enter_context(temporary_server(timeout))
        except ServerStartError as exc:
            if attempt == 1:
                raise FragtrackError(
                    f"the temporary Prefect server did not start within {timeout:g} s, twice "
                    f"({exc}). The machine may be busy: raise {STARTUP_TIMEOUT_ENV}, start a "
                    "server (`prefect server start`, then export "
                    "PREFECT_API_URL=http://127.0.0.1:4200/api), or run with --in-process"
                ) from exc
    raise AssertionError("unreachable")


def lost_after_s() -> float:
    """Seconds a silent Prefect API is given: ``FRAGTRACK_API_LOST_AFTER_S``, else 20.

    Raises
    ------
    ConfigError
        The variable is set but is not a number of seconds between 10 and 3600 (a health
        check may take 5 s).
    """
    text = os.environ.get(LOST_AFTER_ENV, "").strip()
    if not text:
        return LOST_AFTER_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 10.0 <= value <= 3600.0:
        raise ConfigError(
            f"environment variable {LOST_AFTER_ENV}: expected seconds between 10 and 3600, "
            f"got {text!r}"
        )
    return value


def run_guarded(
    work: Callable[[], T],
    *,
    api_url: str | None = None,
    store: str = "",
    cleanup: list[Callable[[], Any]] | None = None,
) -> T:
    """Run ``work`` in a thread and return its result (or raise its error); a stop signal,
    or ``api_url`` silent for :func:`lost_after_s`, ends the process with a message.

    From another thread ``work`` is just called: only the main thread has signal handlers.
    """
    if threading.current_thread() is not threading.main_thread():
        return work()  # signals belong to the main thread: whoever called here handles them
    cleanup = list(cleanup or [])
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = work()
        except BaseException as exc:  # raised again in the calling thread
            box["error"] = exc

    def on_signal(signum: int, _frame: Any) -> None:
        name = signal.Signals(signum).name
        _end(128 + signum, f"stopped by {name}{_resume_hint(store)}", cleanup)

    lost_after = lost_after_s() if api_url else LOST_AFTER_S
    previous = {sig: signal.signal(sig, on_signal) for sig in _STOP_SIGNALS}
    thread = threading.Thread(
        target=contextvars.copy_context().run, args=(target,), name="fragtrack-run", daemon=True
    )
    watch = _ApiWatch(api_url) if api_url else None
    try:
        thread.start()
        while thread.is_alive():
            thread.join(0.5)
            if watch is not None and watch.silent_s() > lost_after:
                _end(
                    EXIT_API_LOST,
                    f"the Prefect API at {api_url} has not answered for {lost_after:g} s; "
                    f"the run stops here{_resume_hint(store)}",
                    cleanup,
                )
    finally:
        if watch is not None:
            watch.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if "error" in box:
        raise box["error"]
    return box["value"]


def _resume_hint(store: str) -> str:
    where = f" in {store}" if store else " in the store"
    return f". Every finished step is stored{where}: run the command again to continue"


def _end(code: int, message: str, cleanup: list[Callable[[], Any]]) -> None:
    """Print ``message``, run ``cleanup`` and end the process with ``code`` at once."""
    sys.stdout.flush()
    print(f"\nfragtrack: error: {message}", file=sys.stderr, flush=True)
    for step in cleanup:  # the helpers end with this process anyway: no error stops this
        with suppress(Exception):
            step()
    os._exit(code)


class _ApiWatch:
    """Polls ``{api}/health`` from a thread; :meth:`silent_s` is how long it has not answered."""

    def __init__(self, api_url: str) -> None:
        self.api_url = api_url
        self._last_answer = time.monotonic()
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="api-watch", daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stopped.wait(_POLL_S):
            if api_answers(self.api_url, timeout_s=5.0, healthy=False):
                self._last_answer = time.monotonic()

    def silent_s(self) -> float:
        return time.monotonic() - self._last_answer

    def stop(self) -> None:
        self._stopped.set()
