"""Spatial intersection of two viewing rays, with residuals.

The rays are those of the distorted detection centroids through :func:`fragtrack.camera.unproject`
(undistorted, in the rig frame). The 3D point is the midpoint of the rays' common perpendicular,
the least-squares point closest to both rays; its residuals are the length of that perpendicular
(``ray_distance_mm``) and the reprojection error in each camera. Rays that are nearly parallel
(angle below ``min_ray_angle_deg``) give no point (NaN, status ``parallel_rays``) rather than a
point far away along the rays; a point behind either camera is flagged ``behind_camera``.

Silhouette centroids of two views are not projections of one 3D point: for an irregular
fragment the triangulated point is off the true centre of mass by a constant amount for a
non-rotating fragment (measured in ``benchmarks/RESULTS.md``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fragtrack import camera as cam
from fragtrack.errors import InputError
from fragtrack.records import Camera
from fragtrack.schema import POINTS, conform, empty

DEFAULT_MIN_RAY_ANGLE_DEG = 2.0


def intersect_rays(
    origin_a: np.ndarray,
    directions_a: np.ndarray,
    origin_b: np.ndarray,
    directions_b: np.ndarray,
    *,
    min_ray_angle_deg: float = DEFAULT_MIN_RAY_ANGLE_DEG,
) -> dict[str, np.ndarray]:
    """Midpoints of the common perpendiculars of N ray pairs.

    Parameters
    ----------
    origin_a, origin_b : (3,) or (N, 3) ndarray
        Ray origins (mm).
    directions_a, directions_b : (N, 3) ndarray
        Ray directions (need not be unit).
    min_ray_angle_deg : float
        Pairs whose rays meet at a smaller angle get NaN points and ``parallel`` True.

    Returns
    -------
    dict
        ``points`` (N, 3), ``distance`` (N,) length of the common perpendicular, ``angle_deg``
        (N,), ``depth_a`` and ``depth_b`` (N,) the ray parameters of the closest points (mm
        along the unit directions; ≤ 0 means behind the origin), ``parallel`` (N,) bool.
    """
    da = np.atleast_2d(np.asarray(directions_a, dtype=np.float64))
    db = np.atleast_2d(np.asarray(directions_b, dtype=np.float64))
    if da.shape != db.shape or da.shape[1:] != (3,):
        raise InputError(
            f"have shapes {da.shape} and {db.shape}",
            field="directions_a, directions_b",
            expected="two (N, 3) arrays",
        )
    da = da / np.linalg.norm(da, axis=1, keepdims=True)
    db = db / np.linalg.norm(db, axis=1, keepdims=True)
    oa = np.broadcast_to(np.asarray(origin_a, dtype=np.float64), da.shape)
    ob = np.broadcast_to(np.asarray(origin_b, dtype=np.float64), db.shape)
    w0 = oa - ob
    b = np.einsum("ij,ij->i", da, db)
    d = np.einsum("ij,ij->i", da, w0)
    e = np.einsum("ij,ij->i", db, w0)
    sin2 = 1.0 - b * b
    angle_deg = np.degrees(np.arccos(np.clip(np.abs(b), 0.0, 1.0)))
    parallel = angle_deg < min_ray_angle_deg
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(parallel, np.nan, (b * e - d) / sin2)
        t = np.where(parallel, np.nan, (e - b * d) / sin2)
    pa = oa + s[:, None] * da
    pb = ob + t[:, None] * db
    return {
        "points": 0.5 * (pa + pb),
        "distance": np.linalg.norm(pa - pb, axis=1),
        "angle_deg": angle_deg,
        "depth_a": s,
        "depth_b": t,
        "parallel": parallel,
    }


def triangulate_pixels(
    cam_a: Camera,
    uv_a: np.ndarray,
    cam_b: Camera,
    uv_b: np.ndarray,
    *,
    min_ray_angle_deg: float = DEFAULT_MIN_RAY_ANGLE_DEG,
) -> dict[str, np.ndarray]:
    """Triangulate N pairs of distorted pixels; :func:`intersect_rays` plus reprojection.

    Parameters
    ----------
    cam_a, cam_b : Camera
    uv_a, uv_b : (N, 2) ndarray
        Distorted pixel coordinates of the same N points in each camera.

    Returns
    -------
    dict
        The keys of :func:`intersect_rays` and ``reprojection_a``, ``reprojection_b`` (N,)
        pixel distances between the projected point and the given pixels.
    """
    uv_a = np.asarray(uv_a, dtype=np.float64).reshape(-1, 2)
    uv_b = np.asarray(uv_b, dtype=np.float64).reshape(-1, 2)
    if len(uv_a) != len(uv_b):
        raise InputError(
            f"have {len(uv_a)} and {len(uv_b)} points", field="uv_a, uv_b", expected="equal counts"
        )
    origin_a, directions_a = cam.unproject(cam_a, uv_a)
    origin_b, directions_b = cam.unproject(cam_b, uv_b)
    result = intersect_rays(
        origin_a, directions_a, origin_b, directions_b, min_ray_angle_deg=min_ray_angle_deg
    )
    for name, camera, uv in (("reprojection_a", cam_a, uv_a), ("reprojection_b", cam_b, uv_b)):
        error = np.full(len(uv), np.nan)
        ok = np.all(np.isfinite(result["points"]), axis=1)
        if ok.any():
            error[ok] = np.linalg.norm(cam.project(camera, result["points"][ok]) - uv[ok], axis=1)
        result[name] = error
    return result


def triangulate_matches(
    matches: pd.DataFrame,
    detections: pd.DataFrame,
    cam_a: Camera,
    cam_b: Camera,
    *,
    min_ray_angle_deg: float = DEFAULT_MIN_RAY_ANGLE_DEG,
) -> pd.DataFrame:
    """One 3D point per two-view match.

    Parameters
    ----------
    matches : pandas.DataFrame
        The :data:`~fragtrack.schema.MATCHES` table; single-view rows are skipped. The
        centroids triangulated are its ``u_*_px, v_*_px`` columns.
    detections : pandas.DataFrame
        The detections table the matches refer to (keys camera_id, frame, detection_id),
        checked to hold every detection referred to.
    cam_a, cam_b : Camera
        The cameras named ``camera_id_a`` and ``camera_id_b`` of the matches.

    Returns
    -------
    pandas.DataFrame
        The :data:`~fragtrack.schema.POINTS` table, in the order of the matches.
    """
    pairs = matches[(matches["detection_id_a"] >= 0) & (matches["detection_id_b"] >= 0)]
    if len(pairs) == 0:
        return empty(POINTS)
    for column, camera in (("camera_id_a", cam_a), ("camera_id_b", cam_b)):
        other = set(pairs[column].unique()) - {camera.camera_id}
        if other:
            raise InputError(
                f"names cameras {sorted(other)}", field=column, expected=camera.camera_id
            )
    # The centroids to triangulate are in the matches (for a split row, one is the centroid of
    # part of a merged blob); the detections must still hold what the matches refer to.
    keyed = detections.set_index(["camera_id", "frame", "detection_id"]).index
    uv = {}
    for side, camera in (("a", cam_a), ("b", cam_b)):
        keys = pd.MultiIndex.from_arrays(
            [
                np.full(len(pairs), camera.camera_id),
                pairs["frame"].to_numpy(),
                pairs[f"detection_id_{side}"].to_numpy(),
            ]
        )
        missing = ~keys.isin(keyed)
        if missing.any():
            raise InputError(
                f"{int(missing.sum())} matches refer to detections of camera "
                f"'{camera.camera_id}' that are not in the detections table",
                field=f"detection_id_{side}",
            )
        uv[side] = pairs[[f"u_{side}_px", f"v_{side}_px"]].to_numpy(np.float64)
    result = triangulate_pixels(cam_a, uv["a"], cam_b, uv["b"], min_ray_angle_deg=min_ray_angle_deg)
    behind = ~result["parallel"] & ((result["depth_a"] <= 0) | (result["depth_b"] <= 0))
    status = np.where(result["parallel"], "parallel_rays", np.where(behind, "behind_camera", "ok"))
    points = result["points"]
    frame = pd.DataFrame(
        {
            "experiment_id": pairs["experiment_id"].to_numpy(),
            "frame": pairs["frame"].to_numpy(),
            "t_s": pairs["t_s"].to_numpy(),
            "camera_id_a": pairs["camera_id_a"].to_numpy(),
            "detection_id_a": pairs["detection_id_a"].to_numpy(),
            "camera_id_b": pairs["camera_id_b"].to_numpy(),
            "detection_id_b": pairs["detection_id_b"].to_numpy(),
            "x_mm": points[:, 0],
            "y_mm": points[:, 1],
            "z_mm": points[:, 2],
            "ray_distance_mm": result["distance"],
            "reprojection_a_px": result["reprojection_a"],
            "reprojection_b_px": result["reprojection_b"],
            "ray_angle_deg": result["angle_deg"],
            "match_status": pairs["status"].to_numpy(),
            "status": status,
        }
    )
    return conform(frame, POINTS)
