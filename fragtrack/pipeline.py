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

import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
import pandas as pd

from fragtrack.config import PipelineConfig, SegmentationConfig
from fragtrack.errors import FrameReadError, InputError
from fragtrack.io.archive import Experiment, open_experiment
from fragtrack.io.frames import FrameSource
from fragtrack.io.store import ArtifactStore
from fragtrack.motion import smooth_tracks
from fragtrack.schema import DETECTIONS, MATCHES, POINTS, TRACKS, empty
from fragtrack.segmentation import BackgroundModel, build_background, segment_frames
from fragtrack.stereo import match_detections
from fragtrack.tracking import track_points
from fragtrack.triangulation import triangulate_matches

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


def background_model(
    experiment: Experiment, camera_id: str, config: SegmentationConfig
) -> BackgroundModel:
    """Background of one camera: its background frames, else the first frames of the range."""
    source = experiment.background_frames(camera_id)
    frames_source = experiment.frames(camera_id)
    if source is not None:
        stack = source.read_many(source.frame_numbers)
    else:
        first = experiment.frame_range[0]
        last = min(first + config.background_frames - 1, frames_source.last_frame)
        stack = frames_source.read_many(range(first, last + 1))
    return build_background(stack, bit_depth=frames_source.bit_depth)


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


def segment_camera(
    experiment: Experiment,
    camera_id: str,
    config: SegmentationConfig,
    *,
    model: BackgroundModel | None = None,
    chunk_size: int = DEFAULT_CHUNK,
    progress: Progress | None = None,
) -> tuple[pd.DataFrame, list[str]]:
    """Detections of one camera over the experiment's frame range, chunk by chunk.

    Returns
    -------
    detections : pandas.DataFrame
        The :data:`~fragtrack.schema.DETECTIONS` rows of this camera.
    problems : list of str
        One line per frame that could not be read (and was skipped).
    """
    if chunk_size < 1:
        raise InputError(f"is {chunk_size}", field="chunk_size", expected="≥ 1")
    model = model or background_model(experiment, camera_id, config)
    source = experiment.frames(camera_id)
    skipped: dict[int, str] = {}
    tables = []
    numbers = list(experiment.frame_numbers)
    for start in range(0, len(numbers), chunk_size):
        frames, kept = _read_chunk(source, numbers[start : start + chunk_size], skipped)
        tables.append(
            segment_frames(
                frames,
                np.asarray(kept, dtype=np.int64),
                model,
                config,
                camera_id=camera_id,
                experiment_id=experiment.experiment_id,
                fps=experiment.fps,
            )
        )
        if progress is not None:
            progress(len(numbers[start : start + chunk_size]))
    tables = [table for table in tables if len(table)]
    detections = pd.concat(tables, ignore_index=True) if tables else empty(DETECTIONS)
    problems = [f"camera {camera_id}: frame {n} skipped: {why}" for n, why in skipped.items()]
    if len(problems) > _MAX_LISTED:
        listed = ", ".join(str(n) for n in list(skipped)[:_MAX_LISTED])
        problems = [
            f"camera {camera_id}: {len(skipped)} frames skipped ({listed}, …); the first: "
            f"{next(iter(skipped.values()))}"
        ]
    return detections, problems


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
    folder: str, camera_id: str, config: SegmentationConfig, chunk_size: int
) -> tuple[pd.DataFrame, list[str]]:
    """Worker of :func:`_segment_cameras`: reopen the experiment and segment one camera."""
    experiment = open_experiment(folder)
    return segment_camera(experiment, camera_id, config, chunk_size=chunk_size)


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
    with ProcessPoolExecutor(max_workers=processes, mp_context=context) as pool:
        futures = [
            pool.submit(
                _segment_in_child,
                str(experiment.folder),
                camera_id,
                config.segmentation,
                chunk_size,
            )
            for camera_id in camera_ids
        ]
        results = []
        for future in futures:
            results.append(future.result())
            if progress is not None:
                progress(len(experiment.frame_numbers))
    return results


def track_experiment(
    experiment: Experiment,
    config: PipelineConfig,
    *,
    chunk_size: int = DEFAULT_CHUNK,
    progress: Progress | None = None,
) -> TrackingResult:
    """Run segmentation, matching, triangulation, tracking and smoothing on one experiment.

    Parameters
    ----------
    experiment : Experiment
        From :func:`fragtrack.io.archive.open_experiment`, with a rig of two cameras (the first
        two cameras are used).
    config : PipelineConfig
    chunk_size : int
        Frames per segmentation call.
    progress : callable, optional
        Receives the number of frames segmented, per chunk and camera (per camera when the
        cameras are segmented in child processes, ``segmentation.camera_processes`` > 1).

    Returns
    -------
    TrackingResult
    """
    if experiment.rig is None or len(experiment.rig.cameras) < 2:
        raise InputError(
            "needs a calibrated rig of two cameras",
            path=experiment.yaml_path,
            field="cameras",
            expected="two cameras with calibration files",
        )
    cam_a, cam_b = experiment.rig.cameras[:2]
    problems: list[str] = []
    tables = []
    for detections, lines in _segment_cameras(
        experiment, [cam_a.camera_id, cam_b.camera_id], config, chunk_size, progress
    ):
        tables.append(detections)
        problems.extend(lines)
    tables = [table for table in tables if len(table)]
    detections = pd.concat(tables, ignore_index=True) if tables else empty(DETECTIONS)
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
        )
    else:
        tracks = empty(TRACKS)
    if len(tracks):
        tracks = smooth_tracks(tracks, config.motion)
    problems.extend(_summarize(experiment, detections, matches, points))
    if len(tracks) == 0:
        problems.append("no fragment was tracked")
    return TrackingResult(
        experiment_id=experiment.experiment_id,
        detections=detections,
        matches=matches,
        points=points,
        tracks=tracks,
        problems=tuple(problems),
    )


def save_tracking(store: ArtifactStore, result: TrackingResult) -> dict[str, str]:
    """Write the four tables of ``result`` to the store; returns table name → key."""
    keys = store.experiment(result.experiment_id)
    written = {}
    for name, key, frame, schema in (
        ("detections", keys.detections, result.detections, DETECTIONS),
        ("matches", keys.matches, result.matches, MATCHES),
        ("points", keys.points, result.points, POINTS),
        ("tracks", keys.tracks, result.tracks, TRACKS),
    ):
        store.write_table(key, frame, schema)
        written[name] = key
    return written
