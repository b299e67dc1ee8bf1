"""A solid texture fixed to each fragment: 3D value noise of object coordinates.

The albedo at an object point is read from a 3D grid of smoothed random values (two octaves,
features ~1.2 mm and ~0.5 mm across, i.e. ~25 px and ~10 px at the default 21 px/mm) by trilinear
interpolation. It moves and turns with the fragment, so Structure-from-Motion finds features
that are fixed to the object.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter, map_coordinates

from fragtrack.errors import InputError

_OCTAVES_MM = ((1.2, 0.6), (0.5, 0.4))
"""(feature size in mm, weight) of the octaves."""


@dataclass(frozen=True, eq=False)
class SolidTexture:
    """Albedo values on a regular grid in a fragment's object frame.

    Attributes
    ----------
    values : (nx, ny, nz) ndarray of float32
        Albedo at the grid nodes, in (0, 1).
    origin_mm : (3,) ndarray
        Object coordinates of node (0, 0, 0).
    spacing_mm : float
        Grid spacing.
    """

    values: np.ndarray
    origin_mm: np.ndarray
    spacing_mm: float

    def sample(self, points_mm: np.ndarray) -> np.ndarray:
        """Albedo at (N, 3) object points (trilinear; points outside take the nearest node)."""
        points = np.asarray(points_mm, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise InputError(f"has shape {points.shape}", field="points_mm", expected="(N, 3)")
        coords = ((points - self.origin_mm) / self.spacing_mm).T
        return map_coordinates(self.values, coords, order=1, mode="nearest").astype(np.float32)


def make_texture(
    rng: np.random.Generator,
    radius_mm: float,
    *,
    mean_albedo: float = 0.45,
    contrast: float = 0.2,
    spacing_mm: float = 0.25,
) -> SolidTexture:
    """Draw a solid texture covering the ball of ``radius_mm`` around the object origin.

    Parameters
    ----------
    rng : numpy.random.Generator
    radius_mm : float
        Bounding radius of the fragment.
    mean_albedo, contrast : float
        Mean albedo and the standard deviation of the texture about it (clipped to 0.05–0.95).
    spacing_mm : float
        Grid spacing; it must resolve the finest octave (0.5 mm).
    """
    if not radius_mm > 0:
        raise InputError(f"is {radius_mm}", field="radius_mm", expected="a positive radius")
    n = int(np.ceil(2.0 * radius_mm / spacing_mm)) + 3
    origin = np.full(3, -spacing_mm * (n - 1) / 2.0)
    field = np.zeros((n, n, n), dtype=np.float32)
    for size_mm, weight in _OCTAVES_MM:
        octave = gaussian_filter(
            rng.standard_normal((n, n, n)).astype(np.float32),
            sigma=size_mm / spacing_mm / 2.0,
            mode="wrap",
        )
        octave /= max(float(octave.std()), 1e-12)
        field += weight * octave
    field /= max(float(field.std()), 1e-12)
    values = np.clip(mean_albedo + contrast * field, 0.05, 0.95).astype(np.float32)
    return SolidTexture(values=values, origin_mm=origin, spacing_mm=float(spacing_mm))
