"""A turning fragment carved with the poses of its tangency fit (:mod:`.tangency`).

Both cameras' silhouettes of ``carve_frames`` frames spread over the track are carved
(:mod:`.carving`) in the object frame of the fit: the rig's axes at the reference frame,
the origin at the centre of mass. The tangencies of a steady spin leave the centre's place
along the spin axis free (every point of the axis follows a parabola); the carved body's
centroid sets it. A tumble is then fitted from the steady fit and the carved body's inertia,
and carved in turn; it replaces the steady spin where its tangencies match better by more
than its five extra parameters explain (the Bayesian information criterion over the views),
and only where the tangencies measure its angular acceleration (:func:`tumble_measured`).
A fit is kept only if its tangencies match to the contour noise (``max_rms_px``) and the
carved body, posed in each frame, explains every carved silhouette (``min_margin``): a wrong
motion carves the body smaller than some silhouette.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import trimesh

from fragtrack.camera import rig_to_camera
from fragtrack.config import TangencyConfig
from fragtrack.errors import GeometryError
from fragtrack.records import Camera
from fragtrack.shape.rotating.carving import carve
from fragtrack.shape.rotating.reconstruct import RotatingResult, silhouette_views
from fragtrack.shape.rotating.tangency import TangencyMotion, fit_tangency_motion
from fragtrack.shape.rotating.turning import instant_frames, pose_margin


@dataclass(frozen=True, eq=False)
class _Carved:
    """A motion, the body carved with it and how well they explain the silhouettes."""

    motion: TangencyMotion
    mesh: trimesh.Trimesh
    margin: float
    rms_px: float
    silhouettes: int


def _carve(
    motion: TangencyMotion,
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    cameras: Mapping[str, Camera],
    config: TangencyConfig,
    voxels: int,
    pad_px: int,
    pixel_band_px: float,
) -> _Carved:
    """Carve with ``motion``'s poses in the frames it was fitted over, without the
    silhouettes that disagree with it; a steady spin's origin moves along its axis to the
    carved centroid."""
    first, last = int(motion.frames.min()), int(motion.frames.max())
    left_out = set(motion.excluded)
    contours_by_frame = {
        f: {cid: c for cid, c in views.items() if (f, cid) not in left_out}
        for f, views in contours_by_frame.items()
    }
    both = {
        f: views
        for f, views in contours_by_frame.items()
        if all(cid in views for cid in cameras) and f in positions_mm and first <= f <= last
    }
    if not both:
        raise GeometryError(
            f"no frame of {first}–{last} has both silhouettes and a position to carve with "
            f"({len(left_out)} silhouettes left out as disagreeing with the motion)"
        )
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
    if motion.inertia is None:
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
    return _Carved(motion, mesh, margin, motion.rms_mm / motion.pixel_mm, len(distances))


def _fault(carved: _Carved, config: TangencyConfig) -> str:
    """Why ``carved`` is rejected, or ``""``."""
    if carved.rms_px > config.max_rms_px:
        return (
            f"the tangencies miss a rigid body in free flight by {carved.rms_px:.2f} px "
            f"(> {config.max_rms_px} px)"
        )
    if carved.margin < config.min_margin:
        return (
            f"the body carved with the tangency poses leaves {-100.0 * carved.margin:.1f} % of "
            f"a silhouette unexplained (> {-100.0 * config.min_margin:.1f} %)"
        )
    return ""


def tumble_measured(motion: TangencyMotion, config: TangencyConfig) -> int:
    """How many independent combinations of a tumble's inertia parameters ``(a, q)`` its
    tangencies measure: eigenvalues of their covariance, in units of the prior's, whose
    standard uncertainty is at most ``tumble_measured_share`` (0 for a steady spin).

    Examples
    --------
    A tumble whose covariance is its prior's measures nothing:

    >>> from types import SimpleNamespace
    >>> config = TangencyConfig()
    >>> sigma = np.r_[[config.inertia_axes_sigma_rad] * 3, [config.inertia_ratio_sigma] * 2]
    >>> covariance = np.eye(14)
    >>> covariance[9:, 9:] = np.diag(sigma**2)
    >>> tumble_measured(SimpleNamespace(inertia=np.eye(3), covariance=covariance), config)
    0
    >>> covariance[9:12, 9:12] /= 100.0  # the axes measured to a tenth of the prior
    >>> tumble_measured(SimpleNamespace(inertia=np.eye(3), covariance=covariance), config)
    3
    """
    if motion.inertia is None:
        return 0
    prior = np.concatenate(
        [np.full(3, config.inertia_axes_sigma_rad), np.full(2, config.inertia_ratio_sigma)]
    )
    covariance = motion.covariance[9:14, 9:14] / np.outer(prior, prior)
    if not np.all(np.isfinite(covariance)):
        return 0
    variances = np.linalg.eigvalsh(0.5 * (covariance + covariance.T))
    return int(np.count_nonzero(variances <= config.tumble_measured_share**2))


def _tumble_fault(tumble: _Carved, config: TangencyConfig) -> str:
    """Why a tumble is not believed, or ``""``: :func:`_fault`, or fewer than three of its
    inertia combinations measured (:func:`tumble_measured`)."""
    measured = tumble_measured(tumble.motion, config)
    if measured < 3:
        return (
            f"the tangencies measure {measured} of its inertia's 5 combinations (3 needed: "
            "the track shows no angular acceleration)"
        )
    return _fault(tumble, config)


def _tumble_explains_more(steady: _Carved, tumble: _Carved) -> bool:
    """Whether the tumble's five more parameters are worth their residuals, by the Bayesian
    information criterion over the views (a contour's error enters all its pairs, so the
    views are the independent data): ``2 V ln(rms_steady / rms_tumble) > 5 ln V``."""
    views = 2 * len(tumble.motion.frames)
    gain = 2.0 * views * np.log(steady.rms_px / max(tumble.rms_px, 1e-12))
    return bool(gain > 5.0 * np.log(views))


def _tumble_start(
    steady: _Carved,
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    carving: tuple,
    config: TangencyConfig,
) -> _Carved:
    """The steady fit and carved body a tumble starts from: the whole track's where its
    residuals are within the robust loss's scale, else the fit of the longest window where
    they are (a tumble drifts from any steady spin as the window grows), carved from the
    frames of that window.

    Raises ``GeometryError`` where they are not within it even in the first window: over a
    window where the fastest rate searched turns a radian, a tumble differs little from a
    steady spin, so no tumble explains what the steady fit misses there."""
    motion = steady.motion
    if steady.rms_px <= config.huber_px:
        return steady
    holds = [
        i for i, (_, rms) in enumerate(motion.stages) if rms / motion.pixel_mm <= config.huber_px
    ]
    if not holds:
        span, rms = motion.stages[0]
        raise GeometryError(
            f"not tried: a steady spin misses by {rms / motion.pixel_mm:.2f} px already "
            f"within {span * 1e3:.1f} ms"
        )
    last = max(holds)
    theta, span = motion.stage_fits[last], motion.stages[last][0]
    within = [
        f for f in contours_by_frame if abs(f - motion.reference_frame) <= span * motion.fps + 1e-9
    ]
    window = dataclasses.replace(
        motion,
        position_mm=theta[:3].copy(),
        velocity_mm_s=theta[3:6].copy(),
        omega_rad_s=theta[6:9].copy(),
        frames=np.array(sorted(within), dtype=np.int64),
        stages=motion.stages[: last + 1],
        stage_fits=motion.stage_fits[: last + 1],
    )
    return _carve(window, *carving)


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
        The fits fail or are rejected, or carving fails.
    """
    config = config or TangencyConfig()
    args = (contours_by_frame, positions_mm, cameras, fps, gravity_mm_s2, config)
    carving = (contours_by_frame, positions_mm, cameras, config, voxels, pad_px, pixel_band_px)
    steady = _carve(fit_tangency_motion(*args), *carving)
    chosen = steady
    tumble_fault = ""
    if config.tumble:
        try:
            start = _tumble_start(steady, contours_by_frame, carving, config)
            inertia = np.asarray(start.mesh.moment_inertia, dtype=np.float64)
            tumble = _carve(
                fit_tangency_motion(*args, start=start.motion, inertia=inertia), *carving
            )
        except GeometryError as error:
            tumble_fault = str(error)
        else:
            tumble_fault = _tumble_fault(tumble, config)
            if tumble_fault == "" and (
                _fault(steady, config) != "" or _tumble_explains_more(steady, tumble)
            ):
                chosen = tumble
    fault = _fault(chosen, config)
    if fault:
        tried = f"; as a tumble: {tumble_fault}" if tumble_fault else ""
        raise GeometryError(f"as a steady spin: {fault}{tried}")
    motion, mesh = chosen.motion, chosen.mesh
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
        silhouettes=chosen.silhouettes,
        silhouettes_dropped=len(motion.excluded),
        reprojection_error_px=chosen.rms_px,
        attempted=2 * len(motion.frames),
        method="tangency",
        motion=motion,
    )
