"""The tracking step: open the experiment, run :func:`fragtrack.pipeline.track_experiment`,
store its four tables; a progress artifact follows the segmentation."""

from __future__ import annotations

import logging
from typing import Any

from fragtrack.config import PipelineConfig, config_from_dict
from fragtrack.io.archive import open_experiment
from fragtrack.io.store import ArtifactStore
from fragtrack.pipeline import save_tracking, track_experiment

STAGE = "track"
RESULT_SECTIONS = ("segmentation", "stereo", "tracking", "motion")
"""The configuration sections that change the tracking tables (the stage's cache key)."""

log = logging.getLogger(__name__)


def tracking_config(settings: PipelineConfig) -> dict[str, Any]:
    """The part of ``settings`` that the tracking step depends on, as a plain mapping."""
    from dataclasses import asdict

    return {name: asdict(getattr(settings, name)) for name in RESULT_SECTIONS}


def track_step(
    store: ArtifactStore,
    *,
    experiment_dir: str,
    experiment_id: str,
    config: dict[str, Any],
    chunk_size: int,
    progress_key: str | None = None,
) -> dict[str, str]:
    """Track one experiment and write detections, matches, points and tracks to the store.

    Parameters
    ----------
    store : ArtifactStore
    experiment_dir : str
        The experiment folder (it has passed validation).
    experiment_id : str
        The id the tables are filed under.
    config : dict
        :func:`tracking_config` of the run's configuration.
    chunk_size : int
        Frames per segmentation call.
    progress_key : str, optional
        Key of a Prefect progress artifact that follows the frames segmented (both cameras);
        None for no artifact (e.g. outside Prefect).

    Returns
    -------
    dict
        ``{key: sha256}`` of the four tables.
    """
    experiment = open_experiment(experiment_dir)
    settings = config_from_dict(PipelineConfig, config, source="track step config")
    progress = None
    if progress_key is not None:
        from tasks.artifacts import Progress

        total = len(experiment.frame_numbers) * min(2, len(experiment.cameras))
        progress = Progress(progress_key, total, f"frames segmented of {experiment_id}")
    result = track_experiment(
        experiment,
        settings,
        chunk_size=chunk_size,
        progress=None if progress is None else progress.advance,
    )
    for problem in result.problems:
        log.warning("%s: %s", experiment_id, problem)
    keys = save_tracking(store, result)
    return {key: store.digest(key) for key in keys.values()}
