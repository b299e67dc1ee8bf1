"""Free flight seen by one calibrated camera: depth and scale from gravity.

A fragment in free flight follows ``p(τ) = p0 + v0 τ + ½ g τ²`` in the camera frame
(``τ = t − t0``, ``t0`` the first fitted frame, ``g`` the rig's gravity rotated into the
camera). The camera sees only its direction, ``(X/Z, Y/Z)``. Without gravity the image track
is the same for ``(s p0, s v0)`` at any scale ``s``; the known acceleration breaks that: the
track's curvature is gravity's component across the line of sight divided by the depth, so
the whole track fixes ``p0`` and ``v0`` in millimetres.

The six unknowns are fitted to the silhouette centroids in undistorted normalized
coordinates (residuals scaled by the focal lengths, so in pixels): first linearly
(``x Z − X = 0``, ``y Z − Y = 0`` is linear in ``p0, v0`` once ``g`` is known), then by
nonlinear least squares with a robust loss; frames beyond four robust sigmas are left out
and the fit is repeated without the robust loss. The standard uncertainties are the
Gauss–Newton covariance ``s² (JᵀJ)⁻¹`` scaled by the residual variance ``s²`` and widened by
the residuals' lag-one autocorrelation (a slowly drifting centroid bias is not white noise).

The depth is **unobservable** when the track is too short, or gravity too nearly along the
line of sight, for its curvature to stand out of the centroid noise: then the relative
standard uncertainty of the depth exceeds ``max_relative_depth_sigma`` and the fit reports
status ``depth_unobservable`` with no 3D values at all (never a made-up scale).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import least_squares

from fragtrack.camera import pixels_to_normalized
from fragtrack.errors import InputError
from fragtrack.records import Camera
from fragtrack.tracking.free_flight import FreeFlight

MonocularStatus = Literal["ok", "depth_unobservable", "too_few_frames"]
_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class MonocularConfig:
    """Settings of the one-camera free-flight fit."""

    max_relative_depth_sigma: float = 0.2
    """Largest relative standard uncertainty of the depth at which the scale is reported."""
    min_frames: int = 12
    """Fewest fitted frames (6 unknowns, 2 numbers a frame)."""
    outlier_sigmas: float = 4.0
    """Frames farther than this many robust sigmas from the robust fit are left out."""
    noise_floor_px: float = 0.005
    """Lower bound of the robust residual scale (pixels)."""
    offset_fraction: float = 0.05
    """Allowance for the constant offset of a silhouette centroid from the projected centre
    of mass, as a fraction of the silhouette's size."""
    drift_fraction: float = 0.004
    """Allowance for the offset's linear and quadratic drift over the track (the view of
    the fragment changes as it moves), as a fraction of the silhouette's size."""


@dataclass(frozen=True, eq=False)
class MonocularFit:
    """The one-camera fit of one track.

    Attributes
    ----------
    status : str
        ``ok``, ``depth_unobservable`` (see the module docstring) or ``too_few_frames``.
    flight : FreeFlight or None
        The free flight in the rig frame (position, velocity at ``t0_s``, gravity and the
        (6, 6) covariance of position and velocity); None unless ``ok``.
    depth_mm, depth_sigma_mm : float
        Depth ``Z`` at ``t0_s`` in the camera frame and its standard uncertainty (NaN when
        no finite fit was found; reported even when unobservable, to say how far off it is).
    residual_px : float
        RMS of the fitted frames' residuals.
    inliers : (N,) bool ndarray
        The frames fitted (outliers left out).
    """

    status: MonocularStatus
    flight: FreeFlight | None
    depth_mm: float
    depth_sigma_mm: float
    residual_px: float
    inliers: np.ndarray

    @property
    def relative_depth_sigma(self) -> float:
        """``depth_sigma_mm / depth_mm`` (NaN without a fit)."""
        return self.depth_sigma_mm / self.depth_mm if self.depth_mm > 0 else float("nan")


def _scaled_model(q: np.ndarray, tau: np.ndarray, g: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame positions times the inverse depth ``w``, of the parameters
    ``q = (x0, y0, w, a, b, c)``: ``w p(τ) = (x0, y0, 1) + (a, b, c) τ + ½ w g τ²`` with
    ``τ`` in units of the track's duration. The projection does not change with the factor
    ``w``, and the straight line ``w = 0`` (infinite depth) is a regular point."""
    start = np.array([q[0], q[1], 1.0])
    return start[None, :] + q[None, 3:] * tau[:, None] + 0.5 * q[2] * g[None, :] * tau[:, None] ** 2


def _from_scaled(q: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(p0, v0)`` in mm and mm/s, and the (6, 6) Jacobian of ``(p0, v0)`` by ``q``."""
    w = q[2]
    start = np.array([q[0], q[1], 1.0])
    p0, v0 = start / w, q[3:] / (w * duration_s)
    jacobian = np.zeros((6, 6))
    jacobian[0, 0] = jacobian[1, 1] = 1.0 / w
    jacobian[:3, 2] = -p0 / w
    jacobian[3:, 2] = -v0 / w
    jacobian[3:, 3:] = np.eye(3) / (w * duration_s)
    return np.concatenate([p0, v0]), jacobian


def _start(xy: np.ndarray, tau: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Starting parameters of :func:`_scaled_model` from the algebraic equations
    ``x Z − X = 0``, ``y Z − Y = 0`` (linear in ``p0, v0`` once ``g`` is known); where they
    put the fragment behind the camera, the straight line through the track (``w = 0``)."""
    n = len(tau)
    rows = np.zeros((2 * n, 6))
    rhs = np.zeros(2 * n)
    for axis in range(2):
        block = slice(axis * n, (axis + 1) * n)
        rows[block, axis] = -1.0
        rows[block, 3 + axis] = -tau
        rows[block, 2] = xy[:, axis]
        rows[block, 5] = xy[:, axis] * tau
        rhs[block] = 0.5 * tau**2 * (g[axis] - xy[:, axis] * g[2])
    p0v0, *_ = np.linalg.lstsq(rows, rhs, rcond=None)
    if p0v0[2] > 0:
        return np.concatenate([p0v0[:2] / p0v0[2], [1.0 / p0v0[2]], p0v0[3:] / p0v0[2]])
    slope = xy[-1] - xy[0]
    return np.array([xy[0, 0], xy[0, 1], 0.0, slope[0], slope[1], 0.0])


def _systematic(
    sensitivity: np.ndarray, tau: np.ndarray, size_px: float, config: MonocularConfig
) -> np.ndarray:
    """(6, 6) covariance of the parameters from a centroid offset ``c + d1 τ + d2 τ²`` per
    image axis (pixels), given the fit's sensitivity ``(JᵀJ)⁻¹ Jᵀ`` (6, 2N) to its data."""
    n = len(tau)
    design = np.zeros((2 * n, 6))
    for axis in range(2):
        design[axis::2, axis] = 1.0
        design[axis::2, 2 + axis] = tau
        design[axis::2, 4 + axis] = tau**2
    sigma = size_px * np.array([config.offset_fraction] * 2 + [config.drift_fraction] * 4)
    effect = sensitivity @ design * sigma[None, :]
    return effect @ effect.T


def _inflation(residual: np.ndarray) -> float:
    """Variance factor ``(1 + ρ) / (1 − ρ)`` of the residuals' lag-one autocorrelation ``ρ``
    (per image axis, averaged; at least 1)."""
    if len(residual) < 4:
        return 1.0
    centred = residual - residual.mean(axis=0)
    denominator = float(np.sum(centred**2))
    if denominator <= 0.0:
        return 1.0
    rho = float(np.sum(centred[1:] * centred[:-1]) / denominator)
    rho = min(max(rho, 0.0), 0.95)
    return (1.0 + rho) / (1.0 - rho)


def fit_monocular(
    t_s: np.ndarray,
    uv_px: np.ndarray,
    camera: Camera,
    gravity_rig_mm_s2: np.ndarray,
    config: MonocularConfig = MonocularConfig(),
    *,
    size_px: float | None = None,
) -> MonocularFit:
    """Fit the free flight of one track seen by one camera (see the module docstring).

    With the silhouette's size, the uncertainties also carry the systematic part: a
    centroid offset from the centre of mass that is constant, or drifts linearly or
    quadratically over the track (std ``config.offset_fraction`` and
    ``config.drift_fraction`` times ``size_px`` per image axis), propagated through the fit.
    A drift that bends the image track like gravity does is what limits the depth.

    Parameters
    ----------
    t_s : (N,) ndarray
        Times of the observations, increasing.
    uv_px : (N, 2) ndarray
        Silhouette centroids, distorted pixels of ``camera``.
    camera : Camera
        Calibrated camera (intrinsics, distortion and its pose in the rig frame).
    gravity_rig_mm_s2 : (3,) ndarray
        Known gravity in the rig frame.
    config : MonocularConfig
    size_px : float, optional
        The silhouette's size (equivalent diameter, pixels); without it the uncertainties
        carry the residuals' noise only.

    Returns
    -------
    MonocularFit
    """
    t = np.asarray(t_s, dtype=np.float64)
    uv = np.asarray(uv_px, dtype=np.float64)
    gravity = np.asarray(gravity_rig_mm_s2, dtype=np.float64)
    if t.ndim != 1 or uv.shape != (len(t), 2):
        raise InputError(
            f"shapes {t.shape} and {uv.shape}", field="t_s, uv_px", expected="(N,), (N, 2)"
        )
    if gravity.shape != (3,) or not np.linalg.norm(gravity) > 0:
        raise InputError(
            f"is {gravity_rig_mm_s2!r}", field="gravity_rig_mm_s2", expected="3 numbers, not 0"
        )
    keep = np.all(np.isfinite(uv), axis=1) & np.isfinite(t)
    if int(keep.sum()) < config.min_frames:
        return _unfitted("too_few_frames", keep & False)
    xy = pixels_to_normalized(camera, uv[keep])
    duration = max(float(t[keep][-1] - t[keep][0]), 1e-12)
    tau = (t[keep] - t[keep][0]) / duration
    g = camera.rotation_cam_from_rig @ gravity * duration**2
    focal = np.array([camera.fx, camera.fy])

    def residual(q: np.ndarray, mask: np.ndarray) -> np.ndarray:
        p = _scaled_model(q, tau[mask], g)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = (p[:, :2] / p[:, 2:3] - xy[mask]) * focal
        return np.where(np.isfinite(r), r, 1e6).ravel()

    q0 = _start(xy, tau, g)
    every = np.ones(len(tau), dtype=bool)
    scale = _MAD_TO_SIGMA * float(np.median(np.abs(residual(q0, every))))
    robust = least_squares(
        residual,
        q0,
        args=(every,),
        loss="soft_l1",
        f_scale=max(scale, config.noise_floor_px),
        x_scale="jac",
    )
    per_frame = np.abs(robust.fun.reshape(-1, 2))
    sigma = max(_MAD_TO_SIGMA * float(np.median(per_frame)), config.noise_floor_px)
    inliers = np.all(per_frame <= config.outlier_sigmas * sigma, axis=1)
    if int(inliers.sum()) < config.min_frames:
        inliers = every
    final = least_squares(residual, robust.x, args=(inliers,), x_scale="jac")
    r = final.fun.reshape(-1, 2)
    variance = float(np.sum(r**2)) / max(r.size - 6, 1) * _inflation(r)
    mask = np.zeros(len(t), dtype=bool)
    mask[np.flatnonzero(keep)[inliers]] = True
    rms = float(np.sqrt(np.mean(r**2)))
    try:
        inverse = np.linalg.inv(final.jac.T @ final.jac)
    except np.linalg.LinAlgError:
        return MonocularFit("depth_unobservable", None, float("nan"), float("nan"), rms, mask)
    covariance_q = variance * inverse
    if size_px is not None and size_px > 0:
        covariance_q += _systematic(inverse @ final.jac.T, tau[inliers], size_px, config)
    w, w_sigma = float(final.x[2]), float(np.sqrt(max(covariance_q[2, 2], 0.0)))
    depth = 1.0 / w if w > 0 else float("nan")
    depth_sigma = w_sigma / w**2 if w > 0 else float("nan")
    in_front = bool(np.all(_scaled_model(final.x, tau[inliers], g)[:, 2] > 0))
    if not (w > 0 and in_front and w_sigma / w <= config.max_relative_depth_sigma):
        return MonocularFit("depth_unobservable", None, depth, depth_sigma, rms, mask)
    state, jacobian = _from_scaled(final.x, duration)
    position, velocity, covariance_rig = _to_rig(
        camera, state[:3], state[3:], jacobian @ covariance_q @ jacobian.T
    )
    flight = FreeFlight(
        t0_s=float(t[keep][0]),
        position_mm=position,
        velocity_mm_s=velocity,
        acceleration_mm_s2=gravity,
        covariance=covariance_rig,
        wobble_rad_s=float("nan"),
        wobble_mm=0.0,
        residual_mm=rms * depth / float(np.mean(focal)),
        frames=int(inliers.sum()),
    )
    return MonocularFit("ok", flight, depth, depth_sigma, rms, mask)


def _to_rig(
    camera: Camera, position_cam: np.ndarray, velocity_cam: np.ndarray, covariance_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and their (6, 6) covariance from the camera into the rig frame."""
    rotation = camera.rotation_cam_from_rig
    rig_from_cam = np.zeros((6, 6))
    rig_from_cam[:3, :3] = rotation.T
    rig_from_cam[3:, 3:] = rotation.T
    return (
        rotation.T @ (position_cam - camera.translation_cam_from_rig_mm),
        rotation.T @ velocity_cam,
        rig_from_cam @ covariance_cam @ rig_from_cam.T,
    )


def _unfitted(status: MonocularStatus, mask: np.ndarray) -> MonocularFit:
    nan = float("nan")
    return MonocularFit(status, None, nan, nan, nan, mask)
