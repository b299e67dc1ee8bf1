"""Experiments as child flow runs of the calling flow: the Prefect ``run_one`` of
:func:`fragtrack.steps.archive.run_archive`, and the command line's listener.

Each experiment is a child flow run started in a worker thread of the archive run (a copy of
its context, so that Prefect files it under the archive run), with no wrapper task around it:
a wrapper task cost a task run per experiment and held every step's records back until the
whole experiment ended.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from flows.experiment import run_experiment_flow
from fragtrack.config import PipelineConfig, config_to_dict
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import RunOne
from fragtrack.steps.execute import error_text
from fragtrack.steps.experiment import ExperimentJob, ExperimentResult, recorded_result
from tasks.retry import is_transient

log = logging.getLogger(__name__)
_LISTENERS: list[Callable[[ExperimentResult], None]] = []


@contextmanager
def experiment_listener(callback: Callable[[ExperimentResult], None]) -> Iterator[None]:
    """Call ``callback(result)`` as each experiment of a run in this process ends (or is
    found fresh): the command line's progress bar. Runs on a worker elsewhere are followed
    by the dashboard's progress artifact instead."""
    _LISTENERS.append(callback)
    try:
        yield
    finally:
        _LISTENERS.remove(callback)


def notify(result: ExperimentResult) -> None:
    """Tell every listener that ``result`` is in (a listener's bug never stops the run)."""
    for callback in list(_LISTENERS):
        try:
            callback(result)
        except Exception:
            log.exception("experiment listener %r failed", callback)


def child_flow_runner(store: ArtifactStore) -> RunOne:
    """Runs one experiment as a child flow run of the current flow run.

    A run that cannot even start for a transient reason (the API answering 503 under load, a
    dropped connection) is started again up to ``orchestration.retries`` times, waiting
    ``retry_backoff_s`` and twice as long each further time.
    """

    def run_one(job: ExperimentJob, settings: PipelineConfig) -> ExperimentResult:
        retries = settings.orchestration.retries
        for attempt in range(retries + 1):
            try:
                run_experiment_flow(
                    experiment_dir=job.folder,
                    store_url=store.spec["url"],
                    experiment_id=job.experiment_id,
                    storage_options=store.spec["storage_options"],
                    config=config_to_dict(settings),
                )
            except Exception as exc:  # the run could not start (the API down or overloaded)
                if attempt < retries and is_transient(exc):
                    time.sleep(settings.orchestration.retry_backoff_s * 2**attempt)
                    continue
                return ExperimentResult(
                    job.experiment_id, job.folder, "failed", error=error_text(exc)
                )
            break
        return recorded_result(store, job)

    return run_one
