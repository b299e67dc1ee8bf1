"""An archive as a Prefect flow: one child experiment run per experiment folder."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

from prefect import flow

from flows.experiment import experiment_id_of, pipeline_config
from flows.fanout import ExperimentJob, run_experiments
from fragtrack.errors import ArchiveError
from fragtrack.io.archive import discover_experiments
from fragtrack.io.manifest import mark_entry, write_manifest_snapshot
from fragtrack.io.store import ArtifactStore
from tasks.artifacts import artifact_key, publish_table
from tasks.validate import STAGE as VALIDATE


def archive_path(archive_url: str) -> Path:
    """The local folder of ``archive_url`` (a path or ``file://``); archives on other
    filesystems are read through a mount."""
    if archive_url.startswith("file://"):
        return Path(archive_url[len("file://") :])
    if "://" in archive_url:
        raise ArchiveError(
            "is not a local folder",
            path=archive_url,
            expected="a path or file:// URL (mount remote archives on the workers)",
        )
    return Path(archive_url)


def archive_jobs(
    folders: list[Path], store: ArtifactStore
) -> tuple[list[ExperimentJob], list[dict[str, Any]]]:
    """Jobs for the experiment folders; folders whose ids collide are recorded failed."""
    by_id: dict[str, list[Path]] = defaultdict(list)
    for folder in folders:
        by_id[experiment_id_of(folder)].append(folder)
    jobs, refused = [], []
    for experiment_id, paths in sorted(by_id.items()):
        if len(paths) == 1:
            jobs.append(ExperimentJob(experiment_id, str(paths[0])))
            continue
        error = (
            f"ArchiveError: id {experiment_id!r} is used by several experiments: "
            f"{[str(p) for p in paths]} (expected an id unique in the archive)"
        )
        mark_entry(store, experiment_id, VALIDATE, "failed", error=error, source=str(paths[0]))
        write_manifest_snapshot(store, experiment_id)
        for path in paths:
            refused.append(
                {
                    "experiment_id": experiment_id,
                    "folder": str(path),
                    "status": "failed",
                    "error": error,
                    "cached": False,
                }
            )
    return jobs, refused


@flow(name="fragtrack-archive")
def archive_flow(
    archive_url: str,
    store_url: str,
    storage_options: dict[str, Any] | None = None,
    config: dict[str, Any] | None = None,
    max_concurrent: int | None = None,
) -> dict[str, Any]:
    """Run every experiment of an archive; one failing experiment never fails the run.

    Parameters
    ----------
    archive_url : str
        The archive folder (path or ``file://``): every folder below it with an
        ``experiment.yaml`` is an experiment (docs/archive.md).
    store_url : str
        The artifact store (folder, ``s3://...``, any fsspec URL).
    storage_options : dict, optional
        fsspec options of the store.
    config : dict, optional
        A partial :class:`~fragtrack.config.PipelineConfig` mapping for every experiment.
    max_concurrent : int, optional
        Experiments at once (default ``orchestration.max_concurrent_experiments``).

    Returns
    -------
    dict
        ``archive``, ``store``, counts, and per experiment its id, folder, status and error.
    """
    settings = pipeline_config(config)
    store = ArtifactStore(store_url, storage_options=storage_options)
    folders = discover_experiments(archive_path(archive_url))
    jobs, refused = archive_jobs(folders, store)
    limit = max_concurrent or settings.orchestration.max_concurrent_experiments
    results = run_experiments(
        jobs,
        store,
        config=config,
        max_concurrent=limit,
        progress_key=artifact_key("archive-progress"),
    )
    results = sorted(results + refused, key=lambda row: (row["experiment_id"], row["folder"]))
    publish_table(
        artifact_key("archive-experiments"),
        results,
        f"experiments of {archive_url} → {store_url}",
    )
    return summary(archive_url, store_url, results)


def summary(archive_url: str | None, store_url: str, results: list[dict[str, Any]]) -> dict:
    """The flow's return value: counts and the per-experiment rows."""
    return {
        "archive": archive_url,
        "store": store_url,
        "experiments": len(results),
        "completed": sum(row["status"] == "completed" for row in results),
        "failed": sum(row["status"] == "failed" for row in results),
        "results": results,
    }
