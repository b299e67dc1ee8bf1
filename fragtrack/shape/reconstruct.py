"""One fragment from its track: the contours of both views, the hull, volume, mass, motion.

This is the glue between the tracking tables and :mod:`fragtrack.shape`: it gathers, for one
track, the sub-pixel contour of each camera's detection in every measured frame and the
track's smoothed position, builds the hull (:func:`fragtrack.shape.hull.fragment_hull`),
estimates the volume (:func:`fragtrack.shape.volume.estimate_volume`) and fills one row of the
:data:`fragtrack.schema.FRAGMENTS` table.

A contour is used only where the silhouette is whole in both views and belongs to this
fragment alone (an occluded, merged or partial silhouette would cut the hull below the true
volume). A frame is left out when, in either camera:

- the stereo match was ambiguous or split from a merged blob (``match_status``);
- several tracks share the detection in that frame;
- the detection touches the image border (``touches_border``);
- its region overlaps, lies inside or comes within ``contact_px`` of another detection's in
  the same image: a fragment split by segmentation, a bright spot inside another fragment's
  silhouette, or two fragments in contact, whose outline is then not the fragment's own. (A
  spot nested inside the silhouette, clear of its outline, leaves that outline whole.)

The hull (:func:`fragtrack.shape.hull.screen_frames`) then also leaves out frames whose
silhouette area is inconsistent with the track's other frames.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import cv2
import numpy as np
import pandas as pd
import trimesh

from fragtrack.config import ShapeConfig
from fragtrack.errors import InputError
from fragtrack.records import Camera
from fragtrack.schema import FRAGMENTS
from fragtrack.segmentation.contours import contour_from_flat
from fragtrack.shape.hull import HullResult, fragment_hull
from fragtrack.shape.prior import ShapePrior
from fragtrack.shape.rotating.spin import spin_columns
from fragtrack.shape.volume import estimate_volume, fragment_properties
from fragtrack.tracking.motion import kinetic_energy_j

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
        Measured frames left out because a silhouette was not whole (see the module docstring).
    exclusions : mapping of str to int
        Left-out frames per reason (``"match"``, ``"shared"``, ``"border"``, ``"contact"``);
        a frame counts once, for the first reason found.
    """

    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]]
    positions_mm: Mapping[int, np.ndarray]
    speed_mm_s: float
    excluded_frames: int
    exclusions: Mapping[str, int] = field(default_factory=dict)


def _exclusive_detections(tracks: pd.DataFrame, column: str) -> set[tuple[int, int]]:
    """(frame, detection id) pairs that exactly one track uses in that frame."""
    used = tracks[tracks[column] >= 0].groupby(["frame", column]).size()
    return {(int(f), int(d)) for (f, d), n in used.items() if n == 1}


def _region(contour: np.ndarray, origin: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Boolean (H, W) mask of a contour's interior on a canvas whose (0, 0) is ``origin``."""
    mask = np.zeros(shape, dtype=np.uint8)
    if len(contour) >= 3:
        cv2.fillPoly(mask, [np.round(contour - origin).astype(np.int32)], 1)
    return mask.astype(bool)


def in_contact(contour: np.ndarray, other: np.ndarray, contact_px: float) -> bool:
    """Whether ``contour``'s region overlaps ``other``'s, lies inside it, or comes within
    ``contact_px`` (pixels) of it. An ``other`` that lies wholly inside ``contour`` (a spot
    detected apart within a silhouette) leaves ``contour``'s outline whole: not in contact.

    Parameters
    ----------
    contour, other : (N, 2), (M, 2) ndarray
        Contours ``(u, v)`` in the same image.
    contact_px : float
        Gap (≥ 0) below which two regions count as touching.
    """
    if len(contour) < 3 or len(other) < 3:
        return False
    reach = int(np.ceil(contact_px)) + 1
    low = np.maximum(contour.min(axis=0), other.min(axis=0)) - reach
    high = np.minimum(contour.max(axis=0), other.max(axis=0)) + reach
    if np.any(high < low):
        return False  # bounding boxes apart by more than the contact distance
    origin = np.floor(np.minimum(contour.min(axis=0), other.min(axis=0))) - reach
    top = np.ceil(np.maximum(contour.max(axis=0), other.max(axis=0))) + reach
    shape = (int(top[1] - origin[1]) + 1, int(top[0] - origin[0]) + 1)
    mine = _region(contour, origin, shape)
    theirs = _region(other, origin, shape)
    if np.any(theirs) and not np.any(
        theirs & ~cv2.erode(mine.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    ):
        return False  # other nested inside, clear of the outline
    if contact_px > 0:
        size = 2 * int(np.ceil(contact_px)) + 1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        mine = cv2.dilate(mine.astype(np.uint8), kernel).astype(bool)
    return bool(np.any(mine & theirs))


def fragment_inputs(
    track_id: int,
    tracks: pd.DataFrame,
    detections: pd.DataFrame,
    points: pd.DataFrame,
    camera_ids: tuple[str, str],
    *,
    contact_px: float = 1.0,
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
    contact_px : float
        A detection whose region comes this close (pixels) to another detection's in the same
        image, or overlaps it, is not a whole silhouette.
    """
    if not np.isfinite(contact_px) or contact_px < 0:
        raise InputError(f"is {contact_px}", field="contact_px", expected="≥ 0 pixels")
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
    columns = ["camera_id", "frame", "detection_id", "contour_uv_px", "touches_border"]
    frames_of_track = set(measured["frame"].astype(int))
    in_frames = detections[
        detections["camera_id"].isin(camera_ids) & detections["frame"].isin(frames_of_track)
    ]
    contour_of: dict[tuple[str, int, int], np.ndarray] = {}
    on_border: set[tuple[str, int, int]] = set()
    neighbours: dict[tuple[str, int], list[int]] = {}
    for d in in_frames[columns].itertuples():
        key = (str(d.camera_id), int(d.frame), int(d.detection_id))
        contour_of[key] = contour_from_flat(d.contour_uv_px)
        if bool(d.touches_border):
            on_border.add(key)
        neighbours.setdefault(key[:2], []).append(key[2])

    def touches_another(key: tuple[str, int, int]) -> bool:
        contour = contour_of[key]
        return any(
            in_contact(contour, contour_of[(key[0], key[1], other)], contact_px)
            for other in neighbours.get(key[:2], [])
            if other != key[2]
        )

    exclusions = {"match": 0, "shared": 0, "border": 0, "contact": 0}
    positions_source = rows[_SMOOTH].to_numpy(np.float64)
    fallback = rows[_FILTERED].to_numpy(np.float64)
    positions_all = np.where(np.isfinite(positions_source), positions_source, fallback)
    positions = {int(frame): positions_all[i] for i, frame in enumerate(rows["frame"].to_numpy())}
    contours: dict[int, dict[str, np.ndarray]] = {}
    for row in measured.itertuples():
        frame, det_a, det_b = int(row.frame), int(row.detection_id_a), int(row.detection_id_b)
        keys = [(cid, frame, det) for cid, det in zip(camera_ids, (det_a, det_b), strict=True)]
        present = [key for key in keys if key[2] >= 0 and key in contour_of]
        if match_status.get((frame, det_a, det_b), "matched") != "matched":
            reason = "match"
        elif (frame, det_a) not in exclusive["a"] or (frame, det_b) not in exclusive["b"]:
            reason = "shared"
        elif any(key in on_border for key in present):
            reason = "border"
        elif any(touches_another(key) for key in present):
            reason = "contact"
        else:
            reason = ""
        if reason:
            exclusions[reason] += 1
            continue
        views = {key[0]: contour_of[key] for key in present if len(contour_of[key]) >= 3}
        if views:
            contours[frame] = views
    velocity = measured[_VELOCITY].to_numpy(np.float64)
    speeds = np.linalg.norm(velocity, axis=1)
    speeds = speeds[np.isfinite(speeds)]
    return FragmentInputs(
        contours_by_frame=contours,
        positions_mm=positions,
        speed_mm_s=float(np.mean(speeds)) if len(speeds) else float("nan"),
        excluded_frames=sum(exclusions.values()),
        exclusions=exclusions,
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
    hull: HullResult | None = None,
) -> tuple[dict[str, object], trimesh.Trimesh | None]:
    """The FRAGMENTS row of one fragment and its hull mesh (object frame, mm) or None.

    A fragment without a hull (one view only, degenerate contours) gets its status and reason
    in the row, never an exception. ``hull``: one built already (else from ``inputs``).
    """
    config = config or ShapeConfig()
    if hull is None:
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
    row.update(spin_columns(None))
    row["rotation_note"] = ""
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
        spin_source="",
        rotation_note="",
    )
    return row
