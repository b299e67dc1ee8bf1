"""Run many experiments as child flow runs, at most N at a time; a failure is a result.

Each experiment is a child flow run of the calling flow, started in a worker thread of its
own (a copy of the caller's context, so that Prefect files it under the calling flow run):
no wrapper task around it. A wrapper task cost a task run per experiment (its engine, three
state events and their recording on the server) and showed twice in the run graph; it also
opened a transaction that held back every step's cache record until the whole experiment
ended (and rolled them all back when one fragment failed).
"""

from __future__ import annotations

import contextvars
import logging
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from flows.experiment import RUN_STAGE, pipeline_config, run_experiment_flow, run_is_fresh
from fragtrack.io.manifest import read_manifest
from fragtrack.io.store import ArtifactStore
from tasks.artifacts import Progress
from tasks.retry import is_transient

log = logging.getLogger(__name__)
_LISTENERS: list[Callable[[dict[str, Any]], None]] = []


@contextmanager
def experiment_listener(callback: Callable[[dict[str, Any]], None]) -> Iterator[None]:
    """Call ``callback(row)`` as each experiment of a run ends (or is found cached).

    For the command line's progress bar: a listener hears the archive runs that execute in
    this process (``fragtrack run``), not those of a worker elsewhere; the dashboard's
    progress artifact serves those. ``row`` is the experiment's result row.
    """
    _LISTENERS.append(callback)
    try:
        yield
    finally:
        _LISTENERS.remove(callback)


def _notify(row: dict[str, Any]) -> None:
    for callback in list(_LISTENERS):
        try:
            callback(row)
        except Exception:  # a listener's bug never stops the run
            log.exception("experiment listener %r failed", callback)


@dataclass(frozen=True)
class ExperimentJob:
    """One experiment to run: its folder and the id its results are filed under."""

    experiment_id: str
    folder: str


def _reason(store: ArtifactStore, experiment_id: str, state: Any) -> str:
    failed = [e for e in read_manifest(store, experiment_id).failed() if e.stage != RUN_STAGE]
    if failed:
        return "; ".join(f"{entry.stage}: {entry.error}" for entry in failed)
    return str(getattr(state, "message", "") or "failed")


def run_experiment(
    job: ExperimentJob,
    store: ArtifactStore,
    config: dict[str, Any] | None,
    *,
    retries: int = 0,
    retry_backoff_s: float = 0.0,
) -> dict[str, Any]:
    """Run ``job`` as a child flow run of the current flow run; never raises for a failed
    experiment.

    A run that cannot even start for a transient reason (:func:`tasks.retry.is_transient`:
    the API answering 503 under load, a dropped connection) is started again up to
    ``retries`` times, waiting ``retry_backoff_s`` and twice as long each further time.

    Returns
    -------
    dict
        ``experiment_id``, ``folder``, ``status`` (completed | failed), ``error`` and
        ``cached`` (False: it ran).
    """
    result = {"experiment_id": job.experiment_id, "folder": job.folder, "cached": False}
    for attempt in range(retries + 1):
        try:
            state = run_experiment_flow(
                experiment_dir=job.folder,
                store_url=store.spec["url"],
                experiment_id=job.experiment_id,
                storage_options=store.spec["storage_options"],
                config=config,
            )
        except Exception as exc:  # the run could not start (the API down or overloaded)
            if attempt < retries and is_transient(exc):
                time.sleep(retry_backoff_s * 2**attempt)
                continue
            return {**result, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
        break
    if state.is_completed():
        return {**result, "status": "completed", "error": None}
    return {**result, "status": "failed", "error": _reason(store, job.experiment_id, state)}


def run_experiments(
    jobs: Sequence[ExperimentJob],
    store: ArtifactStore,
    *,
    config: dict[str, Any] | None,
    max_concurrent: int,
    progress_key: str,
) -> list[dict[str, Any]]:
    """Run ``jobs`` with at most ``max_concurrent`` in flight; call inside a flow. Results
    come back in the order of ``jobs``; a progress artifact follows them.

    An experiment whose last run is fresh (:func:`flows.experiment.run_is_fresh`) starts no
    flow run at all: its row says ``cached``. This is what makes the rerun of a finished
    archive take seconds; inside a run, each step is cached on its own as well.
    """
    if max_concurrent < 1:
        raise ValueError(f"max_concurrent is {max_concurrent}; expected at least 1")
    settings = pipeline_config(config).orchestration
    progress = Progress(progress_key, len(jobs), f"experiments done of {len(jobs)}")
    results: dict[int, dict[str, Any]] = {}
    with ThreadPoolExecutor(max_workers=max_concurrent, thread_name_prefix="experiment") as pool:
        running: dict[Future[dict[str, Any]], int] = {}
        for index, job in enumerate(jobs):
            if run_is_fresh(store, job.experiment_id, job.folder, config):
                results[index] = {**_row(job), "cached": True, "status": "completed"}
                progress.advance()
                _notify(results[index])
                continue
            # each run gets a copy of this flow run's context: Prefect files the child flow
            # run under it (a thread of the pool would otherwise start a flow of its own)
            running[
                pool.submit(
                    contextvars.copy_context().run,
                    run_experiment,
                    job,
                    store,
                    config,
                    retries=settings.retries,
                    retry_backoff_s=settings.retry_backoff_s,
                )
            ] = index
        for finished in as_completed(running):
            index = running[finished]
            try:
                results[index] = finished.result()
            except Exception as exc:  # a bug of ours in one run never loses the others
                results[index] = {**_row(jobs[index]), "error": f"{type(exc).__name__}: {exc}"}
            progress.advance()
            _notify(results[index])
    return [results[index] for index in range(len(jobs))]


def _row(job: ExperimentJob) -> dict[str, Any]:
    return {
        "experiment_id": job.experiment_id,
        "folder": job.folder,
        "cached": False,
        "status": "failed",
        "error": None,
    }
