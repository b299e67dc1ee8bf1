"""Cast shadows taken out of a foreground component: smooth sheets of one ratio.

A shadow on the background differs from the background but has no texture of its own: there
the frame is the background scaled by the share of light the shadow leaves, so the ratio
frame / background is one value, smooth over a few pixels, its variation about a local average
the sensor noise alone. A fragment's surface varies at that scale. So the smooth pixels of a
component that have the most common ratio among them and form a sheet (they survive an opening
by a disk of ``sheet_radius_px``) reaching the component's outline are a shadow; the sheet is
grown into the band next to it that has its ratio (the band that the smoothness window blurs
at the sheet's edge), and the rest of the component, less the thin remnants of the sheet's
outer rim, is fragment. A component that is all sheet is no fragment. A veil of dust, whose
opacity varies across it, is not one ratio and is not taken out.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fragtrack.config import SegmentationConfig
from fragtrack.segmentation.morphology import disk, fill_holes

_SCALE_PX = 2.0
"""Standard deviation of the Gaussian whose residual measures smoothness."""
_WINDOW_PX = 7
"""Box window over which the residual's energy is averaged."""
_BLUR_REACH_PX = int(3 * _SCALE_PX) + _WINDOW_PX // 2
"""How far an edge raises the energy: the Gaussian's support and the window's half."""
_RATIO_SIGMAS = 4.0
"""A pixel has the sheet's ratio when within this many of its noise sigmas of it."""
_RIM_RADIUS_PX = 2
"""What is left of a sheet's outer rim (its edge against the lit background) is at most
``2 · _RIM_RADIUS_PX`` px wide: an opening of that radius removes it."""


def _holding(pixels: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """The 8-connected components of ``pixels`` (bool) that hold a pixel of ``seeds``."""
    n, labels = cv2.connectedComponents(pixels.view(np.uint8), connectivity=8)
    held = np.zeros(n, dtype=bool)
    held[labels[seeds & pixels]] = True
    held[0] = False
    return held[labels]


def _residual_gain() -> float:
    """Variance of (x − Gaussian blur of x) for white noise x of unit variance."""
    kernel = cv2.getGaussianKernel(4 * int(np.ceil(3 * _SCALE_PX)) + 1, _SCALE_PX)
    weights = kernel @ kernel.T
    centre = weights[weights.shape[0] // 2, weights.shape[1] // 2]
    return float(1.0 - 2.0 * centre + np.sum(weights**2))


_GAIN = _residual_gain()


def smoothness_energy(ratio: np.ndarray, ratio_sigma: np.ndarray) -> np.ndarray:
    """(h, w) local energy of ``ratio``'s residual about its Gaussian blur, in units of what
    noise of standard deviation ``ratio_sigma`` alone gives (≈ 1 on a shadow or a veil)."""
    residual = ratio - cv2.GaussianBlur(ratio, (0, 0), _SCALE_PX, borderType=cv2.BORDER_REFLECT)
    return cv2.blur(residual * residual / (_GAIN * ratio_sigma**2), (_WINDOW_PX, _WINDOW_PX))


@dataclass(frozen=True, eq=False)
class Sheet:
    """What :func:`split_sheet` took out of a component.

    Attributes
    ----------
    pixels : (h, w) bool ndarray
        The sheet's pixels (with the band it took and the remnant of its rim).
    ratio : float
        Its frame / background ratio (the share of light a shadow leaves).
    """

    pixels: np.ndarray
    ratio: float


def textured_part(
    frame: np.ndarray,
    background: np.ndarray,
    noise_sigma_dn: float,
    inside: np.ndarray,
    config: SegmentationConfig,
) -> np.ndarray:
    """The pixels of a component that are not a smooth sheet (:func:`split_sheet`)."""
    return split_sheet(frame, background, noise_sigma_dn, inside, config)[0]


def split_sheet(
    frame: np.ndarray,
    background: np.ndarray,
    noise_sigma_dn: float,
    inside: np.ndarray,
    config: SegmentationConfig,
) -> tuple[np.ndarray, Sheet | None]:
    """The pixels of a component that are not a smooth sheet (a cast shadow), and the sheet.

    Parameters
    ----------
    frame, background : (h, w) ndarray
        A crop of the frame and of the background model (DN) around the component.
    noise_sigma_dn : float
        The sensor noise's standard deviation (DN).
    inside : (h, w) bool ndarray
        The component's pixels in the crop.
    config : SegmentationConfig
        ``sheet_energy`` and ``sheet_radius_px`` define a sheet.

    Returns
    -------
    fragment : (h, w) bool ndarray
        ``inside`` itself when the component holds no sheet; otherwise its fragment pixels
        (empty when it is all sheet).
    sheet : Sheet or None
        None when the component holds no sheet.

    Examples
    --------
    >>> import numpy as np
    >>> from fragtrack.config import SegmentationConfig
    >>> background = np.full((40, 40), 1000.0, np.float32)
    >>> shadow = background * 0.5  # a shadow over the whole crop: no fragment in it
    >>> inside = np.zeros((40, 40), bool); inside[5:35, 5:35] = True
    >>> fragment, sheet = split_sheet(np.where(inside, shadow, background), background, 1.0,
    ...                               inside, SegmentationConfig())
    >>> bool(fragment.any()), round(sheet.ratio, 2)
    (False, 0.5)
    """
    bg = np.maximum(background.astype(np.float32), 1.0)
    ratio = frame.astype(np.float32) / bg
    # the ratio's noise per pixel (and the quantization's 1/12 DN²)
    ratio_sigma = np.sqrt(noise_sigma_dn**2 + 1.0 / 12.0) / bg
    energy = smoothness_energy(ratio, ratio_sigma)
    smooth = inside & (energy < config.sheet_energy)
    if not smooth.any():
        return inside, None
    # A shadow is one ratio, the noise aside: the mode of the smooth pixels' ratio.
    values = ratio[smooth]
    width = float(np.median(ratio_sigma[smooth]))
    counts, edges = np.histogram(values, bins=max(1, int(np.ptp(values) / width) + 1))
    peak = int(np.argmax(counts))
    shade = 0.5 * float(edges[peak] + edges[peak + 1])
    alike = np.abs(ratio - shade) <= _RATIO_SIGMAS * ratio_sigma
    opening = disk(config.sheet_radius_px)
    sheet = cv2.morphologyEx((smooth & alike).view(np.uint8), cv2.MORPH_OPEN, opening).view(bool)
    # A shadow reaches the component's outline, which keeps it only as far off as an edge
    # raises the energy; a smooth patch of a fragment's own surface is enclosed by its
    # texture.
    band = disk(config.sheet_radius_px + _BLUR_REACH_PX)
    outline = inside & ~cv2.erode(inside.view(np.uint8), band).view(bool)
    sheet = _holding(sheet, outline)
    if not sheet.any():
        return inside, None
    # the band next to the sheet that the smoothness window blurred, where the ratio is the
    # sheet's
    reach = cv2.dilate(sheet.view(np.uint8), disk(_BLUR_REACH_PX + 1)).view(bool)
    grown = _holding(inside & (sheet | (reach & alike)), sheet)
    rest = inside & ~grown
    if not rest.any():
        return rest, Sheet(grown, shade)
    # less the rim of the sheet left against the background: thin, and without texture
    rim = disk(_RIM_RADIUS_PX)
    core = cv2.morphologyEx(rest.view(np.uint8), cv2.MORPH_OPEN, rim)
    for _ in range(_RIM_RADIUS_PX):
        core = cv2.dilate(core, np.ones((3, 3), np.uint8)) & rest.view(np.uint8)
    fragment = _holding(fill_holes(core.view(bool)), energy >= config.sheet_energy)
    return fragment, Sheet(inside & ~fragment, shade)
