"""Board poses that cover the image, and the rendered board views with their truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fragtrack.camera import pixels_to_normalized, project
from fragtrack.errors import InputError
from fragtrack.records import Camera
from fragtrack.synth.targets.board import BoardSpec
from fragtrack.synth.targets.board_render import render_board_image
from fragtrack.synth.targets.raster import DEFAULT_BLUR_PX, _quantize

_MAX_POSE_TRIES = 400


@dataclass(frozen=True, eq=False)
class TargetView:
    """One rendered board image with its truth.

    Attributes
    ----------
    image : (H, W) uint8 or uint16 ndarray
        The image, quantized to the requested bit depth.
    cam_from_board : (4, 4) ndarray
        Pose of the board: ``x_cam = R @ x_board + t`` (mm).
    corners_px : (N, 2) ndarray
        True (distorted) projections of :meth:`BoardSpec.object_points`, same order.
    """

    image: np.ndarray
    cam_from_board: np.ndarray
    corners_px: np.ndarray


def _rotation(axis_angle: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(axis_angle))
    if angle == 0.0:
        return np.eye(3)
    k = axis_angle / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * kx @ kx


def _inside_image(camera: Camera, uv: np.ndarray, depth: np.ndarray, margin: float) -> bool:
    return bool(
        np.all(depth > 0)
        and np.all(uv[:, 0] >= margin)
        and np.all(uv[:, 0] <= camera.width - 1 - margin)
        and np.all(uv[:, 1] >= margin)
        and np.all(uv[:, 1] <= camera.height - 1 - margin)
    )


def _pattern_corners(board: BoardSpec) -> np.ndarray:
    """(4, 3) rectangle that must be in view: the pattern and half a square of white around.

    (The rest of the plate's white margin may leave the image, so that the pattern can reach
    the image corners, where distortion is largest.)
    """
    s = board.square_mm
    points = board.object_points()
    reach = (
        1.5 * s if board.pattern in ("chessboard", "charuco") else board.circle_radius_mm + 0.5 * s
    )
    x0, x1 = points[:, 0].min() - reach, points[:, 0].max() + reach
    y0, y1 = points[:, 1].min() - reach, points[:, 1].max() + reach
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])


def _push_to_border(
    camera: Camera,
    rotation: np.ndarray,
    translation: np.ndarray,
    corners: np.ndarray,
    centre_frac: tuple[float, float],
    mm_per_px: float,
) -> np.ndarray:
    """Slide the board parallel to the image towards the side/corner ``centre_frac`` names.

    Off-centre grid cells push the pattern until it touches the image border (3 px margin),
    so that the views reach the image corners, where distortion is largest.
    """
    direction = np.array(
        [np.sign(round(centre_frac[0] - 0.5, 6)), np.sign(round(centre_frac[1] - 0.5, 6)), 0.0]
    )
    if not np.any(direction):
        return translation
    low, high = 0.0, float(max(camera.width, camera.height))
    for _ in range(14):
        mid = 0.5 * (low + high)
        moved = translation + direction * mid * mm_per_px
        uv, depth = project(camera.with_pose(rotation, moved), corners, return_depth=True)
        if _inside_image(camera, uv, depth, margin=3.0):
            low = mid
        else:
            high = mid
    return translation + direction * low * mm_per_px


def _sample_board_pose(
    camera: Camera,
    board: BoardSpec,
    rng: np.random.Generator,
    centre_frac: tuple[float, float],
    max_tilt_deg: float,
    fill: tuple[float, float] = (0.8, 1.2),
    max_roll_deg: float = 25.0,
) -> np.ndarray:
    """A board pose with the whole pattern inside the image, centred near ``centre_frac``."""
    corners = _pattern_corners(board)
    diagonal = float(np.linalg.norm(corners[2] - corners[0]))
    centre = corners.mean(axis=0)
    size = min(camera.width, camera.height)
    f = 0.5 * (camera.fx + camera.fy)
    local = camera.with_pose(np.eye(3), np.zeros(3))
    for attempt in range(_MAX_POSE_TRIES):
        shrink = 1.0 - 0.5 * attempt / _MAX_POSE_TRIES
        tilt = np.deg2rad(rng.uniform(0.3, 1.0) * max_tilt_deg)
        phi = rng.uniform(0.0, 2.0 * np.pi)
        roll = np.deg2rad(rng.uniform(-max_roll_deg, max_roll_deg))
        rotation = _rotation(np.array([np.cos(phi), np.sin(phi), 0.0]) * tilt) @ _rotation(
            np.array([0.0, 0.0, roll])
        )
        fraction = rng.uniform(*fill) * shrink
        distance = f * diagonal / (fraction * size)
        target = np.array(
            [
                (centre_frac[0] + rng.normal(0.0, 0.04)) * (camera.width - 1),
                (centre_frac[1] + rng.normal(0.0, 0.04)) * (camera.height - 1),
            ]
        )
        ray = np.append(pixels_to_normalized(camera, target)[0], 1.0)
        ray /= np.linalg.norm(ray)
        translation = distance * ray - rotation @ centre
        normal = rotation[:, 2]
        if abs(float(normal @ ray)) < np.cos(np.deg2rad(65.0)):
            continue
        pose_cam = local.with_pose(rotation, translation)
        uv, depth = project(
            pose_cam, np.vstack([corners, board.object_points()]), return_depth=True
        )
        if _inside_image(camera, uv, depth, margin=3.0):
            translation = _push_to_border(
                local, rotation, translation, corners, centre_frac, distance / f
            )
            pose = np.eye(4)
            pose[:3, :3] = rotation
            pose[:3, 3] = translation
            return pose
    raise InputError(
        f"no pose keeps the whole {board.pattern} board inside the {camera.width}×"
        f"{camera.height} image of {camera.camera_id}",
        field="board",
        expected="a board small enough for the camera's field of view",
    )


def render_board_views(
    camera: Camera,
    board: BoardSpec,
    n_views: int,
    rng: np.random.Generator,
    *,
    bit_depth: int = 8,
    noise_sigma: float = 0.004,
    blur_sigma_px: float = DEFAULT_BLUR_PX,
    max_tilt_deg: float = 45.0,
    fill: tuple[float, float] = (0.8, 1.2),
) -> list[TargetView]:
    """Render ``n_views`` images of ``board`` in varied poses, seen by ``camera``.

    Board centres cycle through a 3 × 3 grid of image positions (shuffled, jittered) so that
    the views together cover the image corners, where distortion is observable; tilts are
    between 30 % and 100 % of ``max_tilt_deg`` about a random in-plane axis, with ±25° of roll;
    every view holds the whole pattern with half a square of its white margin (the rest of the
    plate may leave the image, so that the pattern reaches into the image corners). The
    pattern's diagonal spans ``fill`` (a range of fractions) of the image's smaller side.

    Parameters
    ----------
    camera : Camera
        Intrinsics and distortion of the rendering camera (its rig pose is ignored).
    board : BoardSpec
        The board.
    n_views : int
        Number of images (≥ 1).
    rng : numpy.random.Generator
        Source of poses and noise.
    bit_depth : int
        8, 12 or 16.
    noise_sigma : float
        Gaussian sensor noise as a fraction of full scale.
    blur_sigma_px : float
        Gaussian lens blur, px.
    max_tilt_deg : float
        Largest tilt of the board plane against the camera.
    fill : (float, float)
        Range of the pattern diagonal's image size, as fractions of the image's smaller side.

    Returns
    -------
    list of TargetView
        One per view, with the true (distorted) corner projections.
    """
    if isinstance(n_views, bool) or int(n_views) != n_views or n_views < 1:
        raise InputError(f"is {n_views!r}", field="n_views", expected="an integer ≥ 1")
    if not 0.0 < max_tilt_deg < 80.0:
        raise InputError(f"is {max_tilt_deg}", field="max_tilt_deg", expected="in (0, 80)")
    grid = [(a, b) for a in (0.25, 0.5, 0.75) for b in (0.25, 0.5, 0.75)]
    order = rng.permutation(len(grid))
    local = camera.with_pose(np.eye(3), np.zeros(3))
    object_points = board.object_points()
    views = []
    for index in range(int(n_views)):
        centre_frac = grid[order[index % len(grid)]]
        pose = _sample_board_pose(camera, board, rng, centre_frac, max_tilt_deg, fill)
        image = render_board_image(camera, board, pose, blur_sigma_px=blur_sigma_px)
        corners = project(local.with_pose(pose[:3, :3], pose[:3, 3]), object_points)
        pose.setflags(write=False)
        corners.setflags(write=False)
        quantized = _quantize(image, bit_depth, noise_sigma, rng)
        views.append(TargetView(image=quantized, cam_from_board=pose, corners_px=corners))
    return views
