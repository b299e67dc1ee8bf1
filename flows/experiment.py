"""One experiment as a Prefect flow: :func:`fragtrack.steps.experiment.run_experiment` with the
Prefect executor (a task per unit, mapped over chunks and fragments), then its artifacts.

The flow run ends ``Completed`` when every step and fragment did, ``Partial`` (a Completed
state of that name) when only fragments failed, ``Failed`` otherwise.
"""

from __future__ import annotations

from typing import Any

from prefect import flow
from prefect.states import Completed, Failed, State

from fragtrack.config import OrchestrationConfig, PipelineConfig, config_from_dict
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.experiment import ExperimentJob, ExperimentResult, run_experiment
from tasks.artifacts import publish_experiment
from tasks.executor import PrefectExecutor


def pipeline_config(config: dict[str, Any] | None) -> PipelineConfig:
    """The flow parameter ``config`` (a partial mapping) as a checked PipelineConfig."""
    return config_from_dict(PipelineConfig, config or {}, source="flow parameter 'config'")


def task_runner_for(settings: OrchestrationConfig) -> Any:
    """The experiment flow's task runner: None (Prefect's thread pool) or a DaskTaskRunner on
    ``dask_address``, or on a local cluster of ``dask_workers`` processes when it is empty."""
    if settings.task_runner == "threads":
        return None
    from prefect_dask import DaskTaskRunner

    if settings.dask_address:
        return DaskTaskRunner(address=settings.dask_address)
    return DaskTaskRunner(
        cluster_class="distributed.LocalCluster",
        cluster_kwargs={
            "n_workers": settings.dask_workers,
            "threads_per_worker": 1,
            "processes": True,
            "dashboard_address": None,
        },
    )


def experiment_state(result: ExperimentResult) -> State:
    """The flow run's final state for ``result`` (its row as data)."""
    row = result.row()
    if result.status == "completed":
        return Completed(data=row)
    if result.status == "partial":
        failed = sorted(result.failed_fragments)
        return Completed(name="Partial", message=f"fragments {failed} failed", data=row)
    return Failed(message=result.error or "failed", data=row)


@flow(name="fragtrack-experiment", flow_run_name="experiment-{experiment_id}")
def experiment_flow(
    experiment_dir: str,
    store_url: str,
    experiment_id: str,
    storage_options: dict[str, Any] | None = None,
    config: dict[str, Any] | None = None,
) -> State:
    """Run the steps of one experiment.

    Parameters
    ----------
    experiment_dir : str
        The experiment folder (local or mounted path).
    store_url : str
        The artifact store (a folder or an fsspec URL).
    experiment_id : str
        The id the results are filed under.
    storage_options : dict, optional
        fsspec options of the store (S3 endpoint, ...).
    config : dict, optional
        A (partial) :class:`~fragtrack.config.PipelineConfig` mapping.
    """
    store = ArtifactStore(store_url, storage_options=storage_options)
    settings = pipeline_config(config)
    job = ExperimentJob(experiment_id, experiment_dir)
    result = run_experiment(job, store, settings, PrefectExecutor(store, settings))
    publish_experiment(store, result)
    return experiment_state(result)


def run_experiment_flow(
    experiment_dir: str,
    store_url: str,
    experiment_id: str,
    storage_options: dict[str, Any] | None = None,
    config: dict[str, Any] | None = None,
) -> Any:
    """Run :func:`experiment_flow` with the task runner its configuration asks for; returns
    the final Prefect state (never raises for a failed experiment)."""
    runner = task_runner_for(pipeline_config(config).orchestration)
    configured = (
        experiment_flow if runner is None else experiment_flow.with_options(task_runner=runner)
    )
    return configured(
        experiment_dir=experiment_dir,
        store_url=store_url,
        experiment_id=experiment_id,
        storage_options=storage_options,
        config=config,
        return_state=True,
    )
