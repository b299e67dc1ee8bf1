"""One detection per fragment: a shaded, textured fragment is not split; touching ones are.

The rendered fragments of ``fragtrack.synth`` have faces of different brightness and a
texture: a face turned towards the light can have less than half the contrast of the rest
(the contour level), with specks of full contrast on it and spots that fall below the
threshold. Those specks used to become detections of their own. The images here draw that
case with analytic coverage (``tests.segmentation.drawing``): an ellipse whose right part is a
faint face at 35 % contrast with full-contrast specks and below-threshold spots.
"""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.config import SegmentationConfig
from fragtrack.segmentation import contour_from_flat, polygon_area
from tests.segmentation.drawing import ellipse_coverage, render
from tests.segmentation.test_background import BACKGROUND, SHAPE, SIGMA, _model, _segment

CONTRAST = 2000.0  # DN, the dark face (the fragment's median contrast)
FAINT = 0.35  # the lit face's contrast over CONTRAST: below the 0.5 contour level
CENTER, SEMI_AXES = (140.0, 120.0), (60.0, 45.0)
FACE_U = 165  # columns ≥ this are the lit face (~30 % of the ellipse: the median stays dark)
SPECKS = [(175.0, 100.0), (183.0, 125.0), (190.0, 140.0), (178.0, 150.0), (192.0, 108.0)]
SPOTS = [(180.0, 112.0), (188.0, 132.0), (176.0, 138.0)]


def _disks(centers, radius):
    return np.clip(sum(ellipse_coverage(SHAPE, c, (radius, radius)) for c in centers), 0, 1)


def _textured_contrast() -> np.ndarray:
    """(H, W) contrast (DN) of the textured fragment's surface, before its coverage."""
    contrast = np.full(SHAPE, CONTRAST)
    face = np.zeros(SHAPE, dtype=bool)
    face[:, FACE_U:] = True
    # Specks of r = 2.6 px (21 px², with a 3 × 3 core at full contrast) on the faint face ...
    specks = _disks(SPECKS, 2.6)
    contrast[face] = (CONTRAST * (FAINT + (1 - FAINT) * specks))[face]
    # ... and spots of r = 2 px where it is at 1 % of the contrast: 20 DN < 5 σ = 80 DN.
    spots = _disks(SPOTS, 2.0)
    contrast[face] *= (1 - 0.99 * spots)[face]
    return contrast


def _frame(coverage, contrast, rng):
    image = render(
        coverage,
        background=BACKGROUND,
        foreground=BACKGROUND - contrast,
        noise_sigma=SIGMA,
        dtype=np.uint16,
        rng=rng,
    )
    return image[None]


def test_a_textured_fragment_with_a_faint_face_is_one_detection():
    rng = np.random.default_rng(21)
    model = _model(rng)
    coverage = ellipse_coverage(SHAPE, CENTER, SEMI_AXES)
    frame = _frame(coverage, _textured_contrast(), rng)
    # Splitting at every band below half contrast reproduces the over-split: the specks on the
    # faint face become detections of their own.
    split_everywhere = _segment(frame, model, SegmentationConfig(touching_band_px=0))
    assert len(split_everywhere) > 1
    detections = _segment(frame, model)
    assert len(detections) == 1
    row = detections.iloc[0]
    area = np.pi * SEMI_AXES[0] * SEMI_AXES[1]
    # The coverage moments miss the spots (3 × 12.6 px², below threshold, and their ~1 px
    # faint rims at 35 %: ≈ 3 × 12 px²) and 65 % of the faint face's ~1 px partial rim
    # (≈ 0.65 × 0.5 × 100 px): ≈ 100 px² of 8 482 px², 1.2 %.
    assert area * 0.98 < row.area_px < area * 1.001
    # The outer iso-line runs up to ~1 px inside along the faint face (its edge pixels are
    # below 0.5 once scaled by 35 %): ≲ 100 px of edge × 1 px, 1.2 %.
    assert polygon_area(contour_from_flat(row.contour_uv_px)) == pytest.approx(area, rel=0.015)
    # Lost area ≈ 150 px² at most, ≤ 60 px from the centre: centroid within 150 × 60 / A ≈ 1 px.
    assert row.u_px == pytest.approx(CENTER[0], abs=1.0)
    assert row.v_px == pytest.approx(CENTER[1], abs=1.0)


def test_a_fragment_touching_the_textured_one_stays_apart():
    """A disk 1.3 px from the textured fragment's dark side: two detections, as before."""
    rng = np.random.default_rng(22)
    model = _model(rng)
    # The ellipse's leftmost point is at u = 80; the disk ends 1.3 px before it.
    disk_center, radius = (80.0 - 1.3 - 10.0, 120.0), 10.0
    coverage = np.clip(
        ellipse_coverage(SHAPE, CENTER, SEMI_AXES)
        + ellipse_coverage(SHAPE, disk_center, (radius, radius)),
        0.0,
        1.0,
    )
    frame = _frame(coverage, _textured_contrast(), rng)
    detections = _segment(frame, model).sort_values("u_px")
    assert len(detections) == 2
    disk = detections.iloc[0]
    # As in test_background's touching disks, the gap pixels hold coverage of both and go
    # whole to the nearest piece, here the disk's (the ellipse's edge is flatter): +2.2–2.3 %
    # of its 314 px² and +0.22 px towards the ellipse over 5 noise seeds, the same with a
    # uniform ellipse and with the split at every faint band (the code before this test).
    assert disk.area_px == pytest.approx(np.pi * radius**2, rel=0.03)
    assert disk.u_px == pytest.approx(disk_center[0], abs=0.3)
    assert disk.v_px == pytest.approx(disk_center[1], abs=0.05)
    assert detections.iloc[1].area_px == pytest.approx(np.pi * np.prod(SEMI_AXES), rel=0.02)


@pytest.mark.parametrize("gap_px", [1.3, 2.5])
def test_two_close_disks_stay_two_detections(gap_px):
    """Two uniform disks whose blurred edges join them at the 5 σ threshold are split."""
    rng = np.random.default_rng(23)
    model = _model(rng)
    radius = 12.0
    centers = [(120.0, 120.0), (120.0 + 2 * radius + gap_px, 121.0)]
    frame = _frame(_disks(centers, radius), np.full(SHAPE, CONTRAST), rng)
    detections = _segment(frame, model).sort_values("u_px")
    assert len(detections) == 2
    for row, center in zip(detections.itertuples(), centers, strict=True):
        assert row.area_px == pytest.approx(np.pi * radius**2, rel=0.02)
        assert row.u_px == pytest.approx(center[0], abs=0.15)
        assert row.v_px == pytest.approx(center[1], abs=0.15)
