"""Sub-pixel contours of a soft foreground map and polygon measures.

A fragment edge rendered or imaged with finite pixels gives edge pixels whose value is a mix of
fragment and background in proportion to the covered fraction. Dividing the background
difference by the fragment's own contrast gives a *soft* foreground map ``s`` in [0, 1] that
approximates this coverage; the 0.5 iso-line of ``s`` (marching squares with linear
interpolation, :func:`skimage.measure.find_contours`) then runs along the true edge to a small
fraction of a pixel. A pixel-centre contour (``cv2.findContours``) instead runs half a pixel
inside the edge and loses about ``perimeter / 2`` of area (~3 % on a 60 px disk).

Contours are (M, 2) arrays of ``(u, v)`` pixel coordinates (OpenCV convention, (0, 0) at the
centre of the top-left pixel), closed implicitly (the last vertex connects to the first).
"""

from __future__ import annotations

import cv2
import numpy as np

from fragtrack.errors import InputError
from fragtrack.segmentation.isolines import find_closed_contours


def polygon_area(contour: np.ndarray) -> float:
    """Area enclosed by a closed polygon (shoelace), always ≥ 0.

    Parameters
    ----------
    contour : (M, 2) ndarray
        Vertices ``(u, v)``; the last connects to the first.
    """
    contour = _as_contour(contour)
    if len(contour) < 3:
        return 0.0
    u, v = contour[:, 0], contour[:, 1]
    return float(abs(np.dot(u, np.roll(v, -1)) - np.dot(v, np.roll(u, -1))) / 2.0)


def polygon_centroid(contour: np.ndarray) -> np.ndarray:
    """(2,) centroid ``(u, v)`` of the area enclosed by a closed polygon.

    For a degenerate polygon (zero area) the mean of the vertices is returned.
    """
    contour = _as_contour(contour)
    if len(contour) == 0:
        raise InputError("is empty", field="contour", expected="at least one vertex")
    # Shift to the first vertex for numerical conditioning of the cross products.
    origin = contour[0]
    p = contour - origin
    u, v = p[:, 0], p[:, 1]
    un, vn = np.roll(u, -1), np.roll(v, -1)
    cross = u * vn - un * v
    twice_area = cross.sum()
    if abs(twice_area) < 1e-12:
        return contour.mean(axis=0)
    cu = np.dot(u + un, cross) / (3.0 * twice_area)
    cv = np.dot(v + vn, cross) / (3.0 * twice_area)
    return np.array([cu, cv]) + origin


def outer_contour(soft: np.ndarray, level: float = 0.5) -> np.ndarray | None:
    """The outer iso-line of a soft foreground map, in the map's own pixel coordinates.

    Parameters
    ----------
    soft : (H, W) ndarray
        Foreground map, ~1 inside the object and ~0 outside.
    level : float
        Iso-level, strictly between 0 and 1.

    Returns
    -------
    (M, 2) ndarray or None
        Vertices ``(u, v)`` = (column, row) of the closed iso-line that encloses the largest
        area among the three longest (holes and small islands are dropped), without repeating
        the first vertex; None when the map has no iso-line at ``level``.
    """
    soft = np.asarray(soft)
    if soft.dtype != np.float32:  # float32 maps stay float32: the iso-lines are the same
        soft = soft.astype(np.float64, copy=False)
    if soft.ndim != 2:
        raise InputError(f"has shape {soft.shape}", field="soft", expected="shape (H, W)")
    if not 0.0 < level < 1.0:
        raise InputError(f"is {level}", field="level", expected="0 < level < 1")
    # A zero border makes every iso-line closed, also for objects that touch the map's edge.
    padded = cv2.copyMakeBorder(soft, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0.0)
    contours = find_closed_contours(padded, level)
    if not contours:
        return None
    # An outer boundary is longer than the holes it encloses; other islands of the map are
    # a few noise pixels. Compare areas only among the longest few.
    contours.sort(key=len, reverse=True)
    areas = [_closed_area(c) for c in contours[:3]]
    best = contours[int(np.argmax(areas))]
    if max(areas) <= 0.0:
        return None
    return best[:-1, ::-1] - 1.0


def _closed_area(closed: np.ndarray) -> float:
    """:func:`polygon_area` of a polygon given with its first vertex repeated at the end."""
    a, b = closed[:-1], closed[1:]
    return float(abs(np.dot(a[:, 0], b[:, 1]) - np.dot(a[:, 1], b[:, 0])) / 2.0)


def contour_from_flat(flat: object) -> np.ndarray:
    """(M, 2) contour from the flattened ``[u0, v0, u1, v1, ...]`` of the detections table."""
    array = np.asarray(flat if flat is not None else [], dtype=np.float64)
    if array.ndim != 1 or array.size % 2:
        raise InputError(
            f"has {array.size} values", field="contour_uv_px", expected="an even count"
        )
    return array.reshape(-1, 2)


def _as_contour(contour: np.ndarray) -> np.ndarray:
    array = np.asarray(contour, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise InputError(f"has shape {array.shape}", field="contour", expected="shape (M, 2)")
    return array
