"""Helpers of the reliability tests: a small archive, a ``fragtrack`` subprocess, its
descendants, and a ``prefect server start`` of its own."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

import psutil

from fragtrack.synth.archive import synthesize_archive
from tests.synth_small import small_synth

PREFECT = Path(sys.executable).with_name("prefect")


def small_archive(folder: Path, experiments: int = 1, seed: int = 3) -> Path:
    """A synthetic archive of ``experiments`` quick experiments (2 fragments, 24 frames)."""
    synthesize_archive(
        folder, small_synth(experiments=experiments, fragments=2, frames=24, size_px=256, seed=seed)
    )
    return folder


def fragtrack_env(home: Path, api_url: str | None = None) -> dict[str, str]:
    """The environment of a ``fragtrack`` subprocess: Prefect in ``home``, no telemetry,
    ``PREFECT_API_URL`` only when given."""
    env = {
        **os.environ,
        "PREFECT_HOME": str(home),
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
        "DO_NOT_TRACK": "1",
        "PREFECT_UI_ENABLED": "false",
    }
    env.pop("PREFECT_API_URL", None)
    if api_url:
        env["PREFECT_API_URL"] = api_url
    return env


def start_fragtrack(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    """``fragtrack ARGS`` as a subprocess, stdout and stderr to ``log``.out/.err."""
    return subprocess.Popen(
        [sys.executable, "-m", "fragtrack.cli", *args],
        env=env,
        stdout=log.with_suffix(".out").open("wb"),
        stderr=log.with_suffix(".err").open("wb"),
    )


def descendants(pid: int) -> list[psutil.Process]:
    """Every live descendant of process ``pid`` (none when it has ended)."""
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def wait_for_children(
    process: subprocess.Popen, wanted: tuple[str, ...], timeout_s: float
) -> list[psutil.Process]:
    """Wait until ``process`` has, for each string of ``wanted``, a descendant whose command
    line holds it; returns its descendants then."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise AssertionError(f"the run ended (code {process.returncode}) before {wanted}")
        found = descendants(process.pid)
        lines = []
        for child in found:
            try:
                lines.append(" ".join(child.cmdline()))
            except psutil.Error:
                continue
        if all(any(text in line for line in lines) for text in wanted):
            return found
        time.sleep(0.1)
    raise AssertionError(f"no descendants {wanted} within {timeout_s} s")


def alive(processes: list[psutil.Process]) -> list[str]:
    """The command lines of those of ``processes`` still running (zombies count as ended)."""
    left = []
    for process in processes:
        try:
            if process.is_running() and process.status() != psutil.STATUS_ZOMBIE:
                left.append(f"{process.pid}: {' '.join(process.cmdline())}")
        except psutil.Error:
            continue
    return left


def wait_gone(processes: list[psutil.Process], timeout_s: float) -> list[str]:
    """Wait up to ``timeout_s`` for ``processes`` to end; those still running then."""
    deadline = time.monotonic() + timeout_s
    while (left := alive(processes)) and time.monotonic() < deadline:
        time.sleep(0.2)
    return left


def kill_all(processes: list[psutil.Process]) -> None:
    """SIGKILL whatever of ``processes`` is left (a failed test leaves nothing behind)."""
    for process in processes:
        try:
            process.kill()
        except psutil.Error:
            continue


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextmanager
def prefect_server(home: Path) -> Iterator[tuple[str, subprocess.Popen]]:
    """A ``prefect server start`` of its own (temporary home and database, its own process
    group); yields its API URL and process; always killed."""
    port = _free_port()
    log = (home.parent / "server.log").open("wb")
    process = subprocess.Popen(
        [str(PREFECT), "server", "start", "--host", "127.0.0.1", "--port", str(port)],
        env=fragtrack_env(home),
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    api = f"http://127.0.0.1:{port}/api"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                with urllib.request.urlopen(f"{api}/health", timeout=2) as response:
                    if response.status == 200:
                        break
            except OSError:
                pass
            if process.poll() is not None or time.monotonic() > deadline:
                raise AssertionError("prefect server did not start")
            time.sleep(0.5)
        yield api, process
    finally:
        kill_group(process)
        log.close()


def kill_group(process: subprocess.Popen) -> None:
    """SIGKILL the process group of ``process`` (a server and its workers) and reap it."""
    with suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=30)
