"""Calibration boards: pattern, size and the board points in OpenCV's order."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from fragtrack.errors import InputError

Pattern = Literal["chessboard", "circles", "acircles", "charuco"]
PATTERNS: tuple[str, ...] = ("chessboard", "circles", "acircles", "charuco")
DEFAULT_ARUCO_DICTIONARY = "DICT_4X4_250"


@dataclass(frozen=True)
class BoardSpec:
    """A planar calibration board.

    Parameters
    ----------
    pattern : {"chessboard", "circles", "acircles", "charuco"}
        Chessboard (``cols × rows`` inner corners), symmetric circle grid or OpenCV's
        asymmetric circle grid (``cols`` circles per row, ``rows`` rows, every other row shifted
        by ``square_mm``; circles of one row are ``2·square_mm`` apart), or a ChArUco board
        (OpenCV's ``CharucoBoard``: ``cols × rows`` *squares*, ArUco markers in the white ones,
        ``(cols − 1)(rows − 1)`` corners that may be seen in part).
    cols, rows : int
        Inner corners or circles along the board's X and Y axes (OpenCV's ``patternSize``);
        squares for ChArUco.
    square_mm : float
        Square side (chessboard, ChArUco), circle spacing (symmetric grid) or half the in-row
        spacing (asymmetric grid, as in OpenCV's samples).
    marker_mm : float, optional
        ChArUco only: marker side (default 0.7 × ``square_mm``).
    dictionary : str, optional
        ChArUco only: the ``cv2.aruco`` dictionary name (default ``DICT_4X4_250``).
    """

    pattern: Pattern
    cols: int
    rows: int
    square_mm: float
    marker_mm: float | None = None
    dictionary: str | None = None

    def __post_init__(self) -> None:
        if self.pattern not in PATTERNS:
            raise InputError(f"is {self.pattern!r}", field="pattern", expected=f"one of {PATTERNS}")
        for name in ("cols", "rows"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 2:
                raise InputError(f"is {value!r}", field=name, expected="an integer ≥ 2")
            object.__setattr__(self, name, int(value))
        if not float(self.square_mm) > 0:
            raise InputError(f"is {self.square_mm}", field="square_mm", expected="> 0 mm")
        object.__setattr__(self, "square_mm", float(self.square_mm))
        if self.pattern != "charuco":
            if self.marker_mm is not None or self.dictionary is not None:
                raise InputError(
                    "is only for ChArUco boards", field="marker_mm/dictionary", expected="None"
                )
            return
        marker = 0.7 * self.square_mm if self.marker_mm is None else float(self.marker_mm)
        if not 0 < marker < self.square_mm:
            raise InputError(f"is {marker}", field="marker_mm", expected="in (0, square_mm)")
        object.__setattr__(self, "marker_mm", marker)
        name = DEFAULT_ARUCO_DICTIONARY if self.dictionary is None else str(self.dictionary)
        if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
            raise InputError(f"is {name!r}", field="dictionary", expected="a cv2.aruco DICT_ name")
        object.__setattr__(self, "dictionary", name)
        markers = (self.cols * self.rows) // 2
        capacity = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList.shape[0]
        if markers > capacity:
            raise InputError(
                f"needs {markers} markers but {name} holds {capacity}",
                field="dictionary",
                expected="a larger dictionary or a smaller board",
            )

    @property
    def pattern_size(self) -> tuple[int, int]:
        """``(cols, rows)``, OpenCV's ``patternSize`` (squares for ChArUco)."""
        return (self.cols, self.rows)

    @property
    def n_points(self) -> int:
        if self.pattern == "charuco":
            return (self.cols - 1) * (self.rows - 1)
        return self.cols * self.rows

    def opencv_charuco(self) -> cv2.aruco.CharucoBoard:
        """The ``cv2.aruco.CharucoBoard`` of a ChArUco spec (mm units)."""
        if self.pattern != "charuco":
            raise InputError(f"is {self.pattern!r}", field="pattern", expected="'charuco'")
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, str(self.dictionary)))
        return cv2.aruco.CharucoBoard(
            (self.cols, self.rows), self.square_mm, float(self.marker_mm), dictionary
        )

    def object_points(self) -> np.ndarray:
        """(N, 3) corner or circle centres in the board frame (mm, Z = 0), OpenCV's order.

        Row by row (``rows`` rows along +Y), each row ``cols`` points along +X. ChArUco: the
        board's ``getChessboardCorners()`` (origin at the outer corner of the squares; a
        corner's index is its ChArUco id).
        """
        if self.pattern == "charuco":
            return np.asarray(self.opencv_charuco().getChessboardCorners(), dtype=np.float64)
        i, j = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        i, j = i.ravel().astype(np.float64), j.ravel().astype(np.float64)
        x = (2.0 * j + i % 2) if self.pattern == "acircles" else j
        return np.column_stack([x * self.square_mm, i * self.square_mm, np.zeros(len(i))])

    def plate_extent_mm(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the physical plate, white margin included."""
        s = self.square_mm
        points = self.object_points()
        margin = 2.0 * s if self.pattern in ("chessboard", "charuco") else 1.0 * s
        return (
            float(points[:, 0].min() - margin),
            float(points[:, 0].max() + margin),
            float(points[:, 1].min() - margin),
            float(points[:, 1].max() + margin),
        )

    @property
    def circle_radius_mm(self) -> float:
        """Radius of the circles of a circle grid (0.25 or 0.35 × ``square_mm``)."""
        return (0.25 if self.pattern == "circles" else 0.35) * self.square_mm
