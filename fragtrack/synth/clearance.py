"""Image-space clearance of non-rotating fragments: do two silhouettes come close in a view?

A fragment's silhouette in a frame is the projection of its mesh; its convex hull is bounded
by a *k-DOP*: the interval of the projected convex-hull vertices along each of
:data:`DIRECTIONS` (unit image directions 0°, 22.5°, …, 157.5°). If two fragments' intervals
along one direction are ``g`` pixels apart, their silhouettes are at least ``g`` apart
(projection onto a unit vector shortens distances), so the largest such gap is a cheap,
conservative lower bound of the distance between the two outlines. Vertices are projected with
the camera's real model (pose, intrinsics, Brown distortion); between two distorted vertices
the outline can bulge outwards by a fraction of a pixel, which :data:`DISTORTION_PAD_PX`
covers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from fragtrack.camera import project
from fragtrack.errors import InputError
from fragtrack.records import Camera

_ANGLES = np.deg2rad(np.arange(8) * 22.5)
DIRECTIONS = np.column_stack([np.cos(_ANGLES), np.sin(_ANGLES)])
"""(8, 2) unit image directions of the k-DOP."""
DISTORTION_PAD_PX = 1.0
"""Added to every interval: the outline between two distorted vertices bulges by < 1 px."""
KEY_PAD_PX = 0.5
"""Added between key frames (see :func:`outline`)."""


def hull(vertices_mm: np.ndarray) -> tuple[np.ndarray, float]:
    """Convex-hull vertices of a mesh and the radius of the largest ball about its origin inside.

    Parameters
    ----------
    vertices_mm : (V, 3) ndarray
        Mesh vertices in the object frame (origin at the centre of mass, inside the mesh).

    Returns
    -------
    hull_vertices : (H, 3) ndarray
    inner_radius_mm : float
        Distance from the origin to the nearest hull facet plane: the silhouette always
        contains the projection of this ball.
    """
    vertices = np.asarray(vertices_mm, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 4:
        raise InputError(f"has shape {vertices.shape}", field="vertices_mm", expected="(V ≥ 4, 3)")
    convex = ConvexHull(vertices)
    inner = float(np.max(convex.equations[:, 3]))  # offsets are −distance for an inner origin
    if not inner < 0:
        raise InputError(
            "do not surround the origin", field="vertices_mm", expected="a mesh about its centre"
        )
    return vertices[convex.vertices], -inner


@dataclass(frozen=True, eq=False)
class Outline:
    """k-DOP of one fragment's silhouette in one camera, per frame.

    Attributes
    ----------
    low, high : (F, 8) ndarray
        Smallest and largest projection (px) of the outline along each of :data:`DIRECTIONS`.
    in_image : (F,) ndarray of bool
        Whether the outline's bounding box reaches into the image and the fragment is in
        front of the camera.
    """

    low: np.ndarray
    high: np.ndarray
    in_image: np.ndarray


def outline(
    camera: Camera,
    vertices_mm: np.ndarray,
    rotation: np.ndarray,
    centres_mm: np.ndarray,
    *,
    key_every: int = 20,
) -> Outline:
    """k-DOP of a fragment of fixed orientation at each of its (F, 3) rig positions.

    The centre of mass is projected in every frame; the outline's extent *relative to it* is
    projected exactly in every ``key_every``-th frame (and the last), and each frame takes the
    wider of the two bracketing key frames' extents plus :data:`KEY_PAD_PX`. Each vertex's
    offset from the centre is nearly linear in time between two key frames (a fragment moves at
    most ~8 mm, 3 % of the distance, in 20 frames at 5 m/s and 12 500 fps; the departure from
    linear is ~0.1 % of a ≤ 300 px offset), the extent is the largest of those offsets, a convex
    function, and a convex function lies below the larger of its two ends.

    Parameters
    ----------
    camera : Camera
    vertices_mm : (V, 3) ndarray
        Convex-hull vertices of the mesh in its object frame (a superset is fine).
    rotation : (3, 3) ndarray
        ``rig_from_object`` rotation (constant: the fragment does not spin).
    centres_mm : (F, 3) ndarray
        Centre of mass in the rig frame, per frame.
    key_every : int
        Frames between two exact projections of the vertices (1: every frame).

    Returns
    -------
    Outline
    """
    vertices = np.asarray(vertices_mm, dtype=np.float64)
    centres = np.asarray(centres_mm, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise InputError(f"has shape {vertices.shape}", field="vertices_mm", expected="(V, 3)")
    if centres.ndim != 2 or centres.shape[1] != 3 or len(centres) == 0:
        raise InputError(f"has shape {centres.shape}", field="centres_mm", expected="(F, 3)")
    if int(key_every) != key_every or key_every < 1:
        raise InputError(f"is {key_every}", field="key_every", expected="an integer ≥ 1")
    frames = len(centres)
    keys = np.unique(np.append(np.arange(0, frames, int(key_every)), frames - 1))
    offsets = vertices @ np.asarray(rotation, dtype=np.float64).T
    points = (centres[keys, None, :] + offsets[None, :, :]).reshape(-1, 3)
    uv, depth = project(camera, points, return_depth=True)
    centre_uv, centre_depth = project(camera, centres, return_depth=True)
    along = uv.reshape(len(keys), len(vertices), 2) @ DIRECTIONS.T  # (K, V, 8)
    centre_along = centre_uv @ DIRECTIONS.T  # (F, 8)
    key_low = along.min(axis=1) - centre_along[keys]
    key_high = along.max(axis=1) - centre_along[keys]
    key_front = (depth.reshape(len(keys), len(vertices)) > 0).all(axis=1)
    # frame f lies between keys[i] and keys[i + 1]
    segment = np.clip(np.searchsorted(keys, np.arange(frames), side="right") - 1, 0, None)
    following = np.minimum(segment + 1, len(keys) - 1)
    pad = DISTORTION_PAD_PX + (KEY_PAD_PX if key_every > 1 else 0.0)
    low = centre_along + np.minimum(key_low[segment], key_low[following]) - pad
    high = centre_along + np.maximum(key_high[segment], key_high[following]) + pad
    in_front = key_front[segment] & key_front[following] & (centre_depth > 0)
    # directions 0 and 4 are the image axes u and v: the bounding box
    in_image = (
        in_front
        & (high[:, 0] >= -0.5)
        & (low[:, 0] <= camera.width - 0.5)
        & (high[:, 4] >= -0.5)
        & (low[:, 4] <= camera.height - 0.5)
    )
    return Outline(low=low, high=high, in_image=in_image)


def separation_px(a: Outline, b: Outline) -> np.ndarray:
    """(F,) lower bound of the distance between two outlines per frame (px).

    Negative where the k-DOPs overlap; ``+inf`` where one of the two is out of the image.
    """
    gap = np.maximum(b.low - a.high, a.low - b.high).max(axis=1)
    return np.where(a.in_image & b.in_image, gap, np.inf)
