"""Is a fragment turning? Ask whether one rigid, non-turning body explains all its views.

The hull of several instants of a track (the intersection of every instant's viewing cones,
each placed at the track's position) holds a body that does not turn. Such a hull projects,
in every view it was cut from, onto that view's whole silhouette: it lies in each cone, and
the body lies in it. If the fragment turned between the instants, the cones of different
orientations cut each other and the hull comes out smaller than some silhouette. The test
needs nothing but the geometry the hull already has, and perspective (the viewpoint changing
along the track) is part of it, so a fragment that only moves is never taken for turning.

A view's shortfall is measured against what a contour error of one pixel band could explain:
``perimeter × pixel_band_px / area`` of its silhouette.
"""

from __future__ import annotations

from collections.abc import Mapping

import manifold3d
import numpy as np
import trimesh

from fragtrack.camera import pixels_to_normalized, rig_to_camera
from fragtrack.config import ShapeConfig
from fragtrack.records import Camera
from fragtrack.shape.hull import HullResult, fragment_hull


def _area(contour: np.ndarray) -> float:
    x, y = contour[:, 0], contour[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _perimeter(contour: np.ndarray) -> float:
    closed = np.vstack([contour, contour[:1]])
    return float(np.sum(np.linalg.norm(np.diff(closed, axis=0), axis=1)))


def projected_area(mesh: trimesh.Trimesh, camera: Camera, position_mm: np.ndarray) -> float:
    """Area of a closed mesh's silhouette (placed at ``position_mm``) in the camera's
    undistorted normalized image plane.

    The map ``(x, y, z) → (x/z, y/z, −1/z)`` of camera coordinates is projective: it keeps
    the mesh closed and its faces planar, and takes the viewing rays to parallel lines, so the
    perspective silhouette is the mapped solid's orthographic shadow (manifold3d's
    ``project``).
    """
    camera_mm = rig_to_camera(camera, mesh.vertices + np.asarray(position_mm, np.float64))
    depth = camera_mm[:, 2]
    if np.any(depth <= 0):
        return float("nan")
    mapped = np.column_stack([camera_mm[:, 0] / depth, camera_mm[:, 1] / depth, -1.0 / depth])
    solid = manifold3d.Manifold(
        manifold3d.Mesh(
            vert_properties=mapped.astype(np.float32), tri_verts=mesh.faces.astype(np.uint32)
        )
    )
    return float(solid.project().area())


def rigid_margin(
    hull: HullResult,
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    cameras: Mapping[str, Camera],
    pixel_band_px: float,
) -> float:
    """How well one non-turning body explains the views a hull was cut from.

    Parameters
    ----------
    hull : HullResult
        A hull of several instants (:func:`fragtrack.shape.hull.fragment_hull`), ``ok``.
    contours_by_frame : mapping of int to mapping of str to (N, 2) ndarray
        The silhouettes it was cut from (pixels).
    positions_mm : mapping of int to (3,) ndarray
        The track's positions it was placed at (rig frame).
    cameras : mapping of str to Camera
    pixel_band_px : float
        The contours' uncertainty (``shape.pixel_band_px``).

    Returns
    -------
    float
        The smallest, over the views, of ``projected area / silhouette area − 1`` plus that
        view's pixel-band fraction: negative when some silhouette is not explained (the
        fragment turned); ``inf`` for a hull of one instant (nothing to compare).
    """
    if not hull.ok or hull.mesh is None or len(hull.frames_used) < 2:
        return float("inf")
    frames = list(hull.frames_used)
    identity = np.broadcast_to(np.eye(3), (len(frames), 3, 3))
    centres = np.stack([np.asarray(positions_mm[f], np.float64) for f in frames])
    return pose_margin(
        hull.mesh, frames, identity, centres, contours_by_frame, cameras, pixel_band_px
    )


def pose_margin(
    mesh: trimesh.Trimesh,
    frames: list[int],
    rig_from_object: np.ndarray,
    centres_mm: np.ndarray,
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    cameras: Mapping[str, Camera],
    pixel_band_px: float,
) -> float:
    """How well one rigid body, posed per frame, explains the silhouettes of those frames.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed mesh in the object frame (mm).
    frames : list of int
    rig_from_object : (N, 3, 3) ndarray
        The body's orientation in each frame.
    centres_mm : (N, 3) ndarray
        The object frame's origin in each frame (rig frame).
    contours_by_frame, cameras, pixel_band_px
        As for :func:`rigid_margin`.

    Returns
    -------
    float
        The smallest, over the views, of ``projected area / silhouette area − 1`` plus that
        view's pixel-band fraction (``inf`` without a view to compare).
    """
    margins = []
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    for k, frame in enumerate(frames):
        posed = trimesh.Trimesh(vertices @ rig_from_object[k].T, mesh.faces, process=False)
        for camera_id, contour in contours_by_frame.get(frame, {}).items():
            if camera_id not in cameras:
                continue
            contour = np.asarray(contour, dtype=np.float64)
            area_px = _area(contour)
            camera = cameras[camera_id]
            area = _area(pixels_to_normalized(camera, contour))
            shadow = projected_area(posed, camera, centres_mm[k])
            if area_px <= 0 or area <= 0 or not np.isfinite(shadow):
                continue
            band = _perimeter(contour) * pixel_band_px / area_px
            margins.append(shadow / area - 1.0 + band)
    return float(min(margins)) if margins else float("inf")


def area_screened(hull: HullResult) -> bool:
    """Whether the hull's frame screening left out frames for their silhouette area while it
    kept fewer than two: what a fast turn does (so do partial silhouettes), which leaves
    :func:`rigid_margin` nothing to compare."""
    screened = any("area_outlier" in flag for flag in hull.frame_flags.values())
    return screened and len(hull.frames_used) < 2


def instant_frames(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]], count: int
) -> tuple[int, ...]:
    """Up to ``count`` frames with two silhouettes, evenly spaced along the track."""
    frames = sorted(f for f, views in contours_by_frame.items() if len(views) >= 2)
    if len(frames) <= count:
        return tuple(frames)
    picks = np.unique(np.round(np.linspace(0, len(frames) - 1, count)).astype(int))
    return tuple(frames[i] for i in picks)


def smallest_instant_hull(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    cameras: Mapping[str, Camera],
    positions_mm: Mapping[int, np.ndarray],
    frames: tuple[int, ...],
    config: ShapeConfig,
) -> HullResult:
    """The smallest of the one-instant hulls of ``frames``: each is an upper bound on the
    volume whatever the fragment's rotation, so the smallest is the tightest valid one."""
    best: HullResult | None = None
    for frame in frames:
        hull = fragment_hull(
            {frame: contours_by_frame[frame]}, cameras, {frame: positions_mm[frame]}, config
        )
        if hull.ok and (best is None or hull.volume_bound_mm3 < best.volume_bound_mm3):
            best = hull
    if best is None:  # no instant makes a hull alone: the first one says why
        frame = frames[0]
        return fragment_hull(
            {frame: contours_by_frame[frame]}, cameras, {frame: positions_mm[frame]}, config
        )
    return best
