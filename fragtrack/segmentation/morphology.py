"""Small morphology helpers shared by the segmentation modules."""

from __future__ import annotations

import cv2
import numpy as np


def disk(radius: int) -> np.ndarray:
    """The (2r + 1, 2r + 1) uint8 elliptic structuring element of radius ``radius``."""
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def fill_holes(pixels: np.ndarray) -> np.ndarray:
    """(h, w) bool: ``pixels`` with their holes (4-connected background not reaching the
    array's edge) filled.

    Examples
    --------
    >>> import numpy as np
    >>> ring = np.ones((5, 5), bool); ring[2, 2] = False
    >>> bool(fill_holes(ring).all())
    True
    """
    n, labels = cv2.connectedComponents((~pixels).view(np.uint8), connectivity=4)
    edge = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    hole = np.ones(n, dtype=bool)
    hole[0] = False
    hole[edge] = False
    return pixels | hole[labels]
