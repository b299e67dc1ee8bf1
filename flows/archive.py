"""An archive as a Prefect flow: one child experiment run per experiment folder.

The run ends ``Completed`` when every experiment completed, else ``Partial`` (a Completed
state of that name: one failing experiment never fails the archive, but the run says so).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from prefect import flow
from prefect.runtime import flow_run
from prefect.states import Completed, State

from flows.experiment import pipeline_config
from flows.fanout import child_flow_runner, notify
from fragtrack.errors import ArchiveError
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import archive_jobs, run_archive, summary, write_report
from fragtrack.steps.experiment import ExperimentJob, ExperimentResult
from tasks.artifacts import Progress, artifact_key, publish_report, publish_table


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


def run_jobs(
    jobs: list[ExperimentJob],
    refused: list[ExperimentResult],
    store: ArtifactStore,
    config: dict[str, Any] | None,
    max_concurrent: int | None,
    *,
    name: str,
    description: str,
    archive: str | None,
) -> State:
    """Run the jobs as child flow runs (those that are fresh start none) and publish the
    experiment table; the flow run's final state with the summary as data."""
    settings = pipeline_config(config)
    limit = max_concurrent or settings.orchestration.max_concurrent_experiments
    progress = Progress(
        artifact_key(name, "progress"), len(jobs), f"experiments done of {len(jobs)}"
    )

    def heard(result: ExperimentResult) -> None:
        progress.advance()
        notify(result)

    results = run_archive(
        jobs, store, settings, child_flow_runner(store), max_concurrent=limit, on_result=heard
    )
    for result in refused:
        notify(result)
    outcome = summary(archive, store.url, [*results, *refused])
    publish_table(artifact_key(name, "experiments"), outcome["results"], description)
    report = write_report(store, outcome)
    if report is not None:
        publish_report(store, report, artifact_key(name, "report"), f"HTML report: {description}")
    if outcome["completed"] == outcome["experiments"]:
        return Completed(data=outcome)
    message = (
        f"{outcome['completed']} of {outcome['experiments']} experiments completed, "
        f"{outcome['partial']} partial, {outcome['failed']} failed"
    )
    return Completed(name="Partial", message=message, data=outcome)


def archive_run_name() -> str:
    """``archive-<folder>-<UTC date and time>``: which archive and when, in the run list."""
    url = str(flow_run.parameters.get("archive_url", "")).rstrip("/")
    folder = url.rsplit("/", 1)[-1] or "archive"
    return f"archive-{folder}-{time.strftime('%Y-%m-%dT%H-%M-%SZ', time.gmtime())}"


@flow(name="fragtrack-archive", flow_run_name=archive_run_name)
def archive_flow(
    archive_url: str,
    store_url: str,
    storage_options: dict[str, Any] | None = None,
    config: dict[str, Any] | None = None,
    max_concurrent: int | None = None,
) -> State:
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
        A (partial) :class:`~fragtrack.config.PipelineConfig` mapping for every experiment.
    max_concurrent : int, optional
        Experiments at once (default ``orchestration.max_concurrent_experiments``).

    Returns
    -------
    State
        Its data: ``archive``, ``store``, counts, and per experiment its row.
    """
    store = ArtifactStore(store_url, storage_options=storage_options)
    jobs, refused = archive_jobs(archive_path(archive_url), store)
    return run_jobs(
        jobs,
        refused,
        store,
        config,
        max_concurrent,
        name="archive",
        description=f"experiments of {archive_url} → {store_url}",
        archive=archive_url,
    )
