"""Silhouette carving over many views with known poses: a closed mesh of the visual hull.

Every voxel of a box around the object keeps the smallest signed distance (mm, positive
inside) from its projection to the outline of each view's silhouette; the surface is the zero
level of that field (marching cubes), so it lies between voxel centres where the outlines put
it, not on the voxel grid. With views from all around, as a rotating fragment gives, the hull
converges on the object's convex hull for a convex fragment (DESIGN.md), and keeps a
non-convex one's concavities filled: it is an upper bound on the volume.

A voxel is carved against a view only while it could still be inside: the field of a voxel
already more than two voxels outside is not refined further, which keeps the work near the
surface.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh
from scipy.ndimage import map_coordinates
from skimage.measure import marching_cubes

from fragtrack.errors import GeometryError, InputError

_OUTSIDE = -1e9

MIN_FILL = 0.849
"""The share of its convex hull that a fragment fills, at least, 19 times in 20 in the family
that fills it least (the generator's rocks; ``benchmarks/calibrate_carved_fill.py``): the
lower end of a carved volume's interval, since silhouettes carve down to the body at best and
to its convex hull at least."""


def _project(
    points: np.ndarray, rotation: np.ndarray, translation: np.ndarray, k: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cam = points @ rotation.T + translation
    depth = cam[:, 2]
    safe = np.where(depth > 1e-9, depth, np.nan)
    u = k[0] * cam[:, 0] / safe + k[2]
    v = k[1] * cam[:, 1] / safe + k[3]
    return u, v, depth


def _sample(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples of a distance image at ``(u, v)``; far outside where off the image."""
    height, width = image.shape
    sampled = np.full(len(u), _OUTSIDE)
    inside = np.isfinite(u) & (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
    sampled[inside] = map_coordinates(image, [v[inside], u[inside]], order=1, mode="nearest")
    return sampled


def point_support(
    points: np.ndarray,
    distances: Sequence[np.ndarray],
    intrinsics: np.ndarray,
    rotations: np.ndarray,
    translations: np.ndarray,
    tolerance_px: float,
) -> np.ndarray:
    """Per view, the share of surface points that project inside its silhouette.

    Points on the object's surface (SfM's) project inside every true silhouette; a view whose
    outline belongs to something else (a merged blob, a wrong stereo match) or whose pose is
    off leaves many of them outside, and carving it would cut the object away.

    Parameters
    ----------
    points : (P, 3) ndarray
        Surface points (object frame, mm).
    distances, intrinsics, rotations, translations
        As for :func:`carve_field`.
    tolerance_px : float
        A point up to this far outside an outline still counts as inside.

    Returns
    -------
    (N,) ndarray
        Share in [0, 1] per view (NaN without points).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    shares = np.full(len(distances), np.nan)
    if not len(points):
        return shares
    for view, image in enumerate(distances):
        u, v, _ = _project(points, rotations[view], translations[view], intrinsics[view])
        shares[view] = float(np.mean(_sample(image, u, v) > -tolerance_px))
    return shares


def carve_field(
    distances: Sequence[np.ndarray],
    intrinsics: np.ndarray,
    rotations: np.ndarray,
    translations: np.ndarray,
    box_low: np.ndarray,
    box_high: np.ndarray,
    voxels: int,
) -> tuple[np.ndarray, np.ndarray, float]:
    """The carved signed-distance field on a grid over a box.

    Parameters
    ----------
    distances : sequence of (H_i, W_i) ndarray
        Per view, the signed distance (pixels, positive inside) to the silhouette's outline.
    intrinsics : (N, 4) ndarray
        ``fx, fy, cx, cy`` per view (undistorted pinhole).
    rotations, translations : (N, 3, 3), (N, 3) ndarray
        ``cam_from_object`` per view (mm).
    box_low, box_high : (3,) ndarray
        The box (object frame, mm).
    voxels : int
        Grid cells along the box's longest side.

    Returns
    -------
    field : (I, J, K) ndarray
        Smallest signed distance over the views (mm at the voxel's depth, positive inside).
    origin : (3,) ndarray
        Object coordinates of voxel (0, 0, 0)'s centre.
    spacing : float
        Voxel size (mm).
    """
    count = len(distances)
    intrinsics = np.asarray(intrinsics, dtype=np.float64).reshape(count, 4)
    rotations = np.asarray(rotations, dtype=np.float64).reshape(count, 3, 3)
    translations = np.asarray(translations, dtype=np.float64).reshape(count, 3)
    if count == 0:
        raise InputError("is empty", field="distances", expected="≥ 1 view")
    if voxels < 4:
        raise InputError(f"is {voxels}", field="voxels", expected="≥ 4")
    low, high = np.asarray(box_low, np.float64), np.asarray(box_high, np.float64)
    if not np.all(high > low):
        raise InputError(f"{low} to {high}", field="box", expected="high > low on every axis")
    spacing = float(np.max(high - low)) / voxels
    shape = np.maximum(np.ceil((high - low) / spacing).astype(int), 2)
    axes = [low[i] + spacing * (np.arange(shape[i]) + 0.5) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    field = np.full(len(grid), np.inf)
    active = np.arange(len(grid))
    for view in range(count):
        points = grid[active]
        u, v, depth = _project(points, rotations[view], translations[view], intrinsics[view])
        sampled = _sample(distances[view], u, v)
        metric = sampled * np.where(depth > 0, depth, 0.0) / intrinsics[view, 0]
        field[active] = np.minimum(field[active], metric)
        active = active[field[active] > -2.0 * spacing]
        if not len(active):
            break
    field = np.maximum(field, -4.0 * spacing)  # far outside: the value no longer matters
    return field.reshape(tuple(shape)), np.array([a[0] for a in axes]), spacing


def carved_mesh(field: np.ndarray, origin: np.ndarray, spacing: float) -> trimesh.Trimesh:
    """The closed zero-level surface of a carved field (object frame, mm).

    Raises
    ------
    GeometryError
        When nothing is left inside, the object touches the box (the box was too small), or
        the surface cannot be closed.
    """
    inside = field > 0
    if not inside.any():
        raise GeometryError("carving left nothing inside")
    if inside[[0, -1]].any() or inside[:, [0, -1]].any() or inside[:, :, [0, -1]].any():
        raise GeometryError("the carved object touches its box")
    padded = np.pad(field, 1, constant_values=float(field.min()))
    verts, faces, _, _ = marching_cubes(
        padded, level=0.0, spacing=(spacing,) * 3, allow_degenerate=False
    )
    verts = verts + np.asarray(origin) - spacing
    mesh = trimesh.Trimesh(verts, faces[:, ::-1], process=True)
    if mesh.volume < 0:
        mesh.invert()
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    components = mesh.split(only_watertight=True)
    if len(components) > 1:  # specks left by badly placed views: keep the body
        mesh = max(components, key=lambda m: m.volume)
    if not len(components) or not mesh.is_watertight:
        raise GeometryError("carving gave an open surface (no closed body to measure)")
    return mesh


def carve(
    distances: Sequence[np.ndarray],
    intrinsics: np.ndarray,
    rotations: np.ndarray,
    translations: np.ndarray,
    box_low: np.ndarray,
    box_high: np.ndarray,
    voxels: int,
) -> trimesh.Trimesh:
    """Closed mesh (object frame, mm) of the silhouettes carved with their poses.

    A coarse pass over the given box finds the object; a fine pass of ``voxels`` cells along
    the longest side of the object's own box (plus two coarse cells) makes the mesh.

    Parameters
    ----------
    distances : sequence of (H_i, W_i) ndarray
        Per view, the signed distance (pixels, positive inside) of each pixel centre to the
        silhouette's outline (:func:`fragtrack.shape.rotating.sfm.outline_distance`).
    intrinsics, rotations, translations, box_low, box_high, voxels
        As for :func:`carve_field`.
    """
    coarse, origin, spacing = carve_field(
        distances, intrinsics, rotations, translations, box_low, box_high, 32
    )
    inside = np.argwhere(coarse > 0)
    if not len(inside):
        raise GeometryError("carving left nothing inside")
    low = origin + spacing * (inside.min(axis=0) - 2.5)
    high = origin + spacing * (inside.max(axis=0) + 2.5)
    field, origin, spacing = carve_field(
        distances, intrinsics, rotations, translations, low, high, voxels
    )
    return carved_mesh(field, origin, spacing)
