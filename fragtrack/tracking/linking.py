"""Re-linking of track segments of one fragment across a gap (hidden, merged or cut frames).

A fragment that is merged with another in both views, cut by the border or hidden for longer
than the tracker coasts ends its track; when it is seen again the tracker starts a new one. A
non-rotating fragment in flight is ballistic, so two segments of one fragment lie on one
parabola with the *known* gravity. Per segment, a ballistic fit with known gravity
``x(t) = p + v (t − t_m) + ½ g (t − t_m)²`` to the last (or first) ``link_fit_frames`` measured
points gives the state ``(p, v)`` at the middle ``t_m`` of the gap and its covariance from the
fit residuals (least squares, one outlier rejection pass). An end of segment A and a start of
segment B, later by at most ``link_max_gap_frames``, are compared by the squared Mahalanobis
distance of the two states with the covariance ``C_A + C_B + C_sys``; ``C_sys`` is diagonal,
``link_offset_sigma_mm``² for the positions and ``link_velocity_sigma_mm_s``² for the velocities
(the silhouette-centroid offset of a fragment changes a little between the frames before and
after a merge: partial occlusion, perspective). The pairs within the chi-square gate
``link_chi2`` (6 degrees of freedom) are linked by one global Hungarian assignment (each end
and each start at most once), chains of links become one track, and the frames of each gap are
filled with ``coasted`` rows on the parabola fitted to both sides together. Track ids are then
renumbered 1, 2, … in order of the chains' first ids (the order of confirmation).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

from fragtrack.config import TrackingConfig
from fragtrack.errors import InputError
from fragtrack.schema import TRACKS, conform

_RAW = ["x_raw_mm", "y_raw_mm", "z_raw_mm"]
_OUT_OF_GATE = 1e12
_OUTLIER_SIGMAS = 4.0
_MIN_FIT_POINTS = 4


@dataclass(frozen=True)
class BallisticState:
    """Position and velocity at a reference time, with their covariance.

    Attributes
    ----------
    state : (6,) ndarray
        ``[x, y, z, vx, vy, vz]`` (mm, mm/s) at ``t_ref_s``.
    covariance : (6, 6) ndarray
    t_ref_s : float
    rms_mm : float
        Per-axis RMS residual of the fit (mm).
    """

    state: np.ndarray
    covariance: np.ndarray
    t_ref_s: float
    rms_mm: float


def fit_ballistic(
    t_s: np.ndarray,
    positions_mm: np.ndarray,
    gravity_mm_s2: np.ndarray,
    t_ref_s: float,
    *,
    sigma_floor_mm: float = 0.001,
) -> BallisticState:
    """Least-squares ballistic trajectory with known gravity, state at ``t_ref_s``.

    Parameters
    ----------
    t_s : (N,) ndarray
        Times (N ≥ 4).
    positions_mm : (N, 3) ndarray
        Measured positions.
    gravity_mm_s2 : (3,) ndarray
    t_ref_s : float
        Time of the returned state (may lie outside the samples: an extrapolation, and the
        covariance says how far it can be trusted).
    sigma_floor_mm : float
        Lower bound of the per-axis residual std used for the covariance.

    Returns
    -------
    BallisticState
        Points with residuals beyond 4 robust sigmas are dropped once and the fit repeated.
    """
    t = np.asarray(t_s, dtype=np.float64)
    xyz = np.asarray(positions_mm, dtype=np.float64).reshape(len(t), 3)
    g = np.asarray(gravity_mm_s2, dtype=np.float64).reshape(3)
    if len(t) < _MIN_FIT_POINTS:
        raise InputError(f"has {len(t)} samples", field="t_s", expected="at least 4")
    keep = np.ones(len(t), dtype=bool)
    for _ in range(2):
        tau = t[keep] - t_ref_s
        design = np.column_stack([np.ones_like(tau), tau])
        target = xyz[keep] - 0.5 * tau[:, None] ** 2 * g[None, :]
        coefficients, *_ = np.linalg.lstsq(design, target, rcond=None)
        residual = np.linalg.norm(xyz - _evaluate(coefficients, t - t_ref_s, g), axis=1)
        scale = 1.4826 * np.median(residual[keep]) + sigma_floor_mm
        wider = residual <= _OUTLIER_SIGMAS * scale
        if wider.sum() < _MIN_FIT_POINTS or np.array_equal(wider, keep):
            break
        keep = wider
    n = int(keep.sum())
    tau = t[keep] - t_ref_s
    design = np.column_stack([np.ones_like(tau), tau])
    fitted = _evaluate(coefficients, tau, g)
    rms = float(np.sqrt(np.sum((xyz[keep] - fitted) ** 2) / max(3 * (n - 2), 1)))
    sigma = max(rms, sigma_floor_mm)
    block = sigma**2 * np.linalg.inv(design.T @ design)
    covariance = np.kron(block, np.eye(3))
    return BallisticState(
        state=np.concatenate([coefficients[0], coefficients[1]]),
        covariance=covariance,
        t_ref_s=float(t_ref_s),
        rms_mm=rms,
    )


def _evaluate(coefficients: np.ndarray, tau: np.ndarray, g: np.ndarray) -> np.ndarray:
    """(N, 3) positions of a fit ``[p; v]`` (2, 3) at times ``tau`` from its reference."""
    tau = np.asarray(tau, dtype=np.float64)
    return (
        coefficients[0][None] + tau[:, None] * coefficients[1][None] + 0.5 * tau[:, None] ** 2 * g
    )


@dataclass
class _Segment:
    track_id: int
    rows: pd.DataFrame
    t: np.ndarray
    xyz: np.ndarray

    @property
    def first_frame(self) -> int:
        return int(self.rows["frame"].iloc[0])

    @property
    def last_frame(self) -> int:
        return int(self.rows["frame"].iloc[-1])


def _segments(tracks: pd.DataFrame) -> list[_Segment]:
    out = []
    for track_id, rows in tracks.groupby("track_id", sort=True):
        rows = rows.sort_values("frame", kind="stable")
        measured = (rows["status"] == "measured").to_numpy().copy()
        measured &= np.all(np.isfinite(rows[_RAW].to_numpy(np.float64)), axis=1)
        out.append(
            _Segment(
                track_id=int(track_id),
                rows=rows,
                t=rows["t_s"].to_numpy(np.float64)[measured],
                xyz=rows[_RAW].to_numpy(np.float64)[measured],
            )
        )
    return out


def link_distance(
    before: BallisticState,
    after: BallisticState,
    offset_sigma_mm: float,
    velocity_sigma_mm_s: float,
) -> float:
    """Squared Mahalanobis distance of two states at one time, with the systematic term."""
    if before.t_ref_s != after.t_ref_s:
        raise InputError(
            f"states at {before.t_ref_s} s and {after.t_ref_s} s",
            field="after",
            expected="two states at the same time",
        )
    systematic = np.diag([offset_sigma_mm**2] * 3 + [velocity_sigma_mm_s**2] * 3)
    difference = before.state - after.state
    covariance = before.covariance + after.covariance + systematic
    return float(difference @ np.linalg.solve(covariance, difference))


def link_tracks(
    tracks: pd.DataFrame, config: TrackingConfig, *, gravity_mm_s2: np.ndarray, fps: float
) -> pd.DataFrame:
    """Join the track segments of one fragment and fill their gaps (module docstring).

    Parameters
    ----------
    tracks : pandas.DataFrame
        A :data:`~fragtrack.schema.TRACKS` table (from :func:`fragtrack.tracking.track_points`).
    config : TrackingConfig
        ``link_max_gap_frames`` (0 turns linking off), ``link_fit_frames``, ``link_chi2``,
        ``link_offset_sigma_mm``, ``link_velocity_sigma_mm_s``, ``min_measurement_sigma_mm``.
    gravity_mm_s2 : (3,) ndarray
        Gravity in the rig frame.
    fps : float
        Frame rate (gap rows get ``t_s = frame / fps``).

    Returns
    -------
    pandas.DataFrame
        The tracks table with linked ids renumbered from 1 and gap rows added (``coasted``).
    """
    g = np.asarray(gravity_mm_s2, dtype=np.float64).reshape(3)
    if not fps > 0:
        raise InputError(f"is {fps}", field="fps", expected="a positive frame rate")
    if config.link_fit_frames < _MIN_FIT_POINTS:
        raise InputError(
            f"is {config.link_fit_frames}",
            field="tracking.link_fit_frames",
            expected=f"≥ {_MIN_FIT_POINTS}",
        )
    if len(tracks) == 0 or config.link_max_gap_frames <= 0:
        return tracks
    segments = _segments(tracks)
    fittable = [s for s in segments if len(s.t) >= _MIN_FIT_POINTS]
    n = len(fittable)
    cost = np.full((n, n), _OUT_OF_GATE)
    n_fit = config.link_fit_frames
    floor = config.min_measurement_sigma_mm
    for i, a in enumerate(fittable):
        for j, b in enumerate(fittable):
            gap = b.first_frame - a.last_frame
            if i == j or gap < 1 or gap > config.link_max_gap_frames + 1:
                continue
            t_mid = 0.5 * (a.t[-1] + b.t[0])
            before = fit_ballistic(a.t[-n_fit:], a.xyz[-n_fit:], g, t_mid, sigma_floor_mm=floor)
            after = fit_ballistic(b.t[:n_fit], b.xyz[:n_fit], g, t_mid, sigma_floor_mm=floor)
            d2 = link_distance(
                before, after, config.link_offset_sigma_mm, config.link_velocity_sigma_mm_s
            )
            if d2 <= config.link_chi2:
                cost[i, j] = d2
    following: dict[int, int] = {}
    if n:
        for i, j in zip(*linear_sum_assignment(cost), strict=True):
            if cost[i, j] < _OUT_OF_GATE:
                following[i] = j
    if not following:
        return tracks
    preceded = set(following.values())
    parts = []
    chains = []
    for start in range(n):
        if start in preceded:
            continue
        chain = [start]
        while chain[-1] in following:
            chain.append(following[chain[-1]])
        chains.append(chain)
    in_chain = {fittable[k].track_id for chain in chains for k in chain}
    groups: list[tuple[int, list[pd.DataFrame]]] = []
    for chain in chains:
        frames = [fittable[chain[0]].rows]
        for k, k_next in itertools.pairwise(chain):
            frames.append(_gap_rows(fittable[k], fittable[k_next], g, fps, n_fit, floor))
            frames.append(fittable[k_next].rows)
        groups.append((min(fittable[k].track_id for k in chain), frames))
    for segment in segments:
        if segment.track_id not in in_chain:
            groups.append((segment.track_id, [segment.rows]))
    groups.sort(key=lambda item: item[0])
    for new_id, (_, frames) in enumerate(groups, start=1):
        part = pd.concat([f for f in frames if len(f)], ignore_index=True)
        part["track_id"] = new_id
        parts.append(part)
    out = pd.concat(parts, ignore_index=True)
    return (
        conform(out, TRACKS)
        .sort_values(["track_id", "frame"], kind="stable")
        .reset_index(drop=True)
    )


def _gap_rows(
    a: _Segment, b: _Segment, g: np.ndarray, fps: float, n_fit: int, floor: float
) -> pd.DataFrame:
    """Coasted rows for the frames between two linked segments, on their joint parabola."""
    frames = np.arange(a.last_frame + 1, b.first_frame)
    if len(frames) == 0:
        return a.rows.iloc[:0]
    t = frames / fps
    t_mid = float(t.mean())
    joint = fit_ballistic(
        np.concatenate([a.t[-n_fit:], b.t[:n_fit]]),
        np.concatenate([a.xyz[-n_fit:], b.xyz[:n_fit]]),
        g,
        t_mid,
        sigma_floor_mm=floor,
    )
    n = len(frames)
    return _parabola_rows(
        a.rows["experiment_id"].iloc[0],
        a.track_id,
        frames,
        t,
        t - t_mid,
        joint.state,
        joint.covariance,
        g,
        status=np.full(n, "coasted"),
        detections=(np.full(n, -1), np.full(n, -1)),
        raw=np.full((n, 3), np.nan),
    )


def extend_tracks(
    tracks: pd.DataFrame,
    points: pd.DataFrame,
    config: TrackingConfig,
    *,
    gravity_mm_s2: np.ndarray,
    fps: float,
) -> pd.DataFrame:
    """Grow every track backwards from its first and forwards from its last measured point.

    The Kalman tracker only starts a track from whole-silhouette points, so a fragment that is
    merged with another from the first frame on is found late. Its parabola (a ballistic fit
    with known gravity to the ``link_fit_frames`` measured points nearest the end, refitted as
    points are added) predicts where it was: frame by frame outwards, the nearest point not
    used by any track is taken when it lies within the gate (squared Mahalanobis distance
    ``gate_chi2`` with the fit's covariance plus the point's noise, ``measurement_sigma`` or
    ``merged_point_sigma_mm`` for a weak point); up to ``max_coast_frames`` frames in a row
    may be without one. New rows are ``measured`` or ``weak``, with the parabola's position
    and velocity as the track state; coasted rows only between two taken points.

    Parameters
    ----------
    tracks : pandas.DataFrame
        The tracks table.
    points : pandas.DataFrame
        The points the tracker was given: ``frame``, ``x_mm``, ``y_mm``, ``z_mm``,
        ``detection_id_a``, ``detection_id_b`` and a bool ``weak``.
    config : TrackingConfig
    gravity_mm_s2 : (3,) ndarray
    fps : float

    Returns
    -------
    pandas.DataFrame
        The tracks table with the new rows.
    """
    g = np.asarray(gravity_mm_s2, dtype=np.float64).reshape(3)
    if len(tracks) == 0 or len(points) == 0 or config.link_max_gap_frames <= 0:
        return tracks
    sigma = config.measurement_sigma_mm or config.min_measurement_sigma_mm
    weak = points["weak"].to_numpy(bool) if "weak" in points else np.zeros(len(points), bool)
    xyz = points[["x_mm", "y_mm", "z_mm"]].to_numpy(np.float64)
    frames = points["frame"].to_numpy(np.int64)
    ids_a = points["detection_id_a"].to_numpy(np.int64)
    ids_b = points["detection_id_b"].to_numpy(np.int64)
    by_frame = pd.Series(np.arange(len(points))).groupby(frames).apply(list).to_dict()
    keys = [tracks[c].astype(int).tolist() for c in ("frame", "detection_id_a", "detection_id_b")]
    used_a = set(zip(keys[0], keys[1], strict=True))
    used_b = set(zip(keys[0], keys[2], strict=True))
    used_pair = set(zip(*keys, strict=True))
    first, last = int(frames.min()), int(frames.max())
    parts = []
    for segment in _segments(tracks):
        if len(segment.t) < _MIN_FIT_POINTS:
            parts.append(segment.rows)
            continue
        new_rows = []
        for direction in (-1, 1):
            taken: list[tuple[int, int]] = []
            t_fit = list(segment.t[::-direction][: config.link_fit_frames])
            x_fit = list(segment.xyz[::-direction][: config.link_fit_frames])
            frame = segment.first_frame if direction < 0 else segment.last_frame
            misses = 0
            state = None
            while misses <= config.max_coast_frames:
                frame += direction
                if frame < first or frame > last:
                    break
                if state is None or len(taken) % 10 == 0:
                    state = fit_ballistic(
                        np.array(t_fit), np.array(x_fit), g, 0.0, sigma_floor_mm=sigma
                    )
                t = frame / fps
                noise = max(state.rms_mm, sigma)
                best = _nearest(state, t, g, by_frame.get(frame, []), xyz, weak, config, noise)
                if best is None or _is_used(
                    (frame, int(ids_a[best]), int(ids_b[best])),
                    bool(weak[best]),
                    used_a,
                    used_b,
                    used_pair,
                ):
                    misses += 1
                    continue
                misses = 0
                taken.append((frame, best))
                used_a.add((frame, int(ids_a[best])))
                used_b.add((frame, int(ids_b[best])))
                used_pair.add((frame, int(ids_a[best]), int(ids_b[best])))
                if not weak[best]:
                    t_fit = [t, *t_fit][: config.link_fit_frames]
                    x_fit = [xyz[best], *x_fit][: config.link_fit_frames]
            if taken:
                new_rows.append(_extension_rows(segment, taken, state, g, fps, points, weak))
        parts.append(pd.concat([segment.rows, *new_rows], ignore_index=True))
    out = pd.concat(parts, ignore_index=True)
    return (
        conform(out, TRACKS)
        .sort_values(["track_id", "frame"], kind="stable")
        .reset_index(drop=True)
    )


def _is_used(
    key: tuple[int, int, int],
    weak: bool,
    used_a: set[tuple[int, int]],
    used_b: set[tuple[int, int]],
    used_pair: set[tuple[int, int, int]],
) -> bool:
    """Whether a point (frame, detection a, detection b) is taken: when its pair is, and a
    whole-silhouette point also when either detection is (a merged blob's detection is
    shared by the points of its fragments)."""
    frame, id_a, id_b = key
    if key in used_pair:
        return True
    return not weak and ((frame, id_a) in used_a or (frame, id_b) in used_b)


def _nearest(
    state: BallisticState,
    t: float,
    g: np.ndarray,
    candidates: list[int],
    xyz: np.ndarray,
    weak: np.ndarray,
    config: TrackingConfig,
    sigma: float,
) -> int | None:
    """Index of the candidate point nearest the prediction at ``t`` within the gate, or None."""
    if not candidates:
        return None
    tau = t - state.t_ref_s
    coefficients = state.state.reshape(2, 3)
    predicted = _evaluate(coefficients, np.array([tau]), g)[0]
    jacobian = np.hstack([np.eye(3), tau * np.eye(3)])
    covariance = jacobian @ state.covariance @ jacobian.T
    best, best_d2 = None, config.gate_chi2
    for index in candidates:
        noise = config.merged_point_sigma_mm if weak[index] else sigma
        innovation = xyz[index] - predicted
        d2 = float(innovation @ np.linalg.solve(covariance + noise**2 * np.eye(3), innovation))
        if d2 <= best_d2:
            best, best_d2 = index, d2
    return best


def _extension_rows(
    segment: _Segment,
    taken: list[tuple[int, int]],
    state: BallisticState,
    g: np.ndarray,
    fps: float,
    points: pd.DataFrame,
    weak: np.ndarray,
) -> pd.DataFrame:
    """Rows of the frames from the segment's end to the farthest taken point."""
    taken_at = dict(taken)
    far = taken[-1][0]
    if far < segment.first_frame:
        frames = np.arange(far, segment.first_frame)
    else:
        frames = np.arange(segment.last_frame + 1, far + 1)
    t = frames / fps
    index = np.array([taken_at.get(int(f), -1) for f in frames])
    hit = index >= 0
    safe = np.where(hit, index, 0)
    raw = points[["x_mm", "y_mm", "z_mm"]].to_numpy(np.float64)[safe]
    raw[~hit] = np.nan
    status = np.where(~hit, "coasted", np.where(weak[safe], "weak", "measured"))
    return _parabola_rows(
        segment.rows["experiment_id"].iloc[0],
        segment.track_id,
        frames,
        t,
        t - state.t_ref_s,
        state.state,
        state.covariance,
        g,
        status=status,
        detections=(
            np.where(hit, points["detection_id_a"].to_numpy()[safe], -1),
            np.where(hit, points["detection_id_b"].to_numpy()[safe], -1),
        ),
        raw=raw,
    )


def demote_outliers(
    tracks: pd.DataFrame, config: TrackingConfig, *, gravity_mm_s2: np.ndarray
) -> pd.DataFrame:
    """Mark measured points far off their track's parabola as ``weak``.

    Per track, the ballistic trajectory with known gravity is fitted to the measured raw
    points with repeated outlier rejection; points farther than ``max(4 σ, outlier_mm)`` from
    it (σ the robust residual scale) become ``weak``: a blob of two fragments paired as one
    whole silhouette (the other fragment cut by the border in the other view) gives points
    millimetres off, which no gate catches. Unmodelled drag bends a real trajectory by
    ~0.03 mm over 20 ms (1.5 % of g for a 20 mm rock at 3 m/s), well inside ``outlier_mm``.
    """
    g = np.asarray(gravity_mm_s2, dtype=np.float64).reshape(3)
    if len(tracks) == 0 or config.outlier_mm <= 0:
        return tracks
    out = tracks.copy()
    status = out["status"].to_numpy(dtype=object).copy()
    for _, index in out.groupby("track_id").indices.items():
        rows = out.iloc[index]
        measured = (rows["status"] == "measured").to_numpy()
        if measured.sum() < 2 * _MIN_FIT_POINTS:
            continue
        t = rows["t_s"].to_numpy(np.float64)[measured]
        xyz = rows[_RAW].to_numpy(np.float64)[measured]
        residual, scale = _robust_ballistic(t, xyz, g)
        far = residual > max(_OUTLIER_SIGMAS * scale, config.outlier_mm)
        status[index[np.flatnonzero(measured)[far]]] = "weak"
    out["status"] = status
    return conform(out, TRACKS)


def _robust_ballistic(t: np.ndarray, xyz: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, float]:
    """Residual norms of a known-gravity ballistic fit with trimming, and their robust scale."""
    keep = np.ones(len(t), dtype=bool)
    tau = t - float(np.mean(t))
    design = np.column_stack([np.ones_like(tau), tau])
    target = xyz - 0.5 * tau[:, None] ** 2 * g[None]
    residual = np.zeros(len(t))
    scale = 0.0
    for _ in range(5):
        coefficients, *_ = np.linalg.lstsq(design[keep], target[keep], rcond=None)
        residual = np.linalg.norm(target - design @ coefficients, axis=1)
        scale = 1.4826 * float(np.median(residual[keep]))
        wider = residual <= max(_OUTLIER_SIGMAS * scale, 1e-9)
        if wider.sum() < _MIN_FIT_POINTS or np.array_equal(wider, keep):
            break
        keep = wider
    return residual, scale


def _parabola_rows(
    experiment_id: str,
    track_id: int,
    frames: np.ndarray,
    t: np.ndarray,
    tau: np.ndarray,
    state: np.ndarray,
    covariance: np.ndarray,
    g: np.ndarray,
    *,
    status: np.ndarray,
    detections: tuple[np.ndarray, np.ndarray],
    raw: np.ndarray,
) -> pd.DataFrame:
    """TRACKS rows of one track on a fitted parabola: position, velocity and their sigmas.

    ``state`` is the fit's ``[x0, v0]`` (6,) at ``tau = 0`` and ``covariance`` its (6, 6)
    covariance; ``tau`` is each row's time from that reference.
    """
    coefficients = state.reshape(2, 3)
    position = _evaluate(coefficients, tau, g)
    velocity = coefficients[1][None] + tau[:, None] * g[None]
    block = covariance[np.ix_([0, 3], [0, 3])]
    position_var = block[0, 0] + 2 * tau * block[0, 1] + tau**2 * block[1, 1]
    rows = pd.DataFrame(
        {
            "experiment_id": experiment_id,
            "track_id": track_id,
            "frame": frames,
            "t_s": t,
            "status": status,
            "detection_id_a": detections[0],
            "detection_id_b": detections[1],
            "x_raw_mm": raw[:, 0],
            "y_raw_mm": raw[:, 1],
            "z_raw_mm": raw[:, 2],
            "x_mm": position[:, 0],
            "y_mm": position[:, 1],
            "z_mm": position[:, 2],
            "vx_mm_s": velocity[:, 0],
            "vy_mm_s": velocity[:, 1],
            "vz_mm_s": velocity[:, 2],
            "position_sigma_mm": np.sqrt(position_var),
            "velocity_sigma_mm_s": np.sqrt(block[1, 1]),
        }
    )
    for column in TRACKS.names:
        if column not in rows:
            rows[column] = np.nan
    return conform(rows, TRACKS)
