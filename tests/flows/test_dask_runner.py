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


def test_opencv_runs_one_thread_in_a_dask_task_and_is_left_alone_elsewhere():
    import cv2
    from distributed import Client, LocalCluster

    from tasks.executor import one_opencv_thread_on_dask

    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(2)
        assert one_opencv_thread_on_dask() is False and cv2.getNumThreads() == 2
        with (
            LocalCluster(
                n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
            ) as cluster,
            Client(cluster) as client,
        ):
            on_worker = client.submit(
                lambda: (one_opencv_thread_on_dask(), cv2.getNumThreads())
            ).result()
        assert on_worker == (True, 1)
    finally:
        cv2.setNumThreads(before)
