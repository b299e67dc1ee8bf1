"""Background subtraction on images drawn with analytic anti-aliased coverage.

Noise model of the tolerances: a pixel's difference from the background has std
σ_d = σ·sqrt(1 + 1/N_bg) ≈ σ (N_bg = 10 background frames). Divided by the fragment contrast C,
each non-core pixel of the measured region (rim + 2 px ring, ≈ 2 px × 2 × perimeter) adds an
independent area error of std σ/C, so σ_A ≈ (σ/C)·sqrt(4·perimeter); those pixels sit ~r from
the centre, so the centroid error is ≈ σ_A·r / A.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fragtrack.config import SegmentationConfig
from fragtrack.errors import InputError
from fragtrack.io.tables import read_table, write_table
from fragtrack.schema import DETECTIONS
from fragtrack.segmentation import (
    build_background,
    contour_from_flat,
    estimate_noise_sigma,
    polygon_area,
    polygon_centroid,
    segment_frames,
)
from tests.segmentation.drawing import ellipse_coverage, render

SHAPE = (240, 320)
SIGMA = 16.0  # DN of a 12-bit recording: 0.4 % of full scale, the synthetic default
BACKGROUND = 3000.0


def _stack(coverages, foreground, rng, *, background=BACKGROUND, dtype=np.uint16, sigma=SIGMA):
    return np.stack(
        [
            render(
                c,
                background=background,
                foreground=foreground,
                noise_sigma=sigma,
                dtype=dtype,
                rng=rng,
            )
            for c in coverages
        ]
    )


def _model(rng, *, background=BACKGROUND, dtype=np.uint16, bit_depth=12, sigma=SIGMA):
    empty = [np.zeros(SHAPE)] * 10
    frames = _stack(empty, background, rng, background=background, dtype=dtype, sigma=sigma)
    return build_background(frames, bit_depth=bit_depth)


def _segment(frames, model, config=None):
    return segment_frames(
        frames,
        np.arange(len(frames)) + 100,
        model,
        config or SegmentationConfig(),
        camera_id="cam0",
        experiment_id="exp",
        fps=12_500.0,
    )


def test_noise_sigma_is_recovered_from_a_static_stack():
    rng = np.random.default_rng(1)
    # A structured static scene: the consecutive-frame differences cancel it.
    scene = 1500.0 + 800.0 * np.sin(np.arange(SHAPE[1]) / 7.0)[None, :] * np.ones(SHAPE)
    frames = np.stack(
        [np.rint(scene + rng.normal(0, SIGMA, SHAPE)).astype(np.uint16) for _ in range(10)]
    )
    # 9 × 76 800 differences: the MAD's relative std is ≈ 1.7/sqrt(n) ≈ 0.2 %; quantization
    # adds 1/12 DN² (0.02 %).
    assert estimate_noise_sigma(frames) == pytest.approx(SIGMA, rel=0.01)


@pytest.mark.parametrize(
    ("semi_axes", "foreground", "polarity"),
    [
        ((30.0, 30.0), 600.0, "dark"),  # a 60 px disk, darker than the background
        ((30.0, 30.0), 3900.0, "bright"),  # the same, brighter
        ((41.0, 17.5), 600.0, "both"),  # an ellipse, either polarity allowed
    ],
)
def test_sub_pixel_area_and_centroid_match_the_analytic_shape(semi_axes, foreground, polarity):
    rng = np.random.default_rng(2)
    model = _model(rng)
    center = (150.37, 120.81)
    coverage = ellipse_coverage(SHAPE, center, semi_axes)
    frames = _stack([coverage] * 8, foreground, rng)
    detections = _segment(frames, model, SegmentationConfig(polarity=polarity))
    assert len(detections) == 8
    assert (detections.frame.to_numpy() == np.arange(8) + 100).all()
    area = np.pi * semi_axes[0] * semi_axes[1]
    contrast = abs(foreground - BACKGROUND)
    perimeter = 2 * np.pi * np.sqrt((semi_axes[0] ** 2 + semi_axes[1] ** 2) / 2)  # ≥ true
    sigma_area = SIGMA / contrast * np.sqrt(4 * perimeter)  # ≈ 0.2 px² (see module doc)
    # Per frame: 5 σ; the mean of 8 frames: 5 σ / sqrt(8). Analytic coverage is exact, so
    # only noise remains.
    assert np.all(np.abs(detections.area_px - area) < 5 * sigma_area)
    assert abs(detections.area_px.mean() - area) < 5 * sigma_area / np.sqrt(8)
    sigma_centroid = sigma_area * max(semi_axes) / area  # ≈ 0.003 px
    for column, true in (("u_px", center[0]), ("v_px", center[1])):
        assert np.all(np.abs(detections[column] - true) < 5 * sigma_centroid)
    sign = np.sign(foreground - BACKGROUND)
    assert np.all(np.sign(detections.contrast) == sign)
    # The mean over the thresholded component includes partly covered rim pixels.
    assert np.all(np.abs(detections.contrast) > 0.85 * contrast)
    assert np.all(detections.score > 0.85 * contrast / SIGMA)
    assert not detections.touches_border.any()


def test_sub_pixel_contour_keeps_the_area_a_pixel_contour_loses():
    """DESIGN.md: cv2.findContours loses ~3 % on a 60 px fragment; the 0.5 iso-line does not."""
    rng = np.random.default_rng(3)
    model = _model(rng)
    center, radius = (160.2, 118.6), 30.0
    frame = _stack([ellipse_coverage(SHAPE, center, (radius, radius))], 600.0, rng)
    detection = _segment(frame, model).iloc[0]
    contour = contour_from_flat(detection.contour_uv_px)
    area = np.pi * radius**2
    # The iso-line's chords cut each ~1 px edge segment by a sagitta: loss ≈ π L²/6 ≈ 0.5 px²,
    # and the coverage at a convex edge is below 0.5: ≈ 0.03 % measured; noise ≈ 0.01 %.
    assert polygon_area(contour) == pytest.approx(area, rel=0.001)
    assert polygon_centroid(contour) == pytest.approx(center, abs=0.01)
    radii = np.hypot(contour[:, 0] - center[0], contour[:, 1] - center[1])
    assert np.max(np.abs(radii - radius)) < 0.1
    # Pixel contour of the half-contrast mask runs through pixel centres, ~0.5 px inside.
    mask = (np.abs(frame[0].astype(float) - model.background) > 0.5 * 2400).astype(np.uint8)
    pixel_contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pixel_area = max(cv2.contourArea(c) for c in pixel_contours)
    assert (area - pixel_area) / area > 0.025


def test_small_fragments_are_found_with_their_area():
    """Fragments of ≥ 20 px area (the recall target of issue 4) are all detected."""
    rng = np.random.default_rng(4)
    model = _model(rng)
    centers = [(40.3, 50.7), (120.6, 60.2), (200.1, 180.9), (280.8, 100.4)]
    radii = [2.53, 2.8, 3.2, 4.0]  # areas 20.1 … 50 px
    coverage = sum(ellipse_coverage(SHAPE, c, (r, r)) for c, r in zip(centers, radii, strict=True))
    frames = _stack([coverage] * 10, 600.0, rng)
    detections = _segment(frames, model)
    assert len(detections) == 40
    for frame, group in detections.groupby("frame"):
        assert list(group.detection_id) == [0, 1, 2, 3], frame
        order = np.argsort([c[1] for c in centers], kind="stable")  # raster order: by row
        for (_, row), k in zip(group.iterrows(), order, strict=True):
            area = np.pi * radii[k] ** 2
            # σ/C·sqrt(non-core pixels ≈ 60) ≈ 0.05 px² ≈ 0.25 % of 20 px; 2 % leaves room for
            # the core median of only ~10 pixels.
            assert row.area_px == pytest.approx(area, rel=0.02)
            assert row.u_px == pytest.approx(centers[k][0], abs=0.05)
            assert row.v_px == pytest.approx(centers[k][1], abs=0.05)


def test_empty_frames_border_and_8_bit():
    rng = np.random.default_rng(5)
    model = _model(rng, background=120.0, dtype=np.uint8, bit_depth=8, sigma=1.5)
    assert model.bit_depth == 8 and model.full_scale == 255
    empty = _stack([np.zeros(SHAPE)] * 5, 120.0, rng, background=120.0, dtype=np.uint8, sigma=1.5)
    # 5 σ two-sided: P = 5.7e-7 per pixel, 0.2 false pixels per frame, removed by the opening.
    assert len(_segment(empty, model)) == 0
    cut = ellipse_coverage(SHAPE, (5.0, 100.0), (12.0, 12.0))  # extends past the left edge
    frames = _stack([cut], 30.0, rng, background=120.0, dtype=np.uint8, sigma=1.5)
    detections = _segment(frames, model)
    assert len(detections) == 1
    assert bool(detections.touches_border.iloc[0])
    assert detections.bbox_u0.iloc[0] == 0


def test_background_from_first_frames_with_a_moving_fragment():
    """The per-pixel median of frames with a moving fragment is the empty background."""
    rng = np.random.default_rng(6)
    coverages = [ellipse_coverage(SHAPE, (30.0 + 25.0 * k, 120.0), (8.0, 8.0)) for k in range(11)]
    frames = _stack(coverages, 600.0, rng)
    model = build_background(frames)  # bit depth from the values: 12
    assert model.bit_depth == 12
    assert np.abs(model.background - BACKGROUND).max() < 6 * SIGMA
    detections = _segment(frames, model)
    assert len(detections) == 11
    assert np.allclose(detections.u_px, 30.0 + 25.0 * np.arange(11), atol=0.05)


def test_two_touching_components_do_not_share_pixels():
    rng = np.random.default_rng(7)
    model = _model(rng)
    # 4 px apart: the measurement rings (2 px) would overlap but exclude each other.
    coverage = ellipse_coverage(SHAPE, (100.0, 120.0), (10.0, 10.0)) + ellipse_coverage(
        SHAPE, (124.0, 120.0), (10.0, 10.0)
    )
    detections = _segment(_stack([coverage], 600.0, rng), model)
    assert len(detections) == 2
    assert np.allclose(detections.area_px, np.pi * 100.0, rtol=0.005)


def test_detections_round_trip_through_parquet(tmp_path):
    rng = np.random.default_rng(8)
    model = _model(rng)
    frames = _stack([ellipse_coverage(SHAPE, (100.5, 80.5), (9.0, 6.0))] * 2, 600.0, rng)
    detections = _segment(frames, model)
    path = write_table(tmp_path / "detections.parquet", detections, DETECTIONS)
    back = read_table(path)
    assert list(back.columns) == DETECTIONS.names
    for a, b in zip(back.contour_uv_px, detections.contour_uv_px, strict=True):
        assert np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    assert np.allclose(back.u_px, detections.u_px)
    empty = _segment(frames[:0], model)
    assert len(read_table(write_table(tmp_path / "e.parquet", empty, DETECTIONS))) == 0


def test_bad_arguments_name_the_argument():
    rng = np.random.default_rng(9)
    model = _model(rng)
    frames = _stack([np.zeros(SHAPE)], BACKGROUND, rng)
    with pytest.raises(InputError, match="frame_numbers"):
        segment_frames(
            frames,
            [1, 2],
            model,
            SegmentationConfig(),
            camera_id="c",
            experiment_id="e",
            fps=1.0,
        )
    with pytest.raises(InputError, match="frames"):
        _segment(frames.astype(np.float32), model)
    with pytest.raises(InputError, match="frames"):
        _segment(frames[:, :100], model)


def test_touching_fragments_are_split_where_they_meet_below_half_contrast():
    rng = np.random.default_rng(10)
    model = _model(rng)
    centers, radius = [(100.0, 120.0), (120.8, 121.5)], 10.0  # edges 0.86 px apart
    coverage = np.clip(sum(ellipse_coverage(SHAPE, c, (radius, radius)) for c in centers), 0.0, 1.0)
    frame = _stack([coverage], 600.0, rng)
    # At the 5 σ threshold the faint pixels between them join the two into one component ...
    mask = np.abs(frame[0].astype(float) - model.background) > 5 * model.noise_sigma_dn
    n_components, _ = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    assert n_components - 1 == 1
    # ... at half contrast they are apart: two detections, each with its own disk's measures.
    detections = _segment(frame, model)
    assert len(detections) == 2
    for row, center in zip(detections.sort_values("u_px").itertuples(), centers, strict=True):
        # The pixels of the gap hold coverage of both disks and go whole to their nearest
        # piece: along the ~6 px where the gap is < 1.5 px wide that misattributes a few px²
        # (measured +1.2 % of 314 px²); 2 %, and the centroid moves by ≲ area error × r / A.
        assert row.area_px == pytest.approx(np.pi * radius**2, rel=0.02)
        assert row.u_px == pytest.approx(center[0], abs=0.15)
        assert row.v_px == pytest.approx(center[1], abs=0.15)
        assert polygon_area(contour_from_flat(row.contour_uv_px)) == pytest.approx(
            np.pi * radius**2, rel=0.01
        )
