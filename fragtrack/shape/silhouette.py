"""Silhouette contours of a known mesh in a camera: ground truth for the hull without rendering.

The mesh (object frame) is placed by ``rig_from_object`` (R, t), its vertices are projected
with :func:`fragtrack.camera.project` (lens distortion included), and its front-facing
triangles are filled on an ``s × s`` supersampled grid of the camera's pixels
(``cv2.fillConvexPoly`` per triangle with sub-pixel vertex precision: their union). The
fraction of covered sub-samples is a pixel's coverage, what an ideal sensor integrates; its
0.5 iso-line (:func:`fragtrack.segmentation.contours.outer_contour`) is the sub-pixel contour that
segmentation measures on a sharp image. Edges of large triangles are straight in the distorted
image, so the mesh is first subdivided to ``max_edge_px`` pixels, which keeps the straight-edge
error of the distortion's curvature far below 0.01 px for the rigs here.
"""

from __future__ import annotations

import cv2
import numpy as np
import trimesh

from fragtrack.camera import project
from fragtrack.errors import GeometryError, InputError
from fragtrack.records import Camera
from fragtrack.segmentation.contours import outer_contour

_SHIFT_BITS = 8
_PAD_PX = 3


def coverage_map(
    camera: Camera,
    mesh: trimesh.Trimesh,
    rotation_rig_from_object: np.ndarray,
    translation_mm: np.ndarray,
    *,
    supersample: int = 16,
    max_edge_px: float = 4.0,
) -> tuple[np.ndarray, tuple[int, int]]:
    """Pixel coverage of a mesh's silhouette in a crop of the image.

    Parameters
    ----------
    camera : Camera
    mesh : trimesh.Trimesh
        Closed mesh in its object frame (mm).
    rotation_rig_from_object : (3, 3) ndarray
    translation_mm : (3,) ndarray
        ``x_rig = R @ x_object + t``.
    supersample : int
        Sub-samples per pixel along each axis.
    max_edge_px : float
        Longest projected triangle edge after subdivision (pixels).

    Returns
    -------
    coverage : (h, w) ndarray
        Covered fraction of each pixel of the crop, in [0, 1].
    origin : (int, int)
        ``(u0, v0)`` of the crop's top-left pixel in the image (it may lie outside the image;
        the crop is not clipped).
    """
    if int(supersample) != supersample or supersample < 1:
        raise InputError(f"is {supersample}", field="supersample", expected="an integer ≥ 1")
    rotation = np.asarray(rotation_rig_from_object, dtype=np.float64)
    translation = np.asarray(translation_mm, dtype=np.float64)
    vertices = mesh.vertices @ rotation.T + translation
    uv, depth = project(camera, vertices, return_depth=True)
    if np.any(depth <= 0):
        raise GeometryError(f"the mesh reaches behind camera {camera.camera_id}")
    mm_per_px = float(np.median(depth)) / camera.fx
    faces = mesh.faces
    if max_edge_px > 0:
        vertices, faces = trimesh.remesh.subdivide_to_size(
            vertices, faces, max_edge=max_edge_px * mm_per_px, max_iter=20
        )
        uv, depth = project(camera, vertices, return_depth=True)
    # front-facing triangles (seen from the camera centre) cover the silhouette
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    facing = np.einsum("ij,ij->i", normals, tri[:, 0] - camera.center_rig_mm) < 0
    faces = faces[facing]
    u0 = int(np.floor(uv[:, 0].min())) - _PAD_PX
    v0 = int(np.floor(uv[:, 1].min())) - _PAD_PX
    w = int(np.ceil(uv[:, 0].max())) + _PAD_PX - u0 + 1
    h = int(np.ceil(uv[:, 1].max())) + _PAD_PX - v0 + 1
    s = int(supersample)
    # sub-sample k of pixel i has its centre at i - 0.5 + (k + 0.5)/s: canvas x = (u+0.5)s - 0.5
    canvas_xy = ((uv - [u0, v0]) + 0.5) * s - 0.5
    fixed = np.round(canvas_xy * (1 << _SHIFT_BITS)).astype(np.int32)
    canvas = np.zeros((h * s, w * s), dtype=np.uint8)
    # one call per triangle: fillPoly over a list of polygons fills by the even-odd rule, which
    # leaves holes where front faces of a non-convex mesh overlap in the image
    for triangle in fixed[faces]:
        cv2.fillConvexPoly(canvas, triangle, 1, lineType=cv2.LINE_8, shift=_SHIFT_BITS)
    coverage = canvas.reshape(h, s, w, s).mean(axis=(1, 3), dtype=np.float64)
    return coverage, (u0, v0)


def silhouette_contour(
    camera: Camera,
    mesh: trimesh.Trimesh,
    rotation_rig_from_object: np.ndarray,
    translation_mm: np.ndarray,
    *,
    supersample: int = 16,
    max_edge_px: float = 4.0,
) -> np.ndarray:
    """(N, 2) sub-pixel silhouette contour (distorted pixels, OpenCV) of a placed mesh.

    The 0.5 iso-line of :func:`coverage_map`; see the module docstring.
    """
    coverage, (u0, v0) = coverage_map(
        camera,
        mesh,
        rotation_rig_from_object,
        translation_mm,
        supersample=supersample,
        max_edge_px=max_edge_px,
    )
    contour = outer_contour(coverage, 0.5)
    if contour is None:
        raise GeometryError(f"the mesh covers no pixel of camera {camera.camera_id}")
    return contour + np.array([u0, v0], dtype=np.float64)
