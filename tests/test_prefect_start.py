"""Starting a flow from a command: without PREFECT_API_URL a temporary server of the
command's own answers while the flow runs and is gone after it; one that does not come up is
tried once more, then the error says what to do; the flow's own errors pass through."""

from __future__ import annotations

import os

import pytest

from fragtrack.commands.prefect_run import STARTUP_TIMEOUT_ENV, call_flow
from fragtrack.commands.prefect_server import api_answers
from fragtrack.errors import FragtrackError


@pytest.fixture
def no_api(monkeypatch, tmp_path):
    """No configured server; Prefect's home in a temporary folder."""
    from prefect.settings import PREFECT_API_URL, temporary_settings

    monkeypatch.delenv("PREFECT_API_URL", raising=False)
    monkeypatch.setenv("PREFECT_HOME", str(tmp_path / "home"))
    with temporary_settings({PREFECT_API_URL: None}):
        yield


@pytest.mark.slow
def test_a_temporary_server_answers_during_the_flow_and_is_stopped_after(no_api, monkeypatch):
    monkeypatch.delenv(STARTUP_TIMEOUT_ENV, raising=False)
    from prefect.settings import PREFECT_API_URL

    def start():
        api = PREFECT_API_URL.value()
        return api, api_answers(api), os.environ["PREFECT_API_URL"]

    api, answered, env_api = call_flow(start)
    assert answered and env_api == api and api.startswith("http://127.0.0.1:")
    assert not api_answers(api, timeout_s=1.0)
    assert "PREFECT_API_URL" not in os.environ
    assert float(os.environ[STARTUP_TIMEOUT_ENV]) >= 60  # Prefect's own 20 s is too short


def test_two_failed_starts_say_what_to_do(no_api, monkeypatch):
    monkeypatch.setenv(STARTUP_TIMEOUT_ENV, "0.01")  # no server answers that fast
    calls = []
    with pytest.raises(
        FragtrackError, match=r"within 0.01 s, twice.*PREFECT_API_URL.*--in-process"
    ):
        call_flow(lambda: calls.append(1))
    assert not calls


@pytest.mark.xdist_group("prefect")
def test_the_flows_errors_pass_through_untouched(prefect_server):
    calls = []

    def start():
        calls.append(1)
        raise RuntimeError("something else")

    with pytest.raises(RuntimeError, match="something else"):
        call_flow(start)
    assert len(calls) == 1
