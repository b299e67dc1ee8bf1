"""An archive's run: which experiments, under which ids, which are already done, and the
summary; the same for a fresh run and a rerun, in this process or on Prefect.

:func:`run_archive` takes the function that runs one experiment (in this process:
:func:`in_process_runner`; on Prefect: a child flow run) and runs the jobs that are not fresh,
at most ``max_concurrent`` at once. A failed experiment is a row, never an exception.
"""

from __future__ import annotations

import contextvars
import logging
import re
from collections import defaultdict
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from fragtrack.config import PipelineConfig
from fragtrack.errors import ArchiveError, FragtrackError, StoreError
from fragtrack.io.archive import discover_experiments
from fragtrack.io.experiment_spec import EXPERIMENT_FILE
from fragtrack.io.manifest import (
    experiments_in_store,
    mark_entry,
    read_manifest,
    write_manifest_snapshot,
)
from fragtrack.io.store import ArtifactStore, check_experiment_id
from fragtrack.io.yamlfile import read_yaml_mapping
from fragtrack.report.store_reports import write_archive_report
from fragtrack.steps.execute import InProcessExecutor, error_text
from fragtrack.steps.experiment import (
    ExperimentJob,
    ExperimentResult,
    absolute_folder,
    cached_result,
    recorded_settings,
    run_experiment,
    run_is_fresh,
)
from fragtrack.steps.segment import segment_processes
from fragtrack.steps.validate import VALIDATE

log = logging.getLogger(__name__)

RunOne = Callable[[ExperimentJob, PipelineConfig], ExperimentResult]
"""Runs one experiment with its settings; returns its result (never raises for it)."""


def experiment_id_of(folder: str | Path) -> str:
    """The id an experiment folder is filed under: its ``id`` when experiment.yaml gives a
    usable one, else the folder name made safe (so a broken experiment can be recorded)."""
    folder = Path(folder)
    try:
        value = read_yaml_mapping(folder / EXPERIMENT_FILE, ArchiveError).get("id")
    except (FragtrackError, OSError):
        value = None
    if isinstance(value, str):
        try:
            return check_experiment_id(value)
        except StoreError:
            pass
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", folder.name).lstrip("._-")
    return safe or "experiment"


def archive_jobs(
    archive: str | Path, store: ArtifactStore
) -> tuple[list[ExperimentJob], list[ExperimentResult]]:
    """The jobs of an archive folder; experiments whose ids collide are recorded failed.

    Raises
    ------
    ArchiveError
        The archive folder does not exist or holds no experiment.
    """
    by_id: dict[str, list[Path]] = defaultdict(list)
    for folder in discover_experiments(Path(archive)):
        by_id[experiment_id_of(folder)].append(folder)
    jobs, refused = [], []
    for experiment_id, paths in sorted(by_id.items()):
        if len(paths) == 1:
            jobs.append(ExperimentJob(experiment_id, absolute_folder(paths[0])))
            continue
        error = (
            f"ArchiveError: id {experiment_id!r} is used by several experiments: "
            f"{[str(p) for p in paths]} (expected an id unique in the archive)"
        )
        mark_entry(store, experiment_id, VALIDATE.name, "failed", error=error, source=str(paths[0]))
        write_manifest_snapshot(store, experiment_id)
        refused += [
            ExperimentResult(experiment_id, absolute_folder(p), "failed", error=error)
            for p in paths
        ]
    return jobs, refused


def rerun_jobs(
    store: ArtifactStore, *, failed_only: bool = True, include_unfinished: bool = False
) -> tuple[list[ExperimentJob], list[ExperimentResult]]:
    """The experiments of a store to run again, each with the settings it recorded, and
    those that cannot be (no recorded folder).

    Raises
    ------
    StoreError
        ``store`` holds no fragtrack experiment (not a fragtrack store).
    """
    ids = experiments_in_store(store)
    if not ids:
        raise StoreError(
            f"{store.url} is not a fragtrack store: no experiment manifests in it "
            "(expected the --store folder of an earlier `fragtrack run`)"
        )
    wanted = {"failed", "partial"} | ({"running", "pending"} if include_unfinished else set())
    jobs, unknown = [], []
    for experiment_id in ids:
        manifest = read_manifest(store, experiment_id)
        if failed_only and manifest.status not in wanted:
            continue
        if manifest.source is None:
            unknown.append(
                ExperimentResult(
                    experiment_id,
                    "",
                    "failed",
                    error="the manifest names no experiment folder to rerun from",
                )
            )
            continue
        settings = recorded_settings(store, experiment_id)
        jobs.append(ExperimentJob(experiment_id, manifest.source, settings))
    return jobs, unknown


def fresh_results(
    jobs: Sequence[ExperimentJob], store: ArtifactStore, settings: PipelineConfig
) -> dict[str, ExperimentResult]:
    """The jobs whose last run is fresh, by id, with their cached result (read from the
    store alone: no server is needed to know that an archive is done)."""
    return {
        job.experiment_id: cached_result(store, job)
        for job in jobs
        if run_is_fresh(store, job, job.settings(settings))
    }


def run_archive(
    jobs: Sequence[ExperimentJob],
    store: ArtifactStore,
    settings: PipelineConfig,
    run_one: RunOne,
    *,
    max_concurrent: int = 1,
    on_result: Callable[[ExperimentResult], None] | None = None,
    fresh: dict[str, ExperimentResult] | None = None,
) -> list[ExperimentResult]:
    """Run the jobs that are not fresh, at most ``max_concurrent`` at once; results in the
    order of ``jobs``. ``on_result`` hears each as it ends (a progress bar); ``fresh``:
    :func:`fresh_results` of these jobs when the caller has them already."""
    if max_concurrent < 1:
        raise ArchiveError(
            f"is {max_concurrent}", field="max_concurrent", expected="at least 1 experiment"
        )
    if fresh is None:
        fresh = fresh_results(jobs, store, settings)
    results: dict[int, ExperimentResult] = {}

    def done(index: int, result: ExperimentResult) -> None:
        results[index] = result
        if on_result is not None:
            on_result(result)

    with ThreadPoolExecutor(max_workers=max_concurrent, thread_name_prefix="experiment") as pool:
        running: dict[Future[ExperimentResult], int] = {}
        for index, job in enumerate(jobs):
            if job.experiment_id in fresh:
                done(index, fresh[job.experiment_id])
                continue
            # a copy of the caller's context: an orchestrator files each run under its own
            running[
                pool.submit(contextvars.copy_context().run, run_one, job, job.settings(settings))
            ] = index
        for finished in as_completed(running):
            index = running[finished]
            try:
                result = finished.result()
            except Exception as exc:  # a bug of ours in one run never loses the others
                log.debug("experiment run failed", exc_info=True)
                job = jobs[index]
                result = ExperimentResult(
                    job.experiment_id, job.folder, "failed", error=error_text(exc)
                )
            done(index, result)
    return [results[index] for index in range(len(jobs))]


def in_process_runner(store: ArtifactStore, *, quiet: bool = False) -> RunOne:
    """Runs one experiment here: :class:`InProcessExecutor` with one thread per chunk process."""

    def run_one(job: ExperimentJob, settings: PipelineConfig) -> ExperimentResult:
        threads = segment_processes(settings.orchestration)
        executor = InProcessExecutor(store, settings, threads=threads, quiet=quiet)
        return run_experiment(job, store, settings, executor)

    return run_one


def summary(
    archive: str | None, store_url: str, results: Sequence[ExperimentResult]
) -> dict[str, Any]:
    """Counts and rows of a run (what the flows return and the commands print)."""
    rows = sorted((r.row() for r in results), key=lambda r: (r["experiment_id"], r["folder"]))
    return {
        "archive": archive,
        "store": store_url,
        "experiments": len(rows),
        "completed": sum(row["status"] == "completed" for row in rows),
        "partial": sum(row["status"] == "partial" for row in rows),
        "failed": sum(row["status"] not in ("completed", "partial") for row in rows),
        "results": rows,
    }


def write_report(store: ArtifactStore, outcome: dict[str, Any]) -> str | None:
    """Write the HTML report of a run's :func:`summary` into the store; its key, or None when
    the store could not take it (logged: the run's results stand without it)."""
    try:
        return write_archive_report(store, outcome)
    except FragtrackError as exc:
        log.warning("the archive report was not written: %s", exc)
        return None


def run_archive_in_process(
    archive: str | Path,
    store: ArtifactStore,
    settings: PipelineConfig,
    *,
    quiet: bool = True,
    on_result: Callable[[ExperimentResult], None] | None = None,
) -> list[ExperimentResult]:
    """Every experiment of ``archive`` in this process, one after the other (what
    ``fragtrack run --in-process`` does); the refused ones (colliding ids) included."""
    jobs, refused = archive_jobs(archive, store)
    results = run_archive(
        jobs, store, settings, in_process_runner(store, quiet=quiet), on_result=on_result
    )
    return [*results, *refused]
