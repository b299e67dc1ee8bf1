"""Tracks in one camera's image: the detections' centroids linked over frames.

The linking is the 3D tracker's (:class:`fragtrack.tracking.kalman.Tracker`: Kalman
prediction, Hungarian assignment in a Mahalanobis gate, m-of-n birth, coasting) run on the
points ``(u, v, 0)`` in pixels. Gravity is left to the process noise: its image
acceleration depends on the unknown depth and moves a centroid by far less than a pixel
between frames. Detections that are part of an overlap (:func:`fragtrack.steps.track.
partial_detections`) keep a confirmed track alive as weak measurements and start none.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pandas as pd

from fragtrack.config import TrackingConfig
from fragtrack.errors import InputError
from fragtrack.tracking.kalman import Tracker

VIEW_TRACK_COLUMNS = ("track_id", "frame", "t_s", "status", "detection_id", "u_px", "v_px")
"""Columns of :func:`link_view`'s table."""


@dataclass(frozen=True)
class ViewTrackingConfig:
    """The tracker's settings in pixels (the rest of :class:`TrackingConfig` is used as is)."""

    measurement_sigma_px: float = 0.3
    """Std of a silhouette centroid per image axis."""
    accel_noise_px_s2: float = 2.0e6
    """Std of the image acceleration the constant-velocity prediction leaves out (gravity at
    the unknown depth, perspective)."""
    initial_speed_sigma_px_s: float = 2.0e6
    """Std of the image velocity of a newborn track."""
    weak_sigma_px: float = 5.0
    """Std of the centroid of an overlapping (partial) detection."""
    gate_px: float = 20.0
    """Euclidean gate, when the tracking settings ask for one."""


def link_view(
    detections: pd.DataFrame,
    camera_id: str,
    tracking: TrackingConfig,
    *,
    fps: float,
    config: ViewTrackingConfig = ViewTrackingConfig(),
    partial: set[tuple[str, int, int]] | None = None,
) -> pd.DataFrame:
    """Link one camera's detections into image tracks.

    Parameters
    ----------
    detections : pandas.DataFrame
        :data:`~fragtrack.schema.DETECTIONS` rows (other cameras' rows are ignored).
    camera_id : str
    tracking : TrackingConfig
        Birth, coasting and gate settings (lengths replaced by ``config``'s pixels).
    fps : float
        Frame rate (``t_s = frame / fps``).
    config : ViewTrackingConfig
    partial : set of (camera_id, frame, detection_id), optional
        Detections seen only in part.

    Returns
    -------
    pandas.DataFrame
        :data:`VIEW_TRACK_COLUMNS`, one row per track and frame from its first to its last
        hit; ``status`` measured, weak or coasted (then ``detection_id`` −1, ``u_px`` NaN).
    """
    if not fps > 0:
        raise InputError(f"is {fps}", field="fps", expected="a positive frame rate")
    pixels = dataclasses.replace(
        tracking,
        accel_noise_mm_s2=config.accel_noise_px_s2,
        initial_speed_sigma_mm_s=config.initial_speed_sigma_px_s,
        merged_point_sigma_mm=config.weak_sigma_px,
        gate_mm=config.gate_px,
    )
    tracker = Tracker(pixels, np.zeros(3), config.measurement_sigma_px)
    rows = detections[detections["camera_id"] == camera_id]
    if len(rows) == 0:
        return pd.DataFrame({name: [] for name in VIEW_TRACK_COLUMNS})
    found = partial or set()
    measurements = {
        int(frame): [
            {
                "x_mm": float(row.u_px),
                "y_mm": float(row.v_px),
                "z_mm": 0.0,
                "detection_id_a": int(row.detection_id),
                "detection_id_b": -1,
                "weak": (camera_id, int(frame), int(row.detection_id)) in found,
            }
            for row in group.itertuples()
        ]
        for frame, group in rows.groupby("frame")
    }
    for frame in range(min(measurements), max(measurements) + 1):
        tracker.step(frame, frame / fps, measurements.get(frame, []))
    tracks = tracker.finish(str(rows["experiment_id"].iloc[0]))
    out = tracks.rename(
        columns={"detection_id_a": "detection_id", "x_raw_mm": "u_px", "y_raw_mm": "v_px"}
    )
    return out.loc[:, list(VIEW_TRACK_COLUMNS)].reset_index(drop=True)
