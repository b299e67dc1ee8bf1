"""Intrinsic calibration of one camera (Brown model) from board views, with outlier rejection.

Definitions used in the results:

- **per-view RMS** (px): ``sqrt(mean ‖r‖²)`` over the view's points, ``r`` the 2D reprojection
  residual (OpenCV's per-view error); **rms_px** is the same over all used points (OpenCV's
  calibration RMS).
- **σ0** (px): the a-posteriori standard deviation of unit weight of the adjustment,
  ``sqrt(Σ‖r‖² / (2N − u))`` with ``N`` points and ``u = n_intrinsics + 6 · n_views`` unknowns,
  i.e. per image coordinate, as photogrammetry reports it (and as OpenCV scales its covariance).
- **std**: ``σ0 · sqrt(diag((JᵀJ)⁻¹))`` of each intrinsic parameter, from OpenCV's
  ``stdDeviationsIntrinsics`` of the final adjustment.
- **object-point RMS** (mm, X/Y/Z): a second, self-calibrating adjustment in which the board
  points are unknowns too (Strobl & Hirzinger's object-releasing method, as
  ``cv2.calibrateCameraROExtended``: the first point, point ``cols − 1`` and the last point's Z
  fixed for the datum; :mod:`.object_precision` gives the same figures in a fraction of the
  time); the RMS over all points of the standard deviations it gives each coordinate — the
  paper's "RMS X, Y, Z".
- **outlier views**: one at a time, the worst view is dropped and the camera refitted while its
  per-view RMS exceeds both ``median + mad_k · 1.4826 · MAD`` and ``ratio_k × median`` of the
  current fit's per-view RMS. The MAD test alone would flag ordinary views when all views agree
  closely (small MAD); the ratio test alone ignores the spread. Views whose board was not found
  are listed as rejected with that reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from fragtrack.board import BoardSpec
from fragtrack.calibration.object_precision import object_point_std
from fragtrack.errors import CalibrationError, InputError
from fragtrack.records import Camera

PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
MIN_POINTS_PER_VIEW = 8
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


@dataclass(frozen=True, eq=False)
class IntrinsicCalibration:
    """Result of :func:`calibrate_intrinsics`.

    Attributes
    ----------
    camera : Camera
        The calibrated camera (identity pose).
    rms_px, sigma0_px : float
        Reprojection RMS and σ0 of the final adjustment (module docstring).
    std : dict of str to float
        Standard deviation of each parameter of :data:`PARAMETER_NAMES` (px, or unitless).
    per_view_rms_px : dict of str to float
        Every view whose board was found, under the final camera (rejected views included,
        their pose re-estimated by ``cv2.solvePnP``).
    used : tuple of str
        Views of the final adjustment.
    rejected : dict of str to str
        View → why it was left out.
    object_point_rms_mm : (3,) ndarray or None
        RMS of the object-point standard deviations in X, Y, Z (None when not computed, or
        when some view saw only part of the board: the object-releasing adjustment needs the
        same points in every view).
    cam_from_board : dict of str to (4, 4) ndarray
        Board pose of every used view.
    n_points : int
        Points in the final adjustment.
    k3_fixed : bool
        Whether ``k3`` was held at 0 (its std is then 0).
    """

    camera: Camera
    rms_px: float
    sigma0_px: float
    std: dict[str, float]
    per_view_rms_px: dict[str, float]
    used: tuple[str, ...]
    rejected: dict[str, str]
    object_point_rms_mm: np.ndarray | None
    cam_from_board: dict[str, np.ndarray] = field(repr=False)
    n_points: int = 0
    k3_fixed: bool = False

    def to_dict(self) -> dict[str, object]:
        """Plain mapping (JSON/YAML types) in the layout of the ``--json`` output."""
        cam = self.camera
        out: dict[str, object] = {
            "fx": cam.fx,
            "fy": cam.fy,
            "cx": cam.cx,
            "cy": cam.cy,
            "dist": [float(v) for v in cam.dist],
            "rms_px": self.rms_px,
            "sigma0_px": self.sigma0_px,
            "per_view_rms_px": dict(self.per_view_rms_px),
            "rejected": list(self.rejected),
            "rejected_why": dict(self.rejected),
            "std": dict(self.std),
            "n_points": self.n_points,
            "k3_fixed": self.k3_fixed,
        }
        if self.object_point_rms_mm is not None:
            out["object_point_rms_mm"] = dict(
                zip(("x", "y", "z"), (float(v) for v in self.object_point_rms_mm), strict=True)
            )
        return out


def _pose_matrix(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
    pose[:3, 3] = np.asarray(tvec, dtype=np.float64).ravel()
    return pose


def _view_rms(
    object_points: np.ndarray,
    image_points: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    rvec: np.ndarray,
    tvec: np.ndarray,
) -> float:
    projected, _ = cv2.projectPoints(object_points, rvec, tvec, K, dist)
    residual = projected.reshape(-1, 2) - image_points
    return float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))


def _flags(fix_k3: bool) -> int:
    return cv2.CALIB_FIX_K3 if fix_k3 else 0


def _fit(
    views: list[tuple[np.ndarray, np.ndarray]], image_size: tuple[int, int], flags: int
) -> tuple:
    obj = [o.astype(np.float32) for o, _ in views]
    img = [v.astype(np.float32).reshape(-1, 1, 2) for _, v in views]
    return cv2.calibrateCameraExtended(
        obj, img, image_size, None, None, flags=flags, criteria=_CRITERIA
    )


def calibrate_intrinsics(
    image_points: Sequence[np.ndarray | None],
    board: BoardSpec,
    image_size: tuple[int, int],
    *,
    names: Sequence[str] | None = None,
    camera_id: str = "cam0",
    pixel_size_mm: float | None = None,
    fix_k3: bool | None = None,
    k3_significance: float = 3.0,
    mad_k: float = 3.0,
    ratio_k: float = 2.0,
    min_views: int = 3,
    object_point_precision: bool = True,
) -> IntrinsicCalibration:
    """Calibrate fx, fy, cx, cy and ``(k1, k2, p1, p2, k3)`` from detected board points.

    Parameters
    ----------
    image_points : sequence of (N, 2) ndarray or None
        Detected points per view in the board's order; ``None`` where detection failed; NaN
        rows for points not seen (partial ChArUco views; at least
        :data:`MIN_POINTS_PER_VIEW` per view).
    board : BoardSpec
        The board (its :meth:`~BoardSpec.object_points` give the model).
    image_size : (int, int)
        ``(width, height)`` in pixels.
    names : sequence of str, optional
        A name per view (file names); default ``view00``, ``view01``, …
    camera_id : str
        Id of the returned camera.
    pixel_size_mm : float, optional
        Passed to the camera record.
    fix_k3 : bool or None
        True holds ``k3`` at zero, False always estimates it; None (default) estimates it and
        drops it again (refit with ``k3 = 0``) when it is not significant,
        ``|k3| < k3_significance · σ(k3)`` — for narrow-angle lenses ``k3`` is not determined
        and, left free, bends the model at the image corners where no board point reaches.
    k3_significance : float
        Significance threshold of the test above, in standard deviations.
    mad_k, ratio_k : float
        Outlier thresholds (module docstring).
    min_views : int
        Least number of usable views.
    object_point_precision : bool
        Also run the object-releasing adjustment for the object-point RMS.

    Raises
    ------
    CalibrationError
        Fewer than ``min_views`` usable views (the message names the views and why).
    """
    views_in = list(image_points)
    names = [f"view{i:02d}" for i in range(len(views_in))] if names is None else list(names)
    if len(names) != len(views_in):
        raise InputError(
            f"has {len(names)} names for {len(views_in)} views",
            field="names",
            expected="one name per view",
        )
    if len(set(names)) != len(names):
        raise InputError("holds duplicate names", field="names")
    width, height = (int(v) for v in image_size)
    if width <= 0 or height <= 0:
        raise InputError(f"is {image_size}", field="image_size", expected="(width, height) > 0")
    if min_views < 2:
        raise InputError(f"is {min_views}", field="min_views", expected="≥ 2")
    object_points = board.object_points()
    rejected: dict[str, str] = {}
    detected: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, points in zip(names, views_in, strict=True):
        if points is None:
            rejected[name] = "board not found"
            continue
        array = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(array) != board.n_points:
            rejected[name] = f"{len(array)} points instead of {board.n_points}"
            continue
        seen = np.all(np.isfinite(array), axis=1)  # NaN rows: not seen (partial ChArUco views)
        if seen.sum() < MIN_POINTS_PER_VIEW:
            rejected[name] = f"only {int(seen.sum())} points seen (need {MIN_POINTS_PER_VIEW})"
            continue
        detected[name] = (object_points[seen], array[seen])
    active = list(detected)

    def too_few() -> CalibrationError:
        why = "; ".join(f"{n}: {r}" for n, r in rejected.items()) or "no views given"
        return CalibrationError(
            f"only {len(active)} usable board views of {len(names)} (need {min_views}): {why}"
        )

    if len(active) < min_views:
        raise too_few()
    k3_free = fix_k3 is None or not fix_k3
    flags = _flags(not k3_free)
    while True:
        _, K, dist, rvecs, tvecs, std, _, _ = _fit(
            [detected[n] for n in active], (width, height), flags
        )
        errors = np.array(
            [_view_rms(*detected[n], K, dist, rvecs[i], tvecs[i]) for i, n in enumerate(active)]
        )
        median = float(np.median(errors))
        mad = 1.4826 * float(np.median(np.abs(errors - median)))
        threshold = max(median + mad_k * mad, ratio_k * median)
        worst = int(np.argmax(errors))
        if errors[worst] > threshold and len(active) > min_views:
            rejected[active[worst]] = (
                f"outlier view: reprojection RMS {errors[worst]:.3f} px > {threshold:.3f} px "
                f"(max of median {median:.3f} + {mad_k:g}·MAD and {ratio_k:g}× median)"
            )
            active.pop(worst)
            if len(active) < min_views:
                raise too_few()
            continue
        k3, k3_std = float(np.ravel(dist)[4]), float(np.ravel(std)[8])
        if fix_k3 is None and k3_free and abs(k3) < k3_significance * k3_std:
            # k3 is not significant: refit without it (it only adds noise at the corners).
            k3_free = False
            flags = _flags(True)
            continue
        break
    dist5 = np.asarray(dist, dtype=np.float64).ravel()[:5]
    camera = Camera(
        camera_id=camera_id,
        width=width,
        height=height,
        fx=K[0, 0],
        fy=K[1, 1],
        cx=K[0, 2],
        cy=K[1, 2],
        dist=dist5,
        pixel_size_mm=pixel_size_mm,
    )
    counts = np.array([len(detected[n][1]) for n in active])
    n_points = int(counts.sum())
    residual_ss = float(np.sum(errors**2 * counts))
    n_unknowns = (9 if k3_free else 8) + 6 * len(active)
    sigma0 = float(np.sqrt(residual_ss / (2 * n_points - n_unknowns)))
    std = np.asarray(std, dtype=np.float64).ravel()
    std_map = {name: float(std[i]) for i, name in enumerate(PARAMETER_NAMES)}
    per_view = {n: float(e) for n, e in zip(active, errors, strict=True)}
    for name in detected:
        if name in per_view:
            continue
        ok, rvec, tvec = cv2.solvePnP(*detected[name], K, dist)
        per_view[name] = _view_rms(*detected[name], K, dist, rvec, tvec) if ok else float("nan")
    per_view = {n: per_view[n] for n in names if n in per_view}
    poses = {n: _pose_matrix(rvecs[i], tvecs[i]) for i, n in enumerate(active)}
    complete = all(int(c) == board.n_points for c in counts)
    object_rms = None
    if object_point_precision and complete:
        std_points = object_point_std(
            object_points,
            [detected[n][1] for n in active],
            rvecs,
            tvecs,
            K,
            dist5,
            i_fixed=board.cols - 1,
            fix_k3=not k3_free,
        )
        object_rms = np.sqrt(np.mean(std_points**2, axis=0))
    return IntrinsicCalibration(
        camera=camera,
        rms_px=float(np.sqrt(residual_ss / n_points)),
        sigma0_px=sigma0,
        std=std_map,
        per_view_rms_px=per_view,
        used=tuple(active),
        rejected={n: rejected[n] for n in names if n in rejected},
        object_point_rms_mm=object_rms,
        cam_from_board=poses,
        n_points=n_points,
        k3_fixed=not k3_free,
    )
