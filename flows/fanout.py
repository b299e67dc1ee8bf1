"""Run many experiments as child flow runs, at most N at a time; a failure is a result."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from prefect import task
from prefect.cache_policies import NO_CACHE
from prefect.futures import PrefectFuture, as_completed
from prefect.transactions import BaseTransaction

from flows.experiment import RUN_STAGE, pipeline_config, run_experiment_flow, run_is_fresh
from fragtrack.io.manifest import read_manifest
from fragtrack.io.store import ArtifactStore
from tasks.artifacts import Progress
from tasks.retry import retry_on_transient_io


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


@contextmanager
def _own_transactions() -> Iterator[None]:
    """Run the body with no active Prefect transaction.

    A task opens a transaction, and the transactions of tasks run inside it (here: every step
    of the child experiment run) become its children: their cache records are written only
    when it commits, at the end of the whole experiment, and one failed step (a failed
    fragment) rolls back all of them, so a rerun would find no Prefect cache record of any
    step. Without a parent, each step's record is written when that step completes.
    """
    token = BaseTransaction.__var__.set(None)
    try:
        yield
    finally:
        BaseTransaction.__var__.reset(token)


@task(name="experiment-run", cache_policy=NO_CACHE, persist_result=False)
def run_experiment(
    job: ExperimentJob, store_spec: dict[str, Any], config: dict[str, Any] | None
) -> dict[str, Any]:
    """Run ``job`` as a child flow run; never raises for a failed experiment.

    Returns
    -------
    dict
        ``experiment_id``, ``folder``, ``status`` (completed | failed), ``error`` and
        ``cached`` (False: it ran).
    """
    with _own_transactions():
        state = run_experiment_flow(
            experiment_dir=job.folder,
            store_url=store_spec["url"],
            experiment_id=job.experiment_id,
            storage_options=store_spec["storage_options"],
            config=config,
        )
    result = {"experiment_id": job.experiment_id, "folder": job.folder, "cached": False}
    if state.is_completed():
        return {**result, "status": "completed", "error": None}
    store = ArtifactStore(store_spec["url"], storage_options=store_spec["storage_options"])
    return {**result, "status": "failed", "error": _reason(store, job.experiment_id, state)}


def run_experiments(
    jobs: Sequence[ExperimentJob],
    store: ArtifactStore,
    *,
    config: dict[str, Any] | None,
    max_concurrent: int,
    progress_key: str,
) -> list[dict[str, Any]]:
    """Run ``jobs`` with at most ``max_concurrent`` in flight (a sliding window); call inside a
    flow. Results come back in the order of ``jobs``; a progress artifact follows them.

    An experiment whose last run is fresh (:func:`flows.experiment.run_is_fresh`) starts no
    flow run at all: its row says ``cached``. This is what makes the rerun of a finished
    archive take seconds; inside a run, each step is cached on its own as well.
    """
    if max_concurrent < 1:
        raise ValueError(f"max_concurrent is {max_concurrent}; expected at least 1")
    settings = pipeline_config(config).orchestration
    progress = Progress(progress_key, len(jobs), f"experiments done of {len(jobs)}")
    pending = list(enumerate(jobs))
    running: dict[PrefectFuture[dict[str, Any]], int] = {}
    results: dict[int, dict[str, Any]] = {}
    while pending or running:
        while pending and len(running) < max_concurrent:
            index, job = pending.pop(0)
            if run_is_fresh(store, job.experiment_id, job.folder, config):
                results[index] = {
                    "experiment_id": job.experiment_id,
                    "folder": job.folder,
                    "cached": True,
                    "status": "completed",
                    "error": None,
                }
                progress.advance()
                continue
            future = run_experiment.with_options(
                task_run_name=f"run-{job.experiment_id}",
                retries=settings.retries,
                retry_delay_seconds=settings.retry_backoff_s,
                retry_condition_fn=retry_on_transient_io,
            ).submit(job, store.spec, config)
            running[future] = index
        if not running:
            continue
        finished = next(as_completed(list(running)))
        index = running.pop(finished)
        outcome = finished.result(raise_on_failure=False)
        if isinstance(outcome, BaseException):  # the run could not even start (API down)
            job = jobs[index]
            outcome = {
                "experiment_id": job.experiment_id,
                "folder": job.folder,
                "cached": False,
                "status": "failed",
                "error": f"{type(outcome).__name__}: {outcome}",
            }
        results[index] = outcome
        progress.advance()
    return [results[index] for index in range(len(jobs))]
