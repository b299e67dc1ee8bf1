"""Synthetic images of calibration targets: planar boards and the steel-sphere rig target.

Both renderers trace every output pixel through the full Brown model: the pixel is undistorted
to a normalized viewing ray (:func:`fragtrack.camera.pixels_to_normalized` /
:func:`fragtrack.camera.unproject`) which is intersected exactly with the board plane or tested
exactly against each sphere's tangent cone.

Anti-aliasing is analytic rather than by supersampling: every edge (square border, circle rim,
sphere silhouette) is given as a signed distance in board or angular units; dividing by the norm
of its gradient over the pixel grid turns it into a signed distance in pixels, and the pixel
value is the normal CDF of that distance over ``σ_edge = sqrt(blur² + 1/12)`` px (a Gaussian lens
blur of ``blur_sigma_px`` combined with the box of the pixel, whose variance is 1/12 px²). A
chessboard is the product of two such filtered square waves, exact along the edges and
point-symmetric about every inner corner, so that corners carry no rendering bias. Gaussian
sensor noise (``noise_sigma`` × full scale) is added, and the image is quantized to
``bit_depth`` bits (8 → uint8; 12 or 16 → uint16 holding 0…2^bits − 1).

Spheres are rendered bright (polished steel under a diffuse dome light, seen as a uniformly
bright disc) on a dark backdrop.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import cv2
import numpy as np
from scipy.special import erf

from fragtrack.camera import pixels_to_normalized, project
from fragtrack.errors import InputError
from fragtrack.records import Camera, Rig

Pattern = Literal["chessboard", "circles", "acircles", "charuco"]
PATTERNS: tuple[str, ...] = ("chessboard", "circles", "acircles", "charuco")
DEFAULT_ARUCO_DICTIONARY = "DICT_4X4_250"
_TEXELS_PER_SQUARE = 96
_SUPERSAMPLE = 4

BLACK = 0.10
WHITE = 0.90
BACKDROP = 0.35
SPHERE_BRIGHT = 0.85
SPHERE_BACKDROP = 0.06
DEFAULT_BLUR_PX = 0.5
_MAX_POSE_TRIES = 400


@dataclass(frozen=True)
class BoardSpec:
    """A planar calibration board.

    Parameters
    ----------
    pattern : {"chessboard", "circles", "acircles", "charuco"}
        Chessboard (``cols × rows`` inner corners), symmetric circle grid or OpenCV's
        asymmetric circle grid (``cols`` circles per row, ``rows`` rows, every other row shifted
        by ``square_mm``; circles of one row are ``2·square_mm`` apart), or a ChArUco board
        (OpenCV's ``CharucoBoard``: ``cols × rows`` *squares*, ArUco markers in the white ones,
        ``(cols − 1)(rows − 1)`` corners that may be seen in part).
    cols, rows : int
        Inner corners or circles along the board's X and Y axes (OpenCV's ``patternSize``);
        squares for ChArUco.
    square_mm : float
        Square side (chessboard, ChArUco), circle spacing (symmetric grid) or half the in-row
        spacing (asymmetric grid, as in OpenCV's samples).
    marker_mm : float, optional
        ChArUco only: marker side (default 0.7 × ``square_mm``).
    dictionary : str, optional
        ChArUco only: the ``cv2.aruco`` dictionary name (default ``DICT_4X4_250``).
    """

    pattern: Pattern
    cols: int
    rows: int
    square_mm: float
    marker_mm: float | None = None
    dictionary: str | None = None

    def __post_init__(self) -> None:
        if self.pattern not in PATTERNS:
            raise InputError(f"is {self.pattern!r}", field="pattern", expected=f"one of {PATTERNS}")
        for name in ("cols", "rows"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 2:
                raise InputError(f"is {value!r}", field=name, expected="an integer ≥ 2")
            object.__setattr__(self, name, int(value))
        if not float(self.square_mm) > 0:
            raise InputError(f"is {self.square_mm}", field="square_mm", expected="> 0 mm")
        object.__setattr__(self, "square_mm", float(self.square_mm))
        if self.pattern != "charuco":
            if self.marker_mm is not None or self.dictionary is not None:
                raise InputError(
                    "is only for ChArUco boards", field="marker_mm/dictionary", expected="None"
                )
            return
        marker = 0.7 * self.square_mm if self.marker_mm is None else float(self.marker_mm)
        if not 0 < marker < self.square_mm:
            raise InputError(f"is {marker}", field="marker_mm", expected="in (0, square_mm)")
        object.__setattr__(self, "marker_mm", marker)
        name = DEFAULT_ARUCO_DICTIONARY if self.dictionary is None else str(self.dictionary)
        if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
            raise InputError(f"is {name!r}", field="dictionary", expected="a cv2.aruco DICT_ name")
        object.__setattr__(self, "dictionary", name)
        markers = (self.cols * self.rows) // 2
        capacity = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList.shape[0]
        if markers > capacity:
            raise InputError(
                f"needs {markers} markers but {name} holds {capacity}",
                field="dictionary",
                expected="a larger dictionary or a smaller board",
            )

    @property
    def pattern_size(self) -> tuple[int, int]:
        """``(cols, rows)``, OpenCV's ``patternSize`` (squares for ChArUco)."""
        return (self.cols, self.rows)

    @property
    def n_points(self) -> int:
        if self.pattern == "charuco":
            return (self.cols - 1) * (self.rows - 1)
        return self.cols * self.rows

    def opencv_charuco(self) -> cv2.aruco.CharucoBoard:
        """The ``cv2.aruco.CharucoBoard`` of a ChArUco spec (mm units)."""
        if self.pattern != "charuco":
            raise InputError(f"is {self.pattern!r}", field="pattern", expected="'charuco'")
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, str(self.dictionary)))
        return cv2.aruco.CharucoBoard(
            (self.cols, self.rows), self.square_mm, float(self.marker_mm), dictionary
        )

    def object_points(self) -> np.ndarray:
        """(N, 3) corner or circle centres in the board frame (mm, Z = 0), OpenCV's order.

        Row by row (``rows`` rows along +Y), each row ``cols`` points along +X. ChArUco: the
        board's ``getChessboardCorners()`` (origin at the outer corner of the squares; a
        corner's index is its ChArUco id).
        """
        if self.pattern == "charuco":
            return np.asarray(self.opencv_charuco().getChessboardCorners(), dtype=np.float64)
        i, j = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        i, j = i.ravel().astype(np.float64), j.ravel().astype(np.float64)
        x = (2.0 * j + i % 2) if self.pattern == "acircles" else j
        return np.column_stack([x * self.square_mm, i * self.square_mm, np.zeros(len(i))])

    def plate_extent_mm(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the physical plate, white margin included."""
        s = self.square_mm
        points = self.object_points()
        margin = 2.0 * s if self.pattern in ("chessboard", "charuco") else 1.0 * s
        return (
            float(points[:, 0].min() - margin),
            float(points[:, 0].max() + margin),
            float(points[:, 1].min() - margin),
            float(points[:, 1].max() + margin),
        )

    @property
    def circle_radius_mm(self) -> float:
        """Radius of the circles of a circle grid (0.25 or 0.35 × ``square_mm``)."""
        return (0.25 if self.pattern == "circles" else 0.35) * self.square_mm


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


def _normal_cdf(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + erf(x / np.sqrt(2.0)))


def _edge_sigma(blur_sigma_px: float) -> float:
    return float(np.sqrt(blur_sigma_px**2 + 1.0 / 12.0))


def _pixel_grid(camera: Camera) -> np.ndarray:
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    return np.column_stack([u.ravel(), v.ravel()])


@lru_cache(maxsize=4)
def _normalized_grid_cached(key: tuple[float, ...]) -> np.ndarray:
    width, height, fx, fy, cx, cy, *dist = key
    camera = Camera("grid", int(width), int(height), fx, fy, cx, cy, dist=dist)
    grid = pixels_to_normalized(camera, _pixel_grid(camera))
    grid.setflags(write=False)
    return grid


def _normalized_grid(camera: Camera) -> np.ndarray:
    """(H·W, 2) undistorted normalized coordinates of every pixel (cached per intrinsics).

    Undistorting every pixel is most of a rendering's cost and the same for every image of one
    camera.
    """
    key = (camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy)
    return _normalized_grid_cached(key + tuple(float(v) for v in camera.dist))


def _quantize(
    value: np.ndarray, bit_depth: int, noise_sigma: float, rng: np.random.Generator
) -> np.ndarray:
    if bit_depth not in (8, 12, 16):
        raise InputError(f"is {bit_depth}", field="bit_depth", expected="8, 12 or 16")
    if not noise_sigma >= 0:
        raise InputError(f"is {noise_sigma}", field="noise_sigma", expected="≥ 0")
    full = float(2**bit_depth - 1)
    noisy = value + rng.normal(0.0, noise_sigma, size=value.shape) if noise_sigma else value
    counts = np.rint(np.clip(noisy, 0.0, 1.0) * full)
    return counts.astype(np.uint8 if bit_depth == 8 else np.uint16)


def _grid_gradient_norm(field: np.ndarray) -> np.ndarray:
    """Norm of the pixel-grid gradient of an (H, W) field (units per pixel)."""
    d_v, d_u = np.gradient(field)
    return np.hypot(d_u, d_v)


def _filtered_square_wave(coord: np.ndarray, period_half: float, sigma: np.ndarray) -> np.ndarray:
    """±1 square wave with edges at multiples of ``period_half``, Gaussian-filtered."""
    k = np.floor(coord / period_half)
    parity = np.where(k % 2 == 0, 1.0, -1.0)
    frac = coord - k * period_half
    distance = np.minimum(frac, period_half - frac)
    return parity * erf(distance / (np.sqrt(2.0) * sigma))


def _box_coverage(
    x: np.ndarray,
    y: np.ndarray,
    box: tuple[float, float, float, float],
    gx: np.ndarray,
    gy: np.ndarray,
    sigma_px: float,
) -> np.ndarray:
    """Filtered indicator of an axis-aligned board rectangle (signed distance in pixels)."""
    x0, x1, y0, y1 = box
    sd_x = np.minimum(x - x0, x1 - x) / gx
    sd_y = np.minimum(y - y0, y1 - y) / gy
    return _normal_cdf(np.minimum(sd_x, sd_y) / sigma_px)


def _circle_coverage(
    board: BoardSpec, x: np.ndarray, y: np.ndarray, jac: np.ndarray, sigma_px: float
) -> np.ndarray:
    """Filtered indicator of the union of the grid's circles (circles are well separated)."""
    s = board.square_mm
    radius = board.circle_radius_mm
    best = np.full(x.shape, np.inf)
    best_dx = np.zeros_like(x)
    best_dy = np.zeros_like(x)
    row0 = np.floor(y / s)
    for delta in (0.0, 1.0):
        row = np.clip(row0 + delta, 0, board.rows - 1)
        if board.pattern == "acircles":
            col = np.clip(np.rint((x / s - row % 2) / 2.0), 0, board.cols - 1)
            cx = (2.0 * col + row % 2) * s
        else:
            col = np.clip(np.rint(x / s), 0, board.cols - 1)
            cx = col * s
        dx, dy = x - cx, y - row * s
        rho = np.hypot(dx, dy)
        closer = rho < best
        best = np.where(closer, rho, best)
        best_dx = np.where(closer, dx, best_dx)
        best_dy = np.where(closer, dy, best_dy)
    rho = np.maximum(best, 1e-9)
    nx, ny = best_dx / rho, best_dy / rho
    # d rho / d(u, v) = J^T n, with J[i, j] = d(board_i) / d(pixel_j).
    grad_u = jac[0, 0] * nx + jac[1, 0] * ny
    grad_v = jac[0, 1] * nx + jac[1, 1] * ny
    sd_px = (radius - best) / np.maximum(np.hypot(grad_u, grad_v), 1e-12)
    return _normal_cdf(sd_px / sigma_px)


def render_board_image(
    camera: Camera,
    board: BoardSpec,
    cam_from_board: np.ndarray,
    *,
    blur_sigma_px: float = DEFAULT_BLUR_PX,
) -> np.ndarray:
    """Noise-free (H, W) float image in [0, 1] of ``board`` at pose ``cam_from_board``.

    Parameters
    ----------
    camera : Camera
        Intrinsics and distortion (its pose is ignored).
    board : BoardSpec
        The board.
    cam_from_board : (4, 4) ndarray
        Board pose in the camera frame (mm).
    blur_sigma_px : float
        Standard deviation of the Gaussian lens blur, px.
    """
    pose = np.asarray(cam_from_board, dtype=np.float64)
    if pose.shape != (4, 4):
        raise InputError(f"has shape {pose.shape}", field="cam_from_board", expected="(4, 4)")
    if not blur_sigma_px >= 0:
        raise InputError(f"is {blur_sigma_px}", field="blur_sigma_px", expected="≥ 0")
    sigma_px = _edge_sigma(blur_sigma_px)
    shape = (camera.height, camera.width)
    xy = _normalized_grid(camera)
    homography = np.column_stack([pose[:3, 0], pose[:3, 1], pose[:3, 3]])
    rays = np.column_stack([xy, np.ones(len(xy))])
    board_h = np.linalg.solve(homography, rays.T).T
    w = board_h[:, 2]
    hit = (w > 0).reshape(shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(w > 0, board_h[:, 0] / w, 0.0).reshape(shape)
        y = np.where(w > 0, board_h[:, 1] / w, 0.0).reshape(shape)
    d_xv, d_xu = np.gradient(x)
    d_yv, d_yu = np.gradient(y)
    jac = np.array([[d_xu, d_xv], [d_yu, d_yv]])
    gx = np.maximum(np.hypot(d_xu, d_xv), 1e-12)
    gy = np.maximum(np.hypot(d_yu, d_yv), 1e-12)
    plate = _box_coverage(x, y, board.plate_extent_mm(), gx, gy, sigma_px)
    s = board.square_mm
    if board.pattern == "chessboard":
        squares_box = (-s, board.cols * s, -s, board.rows * s)
        inside = _box_coverage(x, y, squares_box, gx, gy, sigma_px)
        # Clamp so that the outer border of the squares is drawn by ``inside`` alone (a filtered
        # square wave there would fade the outermost squares into a grey seam).
        x_in = np.clip(x, -0.75 * s, (board.cols - 0.25) * s)
        y_in = np.clip(y, -0.75 * s, (board.rows - 0.25) * s)
        checker = _filtered_square_wave(x_in, s, sigma_px * gx) * _filtered_square_wave(
            y_in, s, sigma_px * gy
        )
        checker_value = 0.5 * (WHITE + BLACK) + 0.5 * (WHITE - BLACK) * checker
        face = inside * checker_value + (1.0 - inside) * WHITE
    elif board.pattern == "charuco":
        face = _charuco_face(board, x, y, blur_sigma_px)
    else:
        disc = _circle_coverage(board, x, y, jac, sigma_px)
        face = disc * BLACK + (1.0 - disc) * WHITE
    value = plate * face + (1.0 - plate) * BACKDROP
    return np.where(hit, value, BACKDROP)


@lru_cache(maxsize=4)
def _charuco_texture(board: BoardSpec) -> np.ndarray:
    size = (board.cols * _TEXELS_PER_SQUARE, board.rows * _TEXELS_PER_SQUARE)
    texture = board.opencv_charuco().generateImage(size, marginSize=0, borderBits=1)
    scaled = (BLACK + (WHITE - BLACK) * (texture.astype(np.float32) / 255.0)).astype(np.float32)
    scaled.setflags(write=False)
    return scaled


def _charuco_face(
    board: BoardSpec, x: np.ndarray, y: np.ndarray, blur_sigma_px: float
) -> np.ndarray:
    """A ChArUco board by texture mapping (markers are not analytic shapes).

    OpenCV's own board image (``generateImage``, 96 texels per square) is looked up bilinearly
    at 4 × 4 sub-pixel positions per pixel (board coordinates interpolated from the pixel
    centres' exact ones; the map is smooth), box-averaged to the pixel and blurred by the lens.
    """
    height, width = x.shape
    factor = _SUPERSAMPLE
    texels_per_mm = _TEXELS_PER_SQUARE / board.square_mm
    # cv2.resize puts sub-sample k of pixel i at i + (k + 0.5)/factor − 0.5, as we want.
    map_x = cv2.resize(
        x.astype(np.float32), (width * factor, height * factor), interpolation=cv2.INTER_LINEAR
    )
    map_y = cv2.resize(
        y.astype(np.float32), (width * factor, height * factor), interpolation=cv2.INTER_LINEAR
    )
    texture = _charuco_texture(board)
    samples = cv2.remap(
        texture,
        map_x * texels_per_mm - 0.5,
        map_y * texels_per_mm - 0.5,
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=WHITE,
    )
    face = cv2.resize(samples, (width, height), interpolation=cv2.INTER_AREA).astype(np.float64)
    if blur_sigma_px > 0:
        face = cv2.GaussianBlur(face, (0, 0), blur_sigma_px)
    return face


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


# ---------------------------------------------------------------------------------------------
# Sphere target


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
