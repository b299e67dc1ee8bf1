"""Mask and box average precision of detections against true instance masks (the paper's mAP).

The figures are those of ``pycocotools.cocoeval.COCOeval`` (iou types ``segm`` and ``bbox``,
one category, up to 100 detections per frame or the most that any frame holds): AP@0.5 and
AP@[.5:.95] over all areas, with COCO's 101-point interpolated precision, so that one of two
true fragments found and nothing false gives AP 51/101, not 0.5.

Ground truth is each frame's label image (0 background, ``k`` the visible pixels of fragment
``k``). A fragment smaller than ``min_area_px`` is a *crowd* region: a detection on it is
neither right nor wrong. A detection is its ``contour_uv_px`` outline (OpenCV pixels), filled
as a COCO polygon: a pixel is in when its centre lies inside. Its ``score`` (the network's
probability) orders the detections. Background subtraction gives no probability (its
``score`` is a contrast over noise, on another scale): its detections (``method`` =
``background``) count as 1.0, as do those with a NaN or missing score, and tied scores keep
the order of the frames. The box of either is the box of its mask.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pycocotools import mask as coco_mask
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval
from scipy import ndimage

from fragtrack.errors import InputError
from fragtrack.segmentation.contours import contour_from_flat

_CATEGORY = 1
_PIXEL_CORNER = 0.5  # OpenCV pixel centres → COCO continuous coordinates


@dataclass(frozen=True)
class AveragePrecision:
    """COCO average precision of one set of frames (NaN where no fragment is counted).

    Attributes
    ----------
    mask_ap50, mask_ap : float
        Mask AP at IoU 0.5 and averaged over IoU 0.5, 0.55, …, 0.95.
    box_ap50, box_ap : float
        The same for the boxes.
    frames, detections, fragments : int
        Frames scored, detections in them, counted true fragments (crowd regions left out).
    """

    mask_ap50: float
    mask_ap: float
    box_ap50: float
    box_ap: float
    frames: int
    detections: int
    fragments: int


def contour_rle(flat: Any, shape: tuple[int, int]) -> dict[str, Any]:
    """Compressed COCO run-length code of a detection's filled outline in an image of ``shape``.

    Parameters
    ----------
    flat : sequence of float
        The detections table's ``contour_uv_px``: ``[u0, v0, u1, v1, ...]`` in OpenCV pixels.
    shape : (int, int)
        (height, width) of the image.
    """
    height, width = shape
    contour = contour_from_flat(flat)
    if len(contour) < 3:
        return coco_mask.encode(np.zeros((height, width), np.uint8, order="F"))
    polygon = (contour + _PIXEL_CORNER).reshape(-1).tolist()
    return coco_mask.merge(coco_mask.frPyObjects([polygon], height, width))


def contour_mask(flat: Any, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool mask of a detection's filled outline (:func:`contour_rle`)."""
    return coco_mask.decode(contour_rle(flat, shape)).astype(bool)


def _score(row: Mapping[str, Any]) -> float:
    score = row.get("score")
    if row.get("method") == "background" or score is None or not np.isfinite(float(score)):
        return 1.0
    return float(score)


def _truth_annotations(labels: np.ndarray, min_area_px: float) -> list[dict[str, Any]]:
    annotations = []
    if labels.min(initial=0) < 0:  # negative values are no fragment either
        labels = np.maximum(labels, 0)
    for k, box in enumerate(ndimage.find_objects(labels), start=1):
        if box is None:
            continue
        mask = np.zeros(labels.shape, np.uint8, order="F")
        mask[box] = labels[box] == k
        rle = coco_mask.encode(mask)
        area = float(coco_mask.area(rle))
        annotations.append(
            {
                "category_id": _CATEGORY,
                "segmentation": rle,
                "area": area,
                "bbox": coco_mask.toBbox(rle).tolist(),
                "iscrowd": int(area < min_area_px),
            }
        )
    return annotations


def _detection_annotations(
    rows: Sequence[Mapping[str, Any]], shape: tuple[int, int]
) -> list[dict[str, Any]]:
    annotations = []
    for row in rows:
        rle = contour_rle(row["contour_uv_px"], shape)
        annotations.append(
            {
                "category_id": _CATEGORY,
                "segmentation": rle,
                "area": float(coco_mask.area(rle)),
                "bbox": coco_mask.toBbox(rle).tolist(),
                "iscrowd": 0,
                "score": _score(row),
            }
        )
    return annotations


def _dataset(images: list[dict], annotations: list[dict]) -> COCO:
    dataset = COCO()
    dataset.dataset = {
        "images": images,
        "annotations": annotations,
        "categories": [{"id": _CATEGORY, "name": "fragment"}],
    }
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools reports progress on stdout
        dataset.createIndex()
    return dataset


def _ap(truth: COCO, found: COCO, iou_type: str, max_detections: int) -> tuple[float, float]:
    evaluation = COCOeval(truth, found, iou_type)
    evaluation.params.maxDets = [1, 10, max_detections]
    evaluation.params.areaRng = [[0.0, 1e10]]  # all areas: the only range reported
    evaluation.params.areaRngLbl = ["all"]
    with contextlib.redirect_stdout(io.StringIO()):
        evaluation.evaluate()
        evaluation.accumulate()
    # precision: [IoU threshold, recall threshold, category, area range ("all"), max dets]
    precision = evaluation.eval["precision"][:, :, 0, 0, -1]

    def mean(values: np.ndarray) -> float:
        valid = values[values > -1]
        return float(np.mean(valid)) if valid.size else float("nan")

    return mean(precision[0]), mean(precision)


@dataclass(frozen=True)
class FrameAnnotations:
    """Frames made ready to score, alone or pooled with others (:func:`score`).

    Attributes
    ----------
    frames : tuple of (int, int, tuple of dict, tuple of dict)
        Per frame: height, width, the true and the detected COCO annotations (no ids yet).
    """

    frames: tuple[tuple[int, int, tuple[dict[str, Any], ...], tuple[dict[str, Any], ...]], ...]


def frame_annotations(
    detections: Mapping[Hashable, Sequence[Mapping[str, Any]]],
    truth: Mapping[Hashable, np.ndarray],
    *,
    min_area_px: float = 0.0,
) -> FrameAnnotations:
    """The COCO annotations of the frames in ``truth`` and of their detections.

    Parameters
    ----------
    detections : mapping of frame key to sequence of mappings
        Per frame (any key, e.g. ``(camera_id, frame)``), the rows of its detections with
        ``contour_uv_px`` and optionally ``score`` and ``method``. Frames absent here have
        none; frames absent from ``truth`` are not scored.
    truth : mapping of frame key to (H, W) ndarray
        Per frame, its true instance label image (read one at a time: a lazy mapping keeps
        only the run-length codes in memory).
    min_area_px : float
        True fragments of a smaller visible area are crowd regions (neither found nor missed).
    """
    if not min_area_px >= 0:
        raise InputError(f"is {min_area_px}", field="min_area_px", expected="≥ 0")
    frames = []
    for key, labels in truth.items():
        labels = np.asarray(labels)
        if labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
            raise InputError(
                f"has shape {labels.shape} and dtype {labels.dtype}",
                field=f"truth[{key!r}]",
                expected="an (H, W) integer label image",
            )
        height, width = labels.shape
        true = _truth_annotations(labels, min_area_px)
        found = _detection_annotations(detections.get(key, ()), (height, width))
        frames.append((height, width, tuple(true), tuple(found)))
    return FrameAnnotations(tuple(frames))


def score(*parts: FrameAnnotations) -> AveragePrecision:
    """Mask and box AP of the frames of all ``parts`` together (module docstring)."""
    images: list[dict[str, Any]] = []
    true_annotations: list[dict[str, Any]] = []
    found_annotations: list[dict[str, Any]] = []
    most = 0
    for height, width, true, found in (frame for part in parts for frame in part.frames):
        image_id = len(images) + 1
        images.append({"id": image_id, "width": width, "height": height})
        for source, target in ((true, true_annotations), (found, found_annotations)):
            for annotation in source:  # ids from 1: COCOeval takes 0 for "unmatched"
                target.append({**annotation, "id": len(target) + 1, "image_id": image_id})
        most = max(most, len(found))
    truth_set = _dataset(images, true_annotations)
    found_set = _dataset(images, found_annotations)
    limit = max(100, most)
    mask_ap50, mask_ap = _ap(truth_set, found_set, "segm", limit)
    box_ap50, box_ap = _ap(truth_set, found_set, "bbox", limit)
    return AveragePrecision(
        mask_ap50=mask_ap50,
        mask_ap=mask_ap,
        box_ap50=box_ap50,
        box_ap=box_ap,
        frames=len(images),
        detections=len(found_annotations),
        fragments=sum(1 for a in true_annotations if not a["iscrowd"]),
    )


def average_precision(
    detections: Mapping[Hashable, Sequence[Mapping[str, Any]]],
    truth: Mapping[Hashable, np.ndarray],
    *,
    min_area_px: float = 0.0,
) -> AveragePrecision:
    """Mask and box AP of the detections of the frames in ``truth`` (module docstring;
    the parameters are those of :func:`frame_annotations`)."""
    return score(frame_annotations(detections, truth, min_area_px=min_area_px))
