"""Instance label images of an experiment's frames: the training targets of the Mask R-CNN.

A label image is a PNG (8 or 16 bit, one channel) of the frame's size: 0 where no fragment is
seen (background, shadows, dust), ``k`` > 0 on the visible pixels of fragment ``k``. Per camera
they lie in ``annotations/<camera_id>/`` (the user's, drawn in any labelling tool and exported
this way) or, for a synthetic experiment, in ``ground_truth/masks/<camera_id>/`` (the
renderer's); the file name is the frame number, six digits: ``000123.png``.

Labels can also come as COCO instance segmentation files, ``annotations/<camera_id>/*.json``
(what CVAT and other labelling tools export; :mod:`fragtrack.io.coco_labels` says how their
frames and instances are read). Where several sources label one frame, a label image in
``annotations/`` wins over a COCO file, and both win over ``ground_truth/masks/``. Two COCO
files of one camera must not label the same frame.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator, Mapping
from pathlib import Path

import cv2
import numpy as np

from fragtrack.errors import ArchiveError
from fragtrack.io.coco_labels import CocoFrame, coco_labels, read_coco_frames

ANNOTATION_FOLDER = "annotations"
TRUTH_FOLDER = "ground_truth/masks"
_NAME = re.compile(r"^(\d{6})\.png$")

LabelSource = Path | CocoFrame
"""Where one frame's labels are: a label image, or a frame of a COCO file."""


def _label_images(folder: Path) -> dict[int, Path]:
    if not folder.is_dir():
        return {}
    return {
        int(match.group(1)): path
        for path in folder.iterdir()
        if (match := _NAME.match(path.name)) is not None
    }


def _coco_frames(folder: Path, camera_id: str) -> dict[int, CocoFrame]:
    found: dict[int, CocoFrame] = {}
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        for frame, labels in read_coco_frames(path, camera_id).items():
            if frame in found:
                raise ArchiveError(
                    f"labels frame {frame}, as does {found[frame].path.name}",
                    path=path,
                    field=f"images[{labels.image}]",
                    expected="one COCO file per frame and camera",
                )
            found[frame] = labels
    return found


def truth_masks(experiment_dir: str | os.PathLike[str], camera_id: str) -> dict[int, Path]:
    """Frame number → true label image of a synthetic experiment's camera (the renderer's)."""
    return dict(sorted(_label_images(Path(experiment_dir) / TRUTH_FOLDER / camera_id).items()))


def labelled_frames(
    experiment_dir: str | os.PathLike[str], camera_id: str
) -> dict[int, LabelSource]:
    """Frame number → labels of one camera (empty when the experiment has none).

    Raises
    ------
    ArchiveError
        A COCO file of the camera is malformed (:func:`fragtrack.io.coco_labels.read_coco_frames`)
        or two of them label one frame.
    """
    folder = Path(experiment_dir) / ANNOTATION_FOLDER / camera_id
    found: dict[int, LabelSource] = {}
    found.update(truth_masks(experiment_dir, camera_id))
    found.update(_coco_frames(folder, camera_id))
    found.update(_label_images(folder))
    return dict(sorted(found.items()))


def read_labels(source: LabelSource | str | os.PathLike[str], shape: tuple[int, int]) -> np.ndarray:
    """(H, W) int32 label image, checked against the frame's ``shape``.

    Raises
    ------
    ArchiveError
        The file cannot be read, has colour channels or another size; a COCO frame's
        entry has another size or a segmentation that cannot be decoded.
    """
    if isinstance(source, CocoFrame):
        return coco_labels(source, shape)
    path = source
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


class LabelImages(Mapping[tuple[str, int], np.ndarray]):
    """(camera_id, frame) → label image, each read when asked for: a run's would not fit in
    memory.

    Parameters
    ----------
    paths : mapping of (camera_id, frame) to Path
        The label images.
    shapes : mapping of str to (int, int)
        Each camera's frame size (height, width), checked on read.
    """

    def __init__(
        self, paths: Mapping[tuple[str, int], Path], shapes: Mapping[str, tuple[int, int]]
    ) -> None:
        self._paths = dict(paths)
        self._shapes = dict(shapes)

    def __getitem__(self, key: tuple[str, int]) -> np.ndarray:
        return read_labels(self._paths[key], self._shapes[key[0]])

    def __iter__(self) -> Iterator[tuple[str, int]]:
        return iter(self._paths)

    def __len__(self) -> int:
        return len(self._paths)
