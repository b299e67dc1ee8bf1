"""Anti-aliased test images with analytic pixel coverage of disks and axis-aligned ellipses.

The coverage of a pixel (a unit square centred on its integer coordinates, OpenCV convention)
by a disk is computed in closed form from the antiderivative of the chord half-length
``s(x) = sqrt(r² − x²)``; an axis-aligned ellipse is a disk stretched along the axes, so its
coverage is the stretched disk's times the area ratio. No supersampling: the images are exact.
"""

from __future__ import annotations

import numpy as np


def _chord_integral(x: np.ndarray, r: float) -> np.ndarray:
    """∫_{-r}^{x} sqrt(r² − X²) dX for x clipped to [-r, r]."""
    x = np.clip(x, -r, r)
    return 0.5 * (x * np.sqrt(np.maximum(r * r - x * x, 0.0)) + r * r * np.arcsin(x / r)) + (
        0.25 * np.pi * r * r
    )


def _below_left(x: np.ndarray, y: np.ndarray, r: float) -> np.ndarray:
    """Area of the disk of radius r at the origin with X ≤ x and Y ≤ y (vectorized)."""
    x = np.clip(x, -r, r)
    a = np.sqrt(np.maximum(r * r - y * y, 0.0))  # |X| < a: the line Y = y cuts the chord
    out = np.zeros(np.broadcast(x, y).shape)
    x, y, a = np.broadcast_arrays(x, y, a)
    pos = y >= 0
    # y ≥ 0: full chords 2 s(X) for |X| ≥ a, y + s(X) for |X| < a.
    lo = np.minimum(x, -a)
    full_left = 2.0 * _chord_integral(lo, r)
    mid_hi = np.clip(x, -a, a)
    mid = y * (mid_hi + a) + _chord_integral(mid_hi, r) - _chord_integral(-a, r)
    hi = np.maximum(x, a)
    full_right = 2.0 * (_chord_integral(hi, r) - _chord_integral(a, r))
    out_pos = full_left + mid + full_right
    # y < 0: only |X| < a contributes, with y + s(X).
    neg_hi = np.clip(x, -a, a)
    out_neg = y * (neg_hi + a) + _chord_integral(neg_hi, r) - _chord_integral(-a, r)
    out = np.where(pos, out_pos, np.where(y <= -r, 0.0, out_neg))
    return out


def ellipse_coverage(
    shape: tuple[int, int], center_uv: tuple[float, float], semi_axes: tuple[float, float]
) -> np.ndarray:
    """(H, W) fraction of each pixel covered by an axis-aligned ellipse.

    Parameters
    ----------
    shape : (H, W)
    center_uv : (u, v) centre in pixels
    semi_axes : (a_u, a_v) semi-axes along u and v, pixels
    """
    height, width = shape
    au, av = semi_axes
    r = 1.0
    u_edges = (np.arange(width + 1) - 0.5 - center_uv[0]) / au
    v_edges = (np.arange(height + 1) - 0.5 - center_uv[1]) / av
    f = _below_left(u_edges[None, :], v_edges[:, None], r)
    cells = f[1:, 1:] - f[:-1, 1:] - f[1:, :-1] + f[:-1, :-1]
    return np.clip(cells * au * av, 0.0, 1.0)


def render(
    coverage: np.ndarray,
    *,
    background: float,
    foreground: float,
    noise_sigma: float,
    dtype: type,
    rng: np.random.Generator,
) -> np.ndarray:
    """An integer image: background blended with foreground by coverage, plus Gaussian noise."""
    image = background + (foreground - background) * coverage
    image = image + rng.normal(0.0, noise_sigma, size=image.shape)
    top = np.iinfo(dtype).max
    return np.clip(np.rint(image), 0, top).astype(dtype)
