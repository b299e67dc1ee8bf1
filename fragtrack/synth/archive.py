"""A synthetic archive: ``config.experiments`` experiments with seeds derived from one seed."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from fragtrack.config import SynthConfig
from fragtrack.errors import InputError
from fragtrack.synth.writer import Progress, write_experiment


def experiment_seed(archive_seed: int, index: int) -> int:
    """The seed of experiment ``index`` of an archive drawn with ``archive_seed``."""
    if index < 0 or archive_seed < 0:
        raise InputError(
            f"are {archive_seed}, {index}", field="archive_seed, index", expected="≥ 0"
        )
    return int(np.random.SeedSequence([archive_seed, index]).generate_state(1, dtype=np.uint32)[0])


def experiment_id(index: int) -> str:
    """The id (and folder name) of experiment ``index``: ``exp-000``, ``exp-001``, …"""
    return f"exp-{index:03d}"


def synthesize_archive(
    out: str | os.PathLike[str], config: SynthConfig, *, progress: Progress | None = None
) -> list[Path]:
    """Write ``config.experiments`` synthetic experiments into the archive folder ``out``.

    Experiment ``i`` is ``out/exp-<i>`` with seed :func:`experiment_seed` ``(config.seed, i)``;
    the same configuration always gives the same archive.

    Parameters
    ----------
    out : path
        Archive folder (created).
    config : SynthConfig
    progress : callable, optional
        Called with the number of frames just written.

    Returns
    -------
    list of Path
        The experiment folders.
    """
    if int(config.experiments) != config.experiments or config.experiments < 1:
        raise InputError(f"is {config.experiments}", field="experiments", expected="≥ 1")
    root = Path(out)
    folders = []
    for index in range(config.experiments):
        folders.append(
            write_experiment(
                root / experiment_id(index),
                experiment_id(index),
                config,
                experiment_seed(config.seed, index),
                progress=progress,
            )
        )
    return folders
