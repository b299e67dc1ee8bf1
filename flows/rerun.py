"""Rerun what failed: read the manifests of a store, rerun those experiments.

Inside each rerun experiment the steps whose entries are complete and whose cache keys are
unchanged come from the cache (:mod:`tasks.steps`), so only the failed steps and fragments,
and what depends on them, are computed again. An entry left ``running`` by a crashed worker
is not rerun by default (it may belong to a live run); pass ``include_unfinished``.
"""

from __future__ import annotations

from typing import Any

from prefect import flow

from flows.archive import summary
from flows.experiment import pipeline_config
from flows.fanout import ExperimentJob, run_experiments
from fragtrack.io.manifest import experiments_in_store, read_manifest
from fragtrack.io.store import ArtifactStore
from tasks.artifacts import artifact_key, publish_table


def rerun_jobs(
    store: ArtifactStore, *, failed_only: bool, include_unfinished: bool
) -> tuple[list[ExperimentJob], list[dict[str, Any]]]:
    """The experiments to rerun, and those that cannot be (no recorded source folder)."""
    wanted = {"failed"} | ({"running", "pending"} if include_unfinished else set())
    jobs, unknown = [], []
    for experiment_id in experiments_in_store(store):
        manifest = read_manifest(store, experiment_id)
        if failed_only and manifest.status not in wanted:
            continue
        if manifest.source is None:
            unknown.append(
                {
                    "experiment_id": experiment_id,
                    "folder": "",
                    "status": "failed",
                    "error": "the manifest names no experiment folder to rerun from",
                    "cached": False,
                }
            )
            continue
        jobs.append(ExperimentJob(experiment_id, manifest.source))
    return jobs, unknown


@flow(name="fragtrack-rerun")
def rerun_flow(
    store_url: str,
    storage_options: dict[str, Any] | None = None,
    failed_only: bool = True,
    include_unfinished: bool = False,
    config: dict[str, Any] | None = None,
    max_concurrent: int | None = None,
) -> dict[str, Any]:
    """Rerun the experiments of ``store_url`` that have failed entries (all with
    ``failed_only=False``: finished ones then come from the cache in seconds)."""
    settings = pipeline_config(config)
    store = ArtifactStore(store_url, storage_options=storage_options)
    jobs, unknown = rerun_jobs(
        store, failed_only=failed_only, include_unfinished=include_unfinished
    )
    limit = max_concurrent or settings.orchestration.max_concurrent_experiments
    results = run_experiments(
        jobs,
        store,
        config=config,
        max_concurrent=limit,
        progress_key=artifact_key("rerun-progress"),
    )
    results = sorted(results + unknown, key=lambda row: row["experiment_id"])
    publish_table(artifact_key("rerun-experiments"), results, f"rerun in {store_url}")
    return summary(None, store_url, results)
