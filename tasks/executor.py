"""Work units as Prefect tasks: the same :func:`~fragtrack.steps.execute.execute_unit` as the
in-process executor, with Prefect's retries, names, states and logs.

No Prefect result or cache record is written or read: the manifest entries in the store are
the cache (JSON data that any worker can check against the store). A unit found fresh there
ends in a ``Cached`` state (Completed, named so), which the UI shows as cached; the unit's
problems go to the task run's log.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from prefect import get_run_logger, task
from prefect.cache_policies import NO_CACHE
from prefect.futures import as_completed
from prefect.states import Completed
from prefect.tasks import exponential_backoff

from fragtrack.config import PipelineConfig
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.declared import WorkUnit
from fragtrack.steps.execute import Outcome, StepReference, error_text, execute_unit
from tasks.artifacts import Progress, artifact_key
from tasks.retry import retry_on_transient_io


@task(
    name="step",
    persist_result=False,
    cache_policy=NO_CACHE,
    retry_condition_fn=retry_on_transient_io,
)
def step_task(unit: WorkUnit, store_spec: dict[str, Any], settings: PipelineConfig) -> Any:
    """Run one unit (the store travels as URL + options); ``Cached`` when it was fresh."""
    one_opencv_thread_on_dask()
    store = ArtifactStore(store_spec["url"], storage_options=store_spec["storage_options"])
    reference = execute_unit(unit, store, settings)
    logger = get_run_logger()
    for problem in reference.problems:
        logger.warning("%s: %s", unit.name, problem)
    if reference.cached:
        return Completed(
            name="Cached", message="outputs stored with unchanged inputs", data=reference
        )
    return reference


def one_opencv_thread_on_dask() -> bool:
    """On a Dask worker, OpenCV gets one thread: each of the worker's threads is one core's
    share, and OpenCV's own threads would only contend for the cores of the other tasks.
    Returns whether this runs on a Dask worker."""
    if "distributed" not in sys.modules:  # imported by every Dask worker; not otherwise
        return False
    from distributed import get_worker

    try:
        get_worker()
    except ValueError:  # not in a worker's task
        return False
    import cv2

    cv2.setNumThreads(1)
    return True


class PrefectExecutor:
    """Submits each unit of a batch as a :func:`step_task` and waits for them all; a batch of
    several units advances a progress artifact as they finish.

    Must be used inside a flow run.
    """

    def __init__(self, store: ArtifactStore, settings: PipelineConfig) -> None:
        self.store = store
        self.settings = settings

    def run(self, units: Sequence[WorkUnit], *, label: str) -> list[Outcome]:
        orchestration = self.settings.orchestration
        retries = orchestration.retries
        delays = exponential_backoff(orchestration.retry_backoff_s)(retries) if retries else 0
        futures = [
            step_task.with_options(
                task_run_name=unit.name, retries=retries, retry_delay_seconds=delays
            ).submit(unit, self.store.spec, self.settings)
            for unit in units
        ]
        if len(units) > 1:
            progress = Progress(artifact_key(label), len(units), f"{label} done")
            for _ in as_completed(futures):
                progress.advance()
        outcomes = []
        for unit, future in zip(units, futures, strict=True):
            future.wait()
            value = future.result(raise_on_failure=False)
            if isinstance(value, StepReference):
                outcomes.append(Outcome(unit, reference=value))
            elif isinstance(value, BaseException):
                outcomes.append(Outcome(unit, error=error_text(value)))
            else:
                outcomes.append(Outcome(unit, error=f"unexpected task result {value!r}"))
        return outcomes
