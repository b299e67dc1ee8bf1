"""The tracking step: read the segmentation chunks back, run
:func:`fragtrack.pipeline.track_detections` (match, triangulate, track, smooth) and store the
four tables."""

from __future__ import annotations

import logging
from dataclasses import asdict
from typing import Any

from fragtrack.config import PipelineConfig, config_from_dict
from fragtrack.io.store import ArtifactStore
from fragtrack.pipeline import load_detection_chunks, save_tracking, track_detections
from tasks.experiments import open_for_step

STAGE = "track"
RESULT_SECTIONS = ("stereo", "tracking", "motion")
"""The configuration sections that change the tables computed from the detections (the
segmentation settings reach the stage's key through the chunks' digests)."""

log = logging.getLogger(__name__)


def tracking_config(settings: PipelineConfig) -> dict[str, Any]:
    """The part of ``settings`` that the tracking step depends on, as a plain mapping."""
    return {name: asdict(getattr(settings, name)) for name in RESULT_SECTIONS}


def track_step(
    store: ArtifactStore,
    *,
    experiment_dir: str,
    experiment_id: str,
    config: dict[str, Any],
    chunks: list[list[Any]],
) -> dict[str, str]:
    """Track one experiment from its stored detection chunks; write detections (all chunks
    together), matches, points and tracks to the store.

    Parameters
    ----------
    store : ArtifactStore
    experiment_dir : str
        The experiment folder (it has passed validation).
    experiment_id : str
        The id the tables are filed under.
    config : dict
        :func:`tracking_config` of the run's configuration.
    chunks : list of [camera_id, index]
        The segmentation chunks (:mod:`tasks.segment`), camera A's first, in frame order.

    Returns
    -------
    dict
        ``{key: sha256}`` of the four tables.
    """
    experiment = open_for_step(experiment_dir)
    settings = config_from_dict(PipelineConfig, config, source="track step config")
    detections, problems = load_detection_chunks(
        store, experiment_id, [(str(camera), int(index)) for camera, index in chunks]
    )
    result = track_detections(experiment, detections, settings, problems)
    for problem in result.problems:
        log.warning("%s: %s", experiment_id, problem)
    keys = save_tracking(store, result)
    return {key: store.digest(key) for key in keys.values()}
