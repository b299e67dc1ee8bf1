"""The grey value of a rotating fragment's surface, from the images SfM registered.

Each vertex of the carved mesh takes the image value where it faces the SfM camera most
squarely among the registered frames (its normal turned by that frame's orientation, against
the ray from the camera): a per-vertex texture that glTF viewers show as ``COLOR_0``. Only the
facing is tested, not occlusion, so a vertex in a deep hollow may take the value of the rim in
front of it. Vertices that never face the camera take the median of the others.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from fragtrack.camera import project, rig_to_camera
from fragtrack.errors import InputError
from fragtrack.records import Camera
from fragtrack.shape.rotating.reconstruct import RotatingResult

MAX_FRAMES = 12
"""Registered frames sampled (evenly) at most."""
MIN_FACING = 0.2
"""Cosine between the surface normal and the ray to the camera a vertex must exceed."""


def vertex_grey(
    result: RotatingResult,
    camera: Camera,
    read_frame: Callable[[int], np.ndarray],
    bit_depth: int,
) -> np.ndarray:
    """(N,) grey values in [0, 1] of the mesh's vertices.

    Parameters
    ----------
    result : RotatingResult
        The reconstruction (mesh in its object frame, orientations and centres per frame).
    camera : Camera
        The SfM camera (``result.camera_id``).
    read_frame : callable
        ``frame -> (H, W) image`` of that camera.
    bit_depth : int
        Of the images (their values are divided by ``2**bit_depth − 1``).
    """
    if camera.camera_id != result.camera_id:
        raise InputError(
            f"is {camera.camera_id!r}", field="camera", expected=f"{result.camera_id!r}"
        )
    vertices = np.asarray(result.mesh.vertices, dtype=np.float64)
    normals = np.asarray(result.mesh.vertex_normals, dtype=np.float64)
    picks = np.unique(np.linspace(0, len(result.frames) - 1, MAX_FRAMES).astype(int))
    best = np.full(len(vertices), MIN_FACING)
    grey = np.full(len(vertices), np.nan)
    centre = -camera.rotation_cam_from_rig.T @ camera.translation_cam_from_rig_mm
    full = float(2**bit_depth - 1)
    for k in picks:
        rotation = result.rig_from_object[k]
        points = vertices @ rotation.T + result.centres_rig_mm[k]
        rays = centre - points
        facing = np.einsum("ij,ij->i", normals @ rotation.T, rays) / np.linalg.norm(rays, axis=1)
        depth = rig_to_camera(camera, points)[:, 2]
        better = (facing > best) & (depth > 0)
        if not better.any():
            continue
        uv = project(camera, points[better]).astype(np.float32)
        image = np.asarray(read_frame(int(result.frames[k])), dtype=np.float32)
        if image.ndim == 3:
            image = image.mean(axis=2)
        values = cv2.remap(
            image,
            uv[:, 0].reshape(-1, 1),
            uv[:, 1].reshape(-1, 1),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).ravel()
        grey[better] = values / full
        best[better] = facing[better]
    seen = np.isfinite(grey)
    grey[~seen] = float(np.median(grey[seen])) if seen.any() else 0.5
    return np.clip(grey, 0.0, 1.0)
