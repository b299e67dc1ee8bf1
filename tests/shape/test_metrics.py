"""Mesh comparison and the evaluation's volume figures."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from fragtrack.shape.metrics import chamfer_distance, volume_iou, volume_scores


def test_iou_and_chamfer_of_shifted_boxes():
    a = trimesh.creation.box((10.0, 10.0, 10.0))
    b = a.copy()
    b.apply_translation((5.0, 0.0, 0.0))
    assert volume_iou(a, b) == pytest.approx(500.0 / 1500.0)
    assert volume_iou(a, a) == pytest.approx(1.0)
    assert chamfer_distance(a, a) == pytest.approx(0.0, abs=1e-9)
    # a unit-offset sphere pair: every point is ~1 mm from the other surface (to 5 % here,
    # from the sampling and the icosphere's facets)
    s = trimesh.creation.icosphere(4, radius=5.0)
    t = trimesh.creation.icosphere(4, radius=6.0)
    assert chamfer_distance(s, t, samples=2000) == pytest.approx(1.0, rel=0.05)


def test_volume_scores():
    true = np.array([100.0, 200.0, 300.0, 400.0])
    bound = np.array([150.0, 280.0, 290.0, np.nan])  # the third misses; the fourth has no hull
    bound_hi = bound * 1.05
    estimate = np.array([105.0, 190.0, 270.0, np.nan])
    low, high = estimate * 0.8, estimate * 1.2
    scores = volume_scores(true, bound, bound_hi, estimate, low, high)
    assert scores["fragments"] == 3
    assert scores["bound_coverage"] == pytest.approx(1.0)  # 290·1.05 ≥ 300
    assert scores["bound_median_error_pct"] == pytest.approx(40.0)
    assert scores["estimate_median_abs_error_pct"] == pytest.approx(5.0)
    assert scores["interval_coverage"] == pytest.approx(1.0)
