"""Segmentation of fragments in single camera frames.

:mod:`~fragtrack.segmentation.background` detects fragments by background subtraction;
:mod:`~fragtrack.segmentation.contours` turns a soft foreground map into sub-pixel contours.
"""

from fragtrack.segmentation.background import (
    BackgroundModel,
    build_background,
    detection_records,
    estimate_noise_sigma,
    segment_frames,
)
from fragtrack.segmentation.contours import (
    contour_from_flat,
    outer_contour,
    polygon_area,
    polygon_centroid,
)

__all__ = [
    "BackgroundModel",
    "build_background",
    "contour_from_flat",
    "detection_records",
    "estimate_noise_sigma",
    "outer_contour",
    "polygon_area",
    "polygon_centroid",
    "segment_frames",
]
