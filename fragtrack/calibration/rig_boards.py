"""Rig orientation from board views seen by both cameras at once (``cv2.stereoCalibrate``)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from fragtrack.board import BoardSpec
from fragtrack.calibration.epipolar import epipolar_distances
from fragtrack.calibration.rig import RigCalibration, fundamental_from_pose
from fragtrack.camera import undistort_points
from fragtrack.errors import CalibrationError, InputError
from fragtrack.records import Camera, Rig

_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


def calibrate_rig_from_boards(
    cam0: Camera,
    cam1: Camera,
    board: BoardSpec,
    points0: Sequence[np.ndarray | None],
    points1: Sequence[np.ndarray | None],
    *,
    names: Sequence[str] | None = None,
    min_pairs: int = 3,
) -> RigCalibration:
    """Camera 1's pose in camera 0's frame from simultaneous board views, intrinsics fixed.

    Parameters
    ----------
    cam0, cam1 : Camera
        Calibrated intrinsics (poses ignored).
    board : BoardSpec
        The board.
    points0, points1 : sequence of (N, 2) ndarray or None
        Detected board points of each image pair (same order); ``None`` where not found, NaN
        rows for points not seen (a pair needs 8 points seen in both images).
    names : sequence of str, optional
        A name per pair, for the report.
    min_pairs : int
        Least number of pairs with the board found in both images.

    Returns
    -------
    RigCalibration
        ``epipolar_rms_px`` over all corners of all pairs (undistorted px, both images),
        ``reprojection_rms_px`` is OpenCV's stereo RMS.
    """
    if len(points0) != len(points1):
        raise InputError(
            f"{len(points0)} and {len(points1)} views", field="points1", expected="one per pair"
        )
    names = [f"pair{i:02d}" for i in range(len(points0))] if names is None else list(names)
    seen: dict[int, np.ndarray] = {}
    for i, (a, b) in enumerate(zip(points0, points1, strict=True)):
        if a is None or b is None:
            continue
        # points seen in both images (partial ChArUco views carry NaN rows)
        both = np.all(np.isfinite(np.asarray(a, np.float64).reshape(-1, 2)), axis=1) & np.all(
            np.isfinite(np.asarray(b, np.float64).reshape(-1, 2)), axis=1
        )
        if both.sum() >= 8:
            seen[i] = both
    used = list(seen)
    if len(used) < min_pairs:
        missing = [names[i] for i in range(len(names)) if i not in used]
        raise CalibrationError(
            f"the board was found in both images of only {len(used)} pairs (need {min_pairs}); "
            f"not in both: {missing}"
        )
    object_points = board.object_points()
    obj = [object_points[seen[i]].astype(np.float32) for i in used]
    img0 = [
        np.asarray(points0[i], np.float32).reshape(-1, 2)[seen[i]].reshape(-1, 1, 2) for i in used
    ]
    img1 = [
        np.asarray(points1[i], np.float32).reshape(-1, 2)[seen[i]].reshape(-1, 1, 2) for i in used
    ]
    rms, *_, rotation, translation, _, _ = cv2.stereoCalibrate(
        obj,
        img0,
        img1,
        cam0.K,
        cam0.dist.copy(),
        cam1.K,
        cam1.dist.copy(),
        (cam0.width, cam0.height),
        flags=cv2.CALIB_FIX_INTRINSIC,
        criteria=_CRITERIA,
    )
    translation = np.asarray(translation, dtype=np.float64).ravel()
    F = fundamental_from_pose(cam0, cam1, rotation, translation)
    residuals = []
    per_pair = {}
    for i in used:
        x0 = undistort_points(cam0, np.asarray(points0[i], np.float64).reshape(-1, 2)[seen[i]])
        x1 = undistort_points(cam1, np.asarray(points1[i], np.float64).reshape(-1, 2)[seen[i]])
        distances = epipolar_distances(F, x0, x1)
        per_pair[names[i]] = float(np.sqrt(np.mean(distances**2)))
        residuals.append(distances)
    all_residuals = np.vstack(residuals)
    rig = Rig(
        cameras=(
            cam0.with_pose(np.eye(3), np.zeros(3)),
            cam1.with_pose(np.asarray(rotation, dtype=np.float64), translation),
        )
    )
    return RigCalibration(
        rig=rig,
        method="boards",
        epipolar_rms_px=float(np.sqrt(np.mean(all_residuals**2))),
        reprojection_rms_px=float(rms),
        n_points=len(all_residuals),
        scale={"baseline_mm": float(np.linalg.norm(translation))},
        epipolar_residuals_px=all_residuals,
        details={
            "pairs_used": [names[i] for i in used],
            "per_pair_epipolar_rms_px": per_pair,
        },
    )
