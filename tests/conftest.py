"""Shared test set-up: Prefect in a temporary home, no telemetry; shared paths."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest

if "PREFECT_HOME" not in os.environ:
    # removed when the test process exits (each xdist worker has its own)
    _PREFECT_HOME = tempfile.mkdtemp(prefix="fragtrack-prefect-home-")
    os.environ["PREFECT_HOME"] = _PREFECT_HOME
    atexit.register(shutil.rmtree, _PREFECT_HOME, ignore_errors=True)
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
    when the suffix is already there or outside a loadgroup worker. A test of no group that
    uses a module-scoped fixture joins its module's group (:func:`_module_group`).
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
        ) or _module_group(item)
        suffix = "@" + "_".join(names)
        if names and not item.nodeid.endswith(suffix) and hasattr(item, "_id"):
            item._id = coerce_node_id(item.nodeid + suffix)


def _module_group(item: pytest.Item) -> list[str]:
    """A group of its module for a test without one that uses a module-scoped fixture, so
    that the fixture is built once, not once per worker."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return []
    for definitions in info.name2fixturedefs.values():
        if any(d.scope == "module" for d in definitions):
            return [item.nodeid.split("::")[0].replace("/", ".")]
    return []


S3_CREDENTIALS = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing"}


@pytest.fixture(scope="session")
def s3_endpoint():
    """A real S3 API: a moto server on 127.0.0.1 (dev extra ``moto[server]``), one per test
    session and worker; skips when moto is not installed. Yields the endpoint URL."""
    import socket
    import subprocess
    import sys
    import time

    pytest.importorskip("moto.server", reason="moto[server] (dev extra) is not installed")
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    process = subprocess.Popen(
        [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
        env={**os.environ, **S3_CREDENTIALS},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                    break
            except OSError:
                if process.poll() is not None or time.monotonic() > deadline:
                    pytest.fail(f"moto server did not start on port {port}")
                time.sleep(0.1)
        yield f"http://127.0.0.1:{port}"
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture
def s3_bucket(s3_endpoint, monkeypatch):
    """A new empty bucket on :func:`s3_endpoint`, with the test credentials in the env."""
    import uuid

    import s3fs

    for name, value in S3_CREDENTIALS.items():
        monkeypatch.setenv(name, value)
    bucket = f"fragtrack-{uuid.uuid4().hex[:8]}"
    s3fs.S3FileSystem(endpoint_url=s3_endpoint, skip_instance_cache=True).mkdir(bucket)
    return bucket
