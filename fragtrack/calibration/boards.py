"""Finding the points of a calibration board in an image (OpenCV detectors, sub-pixel).

Chessboards: ``cv2.findChessboardCorners`` (adaptive threshold, normalised image) refined with
``cv2.cornerSubPix`` over a window of 40 % of the smallest corner spacing (3–11 px half size);
when the classic detector fails, ``cv2.findChessboardCornersSB`` (its own sub-pixel fit).
Circle grids: ``cv2.findCirclesGrid`` with a blob detector sized to the image. Points come back
in OpenCV's order, the order of :meth:`fragtrack.board.BoardSpec.object_points`.
"""

from __future__ import annotations

import re

import cv2
import numpy as np

from fragtrack.board import PATTERNS, BoardSpec
from fragtrack.errors import InputError

_BOARD_RE = re.compile(r"^(?P<pattern>[a-z]+):(?P<cols>\d+)x(?P<rows>\d+)$")


def parse_board(text: str, square_mm: float) -> BoardSpec:
    """``"chessboard:9x6"`` (or ``circles:COLSxROWS``, ``acircles:COLSxROWS``) → BoardSpec."""
    match = _BOARD_RE.match(text.strip().lower())
    if match is None or match["pattern"] not in PATTERNS:
        raise InputError(
            f"is {text!r}", field="board", expected=f"PATTERN:COLSxROWS with PATTERN in {PATTERNS}"
        )
    return BoardSpec(match["pattern"], int(match["cols"]), int(match["rows"]), square_mm)


def to_gray8(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 view of a grey or colour image of any integer bit depth (min–max scaled)."""
    array = np.asarray(image)
    if array.ndim == 3:
        if array.shape[2] == 1:
            array = array[:, :, 0]
        else:
            array = cv2.cvtColor(array[:, :, :3], cv2.COLOR_BGR2GRAY)
    if array.ndim != 2:
        raise InputError(f"has shape {array.shape}", field="image", expected="(H, W) or (H, W, 3)")
    if array.dtype == np.uint8:
        return array
    values = array.astype(np.float64)
    low, high = float(values.min()), float(values.max())
    scale = 255.0 / (high - low) if high > low else 0.0
    return np.rint((values - low) * scale).astype(np.uint8)


def _subpix_half_window(corners: np.ndarray, board: BoardSpec) -> int:
    grid = corners.reshape(board.rows, board.cols, 2)
    spacing = min(
        float(np.min(np.linalg.norm(np.diff(grid, axis=1), axis=2))),
        float(np.min(np.linalg.norm(np.diff(grid, axis=0), axis=2))),
    )
    return int(np.clip(0.4 * spacing, 3, 11))


MIN_CHARUCO_CORNERS = 8


def _detect_charuco(
    gray: np.ndarray, board: BoardSpec, subpix_half_window: int | None
) -> np.ndarray | None:
    """ChArUco corners by ``cv2.aruco.CharucoDetector`` (its own sub-pixel refinement)."""
    detector = cv2.aruco.CharucoDetector(board.opencv_charuco())
    corners, ids, _, _ = detector.detectBoard(gray)
    if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
        return None
    ids = ids.ravel()
    corners = corners.reshape(-1, 2).astype(np.float32)
    if subpix_half_window is not None:
        # Only on request: the markers lie 0.15 squares from each corner, and a larger window
        # takes in their edges (OpenCV's own refinement is kept otherwise).
        half = int(subpix_half_window)
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
        corners = cv2.cornerSubPix(
            gray, corners.reshape(-1, 1, 2), (half, half), (-1, -1), criteria
        ).reshape(-1, 2)
    points = np.full((board.n_points, 2), np.nan)
    points[ids] = corners
    return points


def _blob_detector(image: np.ndarray) -> cv2.SimpleBlobDetector:
    params = cv2.SimpleBlobDetector_Params()
    params.minArea = 12.0
    params.maxArea = 0.05 * image.shape[0] * image.shape[1]
    params.minDistBetweenBlobs = 3.0
    return cv2.SimpleBlobDetector_create(params)


def detect_board(
    image: np.ndarray, board: BoardSpec, *, subpix_half_window: int | None = None
) -> np.ndarray | None:
    """Sub-pixel board points of one image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) ndarray
        The image (8 or 16 bit).
    board : BoardSpec
        What to look for.
    subpix_half_window : int, optional
        Half size of ``cornerSubPix``'s window (chessboards). Default: 40 % of the smallest
        corner spacing, 3–11 px. A window reaching past half the spacing takes in the
        neighbouring corners and biases the result (OpenCV's samples use 11 whatever the
        spacing, which is what makes ``left02.jpg`` of their stereo set an outlier view).

    Returns
    -------
    (N, 2) ndarray or None
        Pixel coordinates in OpenCV's order, or ``None`` when the whole board was not found.
        ChArUco boards may be seen in part: corners not found are NaN rows (at least
        :data:`MIN_CHARUCO_CORNERS` must be found).
    """
    if subpix_half_window is not None and subpix_half_window < 1:
        raise InputError(f"is {subpix_half_window}", field="subpix_half_window", expected="≥ 1")
    gray = to_gray8(image)
    size = board.pattern_size
    if board.pattern == "chessboard":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(gray, size, flags=flags)
        if found:
            half = (
                _subpix_half_window(corners, board)
                if subpix_half_window is None
                else int(subpix_half_window)
            )
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
            corners = cv2.cornerSubPix(gray, corners, (half, half), (-1, -1), criteria)
            return corners.reshape(-1, 2).astype(np.float64)
        found, corners = cv2.findChessboardCornersSB(
            gray, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
        )
        return corners.reshape(-1, 2).astype(np.float64) if found else None
    if board.pattern == "charuco":
        return _detect_charuco(gray, board, subpix_half_window)
    grid_flag = (
        cv2.CALIB_CB_SYMMETRIC_GRID if board.pattern == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
    )
    detector = _blob_detector(gray)
    for flags in (grid_flag, grid_flag | cv2.CALIB_CB_CLUSTERING):
        found, centres = cv2.findCirclesGrid(gray, size, flags=flags, blobDetector=detector)
        if found:
            return centres.reshape(-1, 2).astype(np.float64)
    return None
