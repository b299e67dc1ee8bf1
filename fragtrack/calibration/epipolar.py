"""Two-view geometry: eight-point + RANSAC, essential matrix, the right one of four poses.

Image points here are *undistorted pixels* (distortion removed, same K). The fundamental
matrix satisfies ``x1ᵀ F x0 = 0``; residuals are point-to-epipolar-line distances in px.
"""

from __future__ import annotations

import cv2
import numpy as np

from fragtrack.errors import CalibrationError, InputError

MIN_POINTS = 8


def epipolar_distances(F: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """(N, 2) distances (px) of ``x1`` to the epipolar lines of ``x0`` and vice versa.

    Column 0 is the distance in image 0 (to ``Fᵀ x1``), column 1 in image 1 (to ``F x0``).
    """
    h0 = np.column_stack([x0, np.ones(len(x0))])
    h1 = np.column_stack([x1, np.ones(len(x1))])
    lines1 = h0 @ F.T
    lines0 = h1 @ F
    algebraic = np.sum(h1 * lines1, axis=1)
    d1 = np.abs(algebraic) / np.hypot(lines1[:, 0], lines1[:, 1])
    d0 = np.abs(algebraic) / np.hypot(lines0[:, 0], lines0[:, 1])
    return np.column_stack([d0, d1])


def epipolar_rms_px(F: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> float:
    """RMS over both images of the point-to-epipolar-line distances, px."""
    return float(np.sqrt(np.mean(epipolar_distances(F, x0, x1) ** 2)))


def check_configuration(x0: np.ndarray, x1: np.ndarray, tolerance_px: float) -> None:
    """Raise :class:`CalibrationError` for too few, collinear or coplanar correspondences.

    Coplanar scene points are related by a homography between the views, which leaves F
    undetermined (a one-parameter family fits): if a homography explains every correspondence
    to within ``tolerance_px`` the configuration is refused.
    """
    n = len(x0)
    if n < MIN_POINTS:
        raise CalibrationError(
            f"{n} sphere correspondences; the eight-point algorithm needs at least {MIN_POINTS}"
        )
    for index, points in enumerate((x0, x1)):
        singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
        if singular[1] < 1e-3 * singular[0] or singular[1] < 1.0:
            raise CalibrationError(
                f"the sphere centres are collinear in image {index}: F is undetermined; "
                "spread the spheres over the volume"
            )
    homography, _ = cv2.findHomography(x0, x1, 0)
    if homography is not None:
        mapped = cv2.perspectiveTransform(x0.reshape(-1, 1, 2), homography).reshape(-1, 2)
        if float(np.sqrt(np.mean(np.sum((mapped - x1) ** 2, axis=1)))) < tolerance_px:
            raise CalibrationError(
                "the sphere centres are coplanar (one homography maps all of them between the "
                "views): F is undetermined; use a non-planar sphere layout"
            )


def eight_point_ransac(
    x0: np.ndarray,
    x1: np.ndarray,
    rng: np.random.Generator,
    *,
    threshold_px: float = 1.0,
    iterations: int = 500,
) -> tuple[np.ndarray, np.ndarray]:
    """Fundamental matrix by the normalised eight-point algorithm inside RANSAC.

    Minimal samples of eight correspondences give candidate F (``cv2.FM_8POINT``, Hartley's
    normalisation); a correspondence is an inlier when both its epipolar distances are below
    ``threshold_px``; the candidate with most inliers (ties: lowest RMS) is refitted on its
    inliers with the eight-point algorithm.

    Parameters
    ----------
    x0, x1 : (N, 2) ndarray
        Undistorted pixels of the same points in image 0 and 1.
    rng : numpy.random.Generator
        Source of the samples.

    Returns
    -------
    F : (3, 3) ndarray
        Unit-norm fundamental matrix, ``x1ᵀ F x0 = 0``.
    inliers : (N,) bool ndarray
    """
    x0 = np.asarray(x0, dtype=np.float64)
    x1 = np.asarray(x1, dtype=np.float64)
    if x0.shape != x1.shape or x0.ndim != 2 or x0.shape[1] != 2:
        raise InputError(f"shapes {x0.shape}, {x1.shape}", field="x0, x1", expected="(N, 2) each")
    check_configuration(x0, x1, tolerance_px=threshold_px)
    n = len(x0)
    best_inliers = np.zeros(n, dtype=bool)
    best_rms = np.inf
    for _ in range(iterations if n > MIN_POINTS else 1):
        sample = rng.choice(n, MIN_POINTS, replace=False)
        F, _ = cv2.findFundamentalMat(x0[sample], x1[sample], cv2.FM_8POINT)
        if F is None or F.shape != (3, 3):
            continue
        distances = epipolar_distances(F, x0, x1)
        inliers = np.all(distances < threshold_px, axis=1)
        rms = float(np.sqrt(np.mean(distances[inliers] ** 2))) if inliers.any() else np.inf
        if inliers.sum() > best_inliers.sum() or (
            inliers.sum() == best_inliers.sum() and rms < best_rms
        ):
            best_inliers, best_rms = inliers, rms
    if best_inliers.sum() < MIN_POINTS:
        raise CalibrationError(
            f"only {int(best_inliers.sum())} of {n} sphere correspondences agree on one "
            f"epipolar geometry within {threshold_px} px: matching or detection failed"
        )
    F, _ = cv2.findFundamentalMat(x0[best_inliers], x1[best_inliers], cv2.FM_8POINT)
    return F / np.linalg.norm(F), best_inliers


def essential_from_fundamental(F: np.ndarray, K0: np.ndarray, K1: np.ndarray) -> np.ndarray:
    """``E = K1ᵀ F K0`` projected onto the essential manifold (singular values 1, 1, 0)."""
    E = K1.T @ F @ K0
    u, _, vt = np.linalg.svd(E)
    return u @ np.diag([1.0, 1.0, 0.0]) @ vt


def triangulate_normalized(
    rotation: np.ndarray, translation: np.ndarray, n0: np.ndarray, n1: np.ndarray
) -> np.ndarray:
    """(N, 3) points in camera 0's frame from normalized coordinates (midpoint method).

    ``x1 = R x0 + t``; ``n0``, ``n1`` are (N, 2) normalized undistorted coordinates.
    """
    d0 = np.column_stack([n0, np.ones(len(n0))])
    d1 = np.column_stack([n1, np.ones(len(n1))]) @ rotation  # camera-1 rays in camera-0 frame
    c1 = -rotation.T @ translation
    points = np.empty((len(n0), 3))
    for i in range(len(n0)):
        a = np.column_stack([d0[i], -d1[i]])
        depths, *_ = np.linalg.lstsq(a, c1, rcond=None)
        points[i] = 0.5 * (depths[0] * d0[i] + c1 + depths[1] * d1[i])
    return points


def pose_from_essential(
    E: np.ndarray, n0: np.ndarray, n1: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """The one of the four ``(R, t)`` of ``E`` that puts the points in front of both cameras.

    Returns
    -------
    rotation : (3, 3) ndarray
    translation : (3,) ndarray
        Unit length: ``x1 = R x0 + t`` up to scale.
    n_in_front : int
        Points with positive depth in both cameras for the chosen solution.
    """
    r_a, r_b, t = cv2.decomposeEssentialMat(E)
    t = t.ravel()
    best = None
    for rotation in (r_a, r_b):
        for sign in (1.0, -1.0):
            translation = sign * t
            points = triangulate_normalized(rotation, translation, n0, n1)
            depth1 = points @ rotation.T + translation
            front = int(np.sum((points[:, 2] > 0) & (depth1[:, 2] > 0)))
            if best is None or front > best[2]:
                best = (rotation, translation / np.linalg.norm(translation), front)
    assert best is not None
    if best[2] < 0.9 * len(n0):
        raise CalibrationError(
            f"no relative pose puts more than {best[2]} of {len(n0)} points in front of both "
            "cameras: the correspondences are inconsistent"
        )
    return best
