"""Shared test set-up: Prefect in a temporary home, no telemetry; shared paths."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

_PREFECT_HOME = tempfile.mkdtemp(prefix="fragtrack-prefect-home-")
os.environ.setdefault("PREFECT_HOME", _PREFECT_HOME)
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("DO_NOT_TRACK", "1")
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")

REPO_ROOT = Path(__file__).resolve().parents[1]


def _shared_dir() -> Path:
    for candidate in (REPO_ROOT.parent / "shared", REPO_ROOT / "shared"):
        if (candidate / "data").is_dir():
            return candidate
    return REPO_ROOT.parent / "shared"


SHARED_DATA = _shared_dir() / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real third-party data of ``../shared/data`` (skips when absent)."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture(scope="session")
def prefect_server():
    """ONE Prefect test server (SQLite in a temporary folder) for the whole test session.

    Starting it takes 5–15 s, so it is shared. Mark every test that uses it with
    ``@pytest.mark.xdist_group("prefect")``: ``pytest -n 2 --dist loadgroup`` then runs them
    all in one worker, against this one server. Yields the server's API URL.
    """
    from prefect.settings import PREFECT_API_URL
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=120):
        yield PREFECT_API_URL.value()


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Make ``--dist loadgroup`` group again under pytest ≥ 9.

    pytest-xdist (3.8) marks an ``xdist_group`` test by appending ``@<group>`` to
    ``item._nodeid`` in each worker; pytest 9 keeps the id in ``item._id`` instead, so the
    suffix is lost and the group's tests spread over all workers (each starting its own
    Prefect server). This applies the same suffix where pytest 9 reads it; it does nothing
    when the suffix is already there or outside a loadgroup worker.
    """
    if not getattr(config.option, "loadgroup", False):
        return
    try:
        from _pytest.nodeid import coerce_node_id
    except ImportError:  # pytest < 9: xdist's own suffix works
        return
    for item in items:
        names = sorted(
            {
                str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))
                for mark in item.iter_markers("xdist_group")
            }
        )
        suffix = "@" + "_".join(names)
        if names and not item.nodeid.endswith(suffix) and hasattr(item, "_id"):
            item._id = coerce_node_id(item.nodeid + suffix)
