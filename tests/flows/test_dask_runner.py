"""An experiment on a dask.distributed local cluster of two worker processes gives the same
artifacts as the thread-pool run."""

from __future__ import annotations

import os

import pytest

from flows.experiment import run_experiment_flow
from fragtrack.io.manifest import read_entry
from fragtrack.io.store import ArtifactStore
from tests.flows.tiny_archive import write_experiment

pytestmark = pytest.mark.xdist_group("prefect")


def test_dask_cluster_run_matches_thread_run(prefect_server, tmp_path):
    folder = str(write_experiment(tmp_path / "archive" / "exp-d", "exp-d"))
    runs = {}
    for runner in ("threads", "dask"):
        store_url = str(tmp_path / f"store-{runner}")
        config = {"orchestration": {"task_runner": runner, "dask_workers": 2}}
        state = run_experiment_flow(folder, store_url, "exp-d", config=config)
        assert state.is_completed(), state.message
        runs[runner] = ArtifactStore(store_url)
    entries = {name: read_entry(store, "exp-d", "validate") for name, store in runs.items()}
    assert entries["threads"].outputs == entries["dask"].outputs  # same bytes, same digests
    assert entries["threads"].cache_key == entries["dask"].cache_key
    assert runs["threads"].read_bytes("exp-d/experiment.json") == runs["dask"].read_bytes(
        "exp-d/experiment.json"
    )
    # the dask step ran in a worker process, the thread step in this one
    assert entries["threads"].worker.endswith(f":{os.getpid()}")
    assert not entries["dask"].worker.endswith(f":{os.getpid()}")
