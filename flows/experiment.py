"""One experiment as a Prefect flow: its steps as cached, retried, recorded tasks.

Each step is a plain function (:mod:`tasks.steps` says the contract) submitted with
:func:`tasks.steps.submit_step`, each with the output digests of the steps it reads (their
references' ``outputs``) as its input digests. The flow validates the experiment, builds a
background model per camera, maps segmentation over (camera, frame chunk)
(:mod:`tasks.segment`, a progress artifact advancing per finished chunk), tracks the
experiment from the stored chunks (:mod:`tasks.track`: matching, triangulation, tracking,
smoothing), maps reconstruction over the fragments (:mod:`tasks.shape`) and exports the
fragments table and report. The in-process path (``fragtrack run --in-process``) calls the
same library functions (:mod:`fragtrack.pipeline`).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

from prefect import flow
from prefect.futures import as_completed

from fragtrack.config import OrchestrationConfig, PipelineConfig, config_from_dict
from fragtrack.errors import ArchiveError, FragtrackError, StoreError
from fragtrack.io.experiment_spec import EXPERIMENT_FILE
from fragtrack.io.manifest import (
    cache_key,
    digest_path,
    fresh_entry,
    mark_entry,
    read_manifest,
    record_stage,
    stage_code_version,
    write_manifest_snapshot,
)
from fragtrack.io.store import ArtifactStore, check_experiment_id
from fragtrack.io.yamlfile import read_yaml_mapping
from tasks.artifacts import Progress, artifact_key, publish_experiment
from tasks.experiments import open_for_step
from tasks.segment import (
    background_digest,
    background_stage,
    background_step,
    frames_digest,
    network_digest,
    plan_chunks,
    segment_chunk_step,
    segment_processes,
    segmentation_config,
)
from tasks.shape import EXPORT_STAGE as EXPORT
from tasks.shape import STAGE as SHAPE
from tasks.shape import export_step, shape_config, shape_fragment_step, track_ids
from tasks.steps import gather_fragments, map_fragments, submit_step
from tasks.track import STAGE as TRACK
from tasks.track import track_step, tracking_config
from tasks.validate import STAGE as VALIDATE
from tasks.validate import validate_experiment

RUN_STAGE = "run"
"""The manifest entry of a whole experiment run (its key covers every step)."""
STEP_FUNCTIONS: tuple[Any, ...] = (
    validate_experiment,
    background_step,
    segment_chunk_step,
    track_step,
    shape_fragment_step,
    export_step,
)
"""Every step function the flow runs: their code versions are part of the run's key."""


def _result_config(settings: PipelineConfig) -> dict[str, Any]:
    """The configuration that can change results (how the flow is orchestrated cannot)."""
    config = dataclasses.asdict(settings)
    config.pop("orchestration", None)
    return config


def run_key(experiment_dir: str, settings: PipelineConfig) -> tuple[str, dict[str, str]]:
    """The cache key of a whole experiment run and its input digests.

    Equal keys mean the same experiment folder (by ``orchestration.digest_mode``), the same
    result configuration and the same code of every step, so the same results.
    """
    digests = {"experiment": digest_path(experiment_dir, mode=settings.orchestration.digest_mode)}
    version = "|".join(stage_code_version(func) for func in STEP_FUNCTIONS)
    return cache_key(RUN_STAGE, version, _result_config(settings), digests), digests


def run_is_fresh(
    store: ArtifactStore, experiment_id: str, experiment_dir: str, config: dict[str, Any] | None
) -> bool:
    """True when the experiment's last run completed with today's key, every entry of its
    manifest is complete and its outputs are still stored: nothing to do, no flow run needed."""
    try:
        key, _ = run_key(experiment_dir, pipeline_config(config))
    except StoreError:  # the folder is gone: let the run record that
        return False
    if fresh_entry(store, experiment_id, RUN_STAGE, None, key) is None:
        return False
    return read_manifest(store, experiment_id).status == "completed"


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


def _shape_fragments(
    store: ArtifactStore,
    experiment_dir: str,
    experiment_id: str,
    settings: PipelineConfig,
    tracking_outputs: dict[str, str],
) -> tuple[dict[int, dict[str, Any]], dict[int, str]]:
    """One shape task per fragment; returns the completed references and the failures."""
    config = shape_config(settings)
    futures = map_fragments(
        shape_fragment_step,
        stage=SHAPE,
        store=store,
        experiment_id=experiment_id,
        fragment_ids=track_ids(store, experiment_id),
        config=config,
        input_digests=tracking_outputs,
        inputs=lambda _fragment_id: {
            "experiment_dir": experiment_dir,
            "experiment_id": experiment_id,
            "config": config,
        },
        source=experiment_dir,
        orchestration=settings.orchestration,
    )
    return gather_fragments(futures)


def _segment(
    store: ArtifactStore,
    experiment_dir: str,
    experiment_id: str,
    settings: PipelineConfig,
    summary: dict[str, str],
) -> tuple[list[list[Any]], dict[str, str]]:
    """Background per camera, then one segmentation task per (camera, chunk), all at once.

    Returns the chunks as ``[camera_id, index]`` (camera A's first, in frame order) and the
    output digests of every chunk; raises the first chunk's error when one failed (after all
    of them finished, so that a rerun recomputes only the failed ones).
    """
    experiment = open_for_step(experiment_dir)
    mode = settings.orchestration.digest_mode
    config = segmentation_config(settings)
    weights = network_digest(settings)
    common = {"experiment_dir": experiment_dir, "experiment_id": experiment_id, "config": config}
    plans = plan_chunks(experiment, settings.orchestration.frame_chunk)
    backgrounds = {
        camera_id: submit_step(
            background_step,
            stage=background_stage(camera_id),
            store=store,
            experiment_id=experiment_id,
            config=config,
            input_digests={
                **summary,
                "frames": background_digest(experiment, camera_id, settings.segmentation, mode),
            },
            source=experiment_dir,
            inputs={**common, "camera_id": camera_id},
            orchestration=settings.orchestration,
        )
        for camera_id in dict.fromkeys(plan.camera_id for plan in plans)
    }
    models = {camera_id: future.result()["outputs"] for camera_id, future in backgrounds.items()}
    progress = Progress(
        artifact_key("segmentation", experiment_id),
        len(plans),
        f"frame chunks segmented of {experiment_id}",
    )
    futures = [
        submit_step(
            segment_chunk_step,
            stage=plan.stage,
            store=store,
            experiment_id=experiment_id,
            config=config,
            input_digests={
                **summary,
                **models[plan.camera_id],
                **weights,
                "frames": frames_digest(experiment, plan.camera_id, plan.frames, mode=mode),
            },
            source=experiment_dir,
            inputs={
                **common,
                "camera_id": plan.camera_id,
                "index": plan.index,
                "frames": list(plan.frames),
                "processes": segment_processes(settings.orchestration),  # not in the cache key
            },
            orchestration=settings.orchestration,
        )
        for plan in plans
    ]
    for _ in as_completed(futures):
        progress.advance()
    digests: dict[str, str] = {}
    for future in futures:
        digests.update(future.result()["outputs"])  # raises the error of a failed chunk
    return [[plan.camera_id, plan.index] for plan in plans], digests


@flow(name="fragtrack-experiment", flow_run_name="experiment-{experiment_id}")
def experiment_flow(
    experiment_dir: str,
    store_url: str,
    experiment_id: str,
    storage_options: dict[str, Any] | None = None,
    config: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the steps of one experiment; the flow fails when a step of the experiment fails.

    Parameters
    ----------
    experiment_dir : str
        The experiment folder (local or mounted path).
    store_url : str
        The artifact store (a folder or an fsspec URL).
    experiment_id : str
        The id the results are filed under (:func:`experiment_id_of`).
    storage_options : dict, optional
        fsspec options of the store (S3 endpoint, ...).
    config : dict, optional
        A partial :class:`~fragtrack.config.PipelineConfig` mapping.

    Returns
    -------
    dict
        ``experiment_id``, ``status`` and the step references by stage.
    """
    store = ArtifactStore(store_url, storage_options=storage_options)
    settings = pipeline_config(config)
    references: dict[str, Any] = {}
    try:
        try:
            key, digests = run_key(experiment_dir, settings)
        except StoreError as exc:
            mark_entry(
                store, experiment_id, VALIDATE, "failed", error=str(exc), source=experiment_dir
            )
            raise ArchiveError("experiment folder not found", path=experiment_dir) from exc
        with record_stage(
            store,
            experiment_id,
            RUN_STAGE,
            config=_result_config(settings),
            input_digests=digests,
            cache_key=key,
            source=experiment_dir,
        ) as run:
            validated = submit_step(
                validate_experiment,
                stage=VALIDATE,
                store=store,
                experiment_id=experiment_id,
                input_digests=digests,
                source=experiment_dir,
                inputs={"experiment_dir": experiment_dir, "experiment_id": experiment_id},
                orchestration=settings.orchestration,
            )
            references[VALIDATE] = validated.result()
            summary = references[VALIDATE]["outputs"]
            chunks, chunk_digests = _segment(
                store, experiment_dir, experiment_id, settings, summary
            )
            tracked = submit_step(
                track_step,
                stage=TRACK,
                store=store,
                experiment_id=experiment_id,
                config=tracking_config(settings),
                input_digests={**summary, **chunk_digests},
                source=experiment_dir,
                inputs={
                    "experiment_dir": experiment_dir,
                    "experiment_id": experiment_id,
                    "config": tracking_config(settings),
                    "chunks": chunks,
                },
                orchestration=settings.orchestration,
            )
            references[TRACK] = tracked.result()
            references[SHAPE], failed = _shape_fragments(
                store, experiment_dir, experiment_id, settings, references[TRACK]["outputs"]
            )
            row_keys = sorted(
                key
                for reference in references[SHAPE].values()
                for key in reference["outputs"]
                if "/fragment_rows/" in key
            )
            shape_digests = {
                key: digest
                for reference in references[SHAPE].values()
                for key, digest in reference["outputs"].items()
            }
            shape_digests.update({f"failed:{tid}": error for tid, error in failed.items()})
            exported = submit_step(
                export_step,
                stage=EXPORT,
                store=store,
                experiment_id=experiment_id,
                input_digests=shape_digests,
                source=experiment_dir,
                inputs={
                    "experiment_dir": experiment_dir,
                    "experiment_id": experiment_id,
                    "row_keys": row_keys,
                    "failed": {str(tid): error for tid, error in failed.items()},
                    "method": settings.shape.method,
                },
                orchestration=settings.orchestration,
            )
            references[EXPORT] = exported.result()
            for reference in (references[VALIDATE], references[TRACK], references[EXPORT]):
                run.outputs_from(reference["outputs"])
    finally:
        manifest = write_manifest_snapshot(store, experiment_id)
        publish_experiment(store, manifest)
    return {"experiment_id": experiment_id, "status": manifest.status, "steps": references}
