"""Figures that compare a calibration with the truth (synthetic data) or with another one."""

from __future__ import annotations

import numpy as np

from fragtrack.camera import undistort_points
from fragtrack.errors import InputError
from fragtrack.records import Camera


def pixel_grid(camera: Camera, step_px: float = 16.0) -> np.ndarray:
    """(N, 2) pixels on a regular grid over the whole image, borders included."""
    if not step_px > 0:
        raise InputError(f"is {step_px}", field="step_px", expected="> 0")
    us = np.append(np.arange(0.0, camera.width - 1, step_px), camera.width - 1.0)
    vs = np.append(np.arange(0.0, camera.height - 1, step_px), camera.height - 1.0)
    u, v = np.meshgrid(us, vs)
    return np.column_stack([u.ravel(), v.ravel()])


def distortion_difference_px(estimated: Camera, true: Camera, step_px: float = 16.0) -> float:
    """Largest difference of the two cameras' distortion fields over the image, px.

    The distortion field of a camera is ``δ(u) = u − undistort(u)``, the shift in pixels that
    its lens adds at pixel ``u`` (each camera with its own K). The result is
    ``max_u ‖δ_est(u) − δ_true(u)‖`` over a grid spanning the whole image: what is left of
    the lens distortion after correcting an image with the estimated model instead of the true
    one. Errors of focal length and principal point are not included (they are reported as
    such).
    """
    if (estimated.width, estimated.height) != (true.width, true.height):
        raise InputError("image sizes differ", field="estimated", expected="the true size")
    grid = pixel_grid(true, step_px)
    delta_est = grid - undistort_points(estimated, grid)
    delta_true = grid - undistort_points(true, grid)
    return float(np.max(np.linalg.norm(delta_est - delta_true, axis=1)))


def rotation_angle_deg(rotation_a: np.ndarray, rotation_b: np.ndarray) -> float:
    """Angle of the rotation ``A Bᵀ`` between two (3, 3) rotations, degrees."""
    relative = np.asarray(rotation_a) @ np.asarray(rotation_b).T
    cos = np.clip((np.trace(relative) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)))


def direction_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two (3,) directions, degrees."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    cos = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def residual_distortion_px(
    estimated: Camera,
    true: Camera,
    step_px: float = 16.0,
    *,
    within: np.ndarray | None = None,
) -> float:
    """Largest distortion error left after the linear part of the two models is removed, px.

    Every grid pixel ``u`` is undistorted by both cameras into ideal pixels ``p_true(u)`` and
    ``p_est(u)`` (each with its own K). The two ideal images of the same pixels differ by a
    homography where the models differ only by K (focal length, principal point — reported
    separately) or by a small rotation of the camera frame (absorbed by the pose); what a
    best-fitting homography ``H`` cannot explain is the error of the distortion model. The
    result is ``max_u ‖H p_true(u) − p_est(u)‖`` over a grid spanning the whole image, or
    only over the grid pixels inside the convex hull of ``within`` ((M, 2) pixels, e.g. all
    calibration points: the area where the model was measured rather than extrapolated).
    """
    import cv2

    if (estimated.width, estimated.height) != (true.width, true.height):
        raise InputError("image sizes differ", field="estimated", expected="the true size")
    grid = pixel_grid(true, step_px)
    p_true = undistort_points(true, grid)
    p_est = undistort_points(estimated, grid)
    homography, _ = cv2.findHomography(p_true, p_est, 0)
    mapped = cv2.perspectiveTransform(p_true.reshape(-1, 1, 2), homography).reshape(-1, 2)
    error = np.linalg.norm(mapped - p_est, axis=1)
    if within is not None:
        points = np.asarray(within, dtype=np.float32).reshape(-1, 2)
        points = points[np.all(np.isfinite(points), axis=1)]
        hull = cv2.convexHull(points)
        inside = np.array(
            [cv2.pointPolygonTest(hull, (float(u), float(v)), False) >= 0 for u, v in grid]
        )
        error = error[inside]
    return float(np.max(error))
