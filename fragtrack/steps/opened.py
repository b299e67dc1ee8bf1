"""An experiment folder opened once per task thread, not once per step.

Each step of an experiment run (:mod:`fragtrack.steps`) gets the folder's path and used to open
it itself: parse ``experiment.yaml`` and the calibration, list the frames — 17 ms on a small
synthetic experiment, nine times per experiment where the in-process path opens it once.
:func:`open_for_step` keeps the opened experiment per thread (a frame source such as a video
capture must not be read from two threads at once), keyed by the folder's ``stat`` digest
(every file's size and modification time, 3 ms): a changed, added or removed file opens it
again.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

from fragtrack.errors import StoreError
from fragtrack.io.archive import Experiment, open_experiment
from fragtrack.io.manifest import digest_path

MAX_PER_THREAD = 4
"""Experiments one thread keeps open (a thread serves one experiment run at a time)."""

_local = threading.local()


def open_for_step(experiment_dir: str | os.PathLike[str]) -> Experiment:
    """``open_experiment(experiment_dir)``, reused within the calling thread while no file
    of the folder changed.

    Raises
    ------
    ArchiveError, FrameReadError, CalibrationFileError
        From :func:`fragtrack.io.archive.open_experiment` (nothing is kept then).
    """
    folder = Path(experiment_dir)
    try:
        key = (str(folder.resolve()), digest_path(folder, mode="stat"))
    except (StoreError, OSError):
        return open_experiment(folder)  # raises, naming what is missing
    cache: dict[tuple[str, str], Experiment] = getattr(_local, "experiments", None) or {}
    _local.experiments = cache
    experiment = cache.get(key)
    if experiment is None:
        experiment = open_experiment(folder)
        if len(cache) >= MAX_PER_THREAD:
            cache.pop(next(iter(cache)))
        cache[key] = experiment
    return experiment
