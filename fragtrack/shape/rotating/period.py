"""The spin rate of a fragment from its silhouettes alone: the period after which they repeat.

A fragment turning with a constant angular velocity about a fixed axis shows the same
silhouette to a camera again after each full turn (the viewpoint changes only slowly along the
track). Each silhouette is brought to a common frame: centred on its own centroid and scaled
by its depth, so that it measures millimetres across the line of sight, then rasterized on a
small grid. The dissimilarity ``D(τ) = 1 − IoU`` averaged over every pair of frames ``τ``
apart, in both cameras, rises as the fragment turns away from a view and falls back at the
period ``T``; a quadratic fit around that minimum locates it to a fraction of a frame, and the
fit's covariance gives its uncertainty. The rate is ``2π · fps / T``.

It needs more than one full turn in view, and it takes a body with a two-fold symmetry about
its spin axis (which repeats after half a turn) for twice as fast. Where no clear return is
seen, there is no estimate.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from fragtrack.camera import pixels_to_normalized, rig_to_camera
from fragtrack.errors import InputError
from fragtrack.records import Camera
from fragtrack.shape.rotating.spin import spin_columns

GRID = 48
"""Raster cells across the common frame of the silhouettes."""
MIN_PAIRS = 8
"""Pairs of frames a lag needs for its dissimilarity to count."""
MIN_CONTRAST = 0.15
"""The dissimilarity must rise at least this high between the returns (else: not turning)."""
MAX_RETURN = 0.35
"""At the period, the dissimilarity must fall back below this fraction of its peak."""
FIT_HALF_WIDTH = 3
"""Lags on each side of the minimum that the quadratic is fitted to."""


@dataclass(frozen=True)
class SilhouettePeriod:
    """The spin seen in the silhouettes.

    Attributes
    ----------
    rate_rad_s, rate_sigma_rad_s : float
        ``2π · fps / T`` and its standard uncertainty.
    period_frames : float
        ``T``, in frames (sub-frame).
    contrast : float
        Peak dissimilarity between the returns (how different the views of one turn are).
    return_dissimilarity : float
        Dissimilarity at the period (0 for an exact repeat).
    """

    rate_rad_s: float
    rate_sigma_rad_s: float
    period_frames: float
    contrast: float
    return_dissimilarity: float


def _masks(
    contours: Mapping[int, np.ndarray], positions_mm: Mapping[int, np.ndarray], camera: Camera
) -> tuple[np.ndarray, np.ndarray]:
    """(F,) frames and (F, GRID²) silhouettes of one camera in the common frame."""
    frames = np.array(sorted(f for f in contours if f in positions_mm), dtype=np.int64)
    shapes = []
    for frame in frames:
        depth = float(rig_to_camera(camera, np.asarray(positions_mm[frame])[None])[0, 2])
        metric = pixels_to_normalized(camera, np.asarray(contours[frame], dtype=np.float64))
        metric *= depth
        area = 0.5 * (
            metric[:, 0] * np.roll(metric[:, 1], -1) - np.roll(metric[:, 0], -1) * metric[:, 1]
        )
        total = float(area.sum())
        if abs(total) < 1e-12:
            shapes.append(metric - metric.mean(axis=0))
            continue
        cross = metric + np.roll(metric, -1, axis=0)
        centroid = (cross * area[:, None]).sum(axis=0) / (3.0 * total)
        shapes.append(metric - centroid)
    reach = max(float(np.abs(s).max()) for s in shapes) * 1.05
    scale = (GRID - 1) / (2.0 * reach)
    masks = np.zeros((len(shapes), GRID, GRID), dtype=np.uint8)
    for index, shape in enumerate(shapes):
        cells = np.round((shape + reach) * scale * 16.0).astype(np.int32)
        cv2.fillPoly(masks[index], [cells.reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=4)
    return frames, masks.reshape(len(shapes), -1).astype(np.float64)


def _lag_sums(
    contours: Mapping[int, np.ndarray], positions_mm: Mapping[int, np.ndarray], camera: Camera
) -> tuple[np.ndarray, np.ndarray]:
    """(L,) sums of ``1 − IoU`` over the pairs of frames each lag apart, and their counts."""
    frames, masks = _masks(contours, positions_mm, camera)
    inter = masks @ masks.T
    sizes = masks.sum(axis=1)
    union = sizes[:, None] + sizes[None, :] - inter
    iou = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    lags = frames[None, :] - frames[:, None]
    upper = lags > 0
    length = int(frames[-1] - frames[0]) + 1
    sums = np.bincount(lags[upper], weights=1.0 - iou[upper], minlength=length)
    counts = np.bincount(lags[upper], minlength=length)
    return sums, counts


def _curve(sums: np.ndarray, counts: np.ndarray) -> np.ndarray:
    curve = np.full(len(sums), np.nan)
    enough = counts >= MIN_PAIRS
    curve[enough] = sums[enough] / counts[enough]
    curve[0] = 0.0
    return curve


def dissimilarity_by_lag(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    cameras: Mapping[str, Camera],
) -> dict[str, np.ndarray]:
    """Mean ``1 − IoU`` of the silhouettes of frames ``τ`` apart, per camera and together.

    Returns
    -------
    dict of str to (L,) ndarray
        Per camera id, and under ``"all"`` for the cameras together: the dissimilarity at lags
        ``0 … L−1`` frames (NaN where fewer than :data:`MIN_PAIRS` pairs of frames).
    """
    per_camera: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for camera_id, camera in cameras.items():
        contours = {
            f: views[camera_id]
            for f, views in contours_by_frame.items()
            if camera_id in views and f in positions_mm
        }
        if len(contours) >= 2:
            per_camera[camera_id] = _lag_sums(contours, positions_mm, camera)
    if not per_camera:
        return {"all": np.zeros(1)}
    length = max(len(sums) for sums, _ in per_camera.values())
    total_sums, total_counts = np.zeros(length), np.zeros(length, dtype=np.int64)
    curves = {}
    for camera_id, (sums, counts) in per_camera.items():
        total_sums[: len(sums)] += sums
        total_counts[: len(counts)] += counts
        curves[camera_id] = _curve(sums, counts)
    curves["all"] = _curve(total_sums, total_counts)
    return curves


def _first_return(dissimilarity: np.ndarray) -> tuple[float, float, float, float] | None:
    """The period (frames, sub-frame), its fit's standard error, the contrast and the
    dissimilarity at the return, of one dissimilarity curve; None without a clear return."""
    valid = np.flatnonzero(np.isfinite(dissimilarity))
    if len(valid) < 2 * FIT_HALF_WIDTH + 3:
        return None
    contrast = float(np.nanmax(dissimilarity))
    if contrast < MIN_CONTRAST:
        return None
    # the first return: after the views have turned away (half the contrast), the lags
    # until they turn away again; its minimum must come back close to an exact repeat
    risen = valid[dissimilarity[valid] >= 0.5 * contrast]
    after = valid[valid > risen[0]]
    back_in = after[dissimilarity[after] <= MAX_RETURN * contrast]
    if len(back_in) == 0:
        return None
    again = after[(after > back_in[0]) & (dissimilarity[after] >= 0.5 * contrast)]
    window = back_in[back_in < again[0]] if len(again) else back_in
    minimum = int(window[np.argmin(dissimilarity[window])])
    back = float(dissimilarity[minimum])
    if minimum + FIT_HALF_WIDTH > valid[-1]:
        return None
    lags = np.arange(minimum - FIT_HALF_WIDTH, minimum + FIT_HALF_WIDTH + 1)
    values = dissimilarity[lags]
    if not np.all(np.isfinite(values)):
        return None
    design = np.column_stack([np.ones(len(lags)), lags - minimum, (lags - minimum) ** 2])
    coefficients, *_ = np.linalg.lstsq(design, values, rcond=None)
    _, c1, c2 = coefficients
    if c2 <= 0:
        return None
    offset = -c1 / (2.0 * c2)
    if abs(offset) > 1.0:
        return None
    residual = values - design @ coefficients
    variance = float(residual @ residual) / max(len(lags) - 3, 1)
    covariance = np.linalg.inv(design.T @ design) * variance
    gradient = np.array([0.0, -1.0 / (2.0 * c2), c1 / (2.0 * c2**2)])
    offset_sigma = float(np.sqrt(gradient @ covariance @ gradient))
    return minimum + offset, offset_sigma, contrast, back


def silhouette_period(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    cameras: Mapping[str, Camera],
    fps: float,
) -> SilhouettePeriod | None:
    """The spin rate at which a fragment's silhouettes repeat, or None where they do not.

    Parameters
    ----------
    contours_by_frame : mapping of int to mapping of str to (K, 2) ndarray
        Per frame, per camera id, the silhouette's distorted contour (px).
    positions_mm : mapping of int to (3,) ndarray
        The fragment's position per frame (rig frame, mm), for the depth.
    cameras : mapping of str to Camera
    fps : float
        Frame rate.

    Returns
    -------
    SilhouettePeriod or None
        None where the silhouettes hardly change (no turn seen), or do not come back within
        the track.
    """
    if not fps > 0:
        raise InputError(f"is {fps}", field="fps", expected="a positive frame rate")
    curves = dissimilarity_by_lag(contours_by_frame, positions_mm, cameras)
    found = _first_return(curves.pop("all"))
    if found is None:
        return None
    period, sigma, contrast, back = found
    # each camera on its own: their spread is the part of the error that the fit cannot see
    # (the viewpoint drifts along the track, differently for each camera)
    alone = [one[0] for curve in curves.values() if (one := _first_return(curve)) is not None]
    if len(alone) > 1:
        sigma = float(np.sqrt(sigma**2 + np.var(alone, ddof=1) / len(alone)))
    rate = 2.0 * np.pi * fps / period
    return SilhouettePeriod(
        rate_rad_s=float(rate),
        rate_sigma_rad_s=float(rate * sigma / period),
        period_frames=float(period),
        contrast=contrast,
        return_dissimilarity=back,
    )


def period_columns(period: SilhouettePeriod) -> dict[str, float | str]:
    """The FRAGMENTS spin columns of a silhouette period (source ``"silhouettes"``; the axis
    is not known from it)."""
    return {
        **spin_columns(None),
        "spin_source": "silhouettes",
        "spin_rad_s": period.rate_rad_s,
        "spin_sigma_rad_s": period.rate_sigma_rad_s,
    }
