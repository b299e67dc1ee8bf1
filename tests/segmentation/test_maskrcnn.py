"""The Mask R-CNN stage: training crops, the decision per component, training, weights files.

Scenes are drawn with exact pixel coverage (:mod:`tests.segmentation.drawing`): textured discs
(fragments) on a lit backdrop with sensor noise, one in front of another, and a textureless
dark ellipse (a cast shadow), so the true visible masks and their moments are known.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from fragtrack.config import MaskRCNNConfig, MaskRCNNTrainConfig, SegmentationConfig
from fragtrack.errors import InputError
from fragtrack.io.maskrcnn_weights import read_weights, write_weights
from fragtrack.segmentation import build_background
from fragtrack.segmentation.background import foreground_mask, segment_frame
from fragtrack.segmentation.maskrcnn import (
    Instance,
    build_model,
    crop_boxes,
    decide_component,
    network_from_weights,
    predict,
    train,
    training_crops,
    weights_of,
)
from tests.segmentation.drawing import ellipse_coverage

SHAPE = (160, 224)
BACKDROP = 3000.0
NOISE = 12.0
SEG = SegmentationConfig()
CFG = MaskRCNNConfig()


def _scene(rng: np.random.Generator, front=(70.0, 80.0), back=(96.0, 74.0), shadow=(172.0, 60.0)):
    """(frame uint16, labels int32, coverage of front, visible coverage of back, background
    model): disc 1 (r 20 px) in front of disc 2 (r 18 px), a shadow ellipse apart."""
    c1 = ellipse_coverage(SHAPE, front, (20.0, 20.0))
    c2 = ellipse_coverage(SHAPE, back, (18.0, 18.0)) * (1.0 - c1)
    cs = ellipse_coverage(SHAPE, shadow, (22.0, 14.0)) * (1.0 - c1) * (1.0 - c2)
    texture = cv2.GaussianBlur(rng.normal(0, 1, SHAPE), (0, 0), 1.5) * 400.0
    radiance = BACKDROP * (1 - c1 - c2 - cs) + (900.0 + texture) * c1 + (1500.0 + texture) * c2
    radiance += 0.45 * BACKDROP * cs
    noisy = radiance + rng.normal(0, NOISE, SHAPE)
    frame = np.clip(np.rint(noisy), 0, 4095).astype(np.uint16)
    labels = np.where(c1 >= 0.5, 1, np.where(c2 >= 0.5, 2, 0)).astype(np.int32)
    stack = np.clip(np.rint(BACKDROP + rng.normal(0, NOISE, (4, *SHAPE))), 0, 4095)
    model = build_background(stack.astype(np.uint16), bit_depth=12)
    return frame, labels, c1, c2, model


def _components(frame, model):
    mask = foreground_mask(frame, model, SEG)
    _, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    return mask, labels


def test_training_crops_hold_the_visible_fragments_of_each_component():
    frame, labels, _, _, model = _scene(np.random.default_rng(1))
    crops = training_crops(frame, labels, model, SEG, CFG)
    assert len(crops) == 2  # the overlapping pair and the shadow
    pair, shadow = sorted(crops, key=lambda c: -len(c.masks))
    assert len(pair.masks) == 2 and len(shadow.masks) == 0
    for mask, box in zip(pair.masks, pair.boxes, strict=True):
        rows = np.flatnonzero(mask.numpy().any(axis=1))
        cols = np.flatnonzero(mask.numpy().any(axis=0))
        assert box.tolist() == [cols[0], rows[0], cols[-1] + 1, rows[-1] + 1]
    # the crop's pixels of fragment 1 equal the label image's: nothing lost at the crop edge
    assert int(pair.masks[0].sum()) == int(np.count_nonzero(labels == 1))
    image = pair.image.numpy()
    assert np.allclose(image[2], image[0] - image[1], atol=1e-6)
    assert abs(float(np.median(image[1])) - 1.0) < 0.01  # in units of the backdrop level


def test_labels_of_another_size_are_refused():
    frame, labels, _, _, model = _scene(np.random.default_rng(2))
    with pytest.raises(InputError, match="labels"):
        training_crops(frame, labels[:-1], model, SEG, CFG)


def _soft(mask: np.ndarray, sigma: float = 1.0) -> np.ndarray:
    return np.clip(cv2.GaussianBlur(mask.astype(np.float32), (0, 0), sigma), 0.0, 1.0)


def _pair_crop(frame, model):
    mask, components = _components(frame, model)
    boxes = crop_boxes(mask, components, CFG.crop_pad_px, SEG.min_pixels)
    (label, box), *_ = sorted(boxes, key=lambda b: b[1][0])  # the pair is left of the shadow
    return components, label, box


def test_two_instances_split_the_merged_silhouette_at_their_boundary():
    frame, _, c1, c2, model = _scene(np.random.default_rng(3))
    components, label, (u0, v0, u1, v1) = _pair_crop(frame, model)
    crop = (slice(v0, v1), slice(u0, u1))
    instances = [Instance(0.99, _soft(c1[crop] >= 0.5)), Instance(0.97, _soft(c2[crop] >= 0.5))]
    rows = decide_component(frame, model, components, label, (u0, v0, u1, v1), instances, SEG, CFG)
    assert [r["method"] for r in rows] == ["maskrcnn", "maskrcnn"]
    assert [r["score"] for r in rows] == [0.99, 0.97]
    grid_v, grid_u = np.mgrid[: SHAPE[0], : SHAPE[1]]
    for row, coverage in zip(rows, (c1, c2), strict=True):
        area = coverage.sum()
        u, v = (coverage * grid_u).sum() / area, (coverage * grid_v).sum() / area
        # The shared boundary is ~40 px long; placing it within ±0.25 px moves ≤ 10 px² of
        # ~1000: 1 % of the area, and the centroid by ≤ 0.3 px.
        assert row["area_px"] == pytest.approx(area, rel=0.015)
        assert np.hypot(row["u_px"] - u, row["v_px"] - v) < 0.3
        contour = np.asarray(row["contour_uv_px"]).reshape(-1, 2)
        assert len(contour) > 20


def test_one_covering_instance_keeps_the_background_detection_and_none_drops_it():
    rng = np.random.default_rng(4)
    frame, _, c1, _, model = _scene(rng, back=(-100.0, -100.0), shadow=(-100.0, -100.0))
    components, label, (u0, v0, u1, v1) = _pair_crop(frame, model)
    crop = (slice(v0, v1), slice(u0, u1))
    kept = decide_component(
        frame,
        model,
        components,
        label,
        (u0, v0, u1, v1),
        [Instance(0.9, _soft(c1[crop] >= 0.5))],
        SEG,
        CFG,
    )
    assert kept == segment_frame(frame, model, SEG)  # the very rows of background subtraction
    assert decide_component(frame, model, components, label, (u0, v0, u1, v1), [], SEG, CFG) == []
    with pytest.raises(InputError, match="probability"):
        decide_component(
            frame,
            model,
            components,
            label,
            (u0, v0, u1, v1),
            [Instance(0.9, np.ones((3, 3), np.float32))],
            SEG,
            CFG,
        )


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A small model trained briefly on drawn scenes, its losses and its weights file."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(5)
    crops = []
    for _ in range(6):
        front = tuple(rng.uniform([40, 40], [90, 120]))
        back = (front[0] + rng.uniform(18, 30), front[1] + rng.uniform(-12, 12))
        frame, labels, *_, model = _scene(rng, front=front, back=back)
        crops.extend(training_crops(frame, labels, model, SEG, CFG))
    model = build_model(fpn_channels=16)
    config = MaskRCNNTrainConfig(iterations=40, batch_size=2, learning_rate=0.01, seed=0)
    losses = train(model, crops, config)
    path = tmp_path_factory.mktemp("weights") / "m.pt"
    write_weights(path, weights_of(model, 16, {"iterations": 40}))
    return model, crops, losses, path


def test_training_lowers_the_loss(trained):
    _, _, losses, _ = trained
    assert len(losses) == 40 and np.isfinite(losses).all()
    assert np.mean(losses[-10:]) < 0.7 * np.mean(losses[:10])


def test_a_weights_file_gives_back_the_same_network(trained):
    model, crops, _, path = trained
    weights = read_weights(path)
    assert weights.training == {"iterations": 40} and len(weights.digest) == 64
    again = network_from_weights(weights)
    images = [c.image for c in crops[:3]]
    first = model.eval()(images)
    second = again(images)
    for a, b in zip(first, second, strict=True):
        assert torch.equal(a["boxes"], b["boxes"]) and torch.equal(a["masks"], b["masks"])
    found = predict(again, images, 0.0)
    assert [len(f) for f in found] == [len(o["scores"]) for o in second]


def test_bad_weights_files_are_refused_with_the_file_and_field(tmp_path, trained):
    with pytest.raises(InputError, match="does not exist"):
        read_weights(tmp_path / "none.pt")
    (tmp_path / "text.pt").write_text("not a torch file")
    with pytest.raises(InputError, match=r"text\.pt.*cannot be read"):
        read_weights(tmp_path / "text.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(InputError, match=r"other\.pt: field 'format'"):
        read_weights(tmp_path / "other.pt")
    weights = read_weights(trained[3])
    wrong = type(weights)(weights.architecture, 32, weights.state_dict, {})
    with pytest.raises(InputError, match="state_dict"):
        network_from_weights(wrong)


def test_device_names_are_checked():
    from fragtrack.segmentation.maskrcnn import resolve_device

    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(InputError, match="device"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="no GPU"):
            resolve_device("cuda")


def test_instances_that_touch_are_partial_and_their_points_weak():
    import pandas as pd

    from fragtrack.steps.track import partial_detections

    def square(u0, v0, size=10.0):
        return [u0, v0, u0 + size, v0, u0 + size, v0 + size, u0, v0 + size]

    rows = [  # frame 3 of cam0: two touching instances, one apart; a touching background row
        ("cam0", 3, 0, "maskrcnn", square(0, 0)),
        ("cam0", 3, 1, "maskrcnn", square(10.5, 0)),
        ("cam0", 3, 2, "maskrcnn", square(40, 40)),
        ("cam1", 3, 0, "background", square(0, 0)),
        ("cam1", 3, 1, "maskrcnn", square(10.5, 0)),
    ]
    detections = pd.DataFrame(
        rows, columns=["camera_id", "frame", "detection_id", "method", "contour_uv_px"]
    )
    assert partial_detections(detections) == {("cam0", 3, 0), ("cam0", 3, 1)}
    assert partial_detections(detections.iloc[:0]) == set()


def test_track_points_checks_the_partial_flags():
    import pandas as pd

    from fragtrack.config import TrackingConfig
    from fragtrack.tracking.kalman import track_points

    points = pd.DataFrame({"experiment_id": ["e"], "status": ["ok"], "x_mm": [0.0]})
    with pytest.raises(InputError, match="partial"):
        track_points(
            points, TrackingConfig(), fps=100.0, gravity_mm_s2=(0, 9810, 0), partial=[True, False]
        )
