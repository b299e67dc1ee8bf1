"""Shared raster helpers of the target renderers: pixel rays, edges, noise, quantization."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.special import erf

from fragtrack.camera import pixels_to_normalized
from fragtrack.errors import InputError
from fragtrack.records import Camera

BLACK = 0.10
WHITE = 0.90
BACKDROP = 0.35
SPHERE_BRIGHT = 0.85
SPHERE_BACKDROP = 0.06
DEFAULT_BLUR_PX = 0.5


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
