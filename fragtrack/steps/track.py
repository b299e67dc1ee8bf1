"""The track step: the chunks' detections → epipolar matches → 3D points → Kalman tracks →
smoothed motion, stored as the experiment's four tracking tables.

:func:`track_detections` is the computation (tables in, tables out); :func:`track_action` is
the step around it. Problems (unreadable frames, frames without detections, one-view and
ambiguous detections) are logged as warnings, which the run records as the step's problems.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from fragtrack.config import MotionConfig, PipelineConfig, StereoConfig, TrackingConfig
from fragtrack.errors import InputError
from fragtrack.io.archive import Experiment
from fragtrack.io.experiment_store import Outputs
from fragtrack.records import Camera
from fragtrack.schema import MATCHES, POINTS, TRACKS, empty
from fragtrack.steps.declared import Step, StepContext, WorkUnit
from fragtrack.steps.one_camera import ONE_CAMERA, single_camera, view_tracks
from fragtrack.steps.segment import (
    DEFAULT_CHUNK,
    concat_detections,
    segment_camera,
    skipped_problems,
)
from fragtrack.stereo.matching import match_detections
from fragtrack.stereo.triangulation import triangulate_matches
from fragtrack.tracking.kalman import track_points
from fragtrack.tracking.motion import smooth_tracks

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class TrackingResult:
    """The tables of one experiment's tracking and what went wrong on the way."""

    experiment_id: str
    detections: pd.DataFrame
    matches: pd.DataFrame
    points: pd.DataFrame
    tracks: pd.DataFrame
    problems: tuple[str, ...]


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


def run_cameras(experiment: Experiment) -> tuple[Camera, ...]:
    """The cameras the experiment is segmented and tracked with: its one camera
    (:mod:`fragtrack.steps.one_camera`), else the two of :func:`tracking_cameras`."""
    camera = single_camera(experiment)
    return (camera,) if camera is not None else tracking_cameras(experiment)


def track_detections(
    experiment: Experiment,
    detections: pd.DataFrame,
    config: PipelineConfig,
    problems: Sequence[str] = (),
) -> TrackingResult:
    """Match, triangulate, track and smooth the detections of both cameras.

    An experiment with one camera gets its image tracks instead, the 3D columns NaN
    (:func:`fragtrack.steps.one_camera.view_tracks`; no matches, no points).

    Parameters
    ----------
    experiment : Experiment
        With a rig of two cameras (:func:`tracking_cameras`) or of one.
    detections : pandas.DataFrame
        The :data:`~fragtrack.schema.DETECTIONS` rows of both cameras (camera A's first).
    config : PipelineConfig
    problems : sequence of str
        Problems met before (unreadable frames); the result lists them first.

    Returns
    -------
    TrackingResult
    """
    found = list(problems)
    camera = single_camera(experiment)
    if camera is not None:
        found.append(f"{ONE_CAMERA}: no shape, a two-view hull needs two cameras")
        matches, points = empty(MATCHES), empty(POINTS)
        partial = partial_detections(detections)
        tracks = view_tracks(experiment, detections, camera, config.tracking, partial)
    else:
        matches, points, tracks = _stereo_tracks(experiment, detections, config)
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


def _stereo_tracks(
    experiment: Experiment, detections: pd.DataFrame, config: PipelineConfig
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Matches, points and smoothed tracks of the two tracking cameras."""
    cam_a, cam_b = tracking_cameras(experiment)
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
    return matches, points, tracks


def track_experiment(
    experiment: Experiment, config: PipelineConfig, *, chunk_size: int = DEFAULT_CHUNK
) -> TrackingResult:
    """Segment the tracking cameras and track, all in memory (no store, no cache): the
    computation of the segmentation and track steps in one call, for tests and benchmarks."""
    tables, problems = [], []
    for camera in run_cameras(experiment):
        detections, lines = segment_camera(
            experiment, camera.camera_id, config.segmentation, chunk_size=chunk_size
        )
        tables.append(detections)
        problems.extend(lines)
    return track_detections(experiment, concat_detections(tables), config, problems)


def track_action(
    context: StepContext,
    *,
    chunks: list[list[object]],
    stereo: StereoConfig,
    tracking: TrackingConfig,
    motion: MotionConfig,
) -> Outputs:
    """Track one experiment from its stored detection chunks (``[camera_id, index]``, camera
    A's first, in frame order); store detections (all chunks), matches, points and tracks."""
    experiment = context.experiment()
    tables, skipped = context.outputs.read_chunks([(str(c), int(i)) for c, i in chunks])
    problems = [line for camera, lost in skipped.items() for line in skipped_problems(camera, lost)]
    config = PipelineConfig(stereo=stereo, tracking=tracking, motion=motion)
    result = track_detections(experiment, concat_detections(tables), config, problems)
    for problem in result.problems:
        log.warning("%s", problem)
    return context.outputs.write_tracking(
        result.detections, result.matches, result.points, result.tracks
    )


TRACK = Step("track", "experiment", ("stereo", "tracking", "motion"), track_action)


def track_unit(
    experiment_id: str,
    experiment_dir: str,
    chunks: Sequence[WorkUnit],
    digests: dict[str, str],
) -> WorkUnit:
    """The track unit over these chunk units (their output digests are its inputs)."""
    return TRACK.work(
        experiment_id,
        experiment_dir,
        digests,
        chunks=[[unit.arguments["camera_id"], unit.arguments["index"]] for unit in chunks],
    )
