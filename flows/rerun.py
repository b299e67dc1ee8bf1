"""Rerun what failed: the experiments of a store whose manifests record a failure, each with
the settings its run recorded.

Inside each experiment the units whose entries are fresh come from the manifest, so only the
failed units, and what reads their outputs, run again. An entry left ``running`` by a crashed
worker is not rerun by default (it may belong to a live run); pass ``include_unfinished``.
"""

from __future__ import annotations

import time
from typing import Any

from prefect import flow
from prefect.runtime import flow_run
from prefect.states import State

from flows.archive import run_jobs
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import rerun_jobs


def rerun_run_name() -> str:
    """``rerun-<store folder>-<UTC date and time>``: which store and when, in the run list."""
    store = str(flow_run.parameters.get("store_url", "")).rstrip("/")
    name = store.rsplit("/", 1)[-1] or "store"
    return f"rerun-{name}-{time.strftime('%Y-%m-%dT%H-%M-%SZ', time.gmtime())}"


@flow(name="fragtrack-rerun", flow_run_name=rerun_run_name)
def rerun_flow(
    store_url: str,
    storage_options: dict[str, Any] | None = None,
    failed_only: bool = True,
    include_unfinished: bool = False,
    max_concurrent: int | None = None,
) -> State:
    """Rerun the experiments of ``store_url`` that failed or are partial (every experiment
    with ``failed_only=False``: finished ones are found fresh and start nothing).

    Raises
    ------
    StoreError
        ``store_url`` is not a fragtrack store (a mistyped path is never created).
    """
    store = ArtifactStore(store_url, storage_options=storage_options, create=False)
    jobs, unknown = rerun_jobs(
        store, failed_only=failed_only, include_unfinished=include_unfinished
    )
    return run_jobs(
        jobs,
        unknown,
        store,
        None,
        max_concurrent,
        name="rerun",
        description=f"rerun in {store_url}",
        archive=None,
    )
