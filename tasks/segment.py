"""The segmentation steps: one background model per camera, one task per (camera, chunk).

The experiment flow maps :func:`segment_chunk_step` over the cameras and frame chunks
(``orchestration.frame_chunk`` frames each, :func:`fragtrack.pipeline.frame_chunks`); each chunk
writes its detections to the store under its own manifest entry and cache key, so a rerun
after a crash in one chunk recomputes only that chunk. The tracking step
(:mod:`tasks.track`) reads the chunks back.
"""

from __future__ import annotations

import multiprocessing
import os
import re
import threading
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass
from typing import Any

from fragtrack.config import (
    OrchestrationConfig,
    PipelineConfig,
    SegmentationConfig,
    config_from_dict,
)
from fragtrack.errors import InputError
from fragtrack.io.archive import Experiment
from fragtrack.io.manifest import DigestMode, digest_frame_source, digest_value
from fragtrack.io.maskrcnn_weights import file_digest
from fragtrack.io.store import ArtifactStore
from fragtrack.pipeline import (
    background_model,
    background_source,
    check_segmentation,
    frame_chunks,
    load_background,
    save_background,
    save_detection_chunk,
    segment_chunk,
    tracking_cameras,
)
from tasks.experiments import open_for_step

BACKGROUND_STAGE = "background"
SEGMENT_STAGE = "segment"


@dataclass(frozen=True)
class ChunkPlan:
    """One segmentation task: a camera, the chunk's index and its frame numbers."""

    camera_id: str
    index: int
    frames: tuple[int, ...]

    @property
    def stage(self) -> str:
        """The chunk's manifest stage (``segment-<camera>-<index>``)."""
        return f"{SEGMENT_STAGE}-{stage_part(self.camera_id)}-{self.index:05d}"


def stage_part(camera_id: str) -> str:
    """``camera_id`` as part of a stage name (letters, digits, ``_`` and ``-`` only)."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", camera_id)


def background_stage(camera_id: str) -> str:
    """The manifest stage of one camera's background model."""
    return f"{BACKGROUND_STAGE}-{stage_part(camera_id)}"


def segmentation_config(settings: PipelineConfig) -> dict[str, Any]:
    """The settings the segmentation steps depend on (part of their cache keys)."""
    return {"segmentation": asdict(settings.segmentation)}


def network_digest(settings: PipelineConfig) -> dict[str, str]:
    """With method ``maskrcnn``, the weights file's digest (an input of every chunk, so that
    retrained weights segment anew); nothing otherwise.

    Raises
    ------
    ConfigError, InputError
        The method needs weights that are not set or not there (:func:`check_segmentation`).
    """
    segmentation = settings.segmentation
    if segmentation.method != "maskrcnn":
        return {}
    check_segmentation(segmentation)
    return {"maskrcnn_weights": file_digest(str(segmentation.maskrcnn.weights))}


def plan_chunks(experiment: Experiment, chunk_size: int) -> list[ChunkPlan]:
    """The (camera, chunk) tasks of an experiment: its two tracking cameras, camera A first."""
    return [
        ChunkPlan(camera.camera_id, index, tuple(numbers))
        for camera in tracking_cameras(experiment)
        for index, numbers in enumerate(frame_chunks(experiment.frame_numbers, chunk_size))
    ]


def frames_digest(
    experiment: Experiment, camera_id: str, numbers: Any, *, mode: DigestMode = "stat"
) -> str:
    """A digest of the files that hold these frames of ``camera_id`` (one per file: a video or
    ``.mraw`` holding many frames is digested once), with the frame numbers themselves."""
    source = experiment.frames(camera_id)
    numbers = list(numbers)
    paths = sorted({str(source.frame_path(n)) for n in numbers})
    return digest_value(
        {
            "frames": numbers,
            "files": {path: digest_frame_source(path, mode=mode) for path in paths},
        }
    )


def background_digest(
    experiment: Experiment, camera_id: str, config: SegmentationConfig, mode: DigestMode
) -> str:
    """A digest of the frames the camera's background model is built from."""
    source, numbers = background_source(experiment, camera_id, config)
    paths = sorted({str(source.frame_path(n)) for n in numbers})
    return digest_value(
        {
            "source": str(source.path),
            "frames": numbers,
            "files": {path: digest_frame_source(path, mode=mode) for path in paths},
        }
    )


def background_step(
    store: ArtifactStore,
    *,
    experiment_dir: str,
    experiment_id: str,
    camera_id: str,
    config: dict[str, Any],
) -> dict[str, str]:
    """Build camera ``camera_id``'s background model and store it (``.npz``).

    Returns
    -------
    dict
        ``{key: sha256}`` of the stored model.
    """
    experiment = open_for_step(experiment_dir)
    settings = config_from_dict(PipelineConfig, config, source="background step config")
    model = background_model(experiment, camera_id, settings.segmentation)
    return save_background(store, experiment_id, camera_id, model)


def segment_chunk_step(
    store: ArtifactStore,
    *,
    experiment_dir: str,
    experiment_id: str,
    camera_id: str,
    index: int,
    frames: list[int],
    config: dict[str, Any],
    processes: int = 1,
) -> dict[str, str]:
    """Segment one chunk of one camera against its stored background; store the detections
    (:data:`~fragtrack.schema.DETECTIONS`) and the frames that could not be read.

    With ``processes`` > 1 the chunk is segmented in this process's pool of that many
    processes (:func:`segment_processes`), not in the task's thread; a daemonic process (a
    Dask worker) cannot have children and segments in its thread.

    Returns
    -------
    dict
        ``{key: sha256}`` of the chunk's two artifacts.
    """
    settings = config_from_dict(PipelineConfig, config, source="segment step config")
    model = load_background(store, experiment_id, camera_id)
    job = (experiment_dir, camera_id, list(frames), model, settings.segmentation)
    if processes > 1 and not multiprocessing.current_process().daemon:
        try:
            detections, skipped = _pool(processes).submit(_segment_here, *job).result()
        except BrokenProcessPool:  # a worker died (killed, out of memory): a new pool next time
            _reset_pool()
            raise
    else:
        detections, skipped = _segment_here(*job)
    return save_detection_chunk(store, experiment_id, camera_id, index, detections, skipped)


def segment_processes(orchestration: OrchestrationConfig) -> int:
    """How many processes segment chunks (``orchestration.segment_processes``, 0 resolved)."""
    if orchestration.segment_processes < 0:
        raise InputError(
            f"is {orchestration.segment_processes}",
            field="orchestration.segment_processes",
            expected="≥ 0",
        )
    if orchestration.segment_processes:
        return orchestration.segment_processes
    return 1 if orchestration.task_runner == "dask" else os.cpu_count() or 1


def _segment_here(
    experiment_dir: str,
    camera_id: str,
    frames: list[int],
    model: Any,
    config: SegmentationConfig,
) -> tuple[Any, dict[int, str]]:
    experiment = open_for_step(experiment_dir)
    return segment_chunk(experiment, camera_id, frames, model, config)


_POOL: ProcessPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def _pool(processes: int) -> ProcessPoolExecutor:
    """The process pool of this process's runs (made on first use; its size then stays)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            # spawn, not fork: the flow runs threads (a forked child of a threaded process
            # may inherit a held lock)
            context = multiprocessing.get_context("spawn")
            _POOL = ProcessPoolExecutor(max_workers=processes, mp_context=context)
        return _POOL


def _reset_pool() -> None:
    global _POOL
    with _POOL_LOCK:
        if _POOL is not None:
            _POOL.shutdown(wait=False, cancel_futures=True)
        _POOL = None
