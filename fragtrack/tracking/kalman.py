"""3D tracking of triangulated points: Kalman filter with gravity + Hungarian assignment.

Motion model (per fragment, mm and s): state ``[x, y, z, vx, vy, vz]`` with constant velocity
plus the *known* gravity as control input, ``x ← x + v dt + ½ g dt²``, ``v ← v + g dt``; what
gravity does not explain (drag, a collision) is process noise of piecewise-constant white
acceleration with std ``accel_noise_mm_s2``. Measurements are the triangulated points with an
isotropic noise ``measurement_sigma_mm`` (by default estimated from the ray residuals, see
:func:`estimate_measurement_sigma`). The filter is :class:`filterpy.kalman.KalmanFilter`.

Per frame: predict every live track; assign the points to the confirmed tracks by a global
Hungarian assignment (:func:`scipy.optimize.linear_sum_assignment`) on the squared Mahalanobis
distance of the innovation (or the Euclidean distance), pairs beyond the gate excluded; the
points left over go the same way to tentative tracks, and the rest start tentative tracks.
A tentative track is confirmed once it has ``birth_hits`` hits within ``birth_window`` frames
from its start (else dropped); it then gets the next fragment id (1, 2, ... in order of
confirmation) and its rows from its start are kept. A confirmed track missing its point
*coasts* on the prediction and keeps its id for up to ``max_coast_frames`` consecutive frames,
then dies; coasted rows after a track's last hit are dropped. Points of merged silhouettes
(:func:`unmerged`: split or ambiguous pairs, or a detection shared by two pairs) are biased by
millimetres: by default (``merged_points="weak"``) they are measurements of a large std
``merged_point_sigma_mm`` for confirmed tracks only (rows of status ``weak``): they keep the
track and its id through a long merge without moving its state, and start no track. Finally
the segments of one
fragment separated by a longer gap (merged in both views, cut by the border) are joined when
they lie on one ballistic parabola (:func:`fragtrack.tracking.linking.link_tracks`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from fragtrack.config import TrackingConfig
from fragtrack.errors import InputError
from fragtrack.schema import TRACKS, conform, empty
from fragtrack.tracking.linking import demote_outliers, extend_tracks, link_tracks

_H = np.hstack([np.eye(3), np.zeros((3, 3))])
_MAD_TO_SIGMA = 1.4826
_OUT_OF_GATE = 1e12


def estimate_measurement_sigma(points: pd.DataFrame, *, floor_mm: float = 0.001) -> float:
    """Per-axis std (mm) of triangulated points, from their ray residuals.

    With independent errors of std σ perpendicular to each ray, the common perpendicular of
    two rays measures the difference of the two errors along it: std √2·σ. The midpoint's
    error per axis is at most about σ (exactly σ along each camera's depth for a 90° rig, σ/√2
    along the perpendicular), so σ = median(|d|) / (0.6745 √2) is the estimate (robust to the
    few bad pairs).

    Parameters
    ----------
    points : pandas.DataFrame
        The points table (``ray_distance_mm``, ``status``).
    floor_mm : float
        Lower bound of the result.
    """
    good = points.loc[points["status"] == "ok", "ray_distance_mm"].to_numpy(np.float64)
    good = good[np.isfinite(good)]
    if len(good) == 0:
        return floor_mm
    return max(float(np.median(good)) / (0.6745 * np.sqrt(2.0)), floor_mm)


def unmerged(points: pd.DataFrame) -> np.ndarray:
    """Mask of the points that come from one whole silhouette in each view.

    A point is left out when its pair is not ``matched`` (``split``, ``ambiguous``) or when one
    of its detections is also part of another point of the same frame: then that detection is
    a blob of two fragments, and its centroid is neither's.

    Parameters
    ----------
    points : pandas.DataFrame
        Rows of the :data:`~fragtrack.schema.POINTS` table.

    Returns
    -------
    (N,) bool ndarray
    """
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    keep = (points["match_status"] == "matched").to_numpy().copy()
    for column in ("detection_id_a", "detection_id_b"):
        shared = points.duplicated(subset=["frame", column], keep=False).to_numpy()
        keep &= ~shared
    return keep


def _transition(dt: float) -> tuple[np.ndarray, np.ndarray]:
    F = np.eye(6)
    F[:3, 3:] = dt * np.eye(3)
    B = np.vstack([0.5 * dt * dt * np.eye(3), dt * np.eye(3)])
    return F, B


def _process_noise(dt: float, accel_sigma: float) -> np.ndarray:
    g = np.array([0.5 * dt * dt, dt])
    block = np.outer(g, g) * accel_sigma**2
    Q = np.zeros((6, 6))
    for axis in range(3):
        index = [axis, axis + 3]
        Q[np.ix_(index, index)] = block
    return Q


def _status(measurement: dict[str, object] | None) -> str:
    if measurement is None:
        return "coasted"
    return "weak" if measurement.get("weak", False) else "measured"


@dataclass
class _Track:
    kf: KalmanFilter
    first_frame: int
    hits: int = 1
    misses: int = 0
    track_id: int | None = None
    rows: list[dict[str, object]] = field(default_factory=list)
    last_hit_row: int = 0

    @property
    def confirmed(self) -> bool:
        return self.track_id is not None

    def record(self, frame: int, t_s: float, measurement: dict[str, object] | None) -> None:
        x, P = self.kf.x[:, 0], self.kf.P
        row = {
            "frame": frame,
            "t_s": t_s,
            "status": _status(measurement),
            "detection_id_a": measurement["detection_id_a"] if measurement else -1,
            "detection_id_b": measurement["detection_id_b"] if measurement else -1,
            "x_raw_mm": measurement["x_mm"] if measurement else np.nan,
            "y_raw_mm": measurement["y_mm"] if measurement else np.nan,
            "z_raw_mm": measurement["z_mm"] if measurement else np.nan,
            "x_mm": x[0],
            "y_mm": x[1],
            "z_mm": x[2],
            "vx_mm_s": x[3],
            "vy_mm_s": x[4],
            "vz_mm_s": x[5],
            "position_sigma_mm": float(np.sqrt(np.trace(P[:3, :3]) / 3.0)),
            "velocity_sigma_mm_s": float(np.sqrt(np.trace(P[3:, 3:]) / 3.0)),
        }
        self.rows.append(row)
        if measurement:
            self.last_hit_row = len(self.rows)


class Tracker:
    """Frame-by-frame multi-target tracker; see the module docstring for the method.

    Parameters
    ----------
    config : TrackingConfig
    gravity_mm_s2 : (3,) array_like
        Gravity in the rig frame (mm/s²).
    measurement_sigma_mm : float
        Per-axis std of a measured point.
    """

    def __init__(
        self, config: TrackingConfig, gravity_mm_s2: np.ndarray, measurement_sigma_mm: float
    ) -> None:
        gravity = np.asarray(gravity_mm_s2, dtype=np.float64)
        if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
            raise InputError(f"is {gravity_mm_s2!r}", field="gravity_mm_s2", expected="3 numbers")
        if not measurement_sigma_mm > 0:
            raise InputError(
                f"is {measurement_sigma_mm}", field="measurement_sigma_mm", expected="> 0"
            )
        if config.birth_hits < 1 or config.birth_window < config.birth_hits:
            raise InputError(
                f"birth_hits={config.birth_hits}, birth_window={config.birth_window}",
                field="tracking.birth_hits",
                expected="1 ≤ birth_hits ≤ birth_window",
            )
        self.config = config
        self.gravity = gravity.reshape(3, 1)
        self.R = np.eye(3) * measurement_sigma_mm**2
        self.R_weak = np.eye(3) * config.merged_point_sigma_mm**2
        self.live: list[_Track] = []
        self.finished: list[_Track] = []
        self.next_id = 1
        self.frame: int | None = None
        self.t_s: float | None = None

    def _new_track(self, measurement: dict[str, object], frame: int) -> _Track:
        kf = KalmanFilter(dim_x=6, dim_z=3, dim_u=3)
        kf.x = np.array(
            [[measurement["x_mm"]], [measurement["y_mm"]], [measurement["z_mm"]], [0], [0], [0]],
            dtype=np.float64,
        )
        kf.P = np.diag([self.R[0, 0]] * 3 + [self.config.initial_speed_sigma_mm_s**2] * 3)
        kf.H = _H.copy()
        kf.R = self.R.copy()
        return _Track(kf=kf, first_frame=frame)

    def _costs(
        self, tracks: list[_Track], z: np.ndarray, weak: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(T, M) assignment cost and in-gate mask of tracks against measurements."""
        cost = np.empty((len(tracks), len(z)))
        for k, track in enumerate(tracks):
            innovation = z - (_H @ track.kf.x)[:, 0]
            if self.config.gate == "mahalanobis":
                HPH = _H @ track.kf.P @ _H.T
                for flag, R in ((False, self.R), (True, self.R_weak)):
                    chosen = weak == flag
                    if chosen.any():
                        inverse = np.linalg.inv(HPH + R)
                        cost[k, chosen] = np.einsum(
                            "ij,jk,ik->i", innovation[chosen], inverse, innovation[chosen]
                        )
            else:
                cost[k] = np.linalg.norm(innovation, axis=1)
        limit = self.config.gate_chi2 if self.config.gate == "mahalanobis" else self.config.gate_mm
        return cost, cost <= limit

    def _assign(
        self, tracks: list[_Track], z: np.ndarray, free: np.ndarray, weak: np.ndarray
    ) -> list[tuple[_Track, int]]:
        candidates = np.flatnonzero(free)
        if not tracks or len(candidates) == 0:
            return []
        cost, inside = self._costs(tracks, z[candidates], weak[candidates])
        rows, cols = linear_sum_assignment(np.where(inside, cost, _OUT_OF_GATE))
        return [
            (tracks[r], int(candidates[c])) for r, c in zip(rows, cols, strict=True) if inside[r, c]
        ]

    def step(self, frame: int, t_s: float, measurements: list[dict[str, object]]) -> None:
        """Advance to ``frame`` (time ``t_s``) and take its measurements (points rows)."""
        if self.frame is not None:
            if frame <= self.frame:
                raise InputError(
                    f"frame {frame} after frame {self.frame}", field="frame", expected="increasing"
                )
            dt = t_s - self.t_s
            F, B = _transition(dt)
            Q = _process_noise(dt, self.config.accel_noise_mm_s2)
            for track in self.live:
                track.kf.predict(u=self.gravity, B=B, F=F, Q=Q)
        self.frame, self.t_s = frame, t_s
        z = np.array([[m["x_mm"], m["y_mm"], m["z_mm"]] for m in measurements], dtype=np.float64)
        z = z.reshape(-1, 3)
        weak = np.array([bool(m.get("weak", False)) for m in measurements], dtype=bool)
        free = np.ones(len(z), dtype=bool)
        assigned: dict[int, int] = {}
        # Weak measurements (merged silhouettes) only feed confirmed tracks.
        for group, usable in (
            ([t for t in self.live if t.confirmed], np.ones(len(z), dtype=bool)),
            ([t for t in self.live if not t.confirmed], ~weak),
        ):
            for track, index in self._assign(group, z, free & usable, weak):
                free[index] = False
                assigned[id(track)] = index
        survivors = []
        for track in self.live:
            index = assigned.get(id(track))
            if index is not None:
                track.kf.update(z[index].reshape(3, 1), R=self.R_weak if weak[index] else None)
                track.hits += 1
                track.misses = 0
                track.record(frame, t_s, measurements[index])
            else:
                track.misses += 1
                track.record(frame, t_s, None)
            if not track.confirmed and track.hits >= self.config.birth_hits:
                track.track_id = self.next_id
                self.next_id += 1
            if self._alive(track, frame):
                survivors.append(track)
            elif track.confirmed:
                self.finished.append(track)
        for index in np.flatnonzero(free & ~weak):
            track = self._new_track(measurements[index], frame)
            track.record(frame, t_s, measurements[index])
            if self.config.birth_hits <= 1:
                track.track_id = self.next_id
                self.next_id += 1
            survivors.append(track)
        self.live = survivors

    def _alive(self, track: _Track, frame: int) -> bool:
        if track.confirmed:
            return track.misses <= self.config.max_coast_frames
        return frame - track.first_frame + 1 < self.config.birth_window

    def finish(self, experiment_id: str) -> pd.DataFrame:
        """The tracks table of every confirmed track so far (trailing coasted rows dropped)."""
        tracks = [t for t in self.finished + self.live if t.confirmed]
        records = []
        for track in sorted(tracks, key=lambda t: t.track_id):
            for row in track.rows[: track.last_hit_row]:
                records.append({**row, "experiment_id": experiment_id, "track_id": track.track_id})
        if not records:
            return empty(TRACKS)
        frame = pd.DataFrame.from_records(records)
        for column in TRACKS.names:
            if column not in frame:
                frame[column] = np.nan
        return conform(frame, TRACKS)


def track_points(
    points: pd.DataFrame,
    config: TrackingConfig,
    *,
    fps: float,
    gravity_mm_s2: np.ndarray | tuple[float, float, float] | None = None,
    experiment_id: str | None = None,
    partial: np.ndarray | None = None,
) -> pd.DataFrame:
    """Track the triangulated points of one experiment.

    Parameters
    ----------
    points : pandas.DataFrame
        The :data:`~fragtrack.schema.POINTS` table; rows with a status other than ``ok`` are
        ignored; points of merged silhouettes (:func:`unmerged`) are taken as
        ``config.merged_points`` says.
    config : TrackingConfig
    fps : float
        Frame rate; every frame from the first to the last point is a filter step, also
        frames without points (``t_s = frame / fps``).
    gravity_mm_s2 : (3,) array_like, optional
        Gravity in the rig frame; default ``config.gravity_mm_s2``.
    experiment_id : str, optional
        Default: the points' experiment id.
    partial : (N,) bool ndarray, optional
        Per row of ``points``: one of its detections is only part of a silhouette (an
        instance split from overlapping fragments, :func:`fragtrack.steps.track.
        partial_detections`). Such points are treated like those of merged blobs.

    Returns
    -------
    pandas.DataFrame
        The :data:`~fragtrack.schema.TRACKS` table ordered by track_id and frame; the smoothed
        columns are NaN (see :func:`fragtrack.tracking.motion.smooth_tracks`).
    """
    gravity = gravity_mm_s2 if gravity_mm_s2 is not None else config.gravity_mm_s2
    if gravity is None:
        raise InputError(
            "no gravity given",
            field="tracking.gravity_mm_s2",
            expected="the rig frame's gravity vector in mm/s², e.g. [0, 9806.65, 0]",
        )
    if not fps > 0:
        raise InputError(f"is {fps}", field="fps", expected="a positive frame rate")
    if partial is not None and len(partial) != len(points):
        raise InputError(
            f"has {len(partial)} rows", field="partial", expected=f"one per point ({len(points)})"
        )
    if experiment_id is None:
        ids = points["experiment_id"].unique() if len(points) else []
        experiment_id = str(ids[0]) if len(ids) else ""
    sigma = config.measurement_sigma_mm
    if sigma is None:
        sigma = estimate_measurement_sigma(points, floor_mm=config.min_measurement_sigma_mm)
    tracker = Tracker(config, np.asarray(gravity, dtype=np.float64), sigma)
    usable = ((points["status"] == "ok") & np.isfinite(points["x_mm"])).to_numpy()
    good = points[usable]
    whole = unmerged(good)
    if partial is not None:
        whole &= ~np.asarray(partial, dtype=bool)[usable]
    if config.merged_points == "skip":
        good = good[whole]
    else:
        good = good.assign(weak=~whole if config.merged_points == "weak" else False)
    if len(good) == 0:
        return empty(TRACKS)
    columns = ["x_mm", "y_mm", "z_mm", "detection_id_a", "detection_id_b"]
    columns += ["weak"] if "weak" in good else []
    by_frame = {int(f): g[columns].to_dict("records") for f, g in good.groupby("frame")}
    for frame in range(min(by_frame), max(by_frame) + 1):
        tracker.step(frame, frame / fps, by_frame.get(frame, []))
    tracks = tracker.finish(experiment_id)
    g = np.asarray(gravity, np.float64)
    tracks = link_tracks(tracks, config, gravity_mm_s2=g, fps=fps)
    tracks = extend_tracks(tracks, good, config, gravity_mm_s2=g, fps=fps)
    tracks = link_tracks(tracks, config, gravity_mm_s2=g, fps=fps)
    return demote_outliers(tracks, config, gravity_mm_s2=g)
