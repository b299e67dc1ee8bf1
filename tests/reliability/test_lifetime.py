"""A run ends, whatever happens to it: a Prefect server lost mid-run ends the command within
60 s with a message and exit code 4 (the tests give a lost API 10 s, not the default 20 s);
a killed run (SIGTERM, SIGINT, SIGKILL), in this process or on Prefect, leaves no process
behind after 10 s; the next run reuses every finished step."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from fragtrack.commands.prefect_run import EXIT_API_LOST, LOST_AFTER_ENV, lost_after_s
from fragtrack.errors import ConfigError
from tests.reliability.processes import (
    descendants,
    fragtrack_env,
    kill_all,
    kill_group,
    prefect_server,
    small_archive,
    start_fragtrack,
    wait_for_children,
    wait_gone,
)

pytestmark = pytest.mark.slow

LOST_AFTER = "10"
"""Seconds a silent API is given in these tests: a health check may take 5 s, polled every 2 s."""

POOL = "multiprocessing.spawn"
SERVER = "fragtrack.commands.prefect_server"


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    return small_archive(tmp_path_factory.mktemp("lifetime") / "archive", experiments=2)


def _finished_entries(store: Path) -> dict[str, bytes]:
    """The manifest entries of completed units, by path, as bytes."""
    entries = {}
    for path in store.glob("*/manifest/**/*.json"):
        if json.loads(path.read_bytes()).get("status") == "completed":
            entries[str(path.relative_to(store))] = path.read_bytes()
    return entries


def _kill_and_check(process, sig: int, wanted: tuple[str, ...]) -> None:
    children = wait_for_children(process, wanted, timeout_s=180)
    process.send_signal(sig)
    try:
        process.wait(timeout=10)
    except Exception:
        process.kill()
        raise
    children += [c for c in descendants(process.pid) if c not in children]
    left = wait_gone(children, timeout_s=10)
    kill_all(children)
    assert not left, f"left behind 10 s after {signal.Signals(sig).name}: {left}"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_killed_run_in_process_leaves_no_process(archive, tmp_path, sig):
    env = fragtrack_env(tmp_path / "home")
    args = ["run", str(archive), "--store", str(tmp_path / "store"), "--in-process", "--quiet"]
    process = start_fragtrack(args, env, tmp_path / "run")
    _kill_and_check(process, sig, (POOL,))
    if sig != signal.SIGKILL:  # a handled signal says what happened and how to go on
        assert process.returncode == 128 + sig
        err = (tmp_path / "run.err").read_text()
        assert f"stopped by {signal.Signals(sig).name}" in err and "run the command again" in err


def test_killed_synth_leaves_no_renderer(tmp_path):
    env = fragtrack_env(tmp_path / "home")
    args = ["synth", str(tmp_path / "archive"), "--experiments", "2", "--frames", "200"]
    args += ["--size", "256", "--workers", "2", "--quiet"]
    process = start_fragtrack(args, env, tmp_path / "synth")
    _kill_and_check(process, signal.SIGKILL, (POOL,))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killed_prefect_run_leaves_no_server_and_no_pool(archive, tmp_path, sig):
    env = fragtrack_env(tmp_path / "home")  # no PREFECT_API_URL: its own temporary server
    args = ["run", str(archive), "--store", str(tmp_path / "store"), "--quiet"]
    process = start_fragtrack(args, env, tmp_path / "run")
    _kill_and_check(process, sig, (SERVER, POOL))


def test_lost_server_ends_the_run_and_the_next_run_reuses_finished_steps(archive, tmp_path):
    store = tmp_path / "store"
    with prefect_server(tmp_path / "server-home") as (api, server):
        env = fragtrack_env(tmp_path / "home", api_url=api) | {LOST_AFTER_ENV: LOST_AFTER}
        args = ["run", str(archive), "--store", str(store), "--quiet"]
        process = start_fragtrack(args, env, tmp_path / "run")
        children = wait_for_children(process, (POOL,), timeout_s=180)
        deadline = time.monotonic() + 120
        while not _finished_entries(store) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert process.poll() is None, "the run ended before the server was stopped"
        kill_group(server)
        lost = time.monotonic()
        try:
            process.wait(timeout=60)
        except Exception:
            process.kill()
            raise
        took = time.monotonic() - lost
    left = wait_gone(children, timeout_s=10)
    kill_all(children)
    err = (tmp_path / "run.err").read_text()
    assert process.returncode == EXIT_API_LOST, err[-2000:]
    assert took <= 60
    assert "has not answered" in err and "run the command again" in err
    assert "Traceback" not in err
    assert not left, f"left behind: {left}"

    finished = _finished_entries(store)
    assert finished
    again = start_fragtrack(
        ["run", str(archive), "--store", str(store), "--in-process", "--quiet"],
        fragtrack_env(tmp_path / "home"),
        tmp_path / "again",
    )
    assert again.wait(timeout=300) == 0, (tmp_path / "again.err").read_text()[-2000:]
    after = _finished_entries(store)
    redone = [key for key, data in finished.items() if after.get(key) != data]
    assert not redone, f"finished steps redone: {redone}"


_GUARDED = """
import http.server, sys, threading, time
from fragtrack.commands.prefect_run import lost_after_s, run_guarded

class Refusing(http.server.BaseHTTPRequestHandler):
    def do_GET(self):
        self.send_response(401)  # an API that wants a key is there all the same
        self.end_headers()

    def log_message(self, *args):
        pass

server = http.server.HTTPServer(("127.0.0.1", 0), Refusing)
threading.Thread(target=server.serve_forever, daemon=True).start()
api = f"http://127.0.0.1:{server.server_port}/api" if sys.argv[1] == "up" else sys.argv[1]
work_s = lost_after_s() + (6 if sys.argv[1] == "up" else 60)
print(run_guarded(lambda: time.sleep(work_s) or "done", api_url=api), flush=True)
"""


@pytest.mark.parametrize("api", ["up", "http://127.0.0.1:9/api"])
def test_an_api_that_answers_is_not_lost_and_one_that_does_not_is(api, tmp_path):
    import subprocess
    import sys

    started = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-c", _GUARDED, api],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, LOST_AFTER_ENV: LOST_AFTER},
    )
    took = time.monotonic() - started
    if api == "up":
        assert done.returncode == 0 and done.stdout.strip() == "done", done.stderr
    else:
        assert done.returncode == EXIT_API_LOST and "has not answered for 10 s" in done.stderr
        assert took < 30  # ended at the loss (10 s), not when the work was done (70 s)


@pytest.mark.parametrize("value", ["soon", "0", "1e9", "nan"])
def test_a_bad_lost_api_time_is_named(value, monkeypatch):
    monkeypatch.setenv(LOST_AFTER_ENV, value)
    with pytest.raises(ConfigError, match=f"{LOST_AFTER_ENV}.*between 10 and 3600"):
        lost_after_s()
