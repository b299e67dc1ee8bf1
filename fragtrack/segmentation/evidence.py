"""What a foreground component shows of itself: texture of its own, and shape.

A fragment has texture of its own: its surface and shading make the frame vary from pixel to
pixel far beyond the sensor noise. A cast shadow or a veil of dust has none: the frame there is
the background scaled (shadow) or blended with a smooth haze (dust), so the ratio
frame / background is smooth and its pixel-to-pixel variation is the sensor noise alone.
:func:`component_evidence` measures that variation in noise units, and the component's
solidity (area over convex-hull area, low where two fragments overlap in the view), so that
:mod:`fragtrack.segmentation.auto` asks the network only about the components that need it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from fragtrack.segmentation.background import BackgroundModel

_BINOMIAL = np.array([1.0, 2.0, 1.0], np.float32) / 4.0
_HIGH_PASS_GAIN = 1.0 - 2.0 * 0.25 + float(np.sum(np.outer(_BINOMIAL, _BINOMIAL) ** 2))
"""Variance of (x − 3 × 3 binomial blur of x) for white noise x of unit variance."""
_WINDOW_PX = 5
_BLOB_RADIUS_PX = 3
_EDGE_PX = 4
"""Pixels this close to the component's outline are left out: the outline is an edge, of a
fragment and of a shadow alike, and the energy of a pixel reaches 3 px (the high-pass filter
and the window) plus the outline's partly covered pixel."""


@dataclass(frozen=True)
class ComponentEvidence:
    """What a component shows of itself.

    Attributes
    ----------
    area_px : int
    interior_px : int
        Pixels at least ``_EDGE_PX`` inside the outline (where the texture is measured).
    smooth_fraction : float
        Share of the interior whose local texture energy is at the sensor noise's level (no
        texture of its own: shadow or dust); NaN without interior.
    smooth_blob_fraction : float
        The largest connected smooth region (opened by a disk of ``_BLOB_RADIUS_PX``) over the
        component's area: a shadow or a dust veil is one smooth sheet, a fragment's smooth
        facets are patches between its texture.
    solidity : float
        Area over the area of the convex hull (1 for a convex outline).
    """

    area_px: int
    interior_px: int
    smooth_fraction: float
    smooth_blob_fraction: float
    solidity: float


def texture_energy(frame: np.ndarray, background: np.ndarray, noise_sigma_dn: float) -> np.ndarray:
    """(h, w) local energy of frame / background's pixel-to-pixel variation, in units of what
    the sensor noise alone gives (≈ 1 on a shadow or a dust veil, ≫ 1 on a textured surface).

    Parameters
    ----------
    frame, background : (h, w) ndarray
        A crop of the frame and of the background model (DN).
    noise_sigma_dn : float
        The sensor noise's standard deviation (DN).
    """
    bg = np.maximum(background.astype(np.float32), 1.0)
    ratio = frame.astype(np.float32) / bg
    blurred = cv2.sepFilter2D(ratio, -1, _BINOMIAL, _BINOMIAL, borderType=cv2.BORDER_REFLECT)
    high = ratio - blurred
    # noise of the ratio: σ / background, plus the quantization's 1/12 DN²
    expected = _HIGH_PASS_GAIN * (noise_sigma_dn**2 + 1.0 / 12.0) / (bg * bg)
    local = cv2.blur(high * high / expected, (_WINDOW_PX, _WINDOW_PX))
    return local


def component_evidence(
    frame: np.ndarray,
    model: BackgroundModel,
    inside: np.ndarray,
    box: tuple[int, int, int, int],
    smooth_energy: float,
) -> ComponentEvidence:
    """The evidence of one component.

    Parameters
    ----------
    frame : (H, W) ndarray
    model : BackgroundModel
    inside : (h, w) bool ndarray
        The component's pixels within ``box``.
    box : (u0, v0, u1, v1)
        End-exclusive crop of the frame that ``inside`` covers.
    smooth_energy : float
        Texture energy (:func:`texture_energy`) below which a pixel has no texture of its own.

    Returns
    -------
    ComponentEvidence
    """
    u0, v0, u1, v1 = box
    area = int(np.count_nonzero(inside))
    mask = inside.astype(np.uint8)
    interior = cv2.erode(mask, np.ones((2 * _EDGE_PX + 1,) * 2, np.uint8)).astype(bool)
    n_interior = int(np.count_nonzero(interior))
    if n_interior:
        energy = texture_energy(
            frame[v0:v1, u0:u1], model.background[v0:v1, u0:u1], model.noise_sigma_dn
        )
        smooth_px = interior & (energy < smooth_energy)
        smooth = float(np.count_nonzero(smooth_px)) / n_interior
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * _BLOB_RADIUS_PX + 1,) * 2)
        sheet = cv2.morphologyEx(smooth_px.astype(np.uint8), cv2.MORPH_OPEN, disk)
        n, _, stats, _ = cv2.connectedComponentsWithStats(sheet, connectivity=4)
        blob = float(stats[1:, cv2.CC_STAT_AREA].max()) / area if n > 1 else 0.0
    else:
        smooth, blob = float("nan"), float("nan")
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    hull_area = cv2.contourArea(cv2.convexHull(np.concatenate(contours))) if contours else 0.0
    solidity = min(1.0, area / hull_area) if hull_area > 0 else 1.0
    return ComponentEvidence(area, n_interior, smooth, blob, float(solidity))
