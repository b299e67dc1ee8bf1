"""Starting a flow from a command: a temporary server that does not come up is tried once
more, then the error says what to do; other errors pass through untouched."""

from __future__ import annotations

import pytest

from fragtrack.commands.prefect_run import STARTUP_TIMEOUT_ENV, call_flow
from fragtrack.errors import FragtrackError

TIMEOUT = RuntimeError("Timed out while attempting to connect to ephemeral Prefect API server.")


def test_a_slow_server_is_given_time_and_one_more_try(monkeypatch):
    monkeypatch.delenv(STARTUP_TIMEOUT_ENV, raising=False)
    calls = []

    def start():
        calls.append(1)
        if len(calls) == 1:
            raise TIMEOUT
        return "state"

    assert call_flow(start) == "state" and len(calls) == 2
    import os

    assert float(os.environ[STARTUP_TIMEOUT_ENV]) >= 60  # Prefect's own 20 s is too short


def test_two_failed_starts_say_what_to_do(monkeypatch):
    monkeypatch.setenv(STARTUP_TIMEOUT_ENV, "90")

    def start():
        raise TIMEOUT

    with pytest.raises(FragtrackError, match=r"within 90 s, twice.*PREFECT_API_URL.*--in-process"):
        call_flow(start)


def test_other_errors_are_not_retried():
    calls = []

    def start():
        calls.append(1)
        raise RuntimeError("something else")

    with pytest.raises(RuntimeError, match="something else"):
        call_flow(start)
    assert len(calls) == 1
