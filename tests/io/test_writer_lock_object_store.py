"""The writer lock on object stores: a conditional PUT on S3 (moto), a warning elsewhere."""

from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
import threading

import pytest

from fragtrack.io import writer_lock
from fragtrack.io.store import ArtifactStore
from fragtrack.io.writer_lock import LOCK_NAME, ExperimentLockedError, experiment_lock


@pytest.fixture
def s3_store(s3_endpoint, s3_bucket) -> ArtifactStore:
    options = {"endpoint_url": s3_endpoint, "skip_instance_cache": True}
    return ArtifactStore(f"s3://{s3_bucket}/runs", storage_options=options)


def _lock_path(store: ArtifactStore, experiment_id: str) -> str:
    return f"{store.path(experiment_id)}/{LOCK_NAME}"


def test_a_second_writer_on_s3_is_refused_naming_the_first(s3_store):
    with experiment_lock(s3_store, "exp-1"):
        held = json.loads(s3_store.fs.cat_file(_lock_path(s3_store, "exp-1")))
        assert held["pid"] == os.getpid() and held["host"] == socket.gethostname()
        refused = pytest.raises(ExperimentLockedError, match=rf"another run: pid {os.getpid()} on")
        with refused, experiment_lock(s3_store, "exp-1"):
            pass
        with experiment_lock(s3_store, "exp-2"):  # other experiments are free
            pass
        assert s3_store.list("exp-1") == []  # the lock is no artifact
    assert not s3_store.fs.exists(_lock_path(s3_store, "exp-1"))
    with experiment_lock(s3_store, "exp-1"):  # released: the next run takes it
        pass


def test_two_runs_racing_for_the_s3_lock_get_it_once(s3_store):
    barrier = threading.Barrier(6)
    outcomes: list[str] = []
    release = threading.Event()

    def run() -> None:
        barrier.wait()
        try:
            with experiment_lock(s3_store, "exp-race"):
                outcomes.append("held")
                release.wait(30)
        except ExperimentLockedError:
            outcomes.append("refused")

    threads = [threading.Thread(target=run) for _ in range(6)]
    for thread in threads:
        thread.start()
    while len(outcomes) < 6 and any(t.is_alive() for t in threads):
        if outcomes.count("refused") == 5:
            break
        threading.Event().wait(0.05)
    release.set()
    for thread in threads:
        thread.join(60)
    assert sorted(outcomes) == ["held"] + ["refused"] * 5


def test_the_s3_lock_of_a_dead_run_on_this_host_is_broken(s3_store):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    path = _lock_path(s3_store, "exp-1")
    s3_store.fs.pipe_file(
        path, json.dumps({"pid": dead.pid, "host": socket.gethostname()}).encode()
    )
    with experiment_lock(s3_store, "exp-1"):
        assert json.loads(s3_store.fs.cat_file(path))["pid"] == os.getpid()
    s3_store.fs.pipe_file(path, json.dumps({"pid": dead.pid, "host": "another-host"}).encode())
    with (
        pytest.raises(ExperimentLockedError, match="another-host"),
        experiment_lock(s3_store, "exp-1"),
    ):
        pass


def test_stores_without_exclusive_create_warn_once(caplog, monkeypatch):
    monkeypatch.setattr(writer_lock, "_WARNED", set())
    store = ArtifactStore("memory://fragtrack-lock-test")
    with caplog.at_level(logging.WARNING, logger="fragtrack.io.writer_lock"):
        with experiment_lock(store, "exp-1"), experiment_lock(store, "exp-1"):
            pass  # not locked: both enter
        with experiment_lock(store, "exp-2"):
            pass
    warnings = [r.getMessage() for r in caplog.records if "exclusive create" in r.getMessage()]
    assert len(warnings) == 1 and warnings[0].startswith("memory:// stores")
