"""One experiment's two-camera tracking steps as plain functions, and their in-process run.

The steps (issue 4): background model and segmentation per camera (in chunks of frames), epipolar
correspondence, triangulation, Kalman tracking, motion smoothing. Each step takes arrays,
tables and records and returns tables; frames come from the experiment's lazy frame sources
(:mod:`fragtrack.io.archive`), results go to an :class:`~fragtrack.io.store.ArtifactStore`
through :func:`save_tracking`. The orchestration (tasks, flows) calls the same functions.

Bad input does not stop the run: a frame that cannot be read is skipped for that camera, and
every such problem, frames without detections, one-view and ambiguous detections are listed in
:attr:`TrackingResult.problems`.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import queue
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from fragtrack.config import PipelineConfig, SegmentationConfig
from fragtrack.errors import ConfigError, FrameReadError, InputError
from fragtrack.io.annotations import labelled_frames, read_labels
from fragtrack.io.archive import Experiment, open_experiment
from fragtrack.io.frames import FrameSource
from fragtrack.io.maskrcnn_weights import read_weights
from fragtrack.io.store import ArtifactStore
from fragtrack.records import Camera
from fragtrack.schema import DETECTIONS, MATCHES, POINTS, TRACKS, empty
from fragtrack.segmentation import BackgroundModel, build_background, segment_frames
from fragtrack.stereo.matching import match_detections
from fragtrack.stereo.triangulation import triangulate_matches
from fragtrack.tracking.kalman import track_points
from fragtrack.tracking.motion import smooth_tracks

DEFAULT_CHUNK = 50
PARALLEL_MIN_FRAMES = 100
"""Experiments with fewer frames segment their cameras in this process (a child process
costs about a second to start)."""
_MAX_LISTED = 10

Progress = Callable[[int], None]
"""Called with the number of frames just segmented (for a progress bar)."""


@dataclass(frozen=True, eq=False)
class TrackingResult:
    """The tables of one experiment's tracking and what went wrong on the way."""

    experiment_id: str
    detections: pd.DataFrame
    matches: pd.DataFrame
    points: pd.DataFrame
    tracks: pd.DataFrame
    problems: tuple[str, ...]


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
    frames, kept = _read_chunk(experiment.frames(camera_id), list(numbers), skipped)
    detections = segment_frames(
        frames,
        np.asarray(kept, dtype=np.int64),
        model,
        config,
        camera_id=camera_id,
        experiment_id=experiment.experiment_id,
        fps=experiment.fps,
        segment=segment,
    )
    return detections, skipped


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


def check_segmentation(config: SegmentationConfig) -> None:
    """Fail early, before any frame is read, on a Mask R-CNN setting that cannot work.

    Raises
    ------
    ConfigError
        ``method`` is ``maskrcnn`` without ``maskrcnn.weights``.
    InputError
        The weights file is missing or unreadable (names the file).
    """
    if config.method != "maskrcnn":
        return
    weights = config.maskrcnn.weights
    if not weights:
        raise ConfigError(
            "is not set",
            field="segmentation.maskrcnn.weights",
            expected="the weights file of `fragtrack train-maskrcnn` for method maskrcnn",
        )
    stat = os.stat(weights) if os.path.isfile(weights) else None
    if stat is None:
        raise InputError(
            "does not exist",
            path=weights,
            field="segmentation.maskrcnn.weights",
            expected="a weights file written by `fragtrack train-maskrcnn`",
        )
    settings = config.maskrcnn
    path = os.path.abspath(weights)
    _network(path, stat.st_mtime_ns, stat.st_size, settings.threads, settings.device)


def frame_segmenter(
    model: BackgroundModel, config: SegmentationConfig
) -> Callable[[np.ndarray], list[dict[str, object]]] | None:
    """The per-frame segmentation of ``config.method`` (``None``: background subtraction)."""
    if config.method != "maskrcnn":
        return None
    from fragtrack.segmentation.maskrcnn import segment_frame_maskrcnn

    check_segmentation(config)
    weights = os.path.abspath(str(config.maskrcnn.weights))
    stat = os.stat(weights)
    settings = config.maskrcnn
    network = _network(weights, stat.st_mtime_ns, stat.st_size, settings.threads, settings.device)
    return functools.partial(
        segment_frame_maskrcnn,
        model=model,
        network=network,
        segmentation=config,
        config=config.maskrcnn,
    )


def skipped_problems(camera_id: str, skipped: Mapping[int, str]) -> list[str]:
    """The problem lines of one camera's unreadable frames (few listed, many summarized)."""
    problems = [f"camera {camera_id}: frame {n} skipped: {why}" for n, why in skipped.items()]
    if len(problems) > _MAX_LISTED:
        listed = ", ".join(str(n) for n in list(skipped)[:_MAX_LISTED])
        problems = [
            f"camera {camera_id}: {len(skipped)} frames skipped ({listed}, …); the first: "
            f"{next(iter(skipped.values()))}"
        ]
    return problems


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


def _summarize(
    experiment: Experiment, detections: pd.DataFrame, matches: pd.DataFrame, points: pd.DataFrame
) -> list[str]:
    lines = []
    for camera_id in experiment.camera_ids[:2]:
        seen = set(detections.loc[detections.camera_id == camera_id, "frame"])
        empty_frames = [f for f in experiment.frame_numbers if f not in seen]
        if empty_frames:
            lines.append(f"camera {camera_id}: {len(empty_frames)} frames without detections")
    if len(matches):
        status = matches["status"].value_counts()
        for name in ("single_view", "ambiguous"):
            if status.get(name, 0):
                lines.append(f"{int(status[name])} {name.replace('_', '-')} detections")
    bad = points[points["status"] != "ok"] if len(points) else points
    if len(bad):
        lines.append(f"{len(bad)} matched pairs gave no 3D point ({sorted(set(bad.status))})")
    return lines


def _segment_in_child(
    folder: str,
    camera_id: str,
    config: SegmentationConfig,
    chunk_size: int,
    frames_done: Any = None,
) -> tuple[pd.DataFrame, list[str]]:
    """Worker of :func:`_segment_cameras`: reopen the experiment and segment one camera,
    putting the frames of every finished chunk on the ``frames_done`` queue (if any)."""
    experiment = open_experiment(folder)
    report = frames_done.put if frames_done is not None else None
    return segment_camera(experiment, camera_id, config, chunk_size=chunk_size, progress=report)


def _drain(frames_done: Any, progress: Progress) -> None:
    while True:
        try:
            progress(frames_done.get_nowait())
        except queue.Empty:
            return


def _segment_cameras(
    experiment: Experiment,
    camera_ids: list[str],
    config: PipelineConfig,
    chunk_size: int,
    progress: Progress | None,
) -> list[tuple[pd.DataFrame, list[str]]]:
    """Detections and problems per camera: one process per camera, or one after the other."""
    processes = min(config.segmentation.camera_processes, len(camera_ids))
    if processes < 1:
        raise InputError(
            f"is {config.segmentation.camera_processes}",
            field="segmentation.camera_processes",
            expected="≥ 1",
        )
    if processes == 1 or len(experiment.frame_numbers) < PARALLEL_MIN_FRAMES:
        return [
            segment_camera(
                experiment, camera_id, config.segmentation, chunk_size=chunk_size, progress=progress
            )
            for camera_id in camera_ids
        ]
    # spawn, not fork: the caller may run threads (a Prefect worker), and a forked child of a
    # threaded process can deadlock on a lock held by another thread.
    context = multiprocessing.get_context("spawn")
    with (
        context.Manager() as manager,
        ProcessPoolExecutor(max_workers=processes, mp_context=context) as pool,
    ):
        frames_done = manager.Queue() if progress is not None else None
        futures = [
            pool.submit(
                _segment_in_child,
                str(experiment.folder),
                camera_id,
                config.segmentation,
                chunk_size,
                frames_done,
            )
            for camera_id in camera_ids
        ]
        pending = set(futures)
        while pending:  # the children's chunks reach the progress bar as they finish
            _, pending = wait(pending, timeout=0.25)
            if progress is not None:
                _drain(frames_done, progress)
        return [future.result() for future in futures]


def partial_detections(
    detections: pd.DataFrame, contact_px: float = 1.5
) -> set[tuple[str, int, int]]:
    """``(camera_id, frame, detection_id)`` of the Mask R-CNN instances that touch another
    instance of their frame: fragments that overlap in the view, where at least one is seen
    only in part, so its silhouette centroid is not its projection."""
    from fragtrack.segmentation.contours import contour_from_flat
    from fragtrack.shape.reconstruct import in_contact

    found: set[tuple[str, int, int]] = set()
    if not len(detections):
        return found
    split = detections[detections["method"] == "maskrcnn"]
    for (camera_id, frame), group in split.groupby(["camera_id", "frame"]):
        if len(group) < 2:
            continue
        contours = [contour_from_flat(c) for c in group["contour_uv_px"]]
        ids = group["detection_id"].to_numpy()
        for i in range(len(group)):
            for j in range(i + 1, len(group)):
                if in_contact(contours[i], contours[j], contact_px):
                    found.update(
                        {(camera_id, int(frame), int(ids[i])), (camera_id, int(frame), int(ids[j]))}
                    )
    return found


def partial_points(
    points: pd.DataFrame, partial: set[tuple[str, int, int]], cam_a: Camera, cam_b: Camera
) -> np.ndarray | None:
    """Per point: one of its detections is in ``partial`` (``None`` when nothing is)."""
    if not partial:
        return None
    frames = points["frame"].to_numpy()
    a = points["detection_id_a"].to_numpy()
    b = points["detection_id_b"].to_numpy()
    return np.array(
        [
            (cam_a.camera_id, int(f), int(i)) in partial
            or (cam_b.camera_id, int(f), int(j)) in partial
            for f, i, j in zip(frames, a, b, strict=True)
        ],
        dtype=bool,
    )


def tracking_cameras(experiment: Experiment) -> tuple[Camera, Camera]:
    """The two cameras the experiment is tracked with (the first two of its rig)."""
    if experiment.rig is None or len(experiment.rig.cameras) < 2:
        raise InputError(
            "needs a calibrated rig of two cameras",
            path=experiment.yaml_path,
            field="cameras",
            expected="two cameras with calibration files",
        )
    cam_a, cam_b = experiment.rig.cameras[:2]
    return cam_a, cam_b


def track_detections(
    experiment: Experiment,
    detections: pd.DataFrame,
    config: PipelineConfig,
    problems: Sequence[str] = (),
) -> TrackingResult:
    """Match, triangulate, track and smooth the detections of both cameras.

    Parameters
    ----------
    experiment : Experiment
        With a rig of two cameras (:func:`tracking_cameras`).
    detections : pandas.DataFrame
        The :data:`~fragtrack.schema.DETECTIONS` rows of both cameras (camera A's first).
    config : PipelineConfig
    problems : sequence of str
        Problems met before (unreadable frames); the result lists them first.

    Returns
    -------
    TrackingResult
    """
    cam_a, cam_b = tracking_cameras(experiment)
    found = list(problems)
    if len(detections):
        matches = match_detections(
            detections, cam_a, cam_b, config.stereo, experiment_id=experiment.experiment_id
        )
    else:
        matches = empty(MATCHES)
    points = (
        triangulate_matches(matches, detections, cam_a, cam_b) if len(matches) else empty(POINTS)
    )
    gravity = config.tracking.gravity_mm_s2 or experiment.gravity_rig_mm_s2
    if len(points):
        tracks = track_points(
            points,
            config.tracking,
            fps=experiment.fps,
            gravity_mm_s2=np.asarray(gravity, dtype=np.float64),
            experiment_id=experiment.experiment_id,
            partial=partial_points(points, partial_detections(detections), cam_a, cam_b),
        )
    else:
        tracks = empty(TRACKS)
    if len(tracks):
        tracks = smooth_tracks(tracks, config.motion)
    found.extend(_summarize(experiment, detections, matches, points))
    if len(tracks) == 0:
        found.append("no fragment was tracked")
    return TrackingResult(
        experiment_id=experiment.experiment_id,
        detections=detections,
        matches=matches,
        points=points,
        tracks=tracks,
        problems=tuple(found),
    )


def track_experiment(
    experiment: Experiment,
    config: PipelineConfig,
    *,
    chunk_size: int = DEFAULT_CHUNK,
    progress: Progress | None = None,
) -> TrackingResult:
    """Run segmentation, matching, triangulation, tracking and smoothing on one experiment.

    Segmentation runs :func:`segment_camera` per camera (one process per camera for long
    experiments), then :func:`track_detections`; the Prefect flow runs the same pieces as
    tasks (a segmentation task per camera and chunk).

    Parameters
    ----------
    experiment : Experiment
        From :func:`fragtrack.io.archive.open_experiment`, with a rig of two cameras (the first
        two cameras are used).
    config : PipelineConfig
    chunk_size : int
        Frames per segmentation call.
    progress : callable, optional
        Receives the number of frames segmented, per chunk and camera (also when the cameras
        are segmented in child processes, ``segmentation.camera_processes`` > 1).

    Returns
    -------
    TrackingResult
    """
    check_segmentation(config.segmentation)
    cam_a, cam_b = tracking_cameras(experiment)
    problems: list[str] = []
    tables = []
    for detections, lines in _segment_cameras(
        experiment, [cam_a.camera_id, cam_b.camera_id], config, chunk_size, progress
    ):
        tables.append(detections)
        problems.extend(lines)
    return track_detections(experiment, concat_detections(tables), config, problems)


def save_tracking(store: ArtifactStore, result: TrackingResult) -> dict[str, str]:
    """Write the four tables of ``result`` to the store; returns table name → key.

    The tracks go to ``tracking/tracks.parquet`` (:attr:`ExperimentKeys.tracked`); the shape
    stage's merge (:func:`fragtrack.reconstruction.merge_centred_tracks`) writes the final
    ``tracks.parquet`` from them.
    """
    keys = store.experiment(result.experiment_id)
    written = {}
    for name, key, frame, schema in (
        ("detections", keys.detections, result.detections, DETECTIONS),
        ("matches", keys.matches, result.matches, MATCHES),
        ("points", keys.points, result.points, POINTS),
        ("tracks", keys.tracked, result.tracks, TRACKS),
    ):
        store.write_table(key, frame, schema)
        written[name] = key
    return written


def save_background(
    store: ArtifactStore, experiment_id: str, camera_id: str, model: BackgroundModel
) -> dict[str, str]:
    """Write one camera's background model to the store; returns ``{key: sha256}``."""
    key = store.experiment(experiment_id).background(camera_id)
    arrays = {
        "background": model.background,
        "background_dn": model.background_dn,
        "noise_sigma_dn": np.float64(model.noise_sigma_dn),
        "bit_depth": np.int64(model.bit_depth),
        "n_frames": np.int64(model.n_frames),
    }
    return {key: store.write_arrays(key, arrays)}


def load_background(store: ArtifactStore, experiment_id: str, camera_id: str) -> BackgroundModel:
    """The background model :func:`save_background` wrote for ``camera_id``."""
    arrays = store.read_arrays(store.experiment(experiment_id).background(camera_id))
    return BackgroundModel(
        background=arrays["background"],
        background_dn=arrays["background_dn"],
        noise_sigma_dn=float(arrays["noise_sigma_dn"]),
        bit_depth=int(arrays["bit_depth"]),
        n_frames=int(arrays["n_frames"]),
    )


def save_detection_chunk(
    store: ArtifactStore,
    experiment_id: str,
    camera_id: str,
    index: int,
    detections: pd.DataFrame,
    skipped: Mapping[int, str],
) -> dict[str, str]:
    """Write one chunk's detections and its unreadable frames; returns ``{key: sha256}``."""
    keys = store.experiment(experiment_id)
    table = keys.detection_chunk(camera_id, index)
    lost = keys.chunk_skipped(camera_id, index)
    return {
        table: store.write_table(table, detections, DETECTIONS),
        lost: store.write_json(lost, {"skipped": {str(n): why for n, why in skipped.items()}}),
    }


def load_detection_chunks(
    store: ArtifactStore, experiment_id: str, chunks: Sequence[tuple[str, int]]
) -> tuple[pd.DataFrame, list[str]]:
    """The detections of ``(camera_id, chunk index)`` chunks, in that order, and the problem
    lines of their unreadable frames (as :func:`segment_camera` gives them)."""
    keys = store.experiment(experiment_id)
    tables = []
    skipped: dict[str, dict[int, str]] = {}
    for camera_id, index in chunks:
        tables.append(store.read_table(keys.detection_chunk(camera_id, index), DETECTIONS))
        lost = store.read_json(keys.chunk_skipped(camera_id, index))["skipped"]
        skipped.setdefault(camera_id, {}).update({int(n): why for n, why in lost.items()})
    problems = [
        line for camera_id, lost in skipped.items() for line in skipped_problems(camera_id, lost)
    ]
    return concat_detections(tables), problems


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
