"""Pinhole camera with Brown distortion in OpenCV's convention.

Normalized image coordinates ``(x, y) = (X/Z, Y/Z)`` in the camera frame are distorted by

    r² = x² + y²,  radial = 1 + k1 r² + k2 r⁴ + k3 r⁶
    x_d = x·radial + 2 p1 x y + p2 (r² + 2 x²)
    y_d = y·radial + p1 (r² + 2 y²) + 2 p2 x y

and mapped to pixels by ``u = fx x_d + cx``, ``v = fy y_d + cy`` (the same as
``cv2.projectPoints`` with ``distCoeffs = (k1, k2, p1, p2, k3)``).
"""

from __future__ import annotations

import numpy as np

from fragtrack.errors import GeometryError, InputError
from fragtrack.records import Camera

_UNDISTORT_MAX_ITERATIONS = 50
_UNDISTORT_TOLERANCE = 1e-14


def _as_points(points: np.ndarray, dim: int, name: str) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim == 1 and array.shape[0] == dim:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != dim:
        raise InputError(f"has shape {array.shape}", field=name, expected=f"shape (N, {dim})")
    return array


def distort_normalized(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply Brown distortion to normalized coordinates.

    Parameters
    ----------
    xy : (N, 2) ndarray
        Undistorted normalized coordinates.
    dist : (5,) ndarray
        ``(k1, k2, p1, p2, k3)``.

    Returns
    -------
    (N, 2) ndarray
        Distorted normalized coordinates.
    """
    xy = _as_points(xy, 2, "xy")
    k1, k2, p1, p2, k3 = np.asarray(dist, dtype=np.float64)
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.column_stack([xd, yd])


def _distortion_jacobian(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(N, 2, 2) derivative of :func:`distort_normalized` with respect to ``xy``."""
    k1, k2, p1, p2, k3 = dist
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial_dr2 = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    jac = np.empty((len(xy), 2, 2))
    jac[:, 0, 0] = radial + 2.0 * x * x * dradial_dr2 + 2.0 * p1 * y + 6.0 * p2 * x
    jac[:, 0, 1] = 2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y
    jac[:, 1, 0] = 2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y
    jac[:, 1, 1] = radial + 2.0 * y * y * dradial_dr2 + 6.0 * p1 * y + 2.0 * p2 * x
    return jac


def undistort_normalized(xy_distorted: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Invert :func:`distort_normalized` by Newton iteration.

    Unlike ``cv2.undistortPoints`` with its default five fixed-point iterations, this iterates
    to machine precision, so that a project/undistort round trip closes to ~1e-10 px.

    Parameters
    ----------
    xy_distorted : (N, 2) ndarray
        Distorted normalized coordinates.
    dist : (5,) ndarray
        ``(k1, k2, p1, p2, k3)``.

    Returns
    -------
    (N, 2) ndarray
        Undistorted normalized coordinates.
    """
    target = _as_points(xy_distorted, 2, "xy_distorted")
    dist = np.asarray(dist, dtype=np.float64)
    if not np.any(dist):
        return target.copy()
    xy = target.copy()
    for _ in range(_UNDISTORT_MAX_ITERATIONS):
        residual = distort_normalized(xy, dist) - target
        step = np.linalg.solve(_distortion_jacobian(xy, dist), residual[:, :, None])[:, :, 0]
        xy -= step
        if np.max(np.abs(step), initial=0.0) < _UNDISTORT_TOLERANCE:
            break
    return xy


def rig_to_camera(camera: Camera, points_rig: np.ndarray) -> np.ndarray:
    """Transform (N, 3) rig points (mm) into (N, 3) camera coordinates (mm)."""
    points = _as_points(points_rig, 3, "points_rig")
    return points @ camera.rotation_cam_from_rig.T + camera.translation_cam_from_rig_mm


def project(
    camera: Camera, points_rig: np.ndarray, *, return_depth: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Project rig points to distorted pixel coordinates.

    Parameters
    ----------
    camera : Camera
        The camera.
    points_rig : (N, 3) ndarray
        Points in the rig frame, mm.
    return_depth : bool
        Also return each point's depth ``Z`` in the camera frame (mm).

    Returns
    -------
    uv : (N, 2) ndarray
        Pixel coordinates (OpenCV convention).
    depth : (N,) ndarray
        Only with ``return_depth``. Points with depth ≤ 0 lie behind the camera and their
        ``uv`` is meaningless.
    """
    points_cam = rig_to_camera(camera, points_rig)
    depth = points_cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = points_cam[:, :2] / depth[:, None]
    xy_d = distort_normalized(xy, camera.dist)
    uv = np.column_stack([camera.fx * xy_d[:, 0] + camera.cx, camera.fy * xy_d[:, 1] + camera.cy])
    if return_depth:
        return uv, depth
    return uv


def pixels_to_normalized(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """Undistorted normalized coordinates ``(X/Z, Y/Z)`` of (N, 2) distorted pixels."""
    uv = _as_points(uv, 2, "uv")
    xy_d = np.column_stack([(uv[:, 0] - camera.cx) / camera.fx, (uv[:, 1] - camera.cy) / camera.fy])
    return undistort_normalized(xy_d, camera.dist)


def undistort_points(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """Remove lens distortion from (N, 2) pixels; the result is in pixels of the same K."""
    xy = pixels_to_normalized(camera, uv)
    return np.column_stack([camera.fx * xy[:, 0] + camera.cx, camera.fy * xy[:, 1] + camera.cy])


def distort_points(camera: Camera, uv_undistorted: np.ndarray) -> np.ndarray:
    """Apply lens distortion to (N, 2) ideal pixels of the same K (inverse of undistort)."""
    uv = _as_points(uv_undistorted, 2, "uv_undistorted")
    xy = np.column_stack([(uv[:, 0] - camera.cx) / camera.fx, (uv[:, 1] - camera.cy) / camera.fy])
    xy_d = distort_normalized(xy, camera.dist)
    return np.column_stack([camera.fx * xy_d[:, 0] + camera.cx, camera.fy * xy_d[:, 1] + camera.cy])


def unproject(camera: Camera, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Viewing rays of (N, 2) distorted pixels, in the rig frame.

    Returns
    -------
    origin : (3,) ndarray
        The projection centre (mm, rig frame), shared by every ray.
    directions : (N, 3) ndarray
        Unit ray directions in the rig frame, pointing away from the camera (into the scene).
    """
    xy = pixels_to_normalized(camera, uv)
    directions_cam = np.column_stack([xy, np.ones(len(xy))])
    directions_cam /= np.linalg.norm(directions_cam, axis=1, keepdims=True)
    directions = directions_cam @ camera.rotation_cam_from_rig
    return camera.center_rig_mm, directions


def projection_matrix(camera: Camera) -> np.ndarray:
    """(3, 4) matrix ``K [R | t]`` that maps homogeneous rig points to undistorted pixels."""
    return camera.K @ camera.cam_from_rig[:3]


def relative_pose(cam_a: Camera, cam_b: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and translation (mm) of ``b_from_a``: ``x_b = R @ x_a + t``."""
    b_from_a = cam_b.cam_from_rig @ cam_a.rig_from_cam
    return b_from_a[:3, :3], b_from_a[:3, 3]


def skew(vector: np.ndarray) -> np.ndarray:
    """(3, 3) cross-product matrix of a (3,) vector."""
    x, y, z = np.asarray(vector, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def essential_matrix(cam_a: Camera, cam_b: Camera) -> np.ndarray:
    """Essential matrix with ``xb^T E xa = 0`` for normalized undistorted coordinates."""
    rotation, translation = relative_pose(cam_a, cam_b)
    norm = np.linalg.norm(translation)
    if norm == 0:
        raise GeometryError("the two cameras share a projection centre: no epipolar geometry")
    return skew(translation / norm) @ rotation


def fundamental_matrix(cam_a: Camera, cam_b: Camera) -> np.ndarray:
    """Fundamental matrix with ``ub^T F ua = 0`` for undistorted pixels, scaled to unit norm."""
    essential = essential_matrix(cam_a, cam_b)
    fundamental = np.linalg.inv(cam_b.K).T @ essential @ np.linalg.inv(cam_a.K)
    return fundamental / np.linalg.norm(fundamental)
