"""The temporary Prefect server of a command run without ``PREFECT_API_URL``.

Prefect's own ephemeral mode starts its server as a plain child process that outlives a killed
parent. This one is the same API (Prefect's server application under uvicorn, UI and
background services off, the database in ``PREFECT_HOME``), started by the command and watching
it (:func:`fragtrack.lifeline.end_with_parent`): it ends when the command ends, however.

Run as ``python -m fragtrack.commands.prefect_server PORT PARENT_PID``.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

from fragtrack.errors import FragtrackError

SERVER_ENV = {
    "PREFECT_UI_ENABLED": "0",
    "PREFECT__SERVER_EPHEMERAL": "1",  # what Prefect sets for its temporary server: no services
    "PREFECT__SERVER_FINAL": "1",
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
}


class ServerStartError(FragtrackError):
    """The temporary server did not answer in time (or exited)."""


@dataclass(frozen=True)
class TemporaryServer:
    """A running temporary server: its API URL and its process."""

    api_url: str
    process: subprocess.Popen


def api_answers(api_url: str, timeout_s: float = 3.0, *, healthy: bool = True) -> bool:
    """Whether ``GET {api_url}/health`` answers 200 within ``timeout_s`` (with ``healthy``
    False: answers at all; a server that refuses the request, a cloud API asking for a key,
    is there)."""
    try:
        with urllib.request.urlopen(f"{api_url}/health", timeout=timeout_s) as response:
            return response.status == 200 or not healthy
    except urllib.error.HTTPError:
        return not healthy
    except (OSError, ValueError):
        return False


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@contextmanager
def temporary_server(timeout_s: float) -> Iterator[TemporaryServer]:
    """Start a server on a free local port; yield it once its API answers; stop it on leaving.

    Raises
    ------
    ServerStartError
        It did not answer within ``timeout_s`` (its last output in the message).
    """
    port = _free_port()
    api = f"http://127.0.0.1:{port}/api"
    with tempfile.TemporaryFile() as log:
        process = subprocess.Popen(
            [sys.executable, "-m", __name__, str(port), str(os.getpid())],
            env={**os.environ, **SERVER_ENV},
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        try:
            deadline = time.monotonic() + timeout_s
            while not api_answers(api, timeout_s=2.0):
                if process.poll() is not None or time.monotonic() > deadline:
                    log.seek(0)
                    tail = log.read().decode("utf-8", "replace").strip()[-2000:]
                    ended = "" if process.poll() is None else f", exit code {process.returncode}"
                    raise ServerStartError(
                        f"the temporary Prefect server on port {port} did not answer within "
                        f"{timeout_s:g} s{ended}: {tail or 'no output'}"
                    )
                time.sleep(0.2)
            yield TemporaryServer(api, process)
        finally:
            stop(process)


def stop(process: subprocess.Popen) -> None:
    """Terminate ``process``; kill it after 5 s."""
    if process.poll() is not None:
        return
    process.terminate()
    try:
        process.wait(timeout=5)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout=5)


def main(argv: Sequence[str]) -> None:
    """Serve Prefect's API on 127.0.0.1:PORT until PARENT_PID ends (or SIGTERM)."""
    from fragtrack.lifeline import end_with_parent

    port, parent = int(argv[0]), int(argv[1])
    end_with_parent(parent, graceful=True)
    import uvicorn

    uvicorn.run(
        "prefect.server.api.server:create_app",
        factory=True,
        host="127.0.0.1",
        port=port,
        log_level="error",
        lifespan="on",
    )


if __name__ == "__main__":
    main(sys.argv[1:])
