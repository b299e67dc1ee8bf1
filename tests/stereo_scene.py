"""Synthetic two-camera scenes for the stereo, triangulation, tracking and motion tests.

Spheres fly on ballistic trajectories under a gravity vector that is off every rig axis, seen
by the deliberately asymmetric rig of :mod:`tests.fixtures_cameras`. A sphere's silhouette is
computed exactly (the projection of its tangent circle), so that the epipolar-plane extents of
the two views agree exactly; its centroid is the projection of its centre plus Gaussian pixel
noise.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fragtrack import camera as cam
from fragtrack.records import Camera, Rig
from fragtrack.schema import DETECTIONS, POINTS, conform, from_records
from fragtrack.stereo.triangulation import triangulate_pixels
from tests.fixtures_cameras import asymmetric_rig

FPS = 12_500.0
_DIRECTION = np.array([0.12, 0.97, -0.21])
GRAVITY_MM_S2 = 9806.65 * _DIRECTION / np.linalg.norm(_DIRECTION)
CENTER_MM = np.array([0.0, 0.0, 300.0])


def rig() -> Rig:
    return asymmetric_rig()


def sphere_outline(camera: Camera, center: np.ndarray, radius: float, n: int = 72) -> np.ndarray:
    """(n, 2) distorted pixels of the silhouette of a sphere: its tangent circle, projected."""
    c = camera.center_rig_mm
    axis = center - c
    distance = np.linalg.norm(axis)
    axis /= distance
    rim_center = center - axis * radius**2 / distance
    rim_radius = radius * np.sqrt(distance**2 - radius**2) / distance
    helper = np.eye(3)[np.argmin(np.abs(axis))]
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phi = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    rim = rim_center + rim_radius * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    return cam.project(camera, rim)


def ballistic(p0: np.ndarray, v0: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(len(frames), 3) positions x0 + v0 t + ½ g t² at t = frame / FPS."""
    t = np.asarray(frames, dtype=np.float64)[:, None] / FPS
    return p0 + v0 * t + 0.5 * GRAVITY_MM_S2 * t * t


def detections_of(
    rig_: Rig,
    frames: np.ndarray,
    centers: np.ndarray,
    radii: np.ndarray,
    *,
    noise_px: float,
    rng: np.random.Generator,
    visible: np.ndarray | None = None,
    shuffle: bool = True,
) -> tuple[pd.DataFrame, dict[tuple[str, int, int], int]]:
    """Detections of spheres in both cameras.

    Parameters
    ----------
    frames : (F,) int
    centers : (F, K, 3) sphere centres per frame
    radii : (K,) sphere radii (mm)
    visible : (F, K, 2) bool, optional
        Whether sphere k is detected in camera c at frame f.

    Returns
    -------
    detections : the detections table
    truth : (camera_id, frame, detection_id) → sphere index
    """
    records = []
    truth = {}
    n_spheres = centers.shape[1]
    for c, camera in enumerate(rig_.cameras):
        for f, frame in enumerate(frames):
            order = rng.permutation(n_spheres) if shuffle else np.arange(n_spheres)
            detection_id = 0
            for k in order:
                if visible is not None and not visible[f, k, c]:
                    continue
                uv = cam.project(camera, centers[f, k])[0] + rng.normal(0.0, noise_px, 2)
                outline = sphere_outline(camera, centers[f, k], radii[k])
                records.append(
                    {
                        "experiment_id": "synthetic",
                        "camera_id": camera.camera_id,
                        "frame": int(frame),
                        "t_s": frame / FPS,
                        "detection_id": detection_id,
                        "u_px": uv[0],
                        "v_px": uv[1],
                        "area_px": 0.0,
                        "pixel_count": 0,
                        "bbox_u0": int(np.floor(outline[:, 0].min())),
                        "bbox_v0": int(np.floor(outline[:, 1].min())),
                        "bbox_u1": int(np.ceil(outline[:, 0].max())),
                        "bbox_v1": int(np.ceil(outline[:, 1].max())),
                        "mean_intensity": 0.0,
                        "contrast": -1000.0,
                        "touches_border": False,
                        "method": "synthetic",
                        "score": 100.0,
                        "contour_uv_px": outline.ravel().tolist(),
                    }
                )
                truth[(camera.camera_id, int(frame), detection_id)] = int(k)
                detection_id += 1
    return from_records(records, DETECTIONS), truth


def points_of(
    rig_: Rig,
    frames: np.ndarray,
    centers: np.ndarray,
    *,
    noise_px: float,
    rng: np.random.Generator,
    present: np.ndarray | None = None,
) -> tuple[pd.DataFrame, np.ndarray]:
    """Points table from projecting centres with pixel noise and triangulating them.

    Parameters
    ----------
    centers : (F, K, 3)
    present : (F, K) bool, optional
        Whether fragment k yields a point in frame f.

    Returns
    -------
    points : the points table, rows in random order within a frame; ``detection_id_a`` is
        the true fragment index (a test convenience), ``detection_id_b`` the row's rank.
    truth : (len(points),) the true fragment index of every row
    """
    cam_a, cam_b = rig_.cameras
    n_frames, n_spheres, _ = centers.shape
    mask = np.ones((n_frames, n_spheres), bool) if present is None else present
    f_index, k_index = np.nonzero(mask)
    shuffled = np.lexsort((rng.random(len(f_index)), f_index))
    f_index, k_index = f_index[shuffled], k_index[shuffled]
    xyz = centers[f_index, k_index]
    uv_a = cam.project(cam_a, xyz) + rng.normal(0.0, noise_px, (len(xyz), 2))
    uv_b = cam.project(cam_b, xyz) + rng.normal(0.0, noise_px, (len(xyz), 2))
    result = triangulate_pixels(cam_a, uv_a, cam_b, uv_b)
    frame_numbers = np.asarray(frames)[f_index]
    table = pd.DataFrame(
        {
            "experiment_id": "synthetic",
            "frame": frame_numbers,
            "t_s": frame_numbers / FPS,
            "camera_id_a": cam_a.camera_id,
            "detection_id_a": k_index,
            "camera_id_b": cam_b.camera_id,
            "detection_id_b": np.arange(len(xyz)),
            "x_mm": result["points"][:, 0],
            "y_mm": result["points"][:, 1],
            "z_mm": result["points"][:, 2],
            "ray_distance_mm": result["distance"],
            "reprojection_a_px": result["reprojection_a"],
            "reprojection_b_px": result["reprojection_b"],
            "ray_angle_deg": result["angle_deg"],
            "match_status": "matched",
            "status": "ok",
        }
    )
    return conform(table, POINTS), k_index
