"""Rig orientation: camera 1's pose in camera 0's frame, from spheres or from board pairs.

From spheres (the paper's method), for one or several positions of the rigid sphere target:

1. sphere centres per image (:mod:`fragtrack.calibration.spheres`);
2. matching between the views: each camera also sees every sphere's 3D position (direction ×
   distance from its apparent size), and the two 3D sets are congruent — spheres are paired by
   their sorted distances to the other spheres (Hungarian assignment) and the pairing is
   accepted only when a rigid motion maps one set onto the other;
3. all positions pooled, F by the eight-point algorithm inside RANSAC, E = K1ᵀ F K0, and the one
   of E's four poses with the points in front of both cameras;
4. metric scale: with the target's known layout, the ratio of known to triangulated distances
   between spheres; without it, the ratio of the size-based to the triangulated distance of each
   sphere from camera 0 (median);
5. bundle adjustment (``scipy.optimize.least_squares``) of the reprojection errors in both
   images: with a known layout the unknowns are camera 1's pose and every target position (the
   layout is exact, so the result is metric); without one, camera 1's pose with fixed baseline
   length and free sphere centres.

Pooling several target positions is what gives the precision: the paper used 12 spheres in
one position, which determines the five relative-orientation parameters from 12 points only;
every further position adds 12 points spread over a different part of the volume.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from fragtrack.calibration.bundle import adjust_free, adjust_with_layout, kabsch
from fragtrack.calibration.epipolar import (
    eight_point_ransac,
    epipolar_distances,
    essential_from_fundamental,
    pose_from_essential,
    triangulate_normalized,
)
from fragtrack.calibration.spheres import SphereObservation
from fragtrack.camera import pixels_to_normalized, undistort_points
from fragtrack.errors import CalibrationError, InputError
from fragtrack.records import Camera, Rig


def _signatures(points: np.ndarray) -> np.ndarray:
    distances = cdist(points, points)
    return np.sort(distances, axis=1)[:, 1:]


def match_by_distances(
    points0: np.ndarray, points1: np.ndarray, *, tolerance_mm: float
) -> list[tuple[int, int]]:
    """Pair two congruent (N, 3) point sets (any order) by their inter-point distances.

    Raises
    ------
    CalibrationError
        When no pairing maps the sets onto each other within ``tolerance_mm`` (RMS).
    """
    n = min(len(points0), len(points1))
    if n < 3:
        raise CalibrationError(f"{n} spheres in common view; matching needs at least 3")
    s0, s1 = _signatures(points0)[:, : n - 1], _signatures(points1)[:, : n - 1]
    rows, cols = linear_sum_assignment(cdist(s0, s1, metric="cityblock"))
    rotation, translation = kabsch(points0[rows], points1[cols])
    residual = points0[rows] @ rotation.T + translation - points1[cols]
    per_pair = np.linalg.norm(residual, axis=1)
    keep = per_pair < 3.0 * tolerance_mm
    if keep.sum() < 3 or float(np.sqrt(np.mean(per_pair[keep] ** 2))) > tolerance_mm:
        raise CalibrationError(
            "the spheres seen by the two cameras could not be matched: no rigid motion maps one "
            f"view's sphere layout onto the other's within {tolerance_mm} mm"
        )
    return [(int(r), int(c)) for r, c, k in zip(rows, cols, keep, strict=True) if k]


@dataclass(frozen=True, eq=False)
class RigCalibration:
    """Result of a rig calibration.

    Attributes
    ----------
    rig : Rig
        Camera 0 at the rig origin (identity), camera 1 at the estimated pose.
    method : str
        ``"spheres"`` or ``"boards"``.
    epipolar_rms_px : float
        RMS point-to-epipolar-line distance over both images (undistorted px), final geometry.
    reprojection_rms_px : float
        RMS reprojection error of the final adjustment, px.
    n_points : int
        Correspondences used.
    scale : dict of str to float
        Scale check: ``scale_factor`` (metric / unit-baseline), ``distance_rms_mm`` and
        ``distance_max_mm`` (triangulated against known inter-sphere distances, where known),
        ``diameter_mean_mm`` (from cone angles and triangulated distances).
    epipolar_residuals_px : (N, 2) ndarray
        Per correspondence, distances to the epipolar line in image 0 and 1.
    details : dict
        Anything else worth reporting (RANSAC inliers, positions, …).
    """

    rig: Rig
    method: str
    epipolar_rms_px: float
    reprojection_rms_px: float
    n_points: int
    scale: dict[str, float] = field(default_factory=dict)
    epipolar_residuals_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    details: dict[str, object] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict[str, object]:
        """Plain mapping for the calibration report."""
        cam1 = self.rig.cameras[1]
        return {
            "method": self.method,
            "epipolar_rms_px": self.epipolar_rms_px,
            "reprojection_rms_px": self.reprojection_rms_px,
            "n_points": self.n_points,
            "baseline_mm": float(np.linalg.norm(cam1.center_rig_mm)),
            "scale": dict(self.scale),
            "epipolar_residuals_px": self.epipolar_residuals_px.tolist(),
            **{k: v for k, v in self.details.items()},
        }


def fundamental_from_pose(
    cam0: Camera, cam1: Camera, rotation: np.ndarray, t: np.ndarray
) -> np.ndarray:
    """Unit-norm F (undistorted px) of ``x1 = R x0 + t``."""
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    F = np.linalg.inv(cam1.K).T @ tx @ rotation @ np.linalg.inv(cam0.K)
    return F / np.linalg.norm(F)


def _project_cam(camera: Camera, points_cam: np.ndarray) -> np.ndarray:
    projected, _ = cv2.projectPoints(
        points_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, camera.dist
    )
    return projected.reshape(-1, 2)


def _posed(camera: Camera, rotation: np.ndarray, translation: np.ndarray) -> Camera:
    return camera.with_pose(rotation, translation)


def calibrate_rig_from_spheres(
    cam0: Camera,
    cam1: Camera,
    observations: Sequence[tuple[Sequence[SphereObservation], Sequence[SphereObservation]]],
    diameter_mm: float,
    *,
    layout_mm: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    ransac_threshold_px: float = 1.0,
    match_tolerance_mm: float = 2.0,
) -> RigCalibration:
    """Orient camera 1 relative to camera 0 from sphere-target images.

    Parameters
    ----------
    cam0, cam1 : Camera
        Calibrated intrinsics (poses are ignored); camera 0 defines the rig frame.
    observations : sequence of (list of SphereObservation, list of SphereObservation)
        Per target position, the spheres detected by camera 0 and by camera 1.
    diameter_mm : float
        Sphere diameter.
    layout_mm : (n, 3) ndarray, optional
        Sphere centres in the target's own frame (gives scale and a metric adjustment).
    rng : numpy.random.Generator, optional
        RANSAC samples (default: seeded 0, so results repeat).
    ransac_threshold_px : float
        Inlier threshold of the epipolar distance, px.
    match_tolerance_mm : float
        RMS tolerance of the rigid fit that accepts a matching of spheres between views.

    Raises
    ------
    CalibrationError
        Too few spheres, failed matching, or a degenerate (collinear/coplanar) configuration.
    """
    if not diameter_mm > 0:
        raise InputError(f"is {diameter_mm}", field="diameter_mm", expected="> 0 mm")
    if not observations:
        raise CalibrationError("no sphere-target images: nothing to orient the rig from")
    rng = np.random.default_rng(0) if rng is None else rng
    layout = None if layout_mm is None else np.asarray(layout_mm, dtype=np.float64)
    if layout is not None and (layout.ndim != 2 or layout.shape[1] != 3):
        raise InputError(f"has shape {layout.shape}", field="layout_mm", expected="(n, 3)")

    uv0_all, uv1_all, position_of, layout_index = [], [], [], []
    seen0: list[SphereObservation] = []
    for index, (obs0, obs1) in enumerate(observations):
        if len(obs0) < 3 or len(obs1) < 3:
            raise CalibrationError(
                f"target position {index}: {len(obs0)} spheres found by {cam0.camera_id}, "
                f"{len(obs1)} by {cam1.camera_id}; at least 3 in each view are needed"
            )
        p0 = np.array([o.position_cam_mm(diameter_mm) for o in obs0])
        p1 = np.array([o.position_cam_mm(diameter_mm) for o in obs1])
        pairs = match_by_distances(p0, p1, tolerance_mm=match_tolerance_mm)
        if layout is not None:
            to_layout = match_by_distances(
                p0[[i for i, _ in pairs]], layout, tolerance_mm=match_tolerance_mm
            )
            mapping = {pairs[a][0]: b for a, b in to_layout}
        for i, j in pairs:
            if layout is not None and i not in mapping:
                continue
            seen0.append(obs0[i])
            uv0_all.append(obs0[i].centre_px)
            uv1_all.append(obs1[j].centre_px)
            position_of.append(index)
            layout_index.append(mapping[i] if layout is not None else -1)
    uv0, uv1 = np.array(uv0_all), np.array(uv1_all)
    positions = np.array(position_of)
    x0, x1 = undistort_points(cam0, uv0), undistort_points(cam1, uv1)

    F, inliers = eight_point_ransac(x0, x1, rng, threshold_px=ransac_threshold_px)
    uv0, uv1, x0, x1 = uv0[inliers], uv1[inliers], x0[inliers], x1[inliers]
    positions = positions[inliers]
    layout_index = np.array(layout_index)[inliers]
    seen0 = [obs for obs, keep in zip(seen0, inliers, strict=True) if keep]
    E = essential_from_fundamental(F, cam0.K, cam1.K)
    n0, n1 = pixels_to_normalized(cam0, uv0), pixels_to_normalized(cam1, uv1)
    rotation, direction, _ = pose_from_essential(E, n0, n1)
    unit_points = triangulate_normalized(rotation, direction, n0, n1)

    scale_check: dict[str, float] = {}
    if layout is not None:
        known, measured = [], []
        for index in np.unique(positions):
            sel = np.flatnonzero(positions == index)
            iu, ju = np.triu_indices(len(sel), 1)
            known.append(cdist(layout[layout_index[sel]], layout[layout_index[sel]])[iu, ju])
            measured.append(cdist(unit_points[sel], unit_points[sel])[iu, ju])
        k, m = np.concatenate(known), np.concatenate(measured)
        scale = float(np.sum(k * m) / np.sum(m * m))
    else:
        distances = [
            obs.distance_mm(diameter_mm) / float(np.linalg.norm(point))
            for obs, point in zip(seen0, unit_points, strict=True)
        ]
        scale = float(np.median(distances))
    scale_check["scale_factor_initial"] = scale

    translation = direction * scale
    points = unit_points * scale
    if layout is not None:
        rotation, translation, points, _targets = adjust_with_layout(
            cam0, cam1, uv0, uv1, rotation, translation, points, positions, layout, layout_index
        )
    else:
        rotation, translation, points = adjust_free(
            cam0, cam1, uv0, uv1, rotation, translation, points
        )
    cam0_final = _posed(cam0, np.eye(3), np.zeros(3))
    cam1_final = _posed(cam1, rotation, translation)
    rig = Rig(cameras=(cam0_final, cam1_final))
    r0 = _project_cam(cam0, points) - uv0
    r1 = _project_cam(cam1, points @ rotation.T + translation) - uv1
    reprojection = float(np.sqrt(np.mean(np.concatenate([np.sum(r0**2, 1), np.sum(r1**2, 1)]))))
    F_final = fundamental_from_pose(cam0, cam1, rotation, translation)
    residuals = epipolar_distances(F_final, x0, x1)

    # Scale check on the final geometry.
    n_final = triangulate_normalized(rotation, translation, n0, n1)
    diameters = [
        2.0 * float(np.linalg.norm(p)) * np.sin(obs.half_angle_rad)
        for p, obs in zip(n_final, seen0, strict=True)
    ]
    scale_check["diameter_mean_mm"] = float(np.mean(diameters))
    scale_check["diameter_std_mm"] = float(np.std(diameters))
    if layout is not None:
        errors = []
        for index in np.unique(positions):
            sel = np.flatnonzero(positions == index)
            iu, ju = np.triu_indices(len(sel), 1)
            known = cdist(layout[layout_index[sel]], layout[layout_index[sel]])[iu, ju]
            errors.append(cdist(n_final[sel], n_final[sel])[iu, ju] - known)
        errors_all = np.concatenate(errors)
        scale_check["distance_rms_mm"] = float(np.sqrt(np.mean(errors_all**2)))
        scale_check["distance_max_mm"] = float(np.max(np.abs(errors_all)))
    scale_check["baseline_mm"] = float(np.linalg.norm(translation))
    return RigCalibration(
        rig=rig,
        method="spheres",
        epipolar_rms_px=float(np.sqrt(np.mean(residuals**2))),
        reprojection_rms_px=reprojection,
        n_points=len(uv0),
        scale=scale_check,
        epipolar_residuals_px=residuals,
        details={
            "positions": len(observations),
            "ransac_inliers": int(inliers.sum()),
            "ransac_outliers": int((~inliers).sum()),
        },
    )
