"""A turning fragment carved with the poses of its tangency fit (:mod:`.tangency`).

Both cameras' silhouettes of ``carve_frames`` frames spread over the track are carved
(:mod:`.carving`) in the object frame of the fit: the rig's axes at the reference frame,
the origin at the centre of mass. The tangencies leave the centre's place along the spin axis
free (every point of the axis follows a parabola); the carved body's centroid sets it. The fit
is kept only if its tangencies match to the contour noise (``max_rms_px``) and the carved body,
posed in each frame, explains every carved silhouette (``min_margin``): a wrong motion carves
the body smaller than some silhouette.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from fragtrack.camera import rig_to_camera
from fragtrack.config import TangencyConfig
from fragtrack.errors import GeometryError
from fragtrack.records import Camera
from fragtrack.shape.rotating.carving import carve
from fragtrack.shape.rotating.reconstruct import RotatingResult, silhouette_views
from fragtrack.shape.rotating.tangency import fit_tangency_motion
from fragtrack.shape.rotating.turning import instant_frames, pose_margin


def reconstruct_by_tangency(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    cameras: Mapping[str, Camera],
    fps: float,
    gravity_mm_s2: np.ndarray,
    config: TangencyConfig | None = None,
    *,
    voxels: int = 96,
    pad_px: int = 8,
    pixel_band_px: float = 0.5,
) -> RotatingResult:
    """Fit the motion, carve, check (module docstring).

    Parameters
    ----------
    contours_by_frame, positions_mm, cameras, fps, gravity_mm_s2, config
        As for :func:`fragtrack.shape.rotating.tangency.fit_tangency_motion`.
    voxels : int
        Carving grid cells along the longest side of the body's box.
    pad_px : int
        Backdrop kept around each silhouette's distance image.
    pixel_band_px : float
        Outline uncertainty, for the volume band and the explained-silhouette check.

    Returns
    -------
    RotatingResult
        ``method`` ``tangency``, a pose in every frame of ``positions_mm``.

    Raises
    ------
    GeometryError
        The fit fails or is rejected, or carving fails.
    """
    config = config or TangencyConfig()
    motion = fit_tangency_motion(
        contours_by_frame, positions_mm, cameras, fps, gravity_mm_s2, config
    )
    rms_px = motion.rms_mm / motion.pixel_mm
    if rms_px > config.max_rms_px:
        raise GeometryError(
            f"the tangencies miss a rigid body in free flight by {rms_px:.2f} px "
            f"(> {config.max_rms_px} px)"
        )
    both = {
        f: views
        for f, views in contours_by_frame.items()
        if all(cid in views for cid in cameras) and f in positions_mm
    }
    carved = np.asarray(instant_frames(both, config.carve_frames), dtype=np.int64)
    distances, intrinsics, rotations, translations = silhouette_views(
        carved,
        motion.rotations(carved),
        motion.centres_mm(carved),
        contours_by_frame,
        cameras,
        pad_px,
    )
    extent_px = max(
        float(np.ptp(np.asarray(both[int(f)][cid]), axis=0).max())
        for f in carved
        for cid in cameras
    )
    half = extent_px * motion.pixel_mm + 1.0
    mesh = carve(
        distances, intrinsics, rotations, translations, np.full(3, -half), np.full(3, half), voxels
    )
    rate = float(np.linalg.norm(motion.omega_rad_s))
    axis = motion.omega_rad_s / rate if rate > 0 else np.zeros(3)
    shift = float(np.asarray(mesh.center_mass) @ axis) * axis
    mesh = mesh.copy()
    mesh.apply_translation(-shift)
    motion = dataclasses.replace(motion, position_mm=motion.position_mm + shift)
    margin = pose_margin(
        mesh,
        carved.tolist(),
        motion.rotations(carved),
        motion.centres_mm(carved),
        contours_by_frame,
        cameras,
        pixel_band_px,
    )
    if margin < config.min_margin:
        raise GeometryError(
            f"the body carved with the tangency poses leaves {-100.0 * margin:.1f} % of a "
            f"silhouette unexplained (> {-100.0 * config.min_margin:.1f} %)"
        )
    frames = np.array(
        sorted(int(f) for f, p in positions_mm.items() if np.all(np.isfinite(p))), np.int64
    )
    camera = next(iter(cameras.values()))
    depth = float(rig_to_camera(camera, motion.position_mm[None])[0, 2])
    spin = motion.spin()
    return RotatingResult(
        mesh=mesh,
        camera_id=camera.camera_id,
        reference_frame=motion.reference_frame,
        frames=frames,
        centres_rig_mm=motion.centres_mm(frames),
        rig_from_object=motion.rotations(frames),
        spin=spin,
        spin_rad_s=spin.rate_rad_s,
        scale_mm=1.0,
        scale_residual_mm=motion.rms_mm,
        band_mm3=float(mesh.area) * pixel_band_px * depth / camera.fx,
        silhouettes=len(distances),
        silhouettes_dropped=0,
        reprojection_error_px=rms_px,
        attempted=2 * len(motion.frames),
        method="tangency",
        motion=motion,
    )
