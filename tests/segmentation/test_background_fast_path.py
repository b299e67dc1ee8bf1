"""The faster segmentation gives the detections of the implementation it replaced.

Three checks: the vectorized iso-lines are skimage's ``find_contours`` vertex for vertex (also
where values sit exactly on the level); labelling each component in its own box gives the rows,
in the order, of labelling the whole frame; and a fixed frame keeps the numbers that the
previous implementation (skimage's contours, whole-frame labels) measured on it.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from skimage import measure

from fragtrack.config import SegmentationConfig
from fragtrack.segmentation import build_background
from fragtrack.segmentation.background import (
    component_boxes,
    foreground_mask,
    measure_component,
    segment_frame,
)
from fragtrack.segmentation.isolines import _FIRST, _SECOND, _trace, find_closed_contours
from tests.segmentation.drawing import ellipse_coverage, render

SHAPE = (256, 384)
BACKGROUND = 3000.0
SIGMA = 16.0
# (centre (u, v), semi-axes, grey level): dark and bright fragments, one of them small.
FRAGMENTS = [
    ((70.3, 60.8), (31.2, 22.7), 900.0),
    ((190.6, 75.1), (12.4, 18.9), 5200.0),
    ((300.2, 170.4), (40.7, 35.3), 1300.0),
    ((120.9, 190.2), (22.1, 28.6), 800.0),
    ((236.0, 204.5), (6.3, 5.1), 4700.0),
]
# Measured on the scene below by the previous implementation: u, v, area, pixel count, box,
# contrast, contour vertices, sums of the contour's u and v, its first vertex.
PREVIOUS = [
    (70.297909842999, 60.802922740612004, 2225.19091796875, 2307, (39, 38, 101, 83),
     -2024.9013671875, 214, 15069.1126147764, 13029.89799258754, (76.0, 83.1924999968715)),
    (190.61323547334547, 75.11328873089671, 761.6605834960938, 788, (178, 56, 203, 94),
     1057.9244384765625, 130, 24773.784517816814, 9755.684744144179, (192.0, 94.32728948184916)),
    (300.2020553048479, 170.39912127330297, 4513.02099609375, 4626, (260, 135, 341, 206),
     -1657.9830322265625, 302, 90627.33313208303, 51475.31452811159, (308.0, 205.04037269461045)),
    (120.89600489675428, 190.19883606207375, 1985.7313232421875, 2064, (99, 162, 143, 219),
     -2116.77685546875, 204, 24671.50486285842, 38777.71776179765, (126.0, 218.01719514374003)),
    (236.00882205270076, 204.49394076686437, 106.66043090820312, 118, (230, 199, 242, 210),
     985.7415161132812, 46, 10855.982257014404, 9406.89887780719, (239.0, 209.30808244690388)),
]  # fmt: skip


def _scene() -> tuple[np.ndarray, object]:
    rng = np.random.default_rng(17)
    empty = np.zeros(SHAPE)
    stack = [
        render(empty, background=BACKGROUND, foreground=BACKGROUND, noise_sigma=SIGMA,
               dtype=np.uint16, rng=rng)
        for _ in range(10)
    ]  # fmt: skip
    model = build_background(np.stack(stack), bit_depth=12)
    image = np.full(SHAPE, BACKGROUND)
    for centre, axes, grey in FRAGMENTS:
        image = image + (grey - BACKGROUND) * ellipse_coverage(SHAPE, centre, axes)
    noisy = np.clip(np.rint(image + rng.normal(0.0, SIGMA, SHAPE)), 0, 4095)
    return noisy.astype(np.uint16), model


def _maps(seed: int, count: int, levels: int | None) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    maps = []
    for index in range(count):
        height, width = rng.integers(4, 60, 2)
        blurred = cv2.GaussianBlur(rng.random((height, width)), (0, 0), rng.uniform(0.5, 3.0))
        blurred = (blurred - blurred.min()) / (np.ptp(blurred) + 1e-12)
        if levels is not None:  # many values exactly at the level 0.5
            blurred = np.round(blurred * levels) / levels
        padded = np.pad(blurred, 1)
        maps.append(padded.astype(np.float32) if index % 2 else padded)
    return maps


@pytest.mark.parametrize("levels", [None, 2, 4, 8])
def test_iso_lines_are_skimage_s_vertex_for_vertex(levels):
    for soft in _maps(3 + (levels or 0), 120, levels):
        expected = measure.find_contours(soft.astype(np.float64), 0.5)
        found = find_closed_contours(soft, 0.5)
        assert len(found) == len(expected)
        for mine, theirs in zip(found, expected, strict=True):
            assert mine.dtype == np.float64
            np.testing.assert_array_equal(mine, theirs)


def test_the_compiled_tracer_answers_generic_maps_and_leaves_level_values_to_the_arrays():
    for soft in _maps(11, 60, None):
        soft = soft.astype(np.float64)
        above = (soft > 0.5).view(np.uint8)
        mixed = cv2.morphologyEx(
            above, cv2.MORPH_GRADIENT, np.ones((2, 2), np.uint8), anchor=(0, 0)
        )
        rows, cols = np.nonzero(mixed[:-1, :-1])
        if len(rows) == 0:
            continue
        traced, offsets, done = _trace(soft, 0.5, rows * soft.shape[1] + cols, _FIRST, _SECOND)
        assert done
        expected = measure.find_contours(soft, 0.5)
        assert len(offsets) == len(expected) + 1
        for a, b, theirs in zip(offsets[:-1], offsets[1:], expected, strict=True):
            np.testing.assert_array_equal(traced[a:b], theirs)
    on_level = np.pad(np.array([[0.5, 1.0], [1.0, 1.0]]), 1)
    cells = np.array([row * 4 + col for row in range(3) for col in range(3)])  # all of them
    assert not _trace(on_level, 0.5, cells, _FIRST, _SECOND)[2]


def test_iso_lines_of_a_map_with_nan_or_no_crossing():
    soft = np.pad(np.ones((5, 6)), 1)
    soft[3, 3] = np.nan
    expected = measure.find_contours(soft, 0.5)
    found = find_closed_contours(soft, 0.5)
    assert [c.tolist() for c in found] == [c.tolist() for c in expected]
    assert find_closed_contours(np.zeros((6, 6)), 0.5) == []


def test_components_labelled_in_their_box_give_the_whole_frame_rows_in_order():
    rng = np.random.default_rng(5)
    shape = (200, 260)
    config = SegmentationConfig()
    empty = np.zeros(shape)
    stack = [
        render(empty, background=BACKGROUND, foreground=BACKGROUND, noise_sigma=SIGMA,
               dtype=np.uint16, rng=rng)
        for _ in range(10)
    ]  # fmt: skip
    model = build_background(np.stack(stack), bit_depth=12)
    for _ in range(6):
        image = np.full(shape, BACKGROUND)
        for _ in range(14):  # blobs that touch, nest in each other's boxes and cross borders
            centre = rng.uniform(-5, 265), rng.uniform(-5, 205)
            axes = rng.uniform(1.5, 25.0, 2)
            grey = rng.choice([700.0, 5000.0])
            image = image + (grey - BACKGROUND) * ellipse_coverage(shape, centre, tuple(axes))
        frame = np.clip(np.rint(image + rng.normal(0, SIGMA, shape)), 0, 4095).astype(np.uint16)
        mask = foreground_mask(frame, model, config)
        _, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
        expected = [
            row
            for label, box in component_boxes(mask, labels)
            if box[2] * box[3] >= config.min_pixels
            for row in measure_component(frame, model, labels, label, box, config)
        ]
        assert len(expected) > 5
        assert segment_frame(frame, model, config) == expected


def test_a_fixed_frame_keeps_the_previous_implementation_s_numbers():
    frame, model = _scene()
    rows = segment_frame(frame, model, SegmentationConfig())
    assert len(rows) == len(PREVIOUS)
    for row, previous in zip(rows, PREVIOUS, strict=True):
        u, v, area, count, box, contrast, vertices, sum_u, sum_v, first = previous
        # Sums of float32 maps may differ in the last bits between CPUs (SIMD width).
        assert row["u_px"] == pytest.approx(u, rel=1e-9)
        assert row["v_px"] == pytest.approx(v, rel=1e-9)
        assert row["area_px"] == pytest.approx(area, rel=1e-6)
        assert row["contrast"] == pytest.approx(contrast, rel=1e-6)
        assert row["pixel_count"] == count
        assert (row["bbox_u0"], row["bbox_v0"], row["bbox_u1"], row["bbox_v1"]) == box
        contour = np.asarray(row["contour_uv_px"]).reshape(-1, 2)
        assert len(contour) == vertices
        assert float(contour[:, 0].sum()) == pytest.approx(sum_u, rel=1e-12)
        assert float(contour[:, 1].sum()) == pytest.approx(sum_v, rel=1e-12)
        assert tuple(contour[0]) == pytest.approx(first, rel=1e-12)
