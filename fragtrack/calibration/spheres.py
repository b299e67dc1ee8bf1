"""Sphere centres in an image, sub-pixel and free of the perspective offset.

A sphere's silhouette is the image of its tangent cone: the rays ``d`` from the projection
centre that make the angle ``α = asin(r / D)`` with the direction ``a`` of the sphere's centre.
The projected centre of the silhouette ellipse is *not* the image of the sphere's centre (the
perspective offset grows with the off-axis angle and with ``α²``); the image of the centre is
the image of the cone's axis. We therefore

1. segment bright blobs (Otsu threshold, connected components, not touching the border),
2. take the silhouette edge as the sub-pixel iso-line at the level halfway between the blob's
   interior and its surrounding backdrop (marching squares, ``skimage.measure.find_contours``;
   unbiased for a symmetric blur, up to ``σ²/2R`` on a curved edge — 0.003 px here),
3. undistort every edge point to a unit viewing ray with the camera's intrinsics,
4. fit the cone ``(a, α)`` to the rays by least squares on the angular residual
   ``∠(d_i, a) − α`` (a geometric fit of the exact model, started from the rays' mean),
5. report the image of ``a`` (through the distortion model) as the sphere's centre, and
   ``D = r / sin α`` as its distance when the diameter is known.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from skimage.measure import find_contours

from fragtrack.calibration.boards import to_gray8
from fragtrack.camera import pixels_to_normalized, project
from fragtrack.errors import InputError
from fragtrack.records import Camera


@dataclass(frozen=True, eq=False)
class SphereObservation:
    """One sphere seen by one camera.

    Attributes
    ----------
    centre_px : (2,) ndarray
        Distorted pixel image of the sphere's centre (perspective offset removed).
    direction_cam : (3,) ndarray
        Unit direction of the centre in the camera frame.
    half_angle_rad : float
        Half angle ``α`` of the tangent cone.
    edge_rms_px : float
        RMS of the edge points' distances to the fitted cone, in px (``f × angle``).
    n_edge_points : int
        Edge points used.
    area_px : float
        Blob area, px².
    """

    centre_px: np.ndarray
    direction_cam: np.ndarray
    half_angle_rad: float
    edge_rms_px: float
    n_edge_points: int
    area_px: float

    def distance_mm(self, diameter_mm: float) -> float:
        """Distance camera centre → sphere centre from the cone angle, mm."""
        return 0.5 * diameter_mm / float(np.sin(self.half_angle_rad))

    def position_cam_mm(self, diameter_mm: float) -> np.ndarray:
        """(3,) sphere centre in the camera frame from direction and apparent size, mm."""
        return self.distance_mm(diameter_mm) * self.direction_cam


def _angles(directions: np.ndarray, axis: np.ndarray) -> np.ndarray:
    cross = np.linalg.norm(np.cross(directions, axis), axis=1)
    return np.arctan2(cross, directions @ axis)


def _tangent_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def fit_cone(directions: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Fit a circular cone through the origin to (N, 3) unit rays.

    Returns
    -------
    axis : (3,) ndarray
        Unit axis.
    half_angle : float
        Half angle, rad.
    residual : (N,) ndarray
        Angular residual of every ray, rad.
    """
    rays = np.asarray(directions, dtype=np.float64)
    if rays.ndim != 2 or rays.shape[1] != 3 or len(rays) < 5:
        raise InputError(f"has shape {rays.shape}", field="directions", expected="(N ≥ 5, 3)")
    start = rays.mean(axis=0)
    start /= np.linalg.norm(start)
    e1, e2 = _tangent_basis(start)

    def axis_of(params: np.ndarray) -> np.ndarray:
        axis = start + params[0] * e1 + params[1] * e2
        return axis / np.linalg.norm(axis)

    def residual(params: np.ndarray) -> np.ndarray:
        return _angles(rays, axis_of(params)) - params[2]

    alpha0 = float(np.mean(_angles(rays, start)))
    solution = least_squares(residual, np.array([0.0, 0.0, alpha0]), method="lm", xtol=1e-15)
    return axis_of(solution.x), float(solution.x[2]), residual(solution.x)


def _edge_points(crop: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, float] | None:
    inner = cv2.erode(mask, np.ones((5, 5), np.uint8), iterations=1).astype(bool)
    outer = cv2.dilate(mask, np.ones((3, 3), np.uint8), iterations=3).astype(bool)
    ring = ~cv2.dilate(mask, np.ones((3, 3), np.uint8), iterations=1).astype(bool) & outer
    if inner.sum() < 5 or ring.sum() < 5:
        return None
    level = 0.5 * (float(np.median(crop[inner])) + float(np.median(crop[ring])))
    contours = [c for c in find_contours(crop, level) if np.allclose(c[0], c[-1])]
    if not contours:
        return None
    contour = max(contours, key=len)[:-1]
    return contour[:, ::-1], level


def detect_spheres(
    image: np.ndarray,
    camera: Camera,
    *,
    min_area_px: float = 80.0,
    max_edge_rms_px: float = 0.5,
) -> list[SphereObservation]:
    """Find bright spheres on a dark backdrop and their perspective-free centres.

    Parameters
    ----------
    image : (H, W) ndarray
        The image (8 or 16 bit); spheres brighter than the backdrop.
    camera : Camera
        Intrinsics and distortion (the pose is ignored).
    min_area_px : float
        Smallest blob area kept, px².
    max_edge_rms_px : float
        Blobs whose edge departs further from a cone (touching or occluded spheres, dust) are
        dropped.

    Returns
    -------
    list of SphereObservation
        Sorted by ``v`` then ``u`` of the centre.
    """
    values = np.asarray(image)
    if values.ndim != 2:
        raise InputError(f"has shape {values.shape}", field="image", expected="(H, W)")
    if values.shape != (camera.height, camera.width):
        raise InputError(
            f"is {values.shape[1]}×{values.shape[0]}",
            field="image",
            expected=f"{camera.width}×{camera.height} like camera {camera.camera_id}",
        )
    gray = to_gray8(values)
    _, binary = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    image_f = values.astype(np.float64)
    height, width = values.shape
    found = []
    pad = 8
    for label in range(1, count):
        x, y, w, h, area = stats[label]
        if area < min_area_px:
            continue
        if x < pad or y < pad or x + w > width - pad or y + h > height - pad:
            continue
        x0, y0 = x - pad, y - pad
        crop = image_f[y0 : y + h + pad, x0 : x + w + pad]
        mask = (labels[y0 : y + h + pad, x0 : x + w + pad] == label).astype(np.uint8)
        edge = _edge_points(crop, mask)
        if edge is None:
            continue
        points = edge[0] + np.array([x0, y0], dtype=np.float64)
        xy = pixels_to_normalized(camera, points)
        rays = np.column_stack([xy, np.ones(len(xy))])
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        axis, alpha, residual = fit_cone(rays)
        rms_px = float(np.sqrt(np.mean(residual**2))) * 0.5 * (camera.fx + camera.fy)
        if rms_px > max_edge_rms_px:
            continue
        local = camera.with_pose(np.eye(3), np.zeros(3))
        centre = project(local, axis[None, :])[0]
        found.append(
            SphereObservation(
                centre_px=centre,
                direction_cam=axis,
                half_angle_rad=alpha,
                edge_rms_px=rms_px,
                n_edge_points=len(points),
                area_px=float(area),
            )
        )
    found.sort(key=lambda obs: (obs.centre_px[1], obs.centre_px[0]))
    return found
