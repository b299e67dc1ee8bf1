"""``fragtrack evaluate``: the overall per-camera detection figures pool all experiments."""

from __future__ import annotations

import pytest

from fragtrack.commands.evaluate import _detection_block
from fragtrack.evaluate import DetectionCounts


def test_overall_per_camera_figures_sum_every_experiment():
    counts = [
        DetectionCounts("cam0", 400, 501, 500),
        DetectionCounts("cam1", 500, 605, 500),
        DetectionCounts("cam0", 500, 509, 500),
        DetectionCounts("cam1", 276, 333, 443),
    ]
    block = _detection_block(counts)
    assert block["per_camera"]["cam0"]["precision"] == pytest.approx(900 / 1010)
    assert block["per_camera"]["cam0"]["recall"] == pytest.approx(900 / 1000)
    assert block["per_camera"]["cam1"]["precision"] == pytest.approx(776 / 938)
    assert block["per_camera"]["cam1"]["recall"] == pytest.approx(776 / 943)
    assert block["precision"] == pytest.approx(1676 / 1948)
