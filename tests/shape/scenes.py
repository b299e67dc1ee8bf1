"""Cameras and placed meshes for the shape tests."""

from __future__ import annotations

import numpy as np
import trimesh

from fragtrack.records import Camera
from fragtrack.shape.silhouette import silhouette_contour


def perpendicular_rig(distance_mm: float, focal_px: float) -> dict[str, Camera]:
    """cam0 at the origin looking along +Z; cam1 at (D, 0, D) looking along −X, exactly 90°."""
    rotation = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    centre = np.array([distance_mm, 0.0, distance_mm])
    common = {"width": 1024, "height": 1024, "fx": focal_px, "fy": focal_px}
    return {
        "cam0": Camera("cam0", cx=511.5, cy=511.5, **common),
        "cam1": Camera(
            "cam1",
            cx=511.5,
            cy=511.5,
            rotation_cam_from_rig=rotation,
            translation_cam_from_rig_mm=-rotation @ centre,
            **common,
        ),
    }


def contours_of(
    cameras: dict[str, Camera],
    mesh: trimesh.Trimesh,
    positions: dict[int, np.ndarray],
    rotation: np.ndarray | None = None,
) -> dict[int, dict[str, np.ndarray]]:
    """Sub-pixel silhouette contours of ``mesh`` at each position in every camera."""
    rotation = np.eye(3) if rotation is None else rotation
    return {
        frame: {
            cid: silhouette_contour(camera, mesh, rotation, position)
            for cid, camera in cameras.items()
        }
        for frame, position in positions.items()
    }


def cone_grid_volume(
    cameras: dict[str, Camera], centre: np.ndarray, radius: float, *, steps: int = 160
) -> float:
    """Volume of the intersection of the sphere's exact tangent cones (grid integration)."""
    half = 1.7 * radius  # two cylinders at 70° reach r / sin(70°)·√2 ≈ 1.5 r
    axis = (np.arange(steps) + 0.5) / steps * 2 * half - half
    h = axis[1] - axis[0]
    inside_count = 0
    for x in axis:
        y, z = np.meshgrid(axis, axis, indexing="ij")
        points = np.column_stack([np.full(y.size, x), y.ravel(), z.ravel()]) + centre
        inside = np.ones(len(points), dtype=bool)
        for camera in cameras.values():
            apex = camera.center_rig_mm
            to_centre = centre - apex
            distance = np.linalg.norm(to_centre)
            rays = points - apex
            cosine = rays @ to_centre / (np.linalg.norm(rays, axis=1) * distance)
            inside &= cosine >= np.sqrt(1.0 - (radius / distance) ** 2)
        inside_count += int(inside.sum())
    return inside_count * h**3
