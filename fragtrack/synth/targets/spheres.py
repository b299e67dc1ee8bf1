"""The sphere target: layout, positions and images (bright spheres on a dark backdrop)."""

from __future__ import annotations

import numpy as np

from fragtrack.camera import project
from fragtrack.errors import InputError
from fragtrack.records import Camera, Rig
from fragtrack.synth.targets.board_views import _rotation
from fragtrack.synth.targets.raster import (
    DEFAULT_BLUR_PX,
    SPHERE_BACKDROP,
    SPHERE_BRIGHT,
    _edge_sigma,
    _grid_gradient_norm,
    _normal_cdf,
    _normalized_grid,
    _quantize,
)


def common_view_point(rig: Rig) -> np.ndarray:
    """(3,) rig point closest to the optical axes of all cameras (least squares), mm."""
    rows, rhs = [], []
    for camera in rig.cameras:
        direction = camera.viewing_direction_rig
        projector = np.eye(3) - np.outer(direction, direction)
        rows.append(projector)
        rhs.append(projector @ camera.center_rig_mm)
    matrix = np.sum(rows, axis=0)
    if np.linalg.cond(matrix) > 1e8:
        # One camera, or parallel axes: 300 mm in front of camera 0.
        first = rig.cameras[0]
        return first.center_rig_mm + 300.0 * first.viewing_direction_rig
    return np.linalg.solve(matrix, np.sum(rhs, axis=0))


def _spheres_fit_views(
    rig: Rig, centres: np.ndarray, radius: float, margin_px: float = 6.0
) -> bool:
    """True when every sphere is wholly inside every image and no two silhouettes touch."""
    for camera in rig.cameras:
        offsets = centres - camera.center_rig_mm
        distances = np.linalg.norm(offsets, axis=1)
        if np.any(distances <= radius * 1.5):
            return False
        uv, depth = project(camera, centres, return_depth=True)
        if np.any(depth <= radius * 1.5):
            return False
        half_angle = np.arcsin(radius / distances)
        pixels_per_rad = max(camera.fx, camera.fy)
        # Silhouette radius in px, with the extra stretch of distortion and obliquity.
        extent = 1.3 * half_angle * pixels_per_rad + margin_px
        if not (
            np.all(uv[:, 0] >= extent)
            and np.all(uv[:, 0] <= camera.width - 1 - extent)
            and np.all(uv[:, 1] >= extent)
            and np.all(uv[:, 1] <= camera.height - 1 - extent)
        ):
            return False
        directions = offsets / distances[:, None]
        cos = np.clip(directions @ directions.T, -1.0, 1.0)
        separation = np.arccos(cos)
        needed = half_angle[:, None] + half_angle[None, :] + 2.0 * margin_px / pixels_per_rad
        np.fill_diagonal(separation, np.inf)
        if np.any(separation < needed):
            return False
    return True


def _planarity(points: np.ndarray) -> float:
    """Smallest over largest singular value of the centred points (0 for coplanar)."""
    singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return float(singular[-1] / singular[0])


def sphere_target_layout(
    rng: np.random.Generator,
    *,
    n: int = 12,
    diameter_mm: float = 13.09,
    volume_mm: tuple[float, float, float] = (90.0, 90.0, 60.0),
    rig: Rig | None = None,
    min_planarity: float = 0.25,
) -> np.ndarray:
    """Random, clearly non-coplanar sphere centres in a box.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of positions.
    n : int
        Number of spheres (≥ 8, the eight-point algorithm's minimum).
    diameter_mm : float
        Sphere diameter.
    volume_mm : (3,) tuple of float
        Box size along the rig's X, Y, Z axes.
    rig : Rig, optional
        When given, the box is centred on the point nearest to all optical axes and every sphere
        is wholly inside every image with no two silhouettes touching in any camera; without a
        rig the box is centred on the origin (a target frame) and only 3D spacing is enforced.
    min_planarity : float
        Least ratio of the smallest to the largest singular value of the centred layout.

    Returns
    -------
    (n, 3) ndarray
        Sphere centres, mm (rig frame when ``rig`` is given).
    """
    if isinstance(n, bool) or int(n) != n or n < 8:
        raise InputError(f"is {n!r}", field="n", expected="an integer ≥ 8")
    if not diameter_mm > 0:
        raise InputError(f"is {diameter_mm}", field="diameter_mm", expected="> 0 mm")
    size = np.asarray(volume_mm, dtype=np.float64)
    if size.shape != (3,) or np.any(size <= diameter_mm):
        raise InputError(
            f"is {volume_mm}", field="volume_mm", expected="three sizes above the diameter"
        )
    radius = 0.5 * diameter_mm
    origin = np.zeros(3) if rig is None else common_view_point(rig)
    half = 0.5 * size - radius
    for _ in range(200):
        centres: list[np.ndarray] = []
        for _ in range(5000):
            candidate = origin + rng.uniform(-half, half)
            if any(np.linalg.norm(candidate - c) < 1.8 * diameter_mm for c in centres):
                continue
            trial = np.array([*centres, candidate])
            if rig is not None and not _spheres_fit_views(rig, trial, radius):
                continue
            centres.append(candidate)
            if len(centres) == n:
                break
        layout = np.array(centres)
        if len(layout) == n and _planarity(layout) >= min_planarity:
            return layout
    raise InputError(
        f"cannot place {n} spheres of {diameter_mm} mm in {tuple(size)} mm"
        + ("" if rig is None else " visible and apart in every camera"),
        field="volume_mm",
        expected="a larger volume or fewer spheres",
    )


def sphere_target_positions(
    rig: Rig,
    layout_mm: np.ndarray,
    n_positions: int,
    rng: np.random.Generator,
    *,
    diameter_mm: float = 13.09,
    max_shift_mm: float = 15.0,
    max_angle_deg: float = 25.0,
) -> list[np.ndarray]:
    """The rigid sphere target moved to ``n_positions`` places (the first is ``layout_mm``).

    Every further position is a random rotation about the layout's centroid (up to
    ``max_angle_deg``) and a shift (up to ``max_shift_mm`` per axis), kept only when every sphere
    stays wholly visible and apart in every camera.

    Returns
    -------
    list of (n, 3) ndarray
        Sphere centres in the rig frame, mm, one array per position.
    """
    layout = np.asarray(layout_mm, dtype=np.float64)
    if layout.ndim != 2 or layout.shape[1] != 3 or len(layout) < 1:
        raise InputError(f"has shape {layout.shape}", field="layout_mm", expected="(n, 3)")
    if isinstance(n_positions, bool) or int(n_positions) != n_positions or n_positions < 1:
        raise InputError(f"is {n_positions!r}", field="n_positions", expected="an integer ≥ 1")
    radius = 0.5 * diameter_mm
    centroid = layout.mean(axis=0)
    positions = [layout.copy()]
    tries = 0
    while len(positions) < n_positions:
        tries += 1
        if tries > 2000 * n_positions:
            raise InputError(
                f"cannot move the sphere target to {n_positions} visible positions",
                field="n_positions",
                expected="fewer positions or a smaller target",
            )
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        rotation = _rotation(axis * np.deg2rad(rng.uniform(0.0, max_angle_deg)))
        shift = rng.uniform(-max_shift_mm, max_shift_mm, size=3)
        moved = (layout - centroid) @ rotation.T + centroid + shift
        if _spheres_fit_views(rig, moved, radius):
            positions.append(moved)
    return positions


def render_sphere_image(
    camera: Camera,
    centres_mm: np.ndarray,
    diameter_mm: float,
    *,
    blur_sigma_px: float = DEFAULT_BLUR_PX,
) -> np.ndarray:
    """Noise-free (H, W) float image in [0, 1] of bright spheres on a dark backdrop.

    A pixel's ray hits a sphere exactly when its angle ``β`` to the direction of the sphere's
    centre is below the tangent-cone half angle ``α = asin(r / d)``; ``α − β`` divided by the
    pixel-grid gradient of ``β`` is the pixel's signed distance to the silhouette.
    """
    centres = np.asarray(centres_mm, dtype=np.float64)
    if centres.ndim != 2 or centres.shape[1] != 3:
        raise InputError(f"has shape {centres.shape}", field="centres_mm", expected="(n, 3)")
    if not diameter_mm > 0:
        raise InputError(f"is {diameter_mm}", field="diameter_mm", expected="> 0 mm")
    radius = 0.5 * diameter_mm
    sigma_px = _edge_sigma(blur_sigma_px)
    shape = (camera.height, camera.width)
    xy = _normalized_grid(camera)
    directions_cam = np.column_stack([xy, np.ones(len(xy))])
    directions_cam /= np.linalg.norm(directions_cam, axis=1, keepdims=True)
    # The same rays as fragtrack.camera.unproject, from the cached undistorted pixel grid.
    directions = directions_cam @ camera.rotation_cam_from_rig
    origin = camera.center_rig_mm
    coverage = np.zeros(shape)
    pixel_angle = 1.0 / min(camera.fx, camera.fy)
    for centre in centres:
        offset = centre - origin
        distance = float(np.linalg.norm(offset))
        if distance <= radius:
            raise InputError("a sphere encloses the camera", field="centres_mm")
        axis = offset / distance
        if float(axis @ camera.viewing_direction_rig) <= 0:
            continue
        alpha = np.arcsin(radius / distance)
        cos_beta = (directions @ axis).reshape(shape)
        near = cos_beta > np.cos(alpha + 8.0 * pixel_angle)
        rows = np.flatnonzero(near.any(axis=1))
        cols = np.flatnonzero(near.any(axis=0))
        if len(rows) == 0:
            continue
        r0, r1 = max(rows[0] - 2, 0), min(rows[-1] + 3, camera.height)
        c0, c1 = max(cols[0] - 2, 0), min(cols[-1] + 3, camera.width)
        window = directions.reshape(*shape, 3)[r0:r1, c0:c1]
        # β from the cross product: accurate also where β is small.
        sin_beta = np.linalg.norm(np.cross(window, axis), axis=2)
        beta = np.arctan2(sin_beta, window @ axis)
        sd_px = (alpha - beta) / np.maximum(_grid_gradient_norm(beta), 1e-12)
        coverage[r0:r1, c0:c1] = np.maximum(coverage[r0:r1, c0:c1], _normal_cdf(sd_px / sigma_px))
    return SPHERE_BACKDROP + (SPHERE_BRIGHT - SPHERE_BACKDROP) * coverage


def render_sphere_target(
    rig: Rig,
    centres_mm: np.ndarray,
    diameter_mm: float,
    *,
    bit_depth: int = 8,
    noise_sigma: float = 0.004,
    rng: np.random.Generator,
    blur_sigma_px: float = DEFAULT_BLUR_PX,
) -> dict[str, np.ndarray]:
    """One image per camera of the spheres at ``centres_mm`` (rig frame, mm).

    Returns
    -------
    dict of str to (H, W) ndarray
        Camera id → image (uint8 for 8 bit, uint16 otherwise), bright spheres on dark.
    """
    return {
        camera.camera_id: _quantize(
            render_sphere_image(camera, centres_mm, diameter_mm, blur_sigma_px=blur_sigma_px),
            bit_depth,
            noise_sigma,
            rng,
        )
        for camera in rig.cameras
    }
