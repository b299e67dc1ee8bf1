"""Component boxes from outer boundaries agree with OpenCV's full statistics pass."""

from __future__ import annotations

import cv2
import numpy as np

from fragtrack.segmentation.background import component_boxes


def test_boxes_match_connected_components_with_stats():
    rng = np.random.default_rng(31)
    mask = np.zeros((120, 160), np.uint8)
    mask[0:5, 0:7] = 255  # in the corner
    mask[119, 100:160] = 255  # a 1 px line along the bottom edge
    mask[30:60, 40:80] = 255  # a ring around a hole ...
    mask[35:55, 45:75] = 0
    mask[40:50, 50:60] = 255  # ... with a component inside the hole
    mask[70, 20] = 255  # a single pixel
    mask[80:90, 90:95] = 255  # two blocks touching at a corner: one 8-connected component
    mask[90:95, 95:100] = 255
    mask |= (rng.random(mask.shape) < 0.01).astype(np.uint8) * 255  # scattered specks
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    boxes = component_boxes(mask, labels)
    assert [label for label, _ in boxes] == list(range(1, n))
    for label, box in boxes:
        assert box == tuple(int(s) for s in stats[label, :4]), label
    assert component_boxes(np.zeros_like(mask), np.zeros(mask.shape, np.int32)) == []
