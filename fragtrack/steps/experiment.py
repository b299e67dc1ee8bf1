"""One experiment's run, written once: which steps, on which units, with which input digests.

:func:`run_experiment` is the whole middle floor. It validates the experiment, builds a
background per tracking camera, segments every (camera, chunk), tracks, reconstructs every
fragment and exports; each batch of units goes to the executor it is given (in this process,
or Prefect tasks from ``tasks/``), which runs them through
:func:`fragtrack.steps.execute.execute_unit`. A unit's input digests are the output digests of
the units it reads, so a changed or deleted output reruns its unit and, where its new outputs
differ, what reads them; everything else comes from the manifest.

The whole run has a manifest entry of its own (stage ``run``): its key covers the experiment
folder, the result settings and every step's code, its outputs are every output of the run,
and its config is the run's full settings, which ``fragtrack rerun`` reuses.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fragtrack.config import PipelineConfig, config_from_dict, config_to_dict
from fragtrack.errors import FragtrackError, StoreError
from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.manifest import (
    ExperimentStatus,
    Manifest,
    cache_key,
    digest_path,
    fresh_entry,
    mark_entry,
    prune_entries,
    read_entry,
    read_manifest,
    record_stage,
    stage_code_version,
    write_manifest_snapshot,
)
from fragtrack.io.store import ArtifactStore
from fragtrack.io.writer_lock import ExperimentLockedError, experiment_lock
from fragtrack.steps.declared import Step, WorkUnit
from fragtrack.steps.execute import Executor, Outcome, error_text
from fragtrack.steps.export import EXPORT
from fragtrack.steps.opened import open_for_step
from fragtrack.steps.segment import BACKGROUND, SEGMENT, background_units, chunk_units
from fragtrack.steps.shape import SHAPE
from fragtrack.steps.track import TRACK, run_cameras, track_unit
from fragtrack.steps.validate import VALIDATE

log = logging.getLogger(__name__)

RUN_STAGE = "run"
"""The manifest entry of a whole experiment run."""
STEPS: tuple[Step, ...] = (VALIDATE, BACKGROUND, SEGMENT, TRACK, SHAPE, EXPORT)
"""Every step of an experiment, in the order they run."""
NOT_RESULT_SECTIONS = ("orchestration",)
"""Config sections that cannot change a result (how the run is spread)."""


@dataclass(frozen=True)
class ExperimentJob:
    """One experiment to run: the id its results are filed under, its folder (absolute) and,
    for a rerun, the settings its earlier run recorded (a full PipelineConfig mapping)."""

    experiment_id: str
    folder: str
    config: dict[str, Any] | None = None

    def settings(self, default: PipelineConfig) -> PipelineConfig:
        """The job's recorded settings, or ``default``."""
        if self.config is None:
            return default
        return config_from_dict(
            PipelineConfig, self.config, source=f"settings recorded for {self.experiment_id}"
        )


@dataclass(frozen=True)
class ExperimentResult:
    """How an experiment's run ended."""

    experiment_id: str
    folder: str
    status: ExperimentStatus
    error: str | None = None
    cached: bool = False
    failed_fragments: dict[int, str] = field(default_factory=dict)
    problems: tuple[str, ...] = ()
    exported: bool = False
    """This run's export completed (its fragments table is this run's, not an older one)."""

    def row(self) -> dict[str, Any]:
        """The experiment's row of the archive table and the command's summary."""
        return {
            "experiment_id": self.experiment_id,
            "folder": self.folder,
            "status": self.status,
            "cached": self.cached,
            "failed_fragments": len(self.failed_fragments),
            "problems": len(self.problems),
            "error": self.error,
        }


class StepFailedError(FragtrackError):
    """A unit of a step that the rest of the run needs has failed (the run stops there)."""

    def __init__(self, outcome: Outcome) -> None:
        self.outcome = outcome
        super().__init__(f"{outcome.unit.stage}: {outcome.error}")


def result_config(settings: PipelineConfig) -> dict[str, Any]:
    """The settings that can change results (part of the run's key)."""
    config = dataclasses.asdict(settings)
    for name in NOT_RESULT_SECTIONS:
        config.pop(name, None)
    return config


def run_key(experiment_dir: str, settings: PipelineConfig) -> tuple[str, dict[str, str]]:
    """The key of a whole experiment run and its input digest (the experiment folder).

    Raises
    ------
    StoreError
        The folder does not exist or cannot be read.
    """
    digests = {"experiment": digest_path(experiment_dir, mode=settings.orchestration.digest_mode)}
    version = "|".join(stage_code_version(step.action) for step in STEPS)
    return cache_key(RUN_STAGE, version, result_config(settings), digests), digests


def run_is_fresh(store: ArtifactStore, job: ExperimentJob, settings: PipelineConfig) -> bool:
    """True when the experiment's last run completed with today's key, nothing in it failed
    and every output it recorded is stored with its digest: nothing to do."""
    try:
        key, _ = run_key(job.folder, settings)
        if fresh_entry(store, job.experiment_id, RUN_STAGE, None, key) is None:
            return False
        return read_manifest(store, job.experiment_id).status == "completed"
    except FragtrackError:  # a folder gone, a broken manifest: let the run record it
        return False


def cached_result(store: ArtifactStore, job: ExperimentJob) -> ExperimentResult:
    """The result of an experiment whose run is fresh (:func:`run_is_fresh`)."""
    manifest = read_manifest(store, job.experiment_id)
    return ExperimentResult(
        job.experiment_id, job.folder, "completed", cached=True, problems=manifest.problems
    )


class _Run:
    """The bookkeeping of one run: the units planned, their outputs, the first failure."""

    def __init__(self, executor: Executor) -> None:
        self.executor = executor
        self.planned: set[tuple[str, int | None]] = {(RUN_STAGE, None)}
        self.outputs: dict[str, str] = {}

    def batch(self, units: Sequence[WorkUnit], label: str, *, tolerate: bool = False) -> list:
        self.planned.update((unit.stage, unit.fragment_id) for unit in units)
        outcomes = self.executor.run(units, label=label) if units else []
        for outcome in outcomes:
            if outcome.reference is not None:
                self.outputs.update(outcome.reference.outputs)
        failed = [outcome for outcome in outcomes if not outcome.ok]
        if failed and not tolerate:
            raise StepFailedError(failed[0])
        return outcomes


def run_experiment(
    job: ExperimentJob, store: ArtifactStore, settings: PipelineConfig, executor: Executor
) -> ExperimentResult:
    """Run every step of one experiment with ``executor``; never raises for a failure of the
    experiment's own (bad input, a failed step): that is the result's status and error.

    One run writes an experiment at a time (:mod:`fragtrack.io.writer_lock`): while another
    live run holds it, this one is refused (``failed``, the other run named; its manifest is
    not touched).

    Returns
    -------
    ExperimentResult
        ``completed``, ``partial`` (fragments failed, the rest is stored) or ``failed``.
    """
    try:
        with experiment_lock(store, job.experiment_id):
            return _run_locked(job, store, settings, executor)
    except ExperimentLockedError as exc:  # the other run's manifest is left as it is
        return ExperimentResult(job.experiment_id, job.folder, "failed", error=error_text(exc))


def _run_locked(
    job: ExperimentJob, store: ArtifactStore, settings: PipelineConfig, executor: Executor
) -> ExperimentResult:
    """:func:`run_experiment` while this run holds the experiment's writer lock."""
    experiment_id, folder = job.experiment_id, job.folder
    try:
        key, digests = run_key(folder, settings)
    except StoreError as exc:
        error = f"ArchiveError: {folder}: experiment folder not found or unreadable ({exc})"
        mark_entry(store, experiment_id, VALIDATE.name, "failed", error=error, source=folder)
        write_manifest_snapshot(store, experiment_id)
        return ExperimentResult(experiment_id, folder, "failed", error=error)
    run = _Run(executor)
    complete = False
    try:
        with record_stage(
            store,
            experiment_id,
            RUN_STAGE,
            config=config_to_dict(settings),
            input_digests=digests,
            cache_key=key,
            source=folder,
        ) as recorder:
            _steps(run, job, store, settings, digests)
            recorder.outputs_from(run.outputs)
        complete = True
    except Exception:  # recorded in the run's entry (and the failed unit's): the status says
        log.debug("run of %s failed", experiment_id, exc_info=True)
    if complete:  # entries of units this run no longer has (and only then: nothing is lost)
        prune_entries(store, experiment_id, run.planned)
    write_manifest_snapshot(store, experiment_id)
    return dataclasses.replace(recorded_result(store, job), exported=complete)


def recorded_result(store: ArtifactStore, job: ExperimentJob) -> ExperimentResult:
    """An experiment's result as its manifest records it (after a run here or anywhere)."""
    manifest = read_manifest(store, job.experiment_id)
    status = manifest.status
    return ExperimentResult(
        job.experiment_id,
        job.folder,
        status if status in ("completed", "partial") else "failed",
        error=None if status in ("completed", "partial") else _first_error(manifest),
        failed_fragments={
            int(e.fragment_id): str(e.error)
            for e in manifest.fragments()
            if e.status == "failed" and e.fragment_id is not None
        },
        problems=manifest.problems,
    )


def _steps(
    run: _Run,
    job: ExperimentJob,
    store: ArtifactStore,
    settings: PipelineConfig,
    digests: dict[str, str],
) -> None:
    """The steps in order; a failed fragment is recorded, a failure elsewhere raises."""
    experiment_id, folder = job.experiment_id, job.folder
    validated = run.batch([VALIDATE.work(experiment_id, folder, digests)], "validate")[0]
    experiment = open_for_step(folder)
    cameras = [camera.camera_id for camera in run_cameras(experiment)]
    summary = validated.reference.outputs
    backgrounds = {
        outcome.unit.arguments["camera_id"]: outcome.reference.outputs
        for outcome in run.batch(
            background_units(experiment, experiment_id, cameras, settings, summary),
            f"{experiment_id} backgrounds",
        )
    }
    chunks = chunk_units(experiment, experiment_id, cameras, settings, summary, backgrounds)
    chunk_digests: dict[str, str] = {}
    for outcome in run.batch(chunks, f"{experiment_id} frame chunks"):
        chunk_digests.update(outcome.reference.outputs)
    tracked = run.batch(
        [track_unit(experiment_id, folder, chunks, {**summary, **chunk_digests})], "track"
    )[0]
    fragment_ids = ExperimentStore(store, experiment_id).track_ids()
    shaped = run.batch(
        [
            SHAPE.work(experiment_id, folder, tracked.reference.outputs, fragment_id=fid)
            for fid in fragment_ids
        ],
        f"{experiment_id} fragments",
        tolerate=True,
    )
    failures = {int(o.unit.fragment_id): str(o.error) for o in shaped if not o.ok}
    shape_digests = {
        key: digest for o in shaped if o.ok for key, digest in o.reference.outputs.items()
    }
    shape_digests.update({f"failed:{tid}": error for tid, error in failures.items()})
    run.batch(
        [
            EXPORT.work(
                experiment_id,
                folder,
                shape_digests,
                fragment_ids=[int(o.unit.fragment_id) for o in shaped if o.ok],
                failed={str(tid): error for tid, error in sorted(failures.items())},
            )
        ],
        "export",
    )


def _first_error(manifest: Manifest) -> str:
    """The error of the failed unit that stopped the last run (the latest failed
    experiment-level entry: an older one, of a stage that run did not reach, stays in the
    manifest), else the run's own."""
    failed = [e for e in manifest.stages if e.status == "failed"]
    units = sorted(
        (e for e in failed if e.stage != RUN_STAGE), key=lambda e: e.ended_at or "", reverse=True
    )
    entry = (units or failed or [None])[0]
    if entry is None:
        return f"not finished (status {manifest.status})"
    return entry.error if entry.stage == RUN_STAGE else f"{entry.stage}: {entry.error}"


def recorded_settings(store: ArtifactStore, experiment_id: str) -> dict[str, Any] | None:
    """The settings the experiment's last run recorded (None when it recorded none); sections
    that runs no longer take (``synth``, recorded before version 0.2) are left out."""
    entry = read_entry(store, experiment_id, RUN_STAGE)
    if entry is None or not entry.config:
        return None
    sections = {f.name for f in dataclasses.fields(PipelineConfig)}
    return {name: value for name, value in entry.config.items() if name in sections}


def absolute_folder(folder: str | Path) -> str:
    """The folder as an absolute path (a rerun from another working directory finds it)."""
    return str(Path(folder).expanduser().resolve())


__all__ = [
    "RUN_STAGE",
    "STEPS",
    "ExperimentJob",
    "ExperimentResult",
    "StepFailedError",
    "cached_result",
    "recorded_result",
    "recorded_settings",
    "run_experiment",
    "run_is_fresh",
]
