"""One fragment from its track: the contours of both views, the hull, volume, mass, motion.

This is the glue between the tracking tables and :mod:`fragtrack.shape`: it gathers, for one
track, the sub-pixel contour of each camera's detection in every measured frame and the
track's smoothed position, builds the hull (:func:`fragtrack.shape.hull.fragment_hull`),
estimates the volume (:func:`fragtrack.shape.volume.estimate_volume`) and fills one row of the
:data:`fragtrack.schema.FRAGMENTS` table.

A contour is used only where the detection belongs to this fragment alone: rows whose stereo
match was ambiguous or split from a merged blob, and detections that several tracks share in
the same frame, are left out (an occluded or merged silhouette would cut the hull wrongly).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
import trimesh

from fragtrack.config import ShapeConfig
from fragtrack.errors import InputError
from fragtrack.motion import kinetic_energy_j
from fragtrack.records import Camera
from fragtrack.schema import FRAGMENTS
from fragtrack.segmentation.contours import contour_from_flat
from fragtrack.shape.hull import fragment_hull
from fragtrack.shape.prior import ShapePrior
from fragtrack.shape.volume import estimate_volume, fragment_properties

_SMOOTH = ["x_smooth_mm", "y_smooth_mm", "z_smooth_mm"]
_FILTERED = ["x_mm", "y_mm", "z_mm"]
_VELOCITY = ["vx_smooth_mm_s", "vy_smooth_mm_s", "vz_smooth_mm_s"]


@dataclass(frozen=True, eq=False)
class FragmentInputs:
    """What the shape stage needs of one track.

    Attributes
    ----------
    contours_by_frame : mapping of int to mapping of str to (N, 2) ndarray
        Per measured frame, per camera id, the detection's distorted sub-pixel contour (px).
    positions_mm : mapping of int to (3,) ndarray
        The track's smoothed position per frame (rig frame, mm).
    speed_mm_s : float
        Mean smoothed speed over the measured frames (NaN when unknown).
    excluded_frames : int
        Measured frames left out because a contour was shared or ambiguous.
    """

    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]]
    positions_mm: Mapping[int, np.ndarray]
    speed_mm_s: float
    excluded_frames: int


def _exclusive_detections(tracks: pd.DataFrame, column: str) -> set[tuple[int, int]]:
    """(frame, detection id) pairs that exactly one track uses in that frame."""
    used = tracks[tracks[column] >= 0].groupby(["frame", column]).size()
    return {(int(f), int(d)) for (f, d), n in used.items() if n == 1}


def fragment_inputs(
    track_id: int,
    tracks: pd.DataFrame,
    detections: pd.DataFrame,
    points: pd.DataFrame,
    camera_ids: tuple[str, str],
) -> FragmentInputs:
    """Gather the contours and positions of one track (see the module docstring).

    Parameters
    ----------
    track_id : int
        The fragment.
    tracks, detections, points : pandas.DataFrame
        The experiment's TRACKS, DETECTIONS and POINTS tables.
    camera_ids : (str, str)
        Camera a and camera b of the stereo pair (``detection_id_a`` / ``_b``).
    """
    rows = tracks[tracks["track_id"] == track_id]
    if rows.empty:
        raise InputError(f"no track {track_id}", field="track_id", expected="a track of the table")
    measured = rows[rows["status"] == "measured"]
    exclusive = {
        "a": _exclusive_detections(tracks, "detection_id_a"),
        "b": _exclusive_detections(tracks, "detection_id_b"),
    }
    match_status = {
        (int(p.frame), int(p.detection_id_a), int(p.detection_id_b)): str(p.match_status)
        for p in points[["frame", "detection_id_a", "detection_id_b", "match_status"]].itertuples()
    }
    contour_of = {
        (str(d.camera_id), int(d.frame), int(d.detection_id)): d.contour_uv_px
        for d in detections[["camera_id", "frame", "detection_id", "contour_uv_px"]].itertuples()
        if d.camera_id in camera_ids
    }
    positions_source = rows[_SMOOTH].to_numpy(np.float64)
    fallback = rows[_FILTERED].to_numpy(np.float64)
    positions_all = np.where(np.isfinite(positions_source), positions_source, fallback)
    positions = {int(frame): positions_all[i] for i, frame in enumerate(rows["frame"].to_numpy())}
    contours: dict[int, dict[str, np.ndarray]] = {}
    excluded = 0
    for row in measured.itertuples():
        frame, det_a, det_b = int(row.frame), int(row.detection_id_a), int(row.detection_id_b)
        status = match_status.get((frame, det_a, det_b), "matched")
        if status != "matched" or (frame, det_a) not in exclusive["a"]:
            excluded += 1
            continue
        if (frame, det_b) not in exclusive["b"]:
            excluded += 1
            continue
        views = {}
        for camera_id, det in zip(camera_ids, (det_a, det_b), strict=True):
            flat = contour_of.get((camera_id, frame, det))
            if flat is not None:
                contour = contour_from_flat(flat)
                if len(contour) >= 3:
                    views[camera_id] = contour
        if views:
            contours[frame] = views
    velocity = measured[_VELOCITY].to_numpy(np.float64)
    speeds = np.linalg.norm(velocity, axis=1)
    speeds = speeds[np.isfinite(speeds)]
    return FragmentInputs(
        contours_by_frame=contours,
        positions_mm=positions,
        speed_mm_s=float(np.mean(speeds)) if len(speeds) else float("nan"),
        excluded_frames=excluded,
    )


def reconstruct_fragment(
    inputs: FragmentInputs,
    cameras: Mapping[str, Camera],
    density_g_cm3: float,
    *,
    experiment_id: str,
    track_id: int,
    config: ShapeConfig | None = None,
    prior: ShapePrior | None = None,
) -> tuple[dict[str, object], trimesh.Trimesh | None]:
    """The FRAGMENTS row of one fragment and its hull mesh (object frame, mm) or None.

    A fragment without a hull (one view only, degenerate contours) gets its status and reason
    in the row, never an exception.
    """
    config = config or ShapeConfig()
    hull = fragment_hull(inputs.contours_by_frame, cameras, inputs.positions_mm, config)
    estimate = estimate_volume(hull, prior)
    row: dict[str, object] = {
        "experiment_id": experiment_id,
        "track_id": int(track_id),
        "method": hull.method,
        "frames_used": len(hull.frames_used),
        "reference_frame": -1 if hull.reference_frame is None else int(hull.reference_frame),
    }
    row.update(fragment_properties(hull.mesh if hull.ok else None, density_g_cm3, estimate))
    mass = row["mass_g"]
    row["speed_mm_s"] = inputs.speed_mm_s
    row["kinetic_energy_j"] = (
        float(kinetic_energy_j(mass, inputs.speed_mm_s))
        if np.isfinite(float(mass)) and np.isfinite(inputs.speed_mm_s)  # type: ignore[arg-type]
        else float("nan")
    )
    row["mesh_file"] = f"meshes/{int(track_id)}.glb" if hull.ok else ""
    return row, (hull.mesh if hull.ok else None)


def failed_row(
    experiment_id: str, track_id: int, density_g_cm3: float, error: str, method: str
) -> dict[str, object]:
    """A FRAGMENTS row for a fragment whose reconstruction raised (status ``failed``)."""
    row: dict[str, object] = {
        name: float("nan") for name, dtype in FRAGMENTS.dtypes.items() if dtype == "float64"
    }
    row.update(
        experiment_id=experiment_id,
        track_id=int(track_id),
        status="failed",
        error=error,
        method=method,
        frames_used=0,
        reference_frame=-1,
        density_g_cm3=float(density_g_cm3),
        prior_version=0,
        prior_extrapolated=False,
        mesh_file="",
    )
    return row
