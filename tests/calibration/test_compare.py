"""The figures that compare a calibration with the truth."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.calibration.compare import (
    direction_angle_deg,
    distortion_difference_px,
    residual_distortion_px,
    rotation_angle_deg,
)
from fragtrack.records import Camera

TRUE = Camera("c", 1024, 1024, 2600.0, 2598.0, 515.0, 508.0, dist=(-0.1, 0.15, 2e-4, -1e-4, 0))


def _with(**changes) -> Camera:
    values = {k: getattr(TRUE, k) for k in ("fx", "fy", "cx", "cy", "dist")}
    values.update(changes)
    return Camera("c", 1024, 1024, **values)


def test_residual_distortion_ignores_k_but_not_distortion() -> None:
    assert residual_distortion_px(TRUE, TRUE) == pytest.approx(0.0, abs=1e-9)
    # a focal-length and principal-point change is a homography between the ideal images, up to
    # the distortion field it rescales (distortion acts on normalized coordinates): 0.1 % of
    # focal length moves the ≈ 4 px corner distortion by ≈ 0.005 px
    shifted = _with(fx=2602.6, cx=516.0)
    assert residual_distortion_px(shifted, TRUE) < 0.01
    assert distortion_difference_px(shifted, TRUE) > 0.01  # the plain field difference sees it
    # a change of k1 by 1e-3 moves the image corners by ≈ f·k1·r³ ≈ 2600·1e-3·0.28³ ≈ 0.06 px
    bent = _with(dist=(-0.099, 0.15, 2e-4, -1e-4, 0))
    assert 0.01 < residual_distortion_px(bent, TRUE) < 0.1
    centre = np.array([[400.0, 400.0], [620.0, 400.0], [620.0, 620.0], [400.0, 620.0]])
    assert residual_distortion_px(bent, TRUE, within=centre) < residual_distortion_px(bent, TRUE)


def test_angles() -> None:
    c, s = np.cos(0.01), np.sin(0.01)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    assert rotation_angle_deg(rotation, np.eye(3)) == pytest.approx(np.degrees(0.01))
    assert direction_angle_deg([1, 0, 0], [1, 1, 0]) == pytest.approx(45.0)
