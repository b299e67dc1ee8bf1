"""Results against ground truth: detection, 3D tracking and motion figures.

Every function takes the tables a run wrote and the tables of a synthetic experiment's
``ground_truth/`` (:mod:`fragtrack.io.ground_truth`) and returns plain numbers.

Definitions
-----------
Detection (per camera): a true fragment counts in a frame when its *visible* area is at least
``min_area_px`` and its silhouette is not cut by the image border. Detections and true
silhouettes of a frame are paired by a Hungarian assignment on centroid distance, a pair being
allowed within ``max(3 px, 0.5·sqrt(area))`` (half the fragment's linear size). Precision =
pairs / detections, recall = pairs / counted true fragments.

Mask and box AP (the paper's mAP): where true instance label images are known, the
detections of those frames against them with ``pycocotools``
(:mod:`fragtrack.segmentation.average_precision`), fragments under ``min_area_px`` being
crowd regions.

Tracking: the objects of a frame are the fragments counted in *both* cameras (3D needs two
views); the hypotheses are the tracks' rows of that frame. Distances are 3D, in mm, between
the track's filtered position and the true centre of mass, gated at ``max(gate_mm, 0.5·d_eq)``.
MOTA, IDF1 and identity switches come from ``motmetrics``. Each true fragment is then given the
track that matched it in most frames; over the frames where that track was measured:

- position RMSE: RMS of the smoothed position minus the true centre of mass (mm);
- jitter: the same after removing a best-fit offset and linear drift per fragment (the
  precision, free of the constant silhouette-centroid offset);
- centroid offset: |mean error| in % of the fragment's equivalent-sphere diameter (median over
  fragments);
- velocity error: mean of |‖v‖/‖v_true‖ − 1| in %, with the smoothed velocity; direction error:
  mean angle between v and v_true (degrees);
- velocity vector error: median over frames of |v − v_true| / |v_true| in %, with the smoothed
  velocity, and the same (and the speed error) with the free-flight fit's velocity
  (``vx_flight_mm_s…``); with the run's fragments table, the launch velocity's vector error
  and whether the truth lies within 2 standard uncertainties in every component;
- gravity error: the acceleration fitted to the centres (``x_centre_mm…``: the raw points, or
  with a hull those less the silhouette-centroid bias) against the true g, in % of |g|.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import motmetrics as mm
import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

from fragtrack.errors import InputError
from fragtrack.segmentation.average_precision import (
    AveragePrecision,
    FrameAnnotations,
    frame_annotations,
    score,
)
from fragtrack.tracking.motion import fit_acceleration

_POSITION = ["x_smooth_mm", "y_smooth_mm", "z_smooth_mm"]
_FILTERED = ["x_mm", "y_mm", "z_mm"]
_CENTRE = ["x_centre_mm", "y_centre_mm", "z_centre_mm"]
_VELOCITY = ["vx_smooth_mm_s", "vy_smooth_mm_s", "vz_smooth_mm_s"]
_FLIGHT = ["vx_flight_mm_s", "vy_flight_mm_s", "vz_flight_mm_s"]
_LAUNCH = ["vx_launch_mm_s", "vy_launch_mm_s", "vz_launch_mm_s"]
_LAUNCH_SIGMA = ["vx_launch_sigma_mm_s", "vy_launch_sigma_mm_s", "vz_launch_sigma_mm_s"]
_TRUE_POSITION = ["tx_mm", "ty_mm", "tz_mm"]
_TRUE_VELOCITY = ["vx_mm_s", "vy_mm_s", "vz_mm_s"]


@dataclass(frozen=True)
class DetectionCounts:
    """Paired, detected and true counts of one camera (sum them to pool experiments)."""

    camera_id: str
    true_positives: int
    detections: int
    truths: int

    @property
    def precision(self) -> float:
        return self.true_positives / self.detections if self.detections else float("nan")

    @property
    def recall(self) -> float:
        return self.true_positives / self.truths if self.truths else float("nan")


def counted_truth(projections: pd.DataFrame, min_area_px: float) -> pd.DataFrame:
    """True silhouettes that a detector is expected to find (visible area, not border-cut)."""
    keep = (projections["area_px"] >= min_area_px) & ~projections["truncated"].astype(bool)
    return projections[keep]


def _pairwise_px(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) distances between (N, 2) and (M, 2) pixel positions."""
    return np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])


def _gate_px(area_px: np.ndarray) -> np.ndarray:
    return np.maximum(3.0, 0.5 * np.sqrt(np.maximum(area_px, 0.0)))


def detection_counts(
    detections: pd.DataFrame, projections: pd.DataFrame, *, min_area_px: float = 20.0
) -> list[DetectionCounts]:
    """Pair detections with true silhouettes per camera and frame (module docstring).

    Parameters
    ----------
    detections : pandas.DataFrame
        The run's ``detections`` table.
    projections : pandas.DataFrame
        The truth's ``gt_projections`` table.
    min_area_px : float
        Smallest visible area of a true fragment that must be found.
    """
    if min_area_px < 0:
        raise InputError(f"is {min_area_px}", field="min_area_px", expected="≥ 0")
    truth = counted_truth(projections, min_area_px)
    cameras = sorted(set(projections["camera_id"]) | set(detections["camera_id"]))
    results = []
    for camera_id in cameras:
        mine = detections[detections["camera_id"] == camera_id]
        theirs = truth[truth["camera_id"] == camera_id]
        # Detections of fragments too small or cut by the border are neither right nor wrong:
        # leave out those that sit on an uncounted true silhouette.
        uncounted = projections[
            (projections["camera_id"] == camera_id) & ~projections.index.isin(theirs.index)
        ]
        by_frame_truth = dict(list(theirs.groupby("frame")))
        by_frame_uncounted = dict(list(uncounted.groupby("frame")))
        paired = counted_detections = 0
        for frame, rows in mine.groupby("frame"):
            uv = rows[["u_px", "v_px"]].to_numpy(np.float64)
            true_rows = by_frame_truth.get(frame)
            matched = np.zeros(len(rows), dtype=bool)
            if true_rows is not None:
                truv = true_rows[["u_px", "v_px"]].to_numpy(np.float64)
                distance = _pairwise_px(uv, truv)
                allowed = distance <= _gate_px(true_rows["area_px"].to_numpy())[None, :]
                cost = np.where(allowed, distance, 1e9)
                rows_i, cols_i = linear_sum_assignment(cost)
                ok = allowed[rows_i, cols_i]
                matched[rows_i[ok]] = True
                paired += int(ok.sum())
            ignore = np.zeros(len(rows), dtype=bool)
            other = by_frame_uncounted.get(frame)
            if other is not None:
                ouv = other[["u_px", "v_px"]].to_numpy(np.float64)
                distance = _pairwise_px(uv, ouv)
                near = distance <= _gate_px(np.maximum(other["full_area_px"].to_numpy(), 1.0))
                ignore = ~matched & near.any(axis=1)
            counted_detections += int((~ignore).sum())
        results.append(DetectionCounts(camera_id, paired, counted_detections, len(theirs)))
    return results


def detection_frames(
    detections: pd.DataFrame,
    truth: Mapping[tuple[str, int], np.ndarray],
    *,
    min_area_px: float = 20.0,
) -> FrameAnnotations:
    """A run's detections in the frames of ``truth``, made ready for :func:`score` (pool
    several experiments by scoring them together).

    Parameters
    ----------
    detections : pandas.DataFrame
        The run's ``detections`` table.
    truth : mapping of (camera_id, frame) to (H, W) ndarray
        True instance label images; only these frames are scored.
    min_area_px : float
        True fragments of a smaller visible area are neither found nor missed.
    """
    per_frame = {
        (str(camera_id), int(frame)): rows.to_dict("records")
        for (camera_id, frame), rows in detections.groupby(["camera_id", "frame"])
    }
    return frame_annotations(per_frame, truth, min_area_px=min_area_px)


def detection_average_precision(
    detections: pd.DataFrame,
    truth: Mapping[tuple[str, int], np.ndarray],
    *,
    min_area_px: float = 20.0,
) -> AveragePrecision:
    """Mask and box AP of a run's detections in the frames of ``truth`` (module docstring;
    the parameters are those of :func:`detection_frames`)."""
    return score(detection_frames(detections, truth, min_area_px=min_area_px))


def tracking_objects(
    projections: pd.DataFrame, poses: pd.DataFrame, *, min_area_px: float = 20.0
) -> pd.DataFrame:
    """True (fragment, frame) rows counted in every camera, with the true position and velocity."""
    truth = counted_truth(projections, min_area_px)
    n_cameras = projections["camera_id"].nunique()
    seen = truth.groupby(["fragment_id", "frame"])["camera_id"].nunique()
    both = seen[seen >= n_cameras].index
    keyed = poses.set_index(["fragment_id", "frame"])
    return keyed.loc[keyed.index.intersection(both)].reset_index()


def _accumulate(
    tracks: pd.DataFrame,
    objects: pd.DataFrame,
    diameters_mm: dict[int, float],
    gate_mm: float,
) -> tuple[mm.MOTAccumulator, dict[int, int]]:
    accumulator = mm.MOTAccumulator(auto_id=False)
    track_rows = dict(list(tracks.groupby("frame")))
    object_rows = dict(list(objects.groupby("frame")))
    votes: dict[tuple[int, int], int] = {}
    for frame in sorted(set(track_rows) | set(object_rows)):
        truth = object_rows.get(frame)
        hyps = track_rows.get(frame)
        object_ids = [] if truth is None else truth["fragment_id"].astype(int).tolist()
        hyp_ids = [] if hyps is None else hyps["track_id"].astype(int).tolist()
        if object_ids and hyp_ids:
            a = truth[_TRUE_POSITION].to_numpy(np.float64)
            b = hyps[_FILTERED].to_numpy(np.float64)
            distance = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
            gates = np.array([max(gate_mm, 0.5 * diameters_mm.get(i, 0.0)) for i in object_ids])
            distance = np.where(distance <= gates[:, None], distance, np.nan)
            rows_i, cols_i = linear_sum_assignment(np.nan_to_num(distance, nan=1e9))
            for r, c in zip(rows_i, cols_i, strict=True):
                if np.isfinite(distance[r, c]):
                    key = (object_ids[r], hyp_ids[c])
                    votes[key] = votes.get(key, 0) + 1
        else:
            distance = np.empty((len(object_ids), len(hyp_ids)))
        accumulator.update(object_ids, hyp_ids, distance, frameid=int(frame))
    owner: dict[int, int] = {}
    best: dict[int, int] = {}
    for (fragment_id, track_id), count in votes.items():
        if count > best.get(fragment_id, 0):
            best[fragment_id], owner[fragment_id] = count, track_id
    return accumulator, owner


def _fragment_motion(
    rows: pd.DataFrame, truth: pd.DataFrame, diameter_mm: float, gravity_mm_s2: np.ndarray
) -> dict[str, float]:
    error = rows[_POSITION].to_numpy(np.float64) - truth[_TRUE_POSITION].to_numpy(np.float64)
    t = rows["t_s"].to_numpy(np.float64)
    design = np.column_stack([np.ones_like(t), t - t.mean()])
    coefficients, *_ = np.linalg.lstsq(design, error, rcond=None)
    residual = error - design @ coefficients
    velocity = rows[_VELOCITY].to_numpy(np.float64)
    true_velocity = truth[_TRUE_VELOCITY].to_numpy(np.float64)
    speed = np.linalg.norm(velocity, axis=1)
    true_speed = np.linalg.norm(true_velocity, axis=1)
    cosine = np.sum(velocity * true_velocity, axis=1) / np.maximum(speed * true_speed, 1e-12)
    flight = rows[_FLIGHT].to_numpy(np.float64)
    flight_error = np.linalg.norm(flight - true_velocity, axis=1) / true_speed
    out = {
        "frames": float(len(rows)),
        "velocity_vector_error_pct": float(
            100.0 * np.median(np.linalg.norm(velocity - true_velocity, axis=1) / true_speed)
        ),
        "flight_velocity_error_pct": float(100.0 * np.median(flight_error))
        if np.all(np.isfinite(flight))
        else float("nan"),
        "flight_speed_error_pct": float(
            100.0 * np.mean(np.abs(np.linalg.norm(flight, axis=1) / true_speed - 1.0))
        )
        if np.all(np.isfinite(flight))
        else float("nan"),
        "position_rmse_mm": float(np.sqrt(np.mean(np.sum(error**2, axis=1)))),
        "position_jitter_mm": float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))),
        "centroid_offset_mm": float(np.linalg.norm(error.mean(axis=0))),
        "centroid_offset_pct": float(100.0 * np.linalg.norm(error.mean(axis=0)) / diameter_mm),
        "velocity_error_pct": float(100.0 * np.mean(np.abs(speed / true_speed - 1.0))),
        "direction_error_deg": float(np.degrees(np.mean(np.arccos(np.clip(cosine, -1, 1))))),
        "gravity_error_pct": float("nan"),
    }
    if len(rows) >= 5:
        acceleration, _ = fit_acceleration(t, rows[_CENTRE].to_numpy(np.float64))
        out["gravity_error_pct"] = float(
            100.0 * np.linalg.norm(acceleration - gravity_mm_s2) / np.linalg.norm(gravity_mm_s2)
        )
    return out


def _launch(
    results: pd.DataFrame, track_id: int, poses: pd.DataFrame, fragment_id: int
) -> dict[str, float]:
    """Launch velocity error (% of the true speed) and its components' z-scores."""
    row = results[results["track_id"] == track_id]
    nan = {"launch_velocity_error_pct": float("nan"), "launch_z_max": float("nan")}
    if row.empty or not np.all(np.isfinite(row[_LAUNCH].to_numpy(np.float64))):
        return nan
    truth = poses[poses["fragment_id"] == fragment_id]
    at = truth.iloc[int(np.argmin(np.abs(truth["t_s"].to_numpy() - row["launch_t_s"].iloc[0])))]
    true_velocity = at[_TRUE_VELOCITY].to_numpy(np.float64)
    error = row[_LAUNCH].to_numpy(np.float64)[0] - true_velocity
    sigma = row[_LAUNCH_SIGMA].to_numpy(np.float64)[0]
    return {
        "launch_velocity_error_pct": float(
            100.0 * np.linalg.norm(error) / np.linalg.norm(true_velocity)
        ),
        "launch_z_max": float(np.max(np.abs(error) / np.maximum(sigma, 1e-12))),
    }


@dataclass(frozen=True)
class TrackingEvaluation:
    """MOT accumulator (for pooling), per-fragment motion figures and the track owners."""

    accumulator: mm.MOTAccumulator
    fragments: pd.DataFrame
    owner: dict[int, int]


def evaluate_tracking(
    tracks: pd.DataFrame,
    poses: pd.DataFrame,
    projections: pd.DataFrame,
    fragments: pd.DataFrame,
    gravity_mm_s2: Iterable[float],
    *,
    min_area_px: float = 20.0,
    gate_mm: float = 2.0,
    results: pd.DataFrame | None = None,
) -> TrackingEvaluation:
    """MOT events and per-fragment motion figures of one experiment (module docstring).

    With ``results`` (the run's fragments table), also each fragment's launch velocity
    against the truth at its launch time: the vector error and whether every component lies
    within 2 standard uncertainties.
    """
    gravity = np.asarray(list(gravity_mm_s2), dtype=np.float64)
    if gravity.shape != (3,):
        raise InputError(f"is {gravity}", field="gravity_mm_s2", expected="3 numbers")
    diameters = dict(
        zip(
            fragments["fragment_id"].astype(int),
            fragments["equivalent_diameter_mm"].astype(float),
            strict=True,
        )
    )
    objects = tracking_objects(projections, poses, min_area_px=min_area_px)
    accumulator, owner = _accumulate(tracks, objects, diameters, gate_mm)
    keyed = objects.set_index(["fragment_id", "frame"])
    lines = []
    for fragment_id in sorted(objects["fragment_id"].astype(int).unique()):
        line: dict[str, float] = {"fragment_id": fragment_id, "track_id": -1}
        track_id = owner.get(fragment_id)
        if track_id is not None:
            rows = tracks[(tracks["track_id"] == track_id) & (tracks["status"] == "measured")]
            rows = rows[[(fragment_id, f) in keyed.index for f in rows["frame"]]]
            rows = rows[np.all(np.isfinite(rows[_POSITION + _VELOCITY].to_numpy()), axis=1)]
            if len(rows) >= 2:
                truth = keyed.loc[[(fragment_id, int(f)) for f in rows["frame"]]]
                line["track_id"] = track_id
                line.update(_fragment_motion(rows, truth, diameters[fragment_id], gravity))
                if results is not None:
                    line.update(_launch(results, track_id, poses, fragment_id))
        lines.append(line)
    return TrackingEvaluation(accumulator, pd.DataFrame(lines), owner)


def mot_summary(accumulators: list[mm.MOTAccumulator], names: list[str]) -> pd.DataFrame:
    """MOTA, IDF1 and identity switches per accumulator and pooled (row ``OVERALL``)."""
    metrics = mm.metrics.create()
    return metrics.compute_many(
        accumulators,
        metrics=["mota", "idf1", "num_switches", "num_objects", "num_false_positives"],
        names=names,
        generate_overall=True,
    )


def summarize_fragments(per_fragment: pd.DataFrame) -> dict[str, float]:
    """Pooled motion figures over fragments (RMS for errors, medians for offsets)."""
    if per_fragment.empty or "position_rmse_mm" not in per_fragment:
        return {
            key: float("nan")
            for key in (
                "position_rmse_mm",
                "position_jitter_mm",
                "centroid_offset_pct",
                "velocity_error_pct",
                "direction_error_deg",
                "gravity_error_pct",
                "velocity_vector_error_pct",
                "flight_velocity_error_pct",
                "flight_speed_error_pct",
                "launch_velocity_error_pct",
                "launch_within_2_sigma",
            )
        }
    done = per_fragment.dropna(subset=["position_rmse_mm"])
    weights = done["frames"].to_numpy(np.float64)

    def weighted_rms(column: str) -> float:
        values = done[column].to_numpy(np.float64)
        return float(np.sqrt(np.sum(weights * values**2) / np.sum(weights)))

    return {
        "position_rmse_mm": weighted_rms("position_rmse_mm"),
        "position_jitter_mm": weighted_rms("position_jitter_mm"),
        "centroid_offset_pct": float(np.median(done["centroid_offset_pct"])),
        "velocity_error_pct": float(np.average(done["velocity_error_pct"], weights=weights)),
        "direction_error_deg": float(np.average(done["direction_error_deg"], weights=weights)),
        "gravity_error_pct": float(np.nanmedian(done["gravity_error_pct"]))
        if done["gravity_error_pct"].notna().any()
        else float("nan"),
        **{
            name: _median(done, name)
            for name in (
                "velocity_vector_error_pct",
                "flight_velocity_error_pct",
                "flight_speed_error_pct",
                "launch_velocity_error_pct",
            )
        },
        "launch_within_2_sigma": float(np.mean(done["launch_z_max"].dropna() <= 2.0))
        if "launch_z_max" in done and done["launch_z_max"].notna().any()
        else float("nan"),
    }


def _median(frame: pd.DataFrame, column: str) -> float:
    """The median of a column over fragments (NaN when absent or all NaN)."""
    if column not in frame or not frame[column].notna().any():
        return float("nan")
    return float(np.nanmedian(frame[column]))


def shape_pairs(
    fragments: pd.DataFrame, gt_fragments: pd.DataFrame, owner: dict[int, int]
) -> pd.DataFrame:
    """The run's fragment rows next to the true fragment each track carries.

    ``owner`` maps a true fragment id to its main track (:class:`TrackingEvaluation`); the
    result has the FRAGMENTS columns plus ``fragment_id`` and ``true_volume_mm3``.
    """
    by_track = {track: fragment for fragment, track in owner.items()}
    rows = fragments[fragments["track_id"].isin(list(by_track))].copy()
    rows["fragment_id"] = [by_track[int(t)] for t in rows["track_id"]]
    truth = gt_fragments.set_index("fragment_id")["volume_mm3"]
    rows["true_volume_mm3"] = [float(truth.loc[f]) for f in rows["fragment_id"]]
    return rows.reset_index(drop=True)


def quaternion_to_rotation(qw: float, qx: float, qy: float, qz: float) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (w, x, y, z)."""
    q = np.array([qw, qx, qy, qz], dtype=np.float64)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def mesh_agreement(
    hull_mesh: object,
    hull_origin_rig_mm: np.ndarray,
    true_mesh: object,
    rig_from_object: np.ndarray,
) -> tuple[float, float]:
    """Voxel-free volume IoU and Chamfer distance (mm) of a hull and the true mesh, in the rig.

    Parameters
    ----------
    hull_mesh : trimesh.Trimesh
        The hull in its object frame (mm): ``x_rig = x + hull_origin_rig_mm``.
    hull_origin_rig_mm : (3,) ndarray
        The track position of the hull's reference frame.
    true_mesh : trimesh.Trimesh
        The true mesh in its object frame (mm).
    rig_from_object : (4, 4) ndarray
        The true pose at the reference frame.
    """
    from fragtrack.shape.metrics import chamfer_distance, volume_iou

    hull = hull_mesh.copy()  # type: ignore[attr-defined]
    hull.apply_translation(np.asarray(hull_origin_rig_mm, dtype=np.float64))
    truth = true_mesh.copy()  # type: ignore[attr-defined]
    truth.apply_transform(np.asarray(rig_from_object, dtype=np.float64))
    try:
        iou = volume_iou(hull, truth)
    except InputError:  # a stored mesh that is not closed has no volume to compare
        iou = float("nan")
    return iou, chamfer_distance(hull, truth, samples=2000)
