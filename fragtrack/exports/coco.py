"""COCO instance segmentation JSON of an experiment's detections.

One COCO *image* per (camera, frame), one *annotation* per detection with its outer contour as
a polygon mask, its box, its area (the detection's sub-pixel area) and one category,
``fragment``. The track (fragment) a detection belongs to, its camera, frame and detection id
are attributes of the annotation (``track_id`` is null for an untracked detection).

COCO coordinates are continuous with (0, 0) at the top-left *corner* of the image, so an
OpenCV pixel (u, v) (0, 0 at the centre of the top-left pixel) is at ``(u + 0.5, v + 0.5)``;
the inclusive pixel box ``bbox_u0 … bbox_u1`` becomes ``[u0, v0, u1 - u0 + 1, v1 - v0 + 1]``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import pandas as pd

CATEGORY = {"id": 1, "name": "fragment", "supercategory": "fragment"}
_CORNER = 0.5


def default_file_name(camera_id: str, frame: int) -> str:
    """``<camera_id>/<frame, 6 digits>.png``: a name when the recording's own is unknown."""
    return f"{camera_id}/{int(frame):06d}.png"


def _track_of(tracks: pd.DataFrame, camera_ids: tuple[str, ...]) -> dict[tuple, int]:
    owner: dict[tuple[str, int, int], int] = {}
    for camera_id, column in zip(camera_ids, ("detection_id_a", "detection_id_b"), strict=False):
        rows = tracks[tracks[column] >= 0]
        for frame, det, track_id in zip(rows["frame"], rows[column], rows["track_id"], strict=True):
            owner[(camera_id, int(frame), int(det))] = int(track_id)
    return owner


def _polygon(flat: Any) -> list[float]:
    points = np.asarray(flat, dtype=np.float64).reshape(-1, 2) + _CORNER
    return [round(float(value), 4) for value in points.reshape(-1)]


def coco_document(
    detections: pd.DataFrame,
    tracks: pd.DataFrame,
    image_sizes: Mapping[str, tuple[int, int]],
    *,
    camera_ids: tuple[str, ...],
    experiment_id: str,
    file_name: Callable[[str, int], str] = default_file_name,
) -> dict[str, Any]:
    """The COCO document (``info``, ``images``, ``annotations``, ``categories``).

    Parameters
    ----------
    detections : DataFrame
        The ``detections`` table (contours in ``contour_uv_px``).
    tracks : DataFrame
        The ``tracks`` table, for each detection's track id.
    image_sizes : mapping of str to (width, height)
        Each camera's image size in pixels.
    camera_ids : tuple of str
        The pair's cameras in track order (``detection_id_a`` is in the first).
    experiment_id : str
    file_name : callable
        ``(camera_id, frame) -> str``: the image's file name.
    """
    owner = _track_of(tracks, camera_ids)
    order = detections.sort_values(["camera_id", "frame", "detection_id"], kind="stable")
    images: list[dict[str, Any]] = []
    image_of: dict[tuple[str, int], int] = {}
    for camera_id, frame in order[["camera_id", "frame"]].drop_duplicates().itertuples(index=False):
        width, height = image_sizes[str(camera_id)]
        image_of[(str(camera_id), int(frame))] = len(images) + 1
        images.append(
            {
                "id": len(images) + 1,
                "file_name": file_name(str(camera_id), int(frame)),
                "width": int(width),
                "height": int(height),
                "camera_id": str(camera_id),
                "frame": int(frame),
            }
        )
    annotations = []
    for row in order.itertuples(index=False):
        key = (str(row.camera_id), int(row.frame), int(row.detection_id))
        polygon = _polygon(row.contour_uv_px)
        annotations.append(
            {
                "id": len(annotations) + 1,
                "image_id": image_of[key[:2]],
                "category_id": CATEGORY["id"],
                "segmentation": [polygon] if len(polygon) >= 6 else [],
                "area": float(row.area_px),
                "bbox": [
                    float(row.bbox_u0),
                    float(row.bbox_v0),
                    float(row.bbox_u1 - row.bbox_u0 + 1),
                    float(row.bbox_v1 - row.bbox_v0 + 1),
                ],
                "iscrowd": 0,
                "score": float(row.score) if np.isfinite(row.score) else None,
                "attributes": {
                    "track_id": owner.get(key),
                    "camera_id": key[0],
                    "frame": key[1],
                    "detection_id": key[2],
                },
            }
        )
    return {
        "info": {"description": f"fragtrack detections of {experiment_id}", "version": "1.0"},
        "images": images,
        "annotations": annotations,
        "categories": [CATEGORY],
    }
