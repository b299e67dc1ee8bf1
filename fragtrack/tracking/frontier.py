"""Drift-free positions of a translating fragment from its epipolar tangencies (frontier points).

A fragment that does not rotate only translates: in its own frame the rig's cameras translate
by ``−X`` (``X`` its position in frame ``i``). Take two views, camera ``k`` in frame ``i`` and
camera ``l`` in frame ``j`` (the same camera in two frames, or the two cameras in two frames);
their centres in the object frame are ``c1 = C_k − X_i`` and ``c2 = C_l − X_j``, and the line
through them, the baseline, has the direction of ``b = (C_l − C_k) − (X_j − X_i)``. Of the
planes through the baseline, the two outermost that touch the object (at its frontier points)
are seen in both views as the outer epipolar tangents of the silhouettes. With the planes
through the baseline parametrised by their angle ``θ`` about it, ``θ`` of every contour ray of a
view lies in ``[θmin, θmax]``, and both views must give the same two limits. The residuals
``(θmin1 − θmin2, θmax1 − θmax2) · D`` (``D`` the distance from the baseline to the object:
millimetres at the object, so every pair has the same noise, the contour's noise in mm) depend
on ``b``'s direction alone. They need no shape, ignore concavities (only the convex hull of each
contour's rays matters) and fix displacements ``X_j − X_i``; the two cameras' known baseline
sets the scale. The two cameras in one frame (``i = j``) give nothing: ``b`` is then fixed.

Estimation (:func:`register_frontier`): ``references`` frames spread over the track are placed
jointly from all their usable pairs (robust Gauss–Newton, the mean position held at the
starting one's); then every other frame from its pairs with the references, 3 unknowns each,
all frames at once. Derivatives are taken with respect to ``b`` by finite differences (4
evaluations of every pair per iteration). A pair is used when the object is well off the
baseline: every ray within ``max_half_angle`` of the plane through the baseline and the object,
and both silhouettes narrower than ``max_span`` about it; same-camera pairs also need a baseline
of ``min_baseline_mm``. Each contour is first smoothed along itself (``smoothing``): a limit is
an extreme over noisy points, which the noise pushes outwards.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd

from fragtrack.camera import pixels_to_normalized
from fragtrack.errors import InputError
from fragtrack.records import Camera
from fragtrack.schema import TRACKS, conform
from fragtrack.tracking.motion import CENTRE, SOURCE_FRONTIER, SOURCE_SILHOUETTE

_RAW = ["x_raw_mm", "y_raw_mm", "z_raw_mm"]
DEFAULT_REFERENCES = 20
DEFAULT_SMOOTHING = 2
_STEP_MM = 1e-3
_HUBER = 2.5


@dataclass(frozen=True, eq=False)
class FrontierResult:
    """Positions of the whole frames of one track, registered by their epipolar tangencies.

    Attributes
    ----------
    frames : (N,) ndarray of int
        The frames registered (both silhouettes given), ascending.
    positions_mm : (N, 3) ndarray
        Their positions (rig frame, mm); the mean over the references is the starting one's.
    std_mm : (N, 3) ndarray
        Standard deviation of each coordinate from the fit (NaN where the fit is singular).
    rms_mm : (N,) ndarray
        RMS of the frame's tangency residuals (mm at the object).
    pairs : (N,) ndarray of int
        Pairs of views used for the frame.
    reference : (N,) ndarray of bool
        Whether the frame was one of the jointly placed references.
    """

    frames: np.ndarray
    positions_mm: np.ndarray
    std_mm: np.ndarray
    rms_mm: np.ndarray
    pairs: np.ndarray
    reference: np.ndarray


@dataclass(frozen=True, eq=False)
class _Views:
    """Convex-hull ray directions of every view, padded to one length."""

    frame_slot: np.ndarray  # (V,) index into the frames
    camera: np.ndarray  # (V,) index into the camera centres
    directions: np.ndarray  # (V, M, 3) unit rays (rig frame)


def hull_rays(camera: Camera, contours: list[np.ndarray], passes: int) -> list[np.ndarray]:
    """Per contour, the (H, 3) unit rig-frame rays through the convex hull of its undistorted
    points (undistorted all at once: the iteration is per point), after ``passes`` of a
    (1, 2, 1) / 4 filter along the closed contour."""
    if not contours:
        return []
    smoothed = []
    for c in contours:
        for _ in range(passes):
            c = (np.roll(c, 1, axis=0) + 2 * c + np.roll(c, -1, axis=0)) / 4
        smoothed.append(c)
    contours = smoothed
    xy_all = pixels_to_normalized(camera, np.concatenate(contours))
    bounds = np.cumsum([0] + [len(c) for c in contours])
    out = []
    for lo, hi in itertools.pairwise(bounds):
        xy = xy_all[lo:hi]
        index = cv2.convexHull(xy.astype(np.float32), returnPoints=False).ravel()
        rays = np.column_stack([xy[index], np.ones(len(index))])
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        out.append(rays @ camera.rotation_cam_from_rig)
    return out


def _prepare(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    cameras: Mapping[str, Camera],
    passes: int = 0,
) -> tuple[np.ndarray, _Views]:
    ids = list(cameras)
    frames = sorted(
        int(f)
        for f, views in contours_by_frame.items()
        if all(cid in views and len(views[cid]) >= 3 for cid in ids)
    )
    per_camera = [
        hull_rays(
            cameras[cid],
            [np.asarray(contours_by_frame[f][cid], np.float64) for f in frames],
            passes,
        )
        for cid in ids
    ]
    # view 2s + k: frame slot s, camera k
    rays = [per_camera[k][s] for s in range(len(frames)) for k in range(len(ids))]
    slots = np.repeat(np.arange(len(frames)), len(ids))
    cams = np.tile(np.arange(len(ids)), len(frames))
    width = max((len(r) for r in rays), default=1)
    padded = np.empty((len(rays), width, 3))
    for v, r in enumerate(rays):
        padded[v, : len(r)] = r
        padded[v, len(r) :] = r[0]  # a repeated ray changes neither limit
    return np.asarray(frames, dtype=np.int64), _Views(
        slots.astype(np.int64), cams.astype(np.int64), padded
    )


def tangent_limits(
    directions: np.ndarray, e1: np.ndarray, e2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(P, 2) smallest and largest ``θ`` of each pair's rays about the baseline, and the
    (P, 2) indices of the rays that reach them."""
    projected = np.matmul(directions, np.stack([e1, e2], axis=2))  # (P, M, 2)
    slope = projected[:, :, 1] / projected[:, :, 0]
    index = np.column_stack([slope.argmin(axis=1), slope.argmax(axis=1)])
    return np.arctan(np.take_along_axis(slope, index, axis=1)), index


def baseline_basis(b: np.ndarray, towards: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit ``e1`` ⟂ ``b`` towards the object, ``e2 = b̂ × e1``, and the distance ``D``."""
    bn = b / np.linalg.norm(b, axis=1, keepdims=True)
    perp = towards - np.einsum("pk,pk->p", towards, bn)[:, None] * bn
    distance = np.linalg.norm(perp, axis=1)
    e1 = perp / distance[:, None]
    return e1, np.cross(bn, e1), distance


def _with_derivatives(
    d1: np.ndarray, d2: np.ndarray, b: np.ndarray, towards: np.ndarray, distance: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Residuals (P, 2) of pairs with baselines ``b`` and their derivatives (P, 2, 3) with
    respect to ``b``, the residuals in mm at the object.

    The derivatives follow the rays that reach the limits (a step of 1 µm does not move the
    tangency to another hull vertex), so only those 4 rays per pair are evaluated again.
    """
    e1, e2, _ = baseline_basis(b, towards)
    limits1, index1 = tangent_limits(d1, e1, e2)
    limits2, index2 = tangent_limits(d2, e1, e2)
    r = (limits1 - limits2) * distance[:, None]
    active1 = np.take_along_axis(d1, index1[:, :, None], axis=1)  # (P, 2, 3)
    active2 = np.take_along_axis(d2, index2[:, :, None], axis=1)
    jac = np.empty((len(b), 2, 3))
    for axis in range(3):
        step = b.copy()
        step[:, axis] += _STEP_MM
        f1, f2, _ = baseline_basis(step, towards)
        theta1 = np.arctan(
            np.einsum("pqk,pk->pq", active1, f2) / np.einsum("pqk,pk->pq", active1, f1)
        )
        theta2 = np.arctan(
            np.einsum("pqk,pk->pq", active2, f2) / np.einsum("pqk,pk->pq", active2, f1)
        )
        jac[:, :, axis] = ((theta1 - theta2) * distance[:, None] - r) / _STEP_MM
    return r, jac


def pair_conditioning(
    d1: np.ndarray,
    d2: np.ndarray,
    b: np.ndarray,
    towards: np.ndarray,
    same_camera: np.ndarray,
    *,
    max_half_angle: float,
    max_span: float,
    min_baseline_mm: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Which pairs of views are well conditioned, and their distances ``D``.

    Parameters
    ----------
    d1, d2 : (P, M, 3) ndarray
        The two views' rays (one frame for all: the rig's, or the object's).
    b, towards : (P, 3) ndarray
        Baselines (view 1's centre to view 2's) and view 1's centre to the object.
    same_camera : (P,) ndarray of bool
        Pairs of one camera in two frames, which also need ``min_baseline_mm``.
    """
    length = np.linalg.norm(b, axis=1)
    ok = length > 1e-9
    ok &= ~same_camera | (length >= min_baseline_mm)
    b = np.where(ok[:, None], b, 1.0)
    e1, e2, distance = baseline_basis(b, towards)
    ok &= distance > 0
    for d in (d1, d2):
        a = np.einsum("pmk,pk->pm", d, e1)
        s = np.einsum("pmk,pk->pm", d, e2)
        n = np.sqrt(a * a + s * s)
        # rays close to the plane through the baseline and the object, and a narrow fan
        ok &= np.all(a > np.cos(max_half_angle) * n, axis=1)
        theta = np.arctan2(s, a)
        ok &= theta.max(axis=1) - theta.min(axis=1) < max_span
    return ok, distance


def _usable(
    views: _Views,
    v1: np.ndarray,
    v2: np.ndarray,
    positions: np.ndarray,
    centres: np.ndarray,
    *,
    max_half_angle: float,
    max_span: float,
    min_baseline_mm: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which pairs are well conditioned; their ``towards`` vectors and distances."""
    c1 = centres[views.camera[v1]] - positions[views.frame_slot[v1]]
    c2 = centres[views.camera[v2]] - positions[views.frame_slot[v2]]
    towards = -c1  # from view 1's centre to the object (its origin)
    ok, distance = pair_conditioning(
        views.directions[v1],
        views.directions[v2],
        c2 - c1,
        towards,
        views.camera[v1] == views.camera[v2],
        max_half_angle=max_half_angle,
        max_span=max_span,
        min_baseline_mm=min_baseline_mm,
    )
    return ok, towards, distance


def _huber_weights(r: np.ndarray) -> tuple[np.ndarray, float]:
    """IRLS weights of residuals (any shape) and the robust scale (MAD)."""
    scale = 1.4826 * float(np.median(np.abs(r))) if r.size else 0.0
    scale = max(scale, 1e-6)
    a = np.abs(r) / (_HUBER * scale)
    return np.where(a <= 1.0, 1.0, 1.0 / np.maximum(a, 1e-12)), scale


def register_frontier(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    cameras: Mapping[str, Camera],
    positions_mm: Mapping[int, np.ndarray],
    *,
    references: int = DEFAULT_REFERENCES,
    iterations: int = 8,
    max_half_angle_deg: float = 60.0,
    max_span_deg: float = 30.0,
    min_baseline_mm: float = 2.0,
    smoothing: int = DEFAULT_SMOOTHING,
) -> FrontierResult:
    """Register the whole frames of one track by their epipolar tangencies (module docstring).

    Parameters
    ----------
    contours_by_frame : mapping of int to mapping of str to (N, 2) ndarray
        Per frame, per camera id, the distorted sub-pixel contour (px) of a whole silhouette
        (:func:`fragtrack.shape.reconstruct.fragment_inputs`); frames lacking a camera are
        left out.
    cameras : mapping of str to Camera
        The two cameras.
    positions_mm : mapping of int to (3,) ndarray
        Starting positions (rig frame, mm) of at least the frames with contours, e.g. the
        smoothed silhouette-centroid track; they set the mean (the gauge).
    references : int
        Frames placed jointly (evenly spaced over the whole frames, the first and last
        included; at least 3).
    iterations : int
        Gauss–Newton rounds of each stage.
    max_half_angle_deg, max_span_deg, min_baseline_mm : float
        Conditioning of a pair (module docstring).
    smoothing : int
        Passes of a (1, 2, 1) / 4 filter along each contour before its convex hull. The limits
        are extremes over the contour's points, so vertex noise pushes them outwards, more
        where the outline is flat; 2 passes (σ ≈ 1 vertex ≈ 1 px) cut that noise ~2× and
        shrink an outline of curvature radius R px by ~1 / (2R) px (g medians on `clean`
        seeds 0–2: 0.83 / 0.92 / 0.37 % without, 0.52 / 0.39 / 0.37 % with; RESULTS.md).

    Returns
    -------
    FrontierResult
        Empty (no frames) when fewer than 3 frames have both silhouettes.
    """
    if len(cameras) != 2:
        raise InputError(f"has {len(cameras)} cameras", field="cameras", expected="two")
    if int(references) != references or references < 3:
        raise InputError(f"is {references}", field="references", expected="an integer ≥ 3")
    if int(iterations) != iterations or iterations < 1:
        raise InputError(f"is {iterations}", field="iterations", expected="an integer ≥ 1")
    for name, value in (("max_half_angle_deg", max_half_angle_deg), ("max_span_deg", max_span_deg)):
        if not 0 < value < 90:
            raise InputError(f"is {value}", field=name, expected="in (0, 90) degrees")
    if int(smoothing) != smoothing or smoothing < 0:
        raise InputError(f"is {smoothing}", field="smoothing", expected="an integer ≥ 0")
    if not min_baseline_mm >= 0:
        raise InputError(f"is {min_baseline_mm}", field="min_baseline_mm", expected="≥ 0 mm")
    frames, views = _prepare(contours_by_frame, cameras, int(smoothing))
    empty = FrontierResult(
        np.zeros(0, np.int64),
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        np.zeros(0),
        np.zeros(0, np.int64),
        np.zeros(0, bool),
    )
    if len(frames) < 3:
        return empty
    missing = [int(f) for f in frames if int(f) not in positions_mm]
    if missing:
        raise InputError(f"lacks frames {missing[:5]}", field="positions_mm")
    start = np.array([np.asarray(positions_mm[int(f)], dtype=np.float64) for f in frames])
    if start.shape != (len(frames), 3) or not np.all(np.isfinite(start)):
        raise InputError("has non-finite or non-3D positions", field="positions_mm")
    centres = np.array([camera.center_rig_mm for camera in cameras.values()])
    conditions = {
        "max_half_angle": np.radians(max_half_angle_deg),
        "max_span": np.radians(max_span_deg),
        "min_baseline_mm": float(min_baseline_mm),
    }
    n = len(frames)
    chosen = np.unique(np.round(np.linspace(0, n - 1, min(int(references), n))).astype(int))
    is_reference = np.zeros(n, dtype=bool)
    is_reference[chosen] = True
    # views of each frame slot: slot s has views 2s (camera 0) and 2s + 1 (camera 1)
    positions = start.copy()

    # (1) the references jointly: every pair of views of two different references
    ref_views = np.concatenate([2 * chosen, 2 * chosen + 1])
    a_idx, b_idx = np.triu_indices(len(ref_views), 1)
    v1, v2 = ref_views[a_idx], ref_views[b_idx]
    keep = views.frame_slot[v1] != views.frame_slot[v2]
    v1, v2 = v1[keep], v2[keep]
    ok, towards, distance = _usable(views, v1, v2, positions, centres, **conditions)
    v1, v2, towards, distance = v1[ok], v2[ok], towards[ok], distance[ok]
    column = {int(s): i for i, s in enumerate(chosen)}
    c1_col = np.array([column[int(s)] for s in views.frame_slot[v1]], dtype=np.int64)
    c2_col = np.array([column[int(s)] for s in views.frame_slot[v2]], dtype=np.int64)
    m = len(chosen)
    d1, d2 = views.directions[v1], views.directions[v2]
    ref_rms = np.full(m, np.nan)
    ref_std = np.full((m, 3), np.nan)
    ref_pairs = np.bincount(np.concatenate([c1_col, c2_col]), minlength=m)
    if len(v1):
        for _ in range(int(iterations)):
            b = (centres[views.camera[v2]] - positions[views.frame_slot[v2]]) - (
                centres[views.camera[v1]] - positions[views.frame_slot[v1]]
            )
            r, jb = _with_derivatives(d1, d2, b, towards, distance)
            w, scale = _huber_weights(r)
            # b depends on +X_i (view 1) and −X_j (view 2)
            jac = np.zeros((len(v1), 2, m, 3))
            jac[np.arange(len(v1)), :, c1_col] = jb
            jac[np.arange(len(v1)), :, c2_col] -= jb
            jac = jac.reshape(2 * len(v1), 3 * m)
            sw = np.sqrt(w.ravel())
            gauge = np.tile(np.eye(3), m) / m * np.sqrt(w.sum())  # mean displacement 0
            offset = (positions[chosen] - start[chosen]).mean(axis=0) * np.sqrt(w.sum())
            system = np.vstack([jac * sw[:, None], gauge])
            rhs = np.concatenate([-r.ravel() * sw, -offset])
            step, *_ = np.linalg.lstsq(system, rhs, rcond=None)
            positions[chosen] += step.reshape(m, 3)
            if np.max(np.abs(step)) < 1e-6:
                break
        normal = system.T @ system
        covariance = np.linalg.pinv(normal) * scale * scale
        ref_std = np.sqrt(np.clip(np.diag(covariance), 0, None)).reshape(m, 3)
        per = np.concatenate([r[:, 0] ** 2 + r[:, 1] ** 2, r[:, 0] ** 2 + r[:, 1] ** 2])
        count = np.bincount(np.concatenate([c1_col, c2_col]), minlength=m)
        total = np.bincount(np.concatenate([c1_col, c2_col]), per, minlength=m)
        ref_rms = np.sqrt(total / np.maximum(2 * count, 1))

    # (2) every other frame from its pairs with the references (references held)
    others = np.flatnonzero(~is_reference)
    rms = np.full(n, np.nan)
    std = np.full((n, 3), np.nan)
    pairs = np.zeros(n, dtype=np.int64)
    rms[chosen], std[chosen], pairs[chosen] = ref_rms, ref_std, ref_pairs
    if len(others):
        own = np.concatenate([2 * others, 2 * others + 1])
        p1 = np.repeat(own, len(ref_views))
        p2 = np.tile(ref_views, len(own))
        ok, towards, distance = _usable(views, p1, p2, positions, centres, **conditions)
        p1, p2, towards, distance = p1[ok], p2[ok], towards[ok], distance[ok]
        slot = views.frame_slot[p1]
        dp1, dp2 = views.directions[p1], views.directions[p2]
        fixed = centres[views.camera[p2]] - positions[views.frame_slot[p2]]
        for _ in range(int(iterations)):
            b = fixed - (centres[views.camera[p1]] - positions[slot])
            r, jb = _with_derivatives(dp1, dp2, b, towards, distance)  # ∂r/∂X_j = ∂r/∂b
            w, scale = _huber_weights(r)  # one scale: every pair has the contour's noise
            jtj = np.einsum("pq,pqa,pqb->pab", w, jb, jb)
            jtr = np.einsum("pq,pqa,pq->pa", w, jb, r)
            normal = np.zeros((n, 3, 3))
            gradient = np.zeros((n, 3))
            np.add.at(normal, slot, jtj)
            np.add.at(gradient, slot, jtr)
            solvable = others[np.linalg.matrix_rank(normal[others]) == 3]
            if len(solvable) == 0:
                break
            step = -np.linalg.solve(normal[solvable], gradient[solvable][:, :, None])[:, :, 0]
            positions[solvable] += step
            if np.max(np.abs(step)) < 1e-5:
                break
        if len(solvable):
            covariance = np.linalg.inv(normal[solvable]) * scale**2
            std[solvable] = np.sqrt(np.clip(np.diagonal(covariance, axis1=1, axis2=2), 0, None))
        pairs = pairs + np.bincount(slot, minlength=n) * ~is_reference
        total = np.bincount(slot, r[:, 0] ** 2 + r[:, 1] ** 2, minlength=n)
        count = np.bincount(slot, minlength=n)
        rms[others] = np.sqrt(total[others] / np.maximum(2 * count[others], 1))
        unsolved = np.setdiff1d(others, solvable)
        positions[unsolved] = np.nan
    return FrontierResult(frames, positions, std, rms, pairs, is_reference)


def frontier_centres(
    rows: pd.DataFrame,
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    cameras: Mapping[str, Camera],
    *,
    references: int = DEFAULT_REFERENCES,
    min_frames: int = 10,
    max_correction_mm: float = np.inf,
) -> pd.DataFrame | None:
    """One track's rows with frontier-registered centres on its measured rows.

    The registered positions fix the track's displacements; their constant offset is the
    silhouette centroids' (the mean centre over the measured rows equals the mean raw point,
    as :func:`fragtrack.tracking.centre.centre_track`'s ``silhouette`` level). Measured rows
    without both whole silhouettes keep their raw point shifted by the correction
    (registered − raw) interpolated in time from the registered frames.

    Parameters
    ----------
    rows : pandas.DataFrame
        TRACKS rows of one track.
    contours_by_frame, positions_mm, cameras
        As for :func:`register_frontier`.
    references : int
        As for :func:`register_frontier`.
    min_frames : int
        Fewest registered measured frames to trust the registration (a short track's few
        frames leave the joint fit poorly conditioned).
    max_correction_mm : float
        Largest plausible change of the correction (registered − raw) along the track: the
        silhouette centroid's offset from the centre of mass is a fraction of the fragment's
        size, and so is its change. A registration that moves any frame further from the
        correction's mean is rejected as diverged.

    Returns
    -------
    pandas.DataFrame or None
        The rows (TRACKS) with ``x_centre_mm…`` and ``centre_source`` ``frontier`` on measured
        rows, not re-smoothed; None when fewer than ``min_frames`` frames could be registered
        or the correction is implausible.
    """
    if int(min_frames) != min_frames or min_frames < 3:
        raise InputError(f"is {min_frames}", field="min_frames", expected="an integer ≥ 3")
    if not max_correction_mm > 0:
        raise InputError(f"is {max_correction_mm}", field="max_correction_mm", expected="> 0")
    out = conform(rows, TRACKS)
    if out["track_id"].nunique() > 1:
        raise InputError("holds several tracks", field="rows", expected="the rows of one track")
    result = register_frontier(contours_by_frame, cameras, positions_mm, references=references)
    good = np.all(np.isfinite(result.positions_mm), axis=1)
    if good.sum() < 3:
        return None
    raw = out[_RAW].to_numpy(np.float64)
    frames = out["frame"].to_numpy(np.int64)
    t = out["t_s"].to_numpy(np.float64)
    measured = (out["status"].to_numpy() == "measured") & np.all(np.isfinite(raw), axis=1)
    row_of = {int(f): i for i, f in enumerate(frames)}
    index = np.array([row_of.get(int(f), -1) for f in result.frames[good]], dtype=np.int64)
    registered = result.positions_mm[good][index >= 0]
    index = index[index >= 0]
    index_ok = measured[index]
    index, registered = index[index_ok], registered[index_ok]
    if len(index) < min_frames:
        return None
    correction = registered - raw[index]
    spread = np.linalg.norm(correction - correction.mean(axis=0), axis=1)
    if not np.all(np.isfinite(spread)) or spread.max() > max_correction_mm:
        return None
    order = np.argsort(t[index])
    centres = raw.copy()
    for axis in range(3):
        centres[:, axis] += np.interp(t, t[index][order], correction[order, axis])
    centres[index] = registered
    centres += np.nanmean(raw[measured] - centres[measured], axis=0)
    out[CENTRE] = raw
    out["centre_source"] = SOURCE_SILHOUETTE
    where = np.flatnonzero(measured)
    out.loc[where, CENTRE] = centres[where]
    out.loc[where, "centre_source"] = SOURCE_FRONTIER
    return out
