"""Board poses that cover the image, and the rendered board views with their truth."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fragtrack.board import BoardSpec
from fragtrack.camera import pixels_to_normalized, project
from fragtrack.errors import InputError
from fragtrack.records import Camera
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
    *,
    roll_deg: float = 0.0,
    min_tilt_frac: float = 0.3,
) -> np.ndarray:
    """A board pose with the whole pattern inside the image, centred near ``centre_frac``.

    The tilt is ``U(min_tilt_frac, 1) · max_tilt_deg`` about a random in-plane axis, the roll
    about the board normal ``roll_deg ± U(max_roll_deg)``.
    """
    corners = _pattern_corners(board)
    diagonal = float(np.linalg.norm(corners[2] - corners[0]))
    centre = corners.mean(axis=0)
    size = min(camera.width, camera.height)
    f = 0.5 * (camera.fx + camera.fy)
    local = camera.with_pose(np.eye(3), np.zeros(3))
    for attempt in range(_MAX_POSE_TRIES):
        shrink = 1.0 - 0.5 * attempt / _MAX_POSE_TRIES
        tilt = np.deg2rad(rng.uniform(min_tilt_frac, 1.0) * max_tilt_deg)
        phi = rng.uniform(0.0, 2.0 * np.pi)
        roll = np.deg2rad(roll_deg + rng.uniform(-max_roll_deg, max_roll_deg))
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
        if abs(float(normal @ ray)) < np.cos(np.deg2rad(min(max_tilt_deg + 20.0, 85.0))):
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


@dataclass(frozen=True)
class ViewDesign:
    """How the board views of a calibration are laid out (the network design).

    The defaults are the foundation's general-purpose design (tilts 13.5–45°, ±25° roll), which
    every board pattern is detected in; :data:`NARROW_FIELD_DESIGN` is the one for narrow-field
    cameras and chessboards.

    Parameters
    ----------
    max_tilt_deg : float
        Largest tilt of the board plane against the camera, in (0, 80).
    min_tilt_frac : float
        Tilts are drawn in ``[min_tilt_frac, 1] · max_tilt_deg``, in [0, 1].
    roll_steps : int
        Roll orientations cycled through, ``360° / roll_steps`` apart (1: unrolled; 4: 0°, 90°,
        180°, 270°).
    roll_jitter_deg : float
        Uniform roll about each orientation, ±degrees (≥ 0).
    fill : (float, float)
        Range of the pattern diagonal's image size, as fractions of the image's smaller side.
    """

    max_tilt_deg: float = 45.0
    min_tilt_frac: float = 0.3
    roll_steps: int = 1
    roll_jitter_deg: float = 25.0
    fill: tuple[float, float] = (0.8, 1.2)

    def __post_init__(self) -> None:
        if not 0.0 < self.max_tilt_deg < 80.0:
            raise InputError(f"is {self.max_tilt_deg}", field="max_tilt_deg", expected="in (0, 80)")
        if not 0.0 <= self.min_tilt_frac <= 1.0:
            raise InputError(
                f"is {self.min_tilt_frac}", field="min_tilt_frac", expected="in [0, 1]"
            )
        steps = self.roll_steps
        if isinstance(steps, bool) or int(steps) != steps or steps < 1:
            raise InputError(f"is {steps!r}", field="roll_steps", expected="an integer ≥ 1")
        if not self.roll_jitter_deg >= 0.0:
            raise InputError(f"is {self.roll_jitter_deg}", field="roll_jitter_deg", expected="≥ 0")
        low, high = self.fill
        if not 0.0 < low <= high:
            raise InputError(f"is {self.fill}", field="fill", expected="0 < low ≤ high")


NARROW_FIELD_DESIGN = ViewDesign(
    max_tilt_deg=60.0, min_tilt_frac=0.5, roll_steps=4, roll_jitter_deg=15.0, fill=(1.0, 1.4)
)
"""Views for a narrow-field camera (f ≈ 2600 px on 1024², ±11°): tilts of 30–60° (the
perspective of a tilted board is what separates the principal point from the board pose),
rolls of 0/90/180/270° ± 15° and the pattern as large as the image allows (1.0–1.4 × the
image side along its diagonal), so that the views reach the image corners. Chessboards are
found in all of these views; circle grids are not always at 60°."""


_GRID = [(a, b) for a in (0.25, 0.5, 0.75) for b in (0.25, 0.5, 0.75)]
"""Image positions (fractions of width, height) the board centres cycle through."""


def _view_pose(
    camera: Camera,
    board: BoardSpec,
    rng: np.random.Generator,
    design: ViewDesign,
    index: int,
    order: np.ndarray,
) -> np.ndarray:
    """Pose of view ``index``: image position ``_GRID[order[index % 9]]``, orientation
    ``index % roll_steps``."""
    steps = design.roll_steps
    # 9 positions and 4 orientations: over 36 views, every position in every orientation once
    roll_deg = 360.0 / steps * (index % steps)
    return _sample_board_pose(
        camera,
        board,
        rng,
        _GRID[order[index % len(_GRID)]],
        design.max_tilt_deg,
        design.fill,
        design.roll_jitter_deg,
        roll_deg=roll_deg,
        min_tilt_frac=design.min_tilt_frac,
    )


def sample_view_poses(
    camera: Camera,
    board: BoardSpec,
    n_views: int,
    rng: np.random.Generator,
    design: ViewDesign | None = None,
) -> list[np.ndarray]:
    """The board poses of ``n_views`` views, as :func:`render_board_views` draws them.

    Without rendering: for studies of a design from the true corner projections (the poses
    differ from a rendering's with the same ``rng``, which also draws the image noise).

    Returns
    -------
    list of (4, 4) ndarray
        ``cam_from_board`` of each view.
    """
    if isinstance(n_views, bool) or int(n_views) != n_views or n_views < 1:
        raise InputError(f"is {n_views!r}", field="n_views", expected="an integer ≥ 1")
    design = ViewDesign() if design is None else design
    order = rng.permutation(len(_GRID))
    return [_view_pose(camera, board, rng, design, i, order) for i in range(int(n_views))]


def render_board_views(
    camera: Camera,
    board: BoardSpec,
    n_views: int,
    rng: np.random.Generator,
    *,
    bit_depth: int = 8,
    noise_sigma: float = 0.004,
    blur_sigma_px: float = DEFAULT_BLUR_PX,
    design: ViewDesign | None = None,
    max_tilt_deg: float | None = None,
    fill: tuple[float, float] | None = None,
) -> list[TargetView]:
    """Render ``n_views`` images of ``board`` in varied poses, seen by ``camera``.

    Board centres cycle through a 3 × 3 grid of image positions (shuffled, jittered) so that
    the views together cover the image corners, where distortion is observable; tilts and rolls
    follow ``design`` (tilts about a random in-plane axis; the roll orientations cycle so that
    every image position is seen in several of them). Every view holds the whole pattern with
    half a square of its white margin (the rest of the plate may leave the image, so that the
    pattern reaches into the image corners). The pattern's diagonal spans ``design.fill`` (a
    range of fractions) of the image's smaller side.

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
    design : ViewDesign, optional
        Tilts, rolls and image size of the views (default ``ViewDesign()``).
    max_tilt_deg : float, optional
        Overrides ``design.max_tilt_deg``.
    fill : (float, float), optional
        Overrides ``design.fill``.

    Returns
    -------
    list of TargetView
        One per view, with the true (distorted) corner projections.
    """
    if isinstance(n_views, bool) or int(n_views) != n_views or n_views < 1:
        raise InputError(f"is {n_views!r}", field="n_views", expected="an integer ≥ 1")
    design = ViewDesign() if design is None else design
    overrides = {"max_tilt_deg": max_tilt_deg, "fill": fill}
    design = replace(design, **{k: v for k, v in overrides.items() if v is not None})
    order = rng.permutation(len(_GRID))
    local = camera.with_pose(np.eye(3), np.zeros(3))
    object_points = board.object_points()
    views = []
    for index in range(int(n_views)):
        pose = _view_pose(camera, board, rng, design, index, order)
        image = render_board_image(camera, board, pose, blur_sigma_px=blur_sigma_px)
        corners = project(local.with_pose(pose[:3, :3], pose[:3, 3]), object_points)
        pose.setflags(write=False)
        corners.setflags(write=False)
        quantized = _quantize(image, bit_depth, noise_sigma, rng)
        views.append(TargetView(image=quantized, cam_from_board=pose, corners_px=corners))
    return views
