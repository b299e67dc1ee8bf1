"""Instance label images of an experiment's frames: the training targets of the Mask R-CNN.

A label image is a PNG (8 or 16 bit, one channel) of the frame's size: 0 where no fragment is
seen (background, shadows, dust), ``k`` > 0 on the visible pixels of fragment ``k``. Per camera
they lie in ``annotations/<camera_id>/`` (the user's, drawn in any labelling tool and exported
this way) or, for a synthetic experiment, in ``ground_truth/masks/<camera_id>/`` (the
renderer's); the file name is the frame number, six digits: ``000123.png``. Annotations win
where both exist.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import cv2
import numpy as np

from fragtrack.errors import ArchiveError

ANNOTATION_FOLDERS = ("annotations", "ground_truth/masks")
_NAME = re.compile(r"^(\d{6})\.png$")


def labelled_frames(experiment_dir: str | os.PathLike[str], camera_id: str) -> dict[int, Path]:
    """Frame number → label image of one camera (empty when the experiment has none)."""
    found: dict[int, Path] = {}
    for relative in reversed(ANNOTATION_FOLDERS):  # annotations last: they win
        folder = Path(experiment_dir) / relative / camera_id
        if not folder.is_dir():
            continue
        for path in folder.iterdir():
            match = _NAME.match(path.name)
            if match:
                found[int(match.group(1))] = path
    return dict(sorted(found.items()))


def read_labels(path: str | os.PathLike[str], shape: tuple[int, int]) -> np.ndarray:
    """(H, W) int32 label image, checked against the frame's ``shape``.

    Raises
    ------
    ArchiveError
        The file cannot be read, has colour channels or another size.
    """
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ArchiveError("cannot be read as an image", path=path, expected="a PNG label image")
    if image.ndim != 2 or image.dtype not in (np.uint8, np.uint16):
        raise ArchiveError(
            f"has shape {image.shape} and dtype {image.dtype}",
            path=path,
            expected="one channel of 8 or 16 bits (0 background, k fragment k)",
        )
    if image.shape != tuple(shape):
        raise ArchiveError(
            f"is {image.shape[1]}×{image.shape[0]} px",
            path=path,
            expected=f"the frame's size {shape[1]}×{shape[0]} px",
        )
    return image.astype(np.int32)
