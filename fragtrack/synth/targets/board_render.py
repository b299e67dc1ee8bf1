"""A board image: exact ray–plane intersection, analytic or texture anti-aliasing."""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
from scipy.special import erf

from fragtrack.board import BoardSpec
from fragtrack.errors import InputError
from fragtrack.records import Camera
from fragtrack.synth.targets.raster import (
    BACKDROP,
    BLACK,
    DEFAULT_BLUR_PX,
    WHITE,
    _edge_sigma,
    _normal_cdf,
    _normalized_grid,
)

_TEXELS_PER_SQUARE = 96
_SUPERSAMPLE = 4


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
    # Board coordinates of every pixel's ray, H⁻¹ (x, y, 1), column by column (a BLAS product
    # with an inner dimension of 3 is slower than these three fused sums).
    inverse = np.linalg.inv(homography)
    bx, by, w = (
        inverse[i, 0] * xy[:, 0] + inverse[i, 1] * xy[:, 1] + inverse[i, 2] for i in range(3)
    )
    hit = (w > 0).reshape(shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(w > 0, bx / w, 0.0).reshape(shape)
        y = np.where(w > 0, by / w, 0.0).reshape(shape)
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
