"""DLTdv8 and Argus point files: ``<prefix>xypts.csv``, ``xyzpts.csv`` and ``offsets.csv``.

DLTdv (Hedrick 2008, DLTdv8) and Argus keep digitized points as CSV with one row per video
frame and NaN where a point is missing: ``pt1_cam1_X, pt1_cam1_Y, pt1_cam2_X, ...`` for the 2D
points and ``pt1_X, pt1_Y, pt1_Z, ...`` for the 3D ones; point *n* is the *n*-th track (in track
id order), camera *k* the *k*-th camera of the pair. ``offsets.csv`` (``cam1_offset, ...``,
one row per frame) holds the per-camera frame offsets; fragtrack's cameras are synchronised,
so they are 0.

Image coordinates follow DLTdv's and Argus's convention, not OpenCV's: MATLAB pixel
coordinates (the centre of the top-left pixel is (1, 1)) with the vertical axis flipped so that
Y is measured up from the bottom of the image: ``X = u + 1`` and ``Y = height - v`` for an
OpenCV pixel (u, v) (0, 0 at the centre of the top-left pixel, v down). The 2D points are the
detections' centroids (distorted pixels, as digitized); the 3D points are in the rig frame, mm,
from the track columns chosen (by default the triangulated points, whose projections the 2D
points are). Row 1 is the experiment's first frame (``first_frame``).
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from fragtrack.errors import InputError

POSITION_COLUMNS = {
    "raw": ("x_raw_mm", "y_raw_mm", "z_raw_mm"),
    "centre": ("x_centre_mm", "y_centre_mm", "z_centre_mm"),
    "filtered": ("x_mm", "y_mm", "z_mm"),
    "smooth": ("x_smooth_mm", "y_smooth_mm", "z_smooth_mm"),
}


def dltdv_from_opencv(u: np.ndarray, v: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV pixel coordinates to DLTdv's (1-based, Y up from the bottom)."""
    return np.asarray(u, dtype=np.float64) + 1.0, float(height) - np.asarray(v, dtype=np.float64)


def opencv_from_dltdv(x: np.ndarray, y: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`dltdv_from_opencv`."""
    return np.asarray(x, dtype=np.float64) - 1.0, float(height) - np.asarray(y, dtype=np.float64)


def _csv(frame: pd.DataFrame) -> bytes:
    buffer = io.StringIO()
    frame.to_csv(buffer, index=False, na_rep="NaN", float_format="%.6f", lineterminator="\n")
    return buffer.getvalue().encode("utf-8")


def dltdv_files(
    tracks: pd.DataFrame,
    detections: pd.DataFrame,
    camera_ids: Sequence[str],
    heights: Mapping[str, int],
    *,
    frames: tuple[int, int],
    prefix: str = "",
    position: str = "raw",
) -> dict[str, bytes]:
    """The DLTdv files of an experiment's tracks, by file name.

    Parameters
    ----------
    tracks : DataFrame
        The ``tracks`` table (``detection_id_a`` in ``camera_ids[0]``, ``_b`` in the second).
    detections : DataFrame
        The ``detections`` table.
    camera_ids : sequence of str
        The pair's cameras in track order (cam1, cam2).
    heights : mapping of str to int
        Image height of each camera in pixels (for the flipped Y).
    frames : (int, int)
        First and last frame, inclusive: the rows.
    prefix : str
        Prepended to each file name (DLTdv's trial name, e.g. ``"exp-001-"``).
    position : {"raw", "centre", "filtered", "smooth"}
        Which of the track's 3D positions goes into ``xyzpts``.
    """
    if position not in POSITION_COLUMNS:
        raise InputError(f"is {position!r}", field="position", expected=str(list(POSITION_COLUMNS)))
    first, last = int(frames[0]), int(frames[1])
    if last < first:
        raise InputError(f"is {frames}", field="frames", expected="first <= last")
    rows = np.arange(first, last + 1)
    index = pd.Index(rows, name="frame")
    centroid = detections.set_index(["camera_id", "frame", "detection_id"])[["u_px", "v_px"]]
    xy: dict[str, np.ndarray] = {}
    xyz: dict[str, np.ndarray] = {}
    for point, track_id in enumerate(sorted(int(t) for t in tracks["track_id"].unique()), 1):
        track = tracks[tracks["track_id"] == track_id].set_index("frame")
        track = track[~track.index.duplicated()].reindex(index)
        for camera, (camera_id, column) in enumerate(
            zip(camera_ids, ("detection_id_a", "detection_id_b"), strict=False), 1
        ):
            ids = track[column].to_numpy(dtype=np.float64)
            keys = [
                (camera_id, int(frame), int(det))
                for frame, det in zip(rows, ids, strict=True)
                if np.isfinite(det) and det >= 0
            ]
            u = np.full(len(rows), np.nan)
            v = np.full(len(rows), np.nan)
            if keys:
                found = centroid.reindex(pd.MultiIndex.from_tuples(keys))
                at = np.searchsorted(rows, [key[1] for key in keys])
                u[at] = found["u_px"].to_numpy()
                v[at] = found["v_px"].to_numpy()
            x, y = dltdv_from_opencv(u, v, heights[camera_id])
            xy[f"pt{point}_cam{camera}_X"] = x
            xy[f"pt{point}_cam{camera}_Y"] = y
        for axis, column in zip("XYZ", POSITION_COLUMNS[position], strict=True):
            xyz[f"pt{point}_{axis}"] = track[column].to_numpy(dtype=np.float64)
    offsets = {f"cam{k}_offset": np.zeros(len(rows), dtype=np.int64) for k in (1, 2)}
    return {
        f"{prefix}xypts.csv": _csv(pd.DataFrame(xy, index=rows)),
        f"{prefix}xyzpts.csv": _csv(pd.DataFrame(xyz, index=rows)),
        f"{prefix}offsets.csv": _csv(pd.DataFrame(offsets, index=rows)),
    }
