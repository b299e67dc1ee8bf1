"""The segmentation steps: one background model per camera, one unit per (camera, frame chunk).

A chunk's unit names its camera, index and frame numbers, so its cache key is its own; each
writes its detections and the frames it could not read, so a rerun after a failure in one
chunk recomputes that chunk only. The chunks segment in one process pool shared by the run's
threads (:func:`segment_processes`): segmentation holds the GIL for much of its time.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import re
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import cv2
import numpy as np
import pandas as pd

from fragtrack.config import OrchestrationConfig, PipelineConfig, SegmentationConfig
from fragtrack.errors import FrameReadError, InputError
from fragtrack.io.annotations import labelled_frames, read_labels
from fragtrack.io.archive import Experiment
from fragtrack.io.experiment_store import Outputs
from fragtrack.io.frames import FrameSource
from fragtrack.io.manifest import DigestMode, digest_frame_source, digest_value
from fragtrack.io.maskrcnn_weights import file_digest, read_weights, resolve_weights
from fragtrack.lifeline import end_with_parent
from fragtrack.schema import DETECTIONS, empty, from_records
from fragtrack.segmentation import BackgroundModel, build_background, detection_records
from fragtrack.steps.declared import Step, StepContext, WorkUnit
from fragtrack.steps.opened import open_for_step

DEFAULT_CHUNK = 100
_FRAMES_IN_MEMORY = 8
_MAX_LISTED = 10

Progress = Callable[[int], None]
"""Called with the number of frames just segmented (for a progress bar)."""


def background_source(
    experiment: Experiment, camera_id: str, config: SegmentationConfig
) -> tuple[FrameSource, list[int]]:
    """The frames one camera's background is built from: its background frames, else the
    first ``config.background_frames`` frames of the range. Returns the source and numbers."""
    source = experiment.background_frames(camera_id)
    if source is not None:
        return source, list(source.frame_numbers)
    frames_source = experiment.frames(camera_id)
    first = experiment.frame_range[0]
    last = min(first + config.background_frames - 1, frames_source.last_frame)
    return frames_source, list(range(first, last + 1))


def background_model(
    experiment: Experiment, camera_id: str, config: SegmentationConfig
) -> BackgroundModel:
    """Background of one camera: its background frames, else the first frames of the range."""
    source, numbers = background_source(experiment, camera_id, config)
    stack = source.read_many(numbers)
    return build_background(stack, bit_depth=experiment.frames(camera_id).bit_depth)


def frame_chunks(frame_numbers: Sequence[int], chunk_size: int) -> list[list[int]]:
    """``frame_numbers`` cut into consecutive chunks of ``chunk_size`` (the last may be
    shorter): the unit of segmentation work, in-process and as Prefect tasks."""
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise InputError(f"is {chunk_size!r}", field="chunk_size", expected="an integer ≥ 1")
    numbers = list(frame_numbers)
    return [numbers[start : start + chunk_size] for start in range(0, len(numbers), chunk_size)]


def _read_chunk(
    source: FrameSource, numbers: list[int], skipped: dict[int, str]
) -> tuple[np.ndarray, list[int]]:
    frames, kept = [], []
    for number in numbers:
        try:
            frames.append(source.read(number))
            kept.append(number)
        except FrameReadError as exc:
            skipped[number] = str(exc)
    if not frames:
        return np.empty((0, source.height, source.width), dtype=source.dtype), kept
    return np.stack(frames), kept


def segment_chunk(
    experiment: Experiment,
    camera_id: str,
    numbers: Sequence[int],
    model: BackgroundModel,
    config: SegmentationConfig,
) -> tuple[pd.DataFrame, dict[int, str]]:
    """Detections of one camera in one chunk of frames.

    Parameters
    ----------
    experiment : Experiment
    camera_id : str
    numbers : sequence of int
        The chunk's frame numbers (:func:`frame_chunks`).
    model : BackgroundModel
        The camera's background (:func:`background_model`).
    config : SegmentationConfig

    Returns
    -------
    detections : pandas.DataFrame
        The :data:`~fragtrack.schema.DETECTIONS` rows of these frames.
    skipped : dict of int to str
        Frame number → why it could not be read (such frames are left out).
    """
    skipped: dict[int, str] = {}
    segment = frame_segmenter(model, config)
    source = experiment.frames(camera_id)
    numbers = list(numbers)
    records: list[dict[str, object]] = []
    # A few frames at a time: a chunk of 1024² frames would otherwise sit in memory whole.
    for start in range(0, len(numbers), _FRAMES_IN_MEMORY):
        frames, kept = _read_chunk(source, numbers[start : start + _FRAMES_IN_MEMORY], skipped)
        records.extend(
            detection_records(
                frames,
                np.asarray(kept, dtype=np.int64),
                model,
                config,
                camera_id=camera_id,
                experiment_id=experiment.experiment_id,
                fps=experiment.fps,
                segment=segment,
            )
        )
    return from_records(records, DETECTIONS), skipped


@functools.lru_cache(maxsize=2)
def _network(path: str, mtime_ns: int, size: int, threads: int, device: str) -> Any:
    """The Mask R-CNN of a weights file, loaded once per process (and again if it changes)."""
    import torch

    from fragtrack.segmentation.maskrcnn import network_from_weights, resolve_device

    torch.set_num_threads(threads)
    try:
        return network_from_weights(read_weights(path)).to(resolve_device(device))
    except InputError as exc:
        if exc.path is None:
            raise InputError(
                exc.message, path=path, field=exc.field, expected=exc.expected
            ) from exc
        raise


_NETWORK_METHODS = ("maskrcnn", "auto")


def check_segmentation(config: SegmentationConfig) -> None:
    """Fail early, before any frame is read, on a Mask R-CNN setting that cannot work.

    Raises
    ------
    InputError
        The weights file is missing or unreadable (names the file).
    """
    if config.method not in _NETWORK_METHODS:
        return
    weights = resolve_weights(config.maskrcnn.weights)
    stat = os.stat(weights) if weights.is_file() else None
    if stat is None:
        raise InputError(
            "does not exist",
            path=weights,
            field="segmentation.maskrcnn.weights",
            expected="a weights file written by `fragtrack train-maskrcnn`, or 'default'",
        )
    settings = config.maskrcnn
    _network(str(weights), stat.st_mtime_ns, stat.st_size, settings.threads, settings.device)


def frame_segmenter(
    model: BackgroundModel, config: SegmentationConfig
) -> Callable[[np.ndarray], list[dict[str, object]]] | None:
    """The per-frame segmentation of ``config.method`` (``None``: background subtraction)."""
    if config.method not in _NETWORK_METHODS:
        return None
    from fragtrack.segmentation.auto import segment_frame_auto
    from fragtrack.segmentation.maskrcnn import segment_frame_maskrcnn

    check_segmentation(config)
    weights = resolve_weights(config.maskrcnn.weights)
    stat = os.stat(weights)
    settings = config.maskrcnn
    network = _network(
        str(weights), stat.st_mtime_ns, stat.st_size, settings.threads, settings.device
    )
    return functools.partial(
        segment_frame_auto if config.method == "auto" else segment_frame_maskrcnn,
        model=model,
        network=network,
        segmentation=config,
        config=config.maskrcnn,
    )


# FrameSource's refusal of a frame with values above the declared bit depth (fragtrack.io.frames).
_ABOVE_BIT_DEPTH = re.compile(
    r"frame (?P<frame>\d+) holds the value (?P<top>\d+), more than (?P<bits>\d+) bits "
    r"\((?P<pixels>\d+) pixels above (?P<limit>\d+)\)"
)


def _listed(numbers: Sequence[int]) -> str:
    shown = ", ".join(str(n) for n in list(numbers)[:_MAX_LISTED])
    return shown + (", …" if len(numbers) > _MAX_LISTED else "")


def skipped_problems(camera_id: str, skipped: Mapping[int, str]) -> list[str]:
    """The problem lines of one camera's unreadable frames: one line for all the frames with
    values above the declared bit depth (their count, pixels and largest value), then the
    others (few listed, many summarized)."""
    problems = []
    bright = {n: _ABOVE_BIT_DEPTH.search(why) for n, why in skipped.items()}
    bright = {n: found for n, found in bright.items() if found is not None}
    if bright:
        first = next(iter(bright.values()))
        pixels = sum(int(found["pixels"]) for found in bright.values())
        top = max(int(found["top"]) for found in bright.values())
        frames = "1 frame was" if len(bright) == 1 else f"{len(bright)} frames were"
        problems.append(
            f"camera {camera_id}: {frames} skipped ({_listed(list(bright))}): {pixels} pixels "
            f"in all hold more than {first['bits']} bits (values above {first['limit']}, the "
            f"largest {top}); such frames are left out of segmentation and tracking (check "
            "the camera's bit_depth)"
        )
    others = {n: why for n, why in skipped.items() if n not in bright}
    lines = [f"camera {camera_id}: frame {n} skipped: {why}" for n, why in others.items()]
    if len(lines) > _MAX_LISTED:
        lines = [
            f"camera {camera_id}: {len(others)} frames skipped ({_listed(list(others))}); the "
            f"first: {next(iter(others.values()))}"
        ]
    return problems + lines


def concat_detections(tables: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """Detection tables one after the other (empty ones dropped; none gives the schema's
    empty table)."""
    kept = [table for table in tables if len(table)]
    return pd.concat(kept, ignore_index=True) if kept else empty(DETECTIONS)


def segment_camera(
    experiment: Experiment,
    camera_id: str,
    config: SegmentationConfig,
    *,
    model: BackgroundModel | None = None,
    chunk_size: int = DEFAULT_CHUNK,
    progress: Progress | None = None,
) -> tuple[pd.DataFrame, list[str]]:
    """Detections of one camera over the experiment's frame range, chunk by chunk
    (:func:`segment_chunk` on each of :func:`frame_chunks`).

    Returns
    -------
    detections : pandas.DataFrame
        The :data:`~fragtrack.schema.DETECTIONS` rows of this camera.
    problems : list of str
        One line per frame that could not be read (and was skipped).
    """
    chunks = frame_chunks(experiment.frame_numbers, chunk_size)
    model = model or background_model(experiment, camera_id, config)
    skipped: dict[int, str] = {}
    tables = []
    for numbers in chunks:
        detections, lost = segment_chunk(experiment, camera_id, numbers, model, config)
        tables.append(detections)
        skipped.update(lost)
        if progress is not None:
            progress(len(numbers))
    return concat_detections(tables), skipped_problems(camera_id, skipped)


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


def segment_processes(orchestration: OrchestrationConfig) -> int:
    """How many processes segment chunks (``orchestration.segment_processes``; 0: one per core
    this process may run on, so a run pinned to cores, e.g. by ``taskset``, uses those)."""
    if orchestration.segment_processes < 0:
        raise InputError(
            f"is {orchestration.segment_processes}",
            field="orchestration.segment_processes",
            expected="≥ 0",
        )
    if orchestration.segment_processes:
        return orchestration.segment_processes
    return 1 if orchestration.task_runner == "dask" else usable_cores()


def usable_cores() -> int:
    """The cores this process may run on (its affinity where the system has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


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


def _start_worker(parent_pid: int) -> None:
    """Set up a segmentation process: it ends with the run (a killed run leaves no worker
    behind), and OpenCV works in its thread alone (the pool has a process per core, so
    OpenCV's own threads would only wait on the other processes' cores)."""
    cv2.setNumThreads(1)
    end_with_parent(parent_pid)


def _pool(processes: int) -> ProcessPoolExecutor:
    """The process pool of this process's runs (made on first use; its size then stays)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            # spawn, not fork: the flow runs threads (a forked child of a threaded process
            # may inherit a held lock)
            context = multiprocessing.get_context("spawn")
            _POOL = ProcessPoolExecutor(
                max_workers=processes,
                mp_context=context,
                initializer=_start_worker,
                initargs=(os.getpid(),),
            )
        return _POOL


def _reset_pool() -> None:
    global _POOL
    with _POOL_LOCK:
        if _POOL is not None:
            _POOL.shutdown(wait=False, cancel_futures=True)
        _POOL = None


def network_digest(config: SegmentationConfig) -> dict[str, str]:
    """With method ``maskrcnn``, the weights file's digest (an input of every chunk, so that
    retrained weights segment anew); nothing otherwise.

    Raises
    ------
    InputError
        The method needs weights that are not set or not there (:func:`check_segmentation`).
    """
    if config.method not in _NETWORK_METHODS:
        return {}
    check_segmentation(config)
    return {"maskrcnn_weights": file_digest(resolve_weights(config.maskrcnn.weights))}


def background_action(
    context: StepContext, *, camera_id: str, segmentation: SegmentationConfig
) -> Outputs:
    """Build camera ``camera_id``'s background model and store it."""
    model = background_model(context.experiment(), camera_id, segmentation)
    return context.outputs.write_background(camera_id, model)


def segment_chunk_action(
    context: StepContext,
    *,
    camera_id: str,
    index: int,
    frames: list[int],
    segmentation: SegmentationConfig,
    processes: int = 1,
) -> Outputs:
    """Segment one chunk of one camera against its stored background; store the detections
    (:data:`~fragtrack.schema.DETECTIONS`) and the frames that could not be read.

    With ``processes`` > 1 (:func:`segment_processes`) the chunk is segmented in this
    process's pool of that many processes, not in the calling thread; a daemonic process (a
    Dask worker) cannot have children and segments in its thread.
    """
    model = context.outputs.read_background(camera_id)
    job = (context.experiment_dir, camera_id, list(frames), model, segmentation)
    if processes > 1 and not multiprocessing.current_process().daemon:
        try:
            detections, skipped = _pool(processes).submit(_segment_here, *job).result()
        except BrokenProcessPool:  # a worker died (killed, out of memory): a new pool next time
            _reset_pool()
            raise
    else:
        detections, skipped = _segment_here(*job)
    return context.outputs.write_chunk(camera_id, index, detections, skipped)


BACKGROUND = Step("background", "camera", ("segmentation",), background_action)
SEGMENT = Step("segment", "chunk", ("segmentation",), segment_chunk_action)


def background_units(
    experiment: Experiment,
    experiment_id: str,
    camera_ids: Sequence[str],
    settings: PipelineConfig,
    validated: Mapping[str, str],
) -> list[WorkUnit]:
    """One background unit per tracking camera."""
    mode = settings.orchestration.digest_mode
    return [
        BACKGROUND.work(
            experiment_id,
            str(experiment.folder),
            {
                **validated,
                "frames": background_digest(experiment, camera_id, settings.segmentation, mode),
            },
            camera_id=camera_id,
        )
        for camera_id in camera_ids
    ]


def chunk_units(
    experiment: Experiment,
    experiment_id: str,
    camera_ids: Sequence[str],
    settings: PipelineConfig,
    validated: Mapping[str, str],
    backgrounds: Mapping[str, Mapping[str, str]],
) -> list[WorkUnit]:
    """The (camera, chunk) units: camera A's chunks first, each in frame order."""
    mode = settings.orchestration.digest_mode
    weights = network_digest(settings.segmentation)
    return [
        SEGMENT.work(
            experiment_id,
            str(experiment.folder),
            {
                **validated,
                **backgrounds[camera_id],
                **weights,
                "frames": frames_digest(experiment, camera_id, numbers, mode=mode),
            },
            camera_id=camera_id,
            index=index,
            frames=list(numbers),
        ).running_with(processes=segment_processes(settings.orchestration))
        for camera_id in camera_ids
        for index, numbers in enumerate(
            frame_chunks(experiment.frame_numbers, settings.orchestration.frame_chunk)
        )
    ]


def maskrcnn_training_crops(
    experiment: Experiment,
    camera_id: str,
    count: int,
    config: SegmentationConfig,
) -> tuple[list[Any], list[int]]:
    """Training crops of one camera from up to ``count`` labelled frames, evenly spaced
    (:mod:`fragtrack.io.annotations`); background model as for segmentation.

    Returns
    -------
    crops : list of TrainingCrop
        :func:`fragtrack.segmentation.maskrcnn.training_crops` of the frames.
    frames : list of int
        The frames used (none when the camera has no label images).
    """
    from fragtrack.segmentation.maskrcnn import training_crops

    if count < 1:
        raise InputError(f"is {count}", field="frames_per_camera", expected="≥ 1")
    source = experiment.frames(camera_id)
    labelled = {
        n: path
        for n, path in labelled_frames(experiment.folder, camera_id).items()
        if n in set(experiment.frame_numbers)
    }
    if not labelled:
        return [], []
    numbers = list(labelled)
    picks = sorted({numbers[int(i)] for i in np.linspace(0, len(numbers) - 1, count)})
    model = background_model(experiment, camera_id, config)
    crops = []
    for number in picks:
        frame = source.read(number)
        labels = read_labels(labelled[number], frame.shape)
        crops.extend(training_crops(frame, labels, model, config, config.maskrcnn))
    return crops, picks
