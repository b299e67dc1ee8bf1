"""Mask and box AP with pycocotools on frames whose answers are known by construction."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.errors import InputError
from fragtrack.segmentation.average_precision import (
    average_precision,
    contour_mask,
    frame_annotations,
    score,
)
from fragtrack.segmentation.contours import outer_contour

SHAPE = (80, 100)
PART = 51 / 101  # COCO's 101-point precision at recall 0.5 (recall thresholds 0, 0.01, …, 0.5)


def _discs() -> np.ndarray:
    yy, xx = np.mgrid[: SHAPE[0], : SHAPE[1]]
    labels = np.zeros(SHAPE, np.int32)
    for k, (u, v, r) in enumerate([(20.2, 25.7, 9.0), (60.0, 40.4, 14.5), (82.5, 15.0, 6.2)], 1):
        labels[(xx - u) ** 2 + (yy - v) ** 2 <= r * r] = k
    return labels


def _detection(mask: np.ndarray, shift: tuple[float, float] = (0.0, 0.0), **row: object) -> dict:
    contour = outer_contour(mask.astype(np.float64)) + np.asarray(shift)
    return {"contour_uv_px": contour.ravel().tolist(), **row}


def _squares() -> tuple[np.ndarray, np.ndarray]:
    """Two true 10×10 squares, and the first shifted 2 px right: IoU 8/12 with it."""
    labels = np.zeros(SHAPE, np.int32)
    labels[10:20, 10:20] = 1
    labels[40:50, 50:60] = 2
    shifted = np.zeros(SHAPE, bool)
    shifted[10:20, 12:22] = True
    return labels, shifted


def test_a_detection_fills_its_outline_exactly():
    labels = _discs()
    for k in (1, 2, 3):
        np.testing.assert_array_equal(contour_mask(_detection(labels == k)["contour_uv_px"], SHAPE),
                                      labels == k)  # fmt: skip


def test_perfect_detections_score_one():
    labels = _discs()
    found = [_detection(labels == k, score=s) for k, s in ((1, 0.9), (2, float("nan")), (3, None))]
    ap = average_precision({"f": found}, {"f": labels})
    assert (ap.mask_ap50, ap.mask_ap, ap.box_ap50, ap.box_ap) == (1.0, 1.0, 1.0, 1.0)
    assert (ap.frames, ap.detections, ap.fragments) == (1, 3, 3)


def test_one_of_two_found_at_iou_two_thirds_is_hand_computable():
    """AP@0.5: precision 1 up to recall 0.5, none beyond: 51 of COCO's 101 recall points.
    AP@[.5:.95]: the match holds at IoU 0.5, 0.55, 0.6 and 0.65 (4 of 10 thresholds)."""
    labels, shifted = _squares()
    ap = average_precision({0: [_detection(shifted)]}, {0: labels})
    assert ap.mask_ap50 == pytest.approx(PART) and ap.box_ap50 == pytest.approx(PART)
    assert ap.mask_ap == pytest.approx(0.4 * PART) and ap.box_ap == pytest.approx(0.4 * PART)


def test_shifted_detections_lower_the_strict_ap_first():
    labels = _discs()
    figures = []
    for shift in (0.0, 1.0, 2.0, 4.0, 8.0):
        found = [_detection(labels == k, (shift, 0.0)) for k in (1, 2, 3)]
        figures.append(average_precision({0: found}, {0: labels}))
    strict = [f.mask_ap for f in figures]
    assert strict == sorted(strict, reverse=True) and strict[0] == 1.0 and strict[-1] < 0.2
    assert [f.mask_ap50 for f in figures[:3]] == [1.0, 1.0, 1.0]
    assert figures[-1].mask_ap50 < 1.0
    assert [f.box_ap for f in figures] == sorted((f.box_ap for f in figures), reverse=True)


def test_missing_and_extra_detections():
    labels, _ = _squares()
    first = _detection(labels == 1, score=0.9)
    second = _detection(labels == 2, score=0.8)
    wrong = np.zeros(SHAPE, bool)
    wrong[60:70, 80:90] = True
    assert average_precision({0: [first]}, {0: labels}).mask_ap50 == pytest.approx(PART)
    assert average_precision({}, {0: labels}).mask_ap == 0.0
    # A false detection ranked after every right one costs nothing; ranked first it does:
    # precision 0, 1/2, 2/3 at recall 0, 0.5, 1 → 2/3 at every recall point.
    late = _detection(wrong, score=0.5)
    assert average_precision({0: [first, second, late]}, {0: labels}).mask_ap == 1.0
    for early in (
        _detection(wrong, score=float("nan")),  # no score: 1.0
        _detection(wrong, method="background", score=0.1),  # no probability: 1.0
    ):
        ap = average_precision({0: [first, second, early]}, {0: labels})
        assert ap.mask_ap50 == pytest.approx(2 / 3) and ap.box_ap == pytest.approx(2 / 3)
    # A detection in another frame than its fragment's is false there and misses here.
    moved = average_precision({1: [first, second]}, {0: labels, 1: np.zeros(SHAPE, np.int32)})
    assert moved.mask_ap50 == 0.0 and moved.frames == 2


def test_frames_pool_across_parts():
    """All found in one experiment, none in the other: 2 of 4 found, ranked first."""
    labels, _ = _squares()
    found = [_detection(labels == 1), _detection(labels == 2)]
    hit = frame_annotations({"a": found}, {"a": labels})
    miss = frame_annotations({}, {"a": labels})
    assert score(hit).mask_ap50 == 1.0 and score(miss).mask_ap50 == 0.0
    pooled = score(hit, miss)
    assert pooled.mask_ap50 == pytest.approx(PART) and pooled.box_ap == pytest.approx(PART)
    assert (pooled.frames, pooled.detections, pooled.fragments) == (2, 2, 4)
    together = average_precision({0: found}, {0: labels, 1: labels})
    assert together == pooled


def test_fragments_below_the_smallest_area_are_neither_found_nor_missed():
    labels, _ = _squares()
    labels[70:73, 5:8] = 3  # 9 px
    found = [_detection(labels == 1), _detection(labels == 2)]
    assert average_precision({0: found}, {0: labels}).mask_ap50 < 1.0
    ap = average_precision({0: found}, {0: labels}, min_area_px=20)
    assert ap.mask_ap50 == 1.0 and ap.fragments == 2
    on_small = [*found, _detection(labels == 3, score=0.99)]
    assert average_precision({0: on_small}, {0: labels}, min_area_px=20).mask_ap == 1.0


def test_without_fragments_there_is_no_ap():
    ap = average_precision({0: [_detection(_squares()[1])]}, {0: np.zeros(SHAPE, np.int32)})
    assert np.isnan(ap.mask_ap50) and np.isnan(ap.box_ap) and ap.fragments == 0
    with pytest.raises(InputError, match="min_area_px"):
        average_precision({}, {}, min_area_px=-1.0)
    with pytest.raises(InputError, match="integer label image"):
        average_precision({}, {0: np.zeros(SHAPE)})
