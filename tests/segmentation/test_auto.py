"""Method ``auto``: a component's own evidence sends shadows, dust and merged silhouettes to the
network and keeps background subtraction's detections of lone textured fragments."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
import torch

from fragtrack.config import MaskRCNNConfig, SegmentationConfig
from fragtrack.segmentation import build_background
from fragtrack.segmentation.auto import needs_network, segment_frame_auto
from fragtrack.segmentation.background import component_boxes, foreground_mask, segment_frame
from fragtrack.segmentation.evidence import component_evidence, texture_energy
from fragtrack.segmentation.maskrcnn import build_model
from tests.segmentation.drawing import ellipse_coverage

SHAPE = (150, 260)
BACKDROP = 3000.0
NOISE = 12.0
SEG = SegmentationConfig()
CFG = MaskRCNNConfig()


def _frame(rng, fragments=(), shadows=()):
    """(frame uint16, background model): textured discs ``(u, v, r)`` and smooth dark
    ellipses ``(u, v, a, b)`` (the backdrop at 45 %: a cast shadow) on a smooth backdrop."""
    texture = cv2.GaussianBlur(rng.normal(0, 1, SHAPE), (0, 0), 1.2) * 500.0
    radiance = np.full(SHAPE, BACKDROP)
    for u, v, a, b in shadows:
        cover = ellipse_coverage(SHAPE, (u, v), (a, b))
        radiance = radiance * (1 - cover) + 0.45 * BACKDROP * cover
    for u, v, r in fragments:
        cover = ellipse_coverage(SHAPE, (u, v), (r, r))
        radiance = radiance * (1 - cover) + (1200.0 + texture) * cover
    frame = np.clip(np.rint(radiance + rng.normal(0, NOISE, SHAPE)), 0, 4095).astype(np.uint16)
    stack = np.clip(np.rint(BACKDROP + rng.normal(0, NOISE, (6, *SHAPE))), 0, 4095)
    return frame, build_background(stack.astype(np.uint16), bit_depth=12)


def _evidence(frame, model):
    mask = foreground_mask(frame, model, SEG)
    _, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    found = []
    for label, (x, y, w, h) in component_boxes(mask, labels):
        inside = labels[y : y + h, x : x + w] == label
        box = (x, y, x + w, y + h)
        found.append(component_evidence(frame, model, inside, box, CFG.smooth_energy))
    return found


def test_texture_energy_is_one_on_sensor_noise_alone():
    rng = np.random.default_rng(0)
    background = np.full((200, 200), 2500.0, np.float32)
    frame = np.rint(background + rng.normal(0, NOISE, background.shape))
    energy = texture_energy(frame, background, NOISE)
    assert energy.shape == frame.shape
    assert np.median(energy[10:-10, 10:-10]) == pytest.approx(1.0, abs=0.15)


def test_a_textured_disc_is_kept_and_a_shadow_goes_to_the_network():
    rng = np.random.default_rng(1)
    frame, model = _frame(rng, fragments=[(60, 70, 26)], shadows=[(190, 75, 30, 20)])
    disc, shadow = sorted(_evidence(frame, model), key=lambda e: e.smooth_fraction)
    assert disc.smooth_fraction < 0.3 and disc.solidity > 0.97
    assert shadow.smooth_fraction > 0.95 and shadow.solidity > 0.97
    assert not needs_network(disc, CFG)
    assert needs_network(shadow, CFG)


def test_two_overlapping_discs_make_a_non_convex_silhouette_that_goes_to_the_network():
    rng = np.random.default_rng(2)
    frame, model = _frame(rng, fragments=[(96, 75, 24), (140, 80, 22)])
    (merged,) = _evidence(frame, model)
    assert merged.solidity < CFG.gate_solidity
    assert needs_network(merged, CFG)


def test_a_speck_without_interior_goes_to_the_network():
    rng = np.random.default_rng(3)
    frame, model = _frame(rng, fragments=[(100, 75, 2.5)])
    (speck,) = _evidence(frame, model)
    assert speck.interior_px == 0 and np.isnan(speck.smooth_fraction)
    assert needs_network(speck, CFG)


@pytest.fixture(scope="module")
def network():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    return build_model(fpn_channels=16).eval()


def test_auto_gives_background_subtractions_detections_where_nothing_is_asked(network):
    rng = np.random.default_rng(4)
    frame, model = _frame(rng, fragments=[(50, 60, 22), (160, 80, 28), (225, 40, 14)])
    expected = segment_frame(frame, model, SEG)
    found = segment_frame_auto(frame, model, network, SEG, CFG)
    assert len(found) == len(expected) == 3
    for a, b in zip(found, expected, strict=True):
        assert a == b


def test_auto_lets_the_network_decide_the_shadow_only(network):
    rng = np.random.default_rng(5)
    frame, model = _frame(rng, fragments=[(60, 70, 26)], shadows=[(190, 75, 30, 20)])
    background_rows = segment_frame(frame, model, SEG)
    found = segment_frame_auto(frame, model, network, SEG, CFG)
    disc = min(background_rows, key=lambda r: r["u_px"])
    assert disc in found
    # whatever the untrained network says of the shadow, the disc's detection is untouched
    assert all(r == disc or r["u_px"] > 120 for r in found)


def test_auto_with_remove_sheets_takes_a_shadow_out_before_the_network_sees_it(network):
    rng = np.random.default_rng(6)
    # a fragment with its shadow touching it, and a shadow alone
    frame, model = _frame(
        rng, fragments=[(70, 70, 26)], shadows=[(100, 95, 28, 18), (210, 60, 28, 20)]
    )
    without = replace(SEG, remove_sheets=True)
    found = segment_frame_auto(frame, model, network, without, CFG)
    # the shadow alone is gone, the rest is one convex textured fragment the network never sees
    assert len(found) == 1
    assert found[0]["method"] == "background"
    # (where it touched its shadow, the fragment's edge is known to about a pixel)
    assert found[0]["u_px"] == pytest.approx(70, abs=1.0)
    assert found[0]["v_px"] == pytest.approx(70, abs=1.0)


@pytest.mark.parametrize("drop", [False, True])
def test_drop_untextured_drops_an_instance_on_a_shadow_and_keeps_one_on_a_fragment(drop):
    from dataclasses import replace

    from fragtrack.segmentation.maskrcnn import Instance, crop_boxes, decide_component

    rng = np.random.default_rng(4)
    frame, model = _frame(rng, fragments=[(60, 70, 26)], shadows=[(190, 75, 30, 20)])
    config = replace(CFG, drop_untextured=drop)
    mask = foreground_mask(frame, model, SEG)
    _, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    kept = {}
    for label, (u0, v0, u1, v1) in crop_boxes(mask, labels, CFG.crop_pad_px, SEG.min_pixels):
        inside = labels[v0:v1, u0:u1] == label
        # the network takes each whole component for one fragment (a shadow too)
        found = [Instance(0.9, inside.astype(np.float32))]
        rows = decide_component(frame, model, labels, label, (u0, v0, u1, v1), found, SEG, config)
        kept["shadow" if u0 > 120 else "fragment"] = len(rows)
    assert kept == {"fragment": 1, "shadow": 0 if drop else 1}
