"""Experiment archives (docs/archive.md): the writer used by ``fragtrack synth`` and the reader.

An archive is a folder whose sub-folders (at any depth) holding an ``experiment.yaml`` are
experiments. This module writes the pieces of an experiment (its ``experiment.yaml`` and frames)
and opens experiments with every check that docs/archive.md lists.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fragtrack.errors import ArchiveError
from fragtrack.io.atomic import atomic_path
from fragtrack.io.experiment_spec import (
    EXPERIMENT_FILE,
    EXPERIMENT_SCHEMA_VERSION,
    check_experiment_mapping,
    normalise,
)
from fragtrack.io.yamlfile import write_yaml

PNG_COMPRESSION = 1
WRITABLE_FRAME_SUFFIXES = (".png", ".tif", ".tiff")


@dataclass(frozen=True)
class ExperimentLayout:
    """The recommended paths of one camera's files, relative to the experiment folder.

    ``root`` is the experiment folder; :meth:`at` turns a relative path into an absolute one.
    ``experiment.yaml`` is the only fixed name; these are what ``fragtrack synth`` writes.
    """

    root: Path
    experiment_yaml: Path
    rig: Path
    frames: Path
    background: Path
    board: Path
    spheres: Path
    sphere_layout: Path
    ground_truth: Path
    masks: Path

    def at(self, relative: str | os.PathLike[str]) -> Path:
        """The absolute path of ``relative`` (a path relative to the experiment folder)."""
        return self.root / Path(relative)


def experiment_layout(folder: str | os.PathLike[str], camera_id: str) -> ExperimentLayout:
    """The recommended layout of camera ``camera_id``'s files in experiment ``folder``.

    Parameters
    ----------
    folder : path
        The experiment folder.
    camera_id : str
        The camera's id (a folder name: no path separators).
    """
    if not isinstance(camera_id, str) or not camera_id or "/" in camera_id or "\\" in camera_id:
        raise ArchiveError(f"is {camera_id!r}", field="camera_id", expected="a folder name")
    camera = Path("cameras") / camera_id
    return ExperimentLayout(
        root=Path(folder),
        experiment_yaml=Path(EXPERIMENT_FILE),
        rig=Path("rig.yaml"),
        frames=camera / "frames",
        background=camera / "background",
        board=camera / "targets" / "board",
        spheres=camera / "targets" / "spheres",
        sphere_layout=Path("targets") / "spheres.yaml",
        ground_truth=Path("ground_truth"),
        masks=Path("ground_truth") / "masks" / camera_id,
    )


def write_experiment_yaml(folder: str | os.PathLike[str], data: dict[str, Any]) -> Path:
    """Check ``data`` like the reader does (except file existence) and write ``experiment.yaml``.

    Parameters
    ----------
    folder : path
        The experiment folder (created if missing).
    data : dict
        The mapping of docs/archive.md. Paths (``pathlib.Path``), tuples and numpy scalars are
        turned into plain YAML values; ``schema_version`` is added when missing.

    Returns
    -------
    Path
        The written ``experiment.yaml``.
    """
    if not isinstance(data, dict):
        raise ArchiveError(f"is {type(data).__name__}", field="data", expected="a mapping")
    path = Path(folder) / EXPERIMENT_FILE
    plain = normalise(data)
    if "schema_version" not in plain:
        plain = {"schema_version": EXPERIMENT_SCHEMA_VERSION, **plain}
    check_experiment_mapping(plain, path)
    write_yaml(path, plain)
    return path


def write_frame(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write one grey frame atomically: PNG (or TIFF by suffix), 8 or 16 bit by dtype.

    Parameters
    ----------
    path : path
        Target file, ending in ``.png`` (compression level 1, fast) or ``.tif``/``.tiff``.
    image : (H, W) ndarray of uint8 or uint16
        The frame; uint8 gives an 8-bit file, uint16 a 16-bit one.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITABLE_FRAME_SUFFIXES:
        raise ArchiveError(
            f"has suffix {path.suffix!r}", path=path, field="path", expected=".png, .tif or .tiff"
        )
    if (
        not isinstance(image, np.ndarray)
        or image.ndim != 2
        or image.dtype
        not in (
            np.uint8,
            np.uint16,
        )
    ):
        shape = getattr(image, "shape", None)
        dtype = getattr(image, "dtype", type(image).__name__)
        raise ArchiveError(
            f"has shape {shape} and dtype {dtype}",
            path=path,
            field="image",
            expected="a (H, W) uint8 or uint16 array",
        )
    params = [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION] if suffix == ".png" else []
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(image), params):
            raise ArchiveError("could not be written", path=path, field="image")
    return path
