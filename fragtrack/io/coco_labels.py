"""COCO instance segmentation files as label images of one camera's frames.

What CVAT (``instances_default.json``), Labelme-to-COCO and other labelling tools export, and
what ``fragtrack export --format coco`` writes. A file in ``annotations/<camera_id>/*.json``
is read as follows:

- **Frame number** of an entry of ``images[]``: its ``frame_index`` field, else its ``frame``
  field (fragtrack's own export), else the last group of digits in the stem of its
  ``file_name`` (``frames/000123.png`` → 123, ``cam0_123.jpg`` → 123). An entry whose
  ``camera_id`` field names another camera is left out, so one export of both cameras can be
  copied into each camera's folder. ``width`` and ``height`` must be the camera's frame size.
- **Labelled frames** are the entries with at least one annotation; tools list every frame of
  a task, and a frame nobody labelled must not teach the network that it holds no fragment.
- **Instances**: every annotation of a category whose name contains ``shadow``, ``dust``,
  ``background`` or ``ignore`` (Labelme's ``_background_``, ``__ignore__``) is left out;
  every other one is one fragment. Its ``segmentation`` is a list of polygons (COCO
  coordinates, (0, 0) the top-left corner of the image: a pixel belongs to the polygon when
  its centre lies inside), or a run-length encoding with ``counts`` as a compressed string or
  an uncompressed list. Where annotations overlap, the later one in ``annotations[]`` owns
  the pixels. An empty segmentation is no instance.

Every problem raises :class:`~fragtrack.errors.ArchiveError` naming the file and the field.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from pycocotools import mask as coco_mask

from fragtrack.errors import ArchiveError

IGNORED_CATEGORY = re.compile(r"shadow|dust|background|ignore", re.IGNORECASE)
"""Category names that are not fragments."""
_DIGITS = re.compile(r"\d+")


@dataclass(frozen=True, eq=False)
class CocoFrame:
    """The fragment annotations of one frame in a COCO file.

    Attributes
    ----------
    path : Path
        The COCO file.
    image : int
        Index of the frame's entry in ``images[]``.
    width, height : int
        The entry's image size in pixels.
    segmentations : tuple of (int, object)
        ``(index in annotations[], segmentation)`` of each fragment, in file order.
    """

    path: Path
    image: int
    width: int
    height: int
    segmentations: tuple[tuple[int, Any], ...]


def _error(path: Path, field: str, message: str, expected: str) -> ArchiveError:
    return ArchiveError(message, path=path, field=field, expected=expected)


def _integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _list_of_dicts(document: dict[str, Any], key: str, path: Path) -> list[dict[str, Any]]:
    items = document.get(key)
    if not isinstance(items, list):
        raise _error(path, key, "is missing or not a list", "a list of objects")
    for index, item in enumerate(items):
        if not isinstance(item, dict):
            raise _error(path, f"{key}[{index}]", f"is {type(item).__name__}", "an object")
    return items


def _frame_number(image: dict[str, Any], field: str, path: Path) -> int:
    for key in ("frame_index", "frame"):
        if key in image:
            value = image[key]
            if not _integer(value) or value < 0:
                raise _error(path, f"{field}.{key}", f"is {value!r}", "an integer ≥ 0")
            return int(value)
    name = image.get("file_name")
    digits = _DIGITS.findall(PurePosixPath(str(name).replace("\\", "/")).stem) if name else []
    if not isinstance(name, str) or not digits:
        raise _error(
            path,
            f"{field}.file_name",
            f"is {name!r}",
            "a file name whose stem holds the frame number (000123.png), or a frame_index",
        )
    return int(digits[-1])


def _check_polygons(segmentation: list[Any], field: str, path: Path) -> None:
    for index, polygon in enumerate(segmentation):
        ok = (
            isinstance(polygon, list)
            and len(polygon) >= 6
            and len(polygon) % 2 == 0
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in polygon)
            and bool(np.all(np.isfinite(polygon)))
        )
        if not ok:
            raise _error(
                path,
                f"{field}[{index}]",
                "is not a polygon",
                "a list of at least 3 points as finite numbers [x0, y0, x1, y1, ...]",
            )


def _check_rle(segmentation: dict[str, Any], field: str, path: Path, size: list[int]) -> None:
    if segmentation.get("size") != size:
        raise _error(
            path,
            f"{field}.size",
            f"is {segmentation.get('size')!r}",
            f"the image's [height, width] {size}",
        )
    counts = segmentation.get("counts")
    if isinstance(counts, str):
        return
    if not (isinstance(counts, list) and all(_integer(c) and c >= 0 for c in counts)):
        raise _error(
            path, f"{field}.counts", "is not a run-length code", "a string or a list of integers"
        )
    if sum(counts) != size[0] * size[1]:
        raise _error(
            path,
            f"{field}.counts",
            f"covers {sum(counts)} pixels",
            f"runs that cover the image's {size[0] * size[1]} pixels",
        )


def _check_segmentation(segmentation: Any, field: str, path: Path, size: list[int]) -> None:
    if isinstance(segmentation, list):
        _check_polygons(segmentation, field, path)
    elif isinstance(segmentation, dict):
        _check_rle(segmentation, field, path, size)
    else:
        raise _error(
            path,
            field,
            f"is {type(segmentation).__name__}",
            "a list of polygons or a run-length encoding {size, counts}",
        )


def _images(path: Path, document: dict[str, Any], camera_id: str) -> dict[Any, tuple]:
    """Image id → (index, frame, width, height) of this camera's entries."""
    images: dict[Any, tuple] = {}
    frames: dict[int, int] = {}
    for index, image in enumerate(_list_of_dicts(document, "images", path)):
        field = f"images[{index}]"
        if image.get("id") in images:
            raise _error(path, f"{field}.id", f"repeats {image.get('id')!r}", "unique image ids")
        for key in ("width", "height"):
            if not _integer(image.get(key)) or image[key] < 1:
                raise _error(path, f"{field}.{key}", f"is {image.get(key)!r}", "an integer ≥ 1")
        if "camera_id" in image and str(image["camera_id"]) != camera_id:
            images[image.get("id")] = (index, None, 0, 0)
            continue
        frame = _frame_number(image, field, path)
        if frame in frames:
            raise _error(
                path, field, f"is frame {frame}, as is images[{frames[frame]}]", "one per frame"
            )
        frames[frame] = index
        images[image.get("id")] = (index, frame, image["width"], image["height"])
    return images


def _fragment_categories(path: Path, document: dict[str, Any]) -> dict[Any, bool]:
    """Category id → whether it is a fragment."""
    kinds = {}
    for index, category in enumerate(_list_of_dicts(document, "categories", path)):
        name = category.get("name")
        if not isinstance(name, str):
            raise _error(path, f"categories[{index}].name", f"is {name!r}", "a string")
        kinds[category.get("id")] = IGNORED_CATEGORY.search(name) is None
    return kinds


def read_coco_frames(path: str | os.PathLike[str], camera_id: str) -> dict[int, CocoFrame]:
    """Frame number → the fragment annotations of that frame, for one camera.

    Raises
    ------
    ArchiveError
        The file is not JSON, or a field is missing or malformed (the module docstring).
    """
    path = Path(path)
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ArchiveError(
            f"cannot be read as JSON: {exc}",
            path=path,
            expected="a COCO instance segmentation file",
        ) from exc
    if not isinstance(document, dict):
        raise ArchiveError(
            "is not a JSON object", path=path, expected="a COCO file {images, annotations, ...}"
        )
    images = _images(path, document, camera_id)
    fragment = _fragment_categories(path, document)
    annotated: dict[Any, list[tuple[int, Any]]] = {}
    for index, annotation in enumerate(_list_of_dicts(document, "annotations", path)):
        field = f"annotations[{index}]"
        image = images.get(annotation.get("image_id"))
        if image is None:
            raise _error(
                path, f"{field}.image_id", f"is {annotation.get('image_id')!r}", "an id of images[]"
            )
        if image[1] is None:  # another camera's frame
            continue
        category = annotation.get("category_id")
        if category not in fragment:
            raise _error(path, f"{field}.category_id", f"is {category!r}", "an id of categories[]")
        found = annotated.setdefault(annotation.get("image_id"), [])
        if not fragment[category]:
            continue
        if "segmentation" not in annotation:
            raise _error(path, f"{field}.segmentation", "is missing", "polygons or an RLE")
        segmentation = annotation["segmentation"]
        _check_segmentation(segmentation, f"{field}.segmentation", path, [image[3], image[2]])
        found.append((index, segmentation))
    frames = {}
    for image_id, segmentations in annotated.items():
        index, frame, width, height = images[image_id]
        frames[frame] = CocoFrame(path, index, width, height, tuple(segmentations))
    return dict(sorted(frames.items()))


def _decode(frame: CocoFrame, index: int, segmentation: Any) -> np.ndarray:
    """(H, W) bool mask of one annotation."""
    field = f"annotations[{index}].segmentation"
    if isinstance(segmentation, list) and not segmentation:
        return np.zeros((frame.height, frame.width), bool)
    try:
        if isinstance(segmentation, list):
            polygons = coco_mask.frPyObjects(segmentation, frame.height, frame.width)
            rle = coco_mask.merge(polygons)
        elif isinstance(segmentation["counts"], list):
            rle = coco_mask.frPyObjects(segmentation, frame.height, frame.width)
        else:
            rle = {"size": segmentation["size"], "counts": segmentation["counts"].encode("ascii")}
        mask = coco_mask.decode(rle)
        valid = mask.max(initial=0) <= 1 and int(coco_mask.area(rle)) == int(mask.sum())
    except (ValueError, TypeError, UnicodeEncodeError) as exc:
        raise _error(frame.path, field, f"cannot be decoded: {exc}", "a valid RLE") from exc
    if not valid:
        raise _error(
            frame.path, field, "cannot be decoded", "a compressed RLE that covers the image"
        )
    return mask.astype(bool)


def coco_labels(frame: CocoFrame, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) int32 label image of one frame: fragment ``k`` is the ``k``-th annotation.

    Raises
    ------
    ArchiveError
        The image entry's size is not the frame's ``shape``, or a segmentation cannot be
        decoded.
    """
    if (frame.height, frame.width) != tuple(shape):
        raise _error(
            frame.path,
            f"images[{frame.image}].width/height",
            f"is {frame.width}×{frame.height} px",
            f"the frame's size {shape[1]}×{shape[0]} px",
        )
    labels = np.zeros(shape, np.int32)
    for k, (index, segmentation) in enumerate(frame.segmentations, start=1):
        labels[_decode(frame, index, segmentation)] = k
    return labels
