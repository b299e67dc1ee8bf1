"""Shadows taken out of components (``segmentation.remove_sheets``), on drawn frames.

The frames are drawn here, not by the project's generator: a background with a brightness
gradient, fragments as ellipses with a blurred-noise texture, and cast shadows as ellipses in
which the background keeps 45 % of its light (the fragment in front of its shadow hides it).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import cv2
import numpy as np
import pytest

from fragtrack.commands.run import add_arguments, settings_of
from fragtrack.config import SegmentationConfig
from fragtrack.segmentation import build_background
from fragtrack.segmentation.background import segment_frame
from fragtrack.segmentation.sheets import textured_part
from tests.segmentation.drawing import ellipse_coverage

SHAPE = (220, 300)
SIGMA = 12.0
SHADE = 0.45


def _background() -> np.ndarray:
    u = np.arange(SHAPE[1])[None, :]
    v = np.arange(SHAPE[0])[:, None]
    return 2600.0 + 3.0 * u - 2.0 * v  # an unevenly lit backdrop


def _texture(rng: np.random.Generator) -> np.ndarray:
    field = cv2.GaussianBlur(rng.standard_normal(SHAPE), (0, 0), 1.5)
    return 1400.0 + 600.0 * field / field.std()


def _frame(
    rng: np.random.Generator,
    fragments: list[tuple[tuple[float, float], tuple[float, float]]],
    shadows: list[tuple[tuple[float, float], tuple[float, float]]],
    *,
    patch: tuple[tuple[float, float], tuple[float, float]] | None = None,
) -> np.ndarray:
    lit = _background()
    shade = np.zeros(SHAPE)
    for centre, axes in shadows:
        shade = np.maximum(shade, ellipse_coverage(SHAPE, centre, axes))
    image = lit * (1.0 - (1.0 - SHADE) * shade)
    texture = _texture(rng)
    if patch is not None:  # a smooth face of the fragment, as dark as a shadow
        flat = ellipse_coverage(SHAPE, *patch)
        texture = texture * (1.0 - flat) + SHADE * lit * flat
    for centre, axes in fragments:
        cover = ellipse_coverage(SHAPE, centre, axes)
        image = image * (1.0 - cover) + texture * cover
    noisy = image + rng.normal(0.0, SIGMA, SHAPE)
    return np.clip(np.rint(noisy), 0, 4095).astype(np.uint16)


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(3)
    stack = [_frame(rng, [], []) for _ in range(10)]
    return build_background(np.stack(stack), bit_depth=12)


CONFIG = SegmentationConfig()
WITHOUT = replace(CONFIG, remove_sheets=True)
FRAGMENT = ((120.3, 100.7), (34.2, 26.6))


def test_a_shadow_beside_its_fragment_is_taken_out(model):
    # the shadow falls down and to the left, overlapping the fragment's side
    frame = _frame(np.random.default_rng(5), [FRAGMENT], [((88.0, 128.0), (40.0, 30.0))])
    merged = segment_frame(frame, model, CONFIG)
    assert len(merged) == 1
    assert np.hypot(merged[0]["u_px"] - 120.3, merged[0]["v_px"] - 100.7) > 5.0
    rows = segment_frame(frame, model, WITHOUT)
    assert len(rows) == 1
    # the side the shadow touched has no sub-pixel edge: a pixel or so of error there
    assert rows[0]["u_px"] == pytest.approx(120.3, abs=0.5)
    assert rows[0]["v_px"] == pytest.approx(100.7, abs=0.5)
    assert rows[0]["area_px"] == pytest.approx(np.pi * 34.2 * 26.6, rel=0.03)


def test_a_shadow_alone_is_no_fragment(model):
    frame = _frame(np.random.default_rng(6), [], [((150.0, 110.0), (45.0, 30.0))])
    assert len(segment_frame(frame, model, CONFIG)) == 1
    assert segment_frame(frame, model, WITHOUT) == []


def test_fragments_without_shadows_keep_their_detections(model):
    rng = np.random.default_rng(7)
    frame = _frame(rng, [FRAGMENT, ((240.0, 60.0), (18.0, 22.0)), ((230.0, 170.0), (9.0, 7.0))], [])
    assert segment_frame(frame, model, WITHOUT) == segment_frame(frame, model, CONFIG)


def test_a_smooth_face_inside_a_fragment_is_not_cut_out(model):
    patch = ((118.0, 98.0), (12.0, 9.0))  # enclosed by the fragment's texture
    frame = _frame(np.random.default_rng(8), [FRAGMENT], [], patch=patch)
    assert segment_frame(frame, model, WITHOUT) == segment_frame(frame, model, CONFIG)


def test_textured_part_returns_the_component_itself_when_it_holds_no_sheet(model):
    frame = _frame(np.random.default_rng(9), [FRAGMENT], [])
    inside = ellipse_coverage(SHAPE, *FRAGMENT) > 0.5
    kept = textured_part(frame, model.background, model.noise_sigma_dn, inside, WITHOUT)
    assert kept is inside


def test_the_run_command_s_remove_shadows_option_sets_remove_sheets():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert not settings_of(
        parser.parse_args(["ARCHIVE", "--store", "S"])
    ).segmentation.remove_sheets
    args = parser.parse_args(["ARCHIVE", "--store", "S", "--remove-shadows"])
    assert settings_of(args).segmentation.remove_sheets
