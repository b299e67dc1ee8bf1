"""Instance segmentation with a Mask R-CNN (torchvision) where background subtraction fails.

Background subtraction (:mod:`fragtrack.segmentation.background`) finds every pixel that differs
from the background, but one connected component of them may hold two overlapping fragments, a
fragment and its cast shadow, or a shadow alone. The network is asked only about those
components: each component's box (padded by ``crop_pad_px``) is cut from the frame, and the
network sees three channels, the frame, the background model and their difference, each divided
by the background's median level (so that exposure does not matter, and a shadow, which is
darker background *without* the fragments' texture, is told from a fragment by what the
background holds there). Its instances then decide the component's detections:

- no instance: the component is a shadow or dust and is dropped;
- one instance covering the component (mask IoU ≥ ``keep_iou``): the background detection is
  kept as it is (its sub-pixel outline is better than a 28 × 28 mask's);
- otherwise each instance becomes a detection. Its soft map is the product of the component's
  coverage (frame − background over the fragment's contrast, as in background subtraction) and
  the instance's mask probability, so the outline follows the background edge where the
  fragment meets the background and the network's boundary where it meets another fragment or
  its shadow.

The model is small, to train on a CPU: a ResNet-18 trunk with group normalization, a 64-channel
feature pyramid (strides 4–32 and a pooled level), anchors of 16–256 px and light heads. Images
are never resized: pixel scale is part of what the network learns. Weights are trained by
:func:`train` on crops made by :func:`training_crops` from frames with an instance label image
(synthetic ground truth, or the user's annotations), and stored by
:mod:`fragtrack.io.maskrcnn_weights`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import nn
from torchvision.models import resnet18
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads, MaskRCNNPredictor
from torchvision.models.detection.transform import GeneralizedRCNNTransform

from fragtrack.config import MaskRCNNConfig, MaskRCNNTrainConfig, SegmentationConfig
from fragtrack.errors import InputError
from fragtrack.io.maskrcnn_weights import MaskRCNNWeights
from fragtrack.segmentation.background import (
    SHADOW_LABEL,
    BackgroundModel,
    component_boxes,
    foreground_mask,
    mask_box,
    measure_component,
)
from fragtrack.segmentation.evidence import component_evidence
from fragtrack.segmentation.sheets import textured_part

ComponentFilter = Callable[
    [np.ndarray, BackgroundModel, np.ndarray, tuple[int, int, int, int]], bool
]
"""``(frame, model, inside, box) → bool``: whether the network decides a component."""

METHOD = "maskrcnn"
ARCHITECTURE = "resnet18-gn-fpn64"
_ANCHOR_SIZES = ((16,), (32,), (64,), (128,), (256,))
_MIN_INSTANCE_PX = 12
"""A labelled fragment with fewer pixels inside a crop is not a training target there."""


class _NoResize(GeneralizedRCNNTransform):
    """torchvision's transform without its resize: crops keep their pixel scale."""

    def resize(self, image, target=None):  # type: ignore[no-untyped-def]
        return image, target


def build_model(fpn_channels: int = 64) -> MaskRCNN:
    """A fresh (untrained) fragment Mask R-CNN: two classes, background and fragment.

    Parameters
    ----------
    fpn_channels : int
        Channels of the feature pyramid and of the heads.

    Returns
    -------
    torchvision.models.detection.MaskRCNN
        Inputs: a list of (3, H, W) float tensors from :func:`network_input`.
    """
    if fpn_channels < 16 or fpn_channels % 16:
        raise InputError(f"is {fpn_channels}", field="fpn_channels", expected="a multiple of 16")
    trunk = resnet18(weights=None, norm_layer=lambda channels: nn.GroupNorm(16, channels))
    backbone = BackboneWithFPN(
        trunk,
        return_layers={"layer1": "0", "layer2": "1", "layer3": "2", "layer4": "3"},
        in_channels_list=[64, 128, 256, 512],
        out_channels=fpn_channels,
    )
    anchors = AnchorGenerator(sizes=_ANCHOR_SIZES, aspect_ratios=((0.5, 1.0, 2.0),) * 5)
    model = MaskRCNN(
        backbone,
        rpn_anchor_generator=anchors,
        rpn_pre_nms_top_n_train=600,
        rpn_post_nms_top_n_train=300,
        rpn_pre_nms_top_n_test=300,
        rpn_post_nms_top_n_test=100,
        box_head=TwoMLPHead(fpn_channels * 7 * 7, 256),
        box_predictor=FastRCNNPredictor(256, 2),
        box_batch_size_per_image=128,
        box_detections_per_img=30,
        mask_head=MaskRCNNHeads(fpn_channels, [fpn_channels] * 4, 1),
        mask_predictor=MaskRCNNPredictor(fpn_channels, fpn_channels, 2),
    )
    model.transform = _NoResize(
        min_size=800, max_size=1333, image_mean=[1.0, 1.0, 0.0], image_std=[0.25, 0.25, 0.25]
    )
    return model


def resolve_device(device: str) -> torch.device:
    """``auto``: the GPU where torch sees one, else the CPU; ``cpu`` or ``cuda`` as named."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise InputError("is 'cuda' but torch sees no GPU", field="device", expected="auto or cpu")
    if device not in ("cpu", "cuda"):
        raise InputError(f"is {device!r}", field="device", expected="auto, cpu or cuda")
    return torch.device(device)


def background_level(model: BackgroundModel) -> float:
    """The background's median value (DN): the scale of the network's input channels."""
    level = float(np.median(model.background[::4, ::4]))
    if not level > 0:
        raise InputError(
            f"has median {level}", field="background", expected="a lit (positive) background"
        )
    return level


def network_input(frame: np.ndarray, background: np.ndarray, level: float) -> torch.Tensor:
    """The (3, h, w) float32 input of one crop: frame, background and frame − background, in
    units of the background level ``level``.

    Parameters
    ----------
    frame : (h, w) ndarray
        The crop in recorded DN.
    background : (h, w) ndarray
        The background model over the same pixels (DN).
    level : float
        :func:`background_level`.
    """
    if frame.shape != background.shape or frame.ndim != 2:
        raise InputError(
            f"frame {frame.shape}, background {background.shape}",
            field="frame",
            expected="two (h, w) arrays of the same shape",
        )
    f = frame.astype(np.float32) / np.float32(level)
    b = background.astype(np.float32) / np.float32(level)
    return torch.from_numpy(np.stack([f, b, f - b]))


def crop_boxes(
    mask: np.ndarray, labels: np.ndarray, pad_px: int, min_pixels: int
) -> list[tuple[int, tuple[int, int, int, int]]]:
    """``(label, (u0, v0, u1, v1))`` per foreground component: its box padded by ``pad_px``,
    clipped to the image, end-exclusive."""
    height, width = mask.shape
    boxes = []
    for label, (x, y, w, h) in component_boxes(mask, labels):
        if w * h < min_pixels:
            continue
        boxes.append(
            (
                label,
                (
                    max(x - pad_px, 0),
                    max(y - pad_px, 0),
                    min(x + w + pad_px, width),
                    min(y + h + pad_px, height),
                ),
            )
        )
    return boxes


@dataclass(frozen=True, eq=False)
class TrainingCrop:
    """One training sample: a crop's network input and its fragments.

    Attributes
    ----------
    image : (3, h, w) float32 tensor
        :func:`network_input` of the crop.
    masks : (K, h, w) uint8 tensor
        The visible pixels of each labelled fragment in the crop (K may be 0: a shadow).
    boxes : (K, 4) float32 tensor
        ``(u0, v0, u1, v1)`` of each mask, end-exclusive.
    """

    image: torch.Tensor
    masks: torch.Tensor
    boxes: torch.Tensor


def training_crops(
    frame: np.ndarray,
    labels: np.ndarray,
    model: BackgroundModel,
    segmentation: SegmentationConfig,
    config: MaskRCNNConfig,
) -> list[TrainingCrop]:
    """The crops that inference would cut from ``frame``, with their true fragments.

    Parameters
    ----------
    frame : (H, W) uint8/uint16 ndarray
        A recorded frame.
    labels : (H, W) integer ndarray
        Instance label image of the frame: 0 background (and shadows, dust), k > 0 the visible
        pixels of fragment k (synthetic ground truth masks, or annotations in the same form).
    model : BackgroundModel
        The camera's background.
    segmentation : SegmentationConfig
        Settings of the foreground mask whose components are cropped.
    config : MaskRCNNConfig

    Returns
    -------
    list of TrainingCrop
    """
    if labels.shape != frame.shape:
        raise InputError(
            f"is {labels.shape}", field="labels", expected=f"the frame's shape {frame.shape}"
        )
    mask = foreground_mask(frame, model, segmentation)
    _, components = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    level = background_level(model)
    crops = []
    for _, (u0, v0, u1, v1) in crop_boxes(
        mask, components, config.crop_pad_px, segmentation.min_pixels
    ):
        window = labels[v0:v1, u0:u1]
        ids = [int(k) for k in np.unique(window) if k > 0]
        masks, boxes = [], []
        for k in ids:
            inside = window == k
            if np.count_nonzero(inside) < _MIN_INSTANCE_PX:
                continue
            rows = np.flatnonzero(inside.any(axis=1))
            cols = np.flatnonzero(inside.any(axis=0))
            masks.append(inside)
            boxes.append([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1])
        h, w = v1 - v0, u1 - u0
        crops.append(
            TrainingCrop(
                image=network_input(frame[v0:v1, u0:u1], model.background[v0:v1, u0:u1], level),
                masks=torch.from_numpy(np.array(masks, dtype=np.uint8).reshape(-1, h, w)),
                boxes=torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4),
            )
        )
    return crops


def _window(
    image: torch.Tensor,
    masks: torch.Tensor,
    size: int,
    rng: np.random.Generator,
    random_fraction: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """A ``size`` × ``size`` window of a larger crop, with the fragments that keep at least
    ``_MIN_INSTANCE_PX`` pixels in it: centred near one of its fragments when it has any,
    except for a share ``random_fraction`` of the draws, centred anywhere."""
    _, h, w = image.shape
    if h <= size and w <= size:
        return image, masks
    # (no draw at all for a share of 0: the windows of earlier trainings come out the same)
    if len(masks) and (random_fraction == 0.0 or rng.random() >= random_fraction):
        rows, cols = torch.nonzero(masks[int(rng.integers(len(masks)))], as_tuple=True)
        k = int(rng.integers(len(rows)))
        centre_v, centre_u = int(rows[k]), int(cols[k])
    else:
        centre_v, centre_u = int(rng.integers(h)), int(rng.integers(w))
    v0 = int(np.clip(centre_v - size // 2, 0, max(h - size, 0)))
    u0 = int(np.clip(centre_u - size // 2, 0, max(w - size, 0)))
    image = image[:, v0 : v0 + size, u0 : u0 + size]
    masks = masks[:, v0 : v0 + size, u0 : u0 + size]
    keep = masks.flatten(1).sum(dim=1) >= _MIN_INSTANCE_PX
    return image, masks[keep]


def _augment(
    crop: TrainingCrop,
    rng: np.random.Generator,
    max_crop_px: int | None = None,
    random_window_fraction: float = 0.0,
) -> tuple[torch.Tensor, dict]:
    """The paper's augmentations: flips, rotations (by multiples of 90° so that the pixel grid
    stays exact), brightness, contrast and sharpness; crops larger than ``max_crop_px`` are
    cut to a window of that size (:func:`_window`)."""
    image, masks = crop.image, crop.masks
    if max_crop_px is not None:
        image, masks = _window(image, masks, max_crop_px, rng, random_window_fraction)
    turns = int(rng.integers(4))
    if turns:
        image, masks = torch.rot90(image, turns, (1, 2)), torch.rot90(masks, turns, (1, 2))
    if rng.random() < 0.5:
        image, masks = image.flip(2), masks.flip(2)
    gain = float(rng.uniform(0.8, 1.25))
    contrast = float(rng.uniform(0.85, 1.15))
    sharpness = float(rng.uniform(-0.6, 0.6))
    frame = _sharpen(image[1] + image[2] * contrast, sharpness)
    background = _sharpen(image[1], sharpness)
    image = torch.stack([frame, background, frame - background]) * gain
    boxes = []
    for m in masks:
        rows = torch.nonzero(m.any(dim=1)).flatten()
        cols = torch.nonzero(m.any(dim=0)).flatten()
        boxes.append([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1])
    target = {
        "boxes": torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4),
        "labels": torch.ones(len(masks), dtype=torch.int64),
        "masks": masks.contiguous(),
    }
    return image.contiguous(), target


def _sharpen(channel: torch.Tensor, amount: float) -> torch.Tensor:
    """Unsharp masking of an (h, w) channel: ``amount`` > 0 sharpens, < 0 blurs (towards a
    3 × 3 binomial blur at −1), as a lens focused better or worse would."""
    kernel = torch.tensor([1.0, 2.0, 1.0]) / 4.0
    kernel = (kernel[:, None] * kernel[None, :]).to(channel)
    padded = torch.nn.functional.pad(channel[None, None], (1, 1, 1, 1), mode="replicate")
    blurred = torch.nn.functional.conv2d(padded, kernel[None, None])[0, 0]
    return channel + amount * (channel - blurred)


def train(
    model: MaskRCNN,
    crops: Sequence[TrainingCrop],
    config: MaskRCNNTrainConfig,
    *,
    progress: Callable[[int, float], None] | None = None,
) -> list[float]:
    """Train ``model`` in place on ``crops`` (SGD with momentum, linear warm-up, cosine decay).

    Parameters
    ----------
    model : MaskRCNN
        From :func:`build_model` (fresh, or loaded to continue training).
    crops : sequence of TrainingCrop
        From :func:`training_crops`.
    config : MaskRCNNTrainConfig
    progress : callable, optional
        Called after every iteration with (iteration, loss).

    Returns
    -------
    list of float
        The total loss of every iteration.
    """
    if not crops:
        raise InputError("is empty", field="crops", expected="at least one training crop")
    if not any(len(c.masks) for c in crops):
        raise InputError(
            "hold no labelled fragment", field="crops", expected="crops with fragments"
        )
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    parameters = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.SGD(
        parameters, lr=config.learning_rate, momentum=0.9, weight_decay=config.weight_decay
    )
    warmup = max(1, min(config.iterations // 10, 200))

    def rate(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        decay = (step - warmup) / max(1, config.iterations - warmup)
        return 0.5 * (1.0 + math.cos(math.pi * decay))

    schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, rate)
    device = resolve_device(config.device)
    model.to(device)
    model.train()
    losses = []
    for step in range(config.iterations):
        batch = [crops[int(i)] for i in rng.integers(len(crops), size=config.batch_size)]
        images, targets = zip(
            *(_augment(c, rng, config.max_crop_px, config.random_window_fraction) for c in batch),
            strict=True,
        )
        loss_parts = model(
            [image.to(device) for image in images],
            [{key: value.to(device) for key, value in t.items()} for t in targets],
        )
        loss = sum(loss_parts.values())
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(parameters, 10.0)
        optimizer.step()
        schedule.step()
        losses.append(float(loss.detach()))
        if progress is not None:
            progress(step + 1, losses[-1])
    model.eval()
    return losses


@dataclass(frozen=True, eq=False)
class Instance:
    """One instance the network found in a crop.

    Attributes
    ----------
    score : float
    probability : (h, w) float32 ndarray
        Mask probability over the crop.
    """

    score: float
    probability: np.ndarray


@torch.no_grad()
def predict(
    model: MaskRCNN, images: Sequence[torch.Tensor], score_threshold: float
) -> list[list[Instance]]:
    """The instances of each crop above ``score_threshold``, best first."""
    model.eval()
    if not images:
        return []
    device = next(model.parameters()).device
    outputs = model([image.to(device) for image in images])
    found = []
    for out in outputs:
        out = {key: value.cpu() for key, value in out.items()}
        keep = out["scores"] >= score_threshold
        found.append(
            [
                Instance(float(s), m[0].numpy())
                for s, m in zip(out["scores"][keep], out["masks"][keep], strict=True)
            ]
        )
    return found


def predict_batched(
    model: MaskRCNN, images: Sequence[torch.Tensor], batch_size: int, score_threshold: float
) -> list[list[Instance]]:
    """:func:`predict` of many crops, ``batch_size`` at a time, in the order given. Crops of
    like size go together (a batch is padded to its largest crop)."""
    order = sorted(range(len(images)), key=lambda i: images[i].shape[1] * images[i].shape[2])
    found: list[list[Instance]] = [[] for _ in images]
    for start in range(0, len(order), batch_size):
        chunk = order[start : start + batch_size]
        for i, instances in zip(
            chunk, predict(model, [images[i] for i in chunk], score_threshold), strict=True
        ):
            found[i] = instances
    return found


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 0.0


def segment_frame_maskrcnn(
    frame: np.ndarray,
    model: BackgroundModel,
    network: MaskRCNN,
    segmentation: SegmentationConfig,
    config: MaskRCNNConfig,
    *,
    ask: ComponentFilter | None = None,
) -> list[dict[str, object]]:
    """Detections of one (H, W) frame as row mappings (without the identifying columns):
    background subtraction's components, decided by the network as the module says.

    ``ask(frame, model, inside, box)`` (``inside``: the component's pixels in its crop
    ``box``) chooses the components the network decides; the others keep background
    subtraction's detections (:mod:`fragtrack.segmentation.auto`). Without it, the network
    decides every component."""
    mask = foreground_mask(frame, model, segmentation)
    _, components = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    boxes = crop_boxes(mask, components, config.crop_pad_px, segmentation.min_pixels)
    if segmentation.remove_sheets:
        boxes = _remove_sheets(frame, model, components, boxes, segmentation)
    level = background_level(model)
    asked = [
        ask is None or ask(frame, model, components[v0:v1, u0:u1] == label, (u0, v0, u1, v1))
        for label, (u0, v0, u1, v1) in boxes
    ]
    images = [
        network_input(frame[v0:v1, u0:u1], model.background[v0:v1, u0:u1], level)
        for (_, (u0, v0, u1, v1)), a in zip(boxes, asked, strict=True)
        if a
    ]
    answers = iter(predict_batched(network, images, config.batch_size, config.score))
    rows: list[dict[str, object]] = []
    for (label, box), a in zip(boxes, asked, strict=True):
        if a:
            rows.extend(
                decide_component(
                    frame, model, components, label, box, next(answers), segmentation, config
                )
            )
        else:
            inside = components[box[1] : box[3], box[0] : box[2]] == label
            rows.extend(
                measure_component(
                    frame, model, components, label, mask_box(inside, box[0], box[1]), segmentation
                )
            )
    return rows


def _remove_sheets(
    frame: np.ndarray,
    model: BackgroundModel,
    components: np.ndarray,
    boxes: list[tuple[int, tuple[int, int, int, int]]],
    segmentation: SegmentationConfig,
) -> list[tuple[int, tuple[int, int, int, int]]]:
    """Take the cast shadows out of the components (:mod:`.sheets`), in place:
    their pixels get :data:`~.background.SHADOW_LABEL` (neither a component nor background);
    the boxes of the components that keep pixels."""
    kept = []
    for label, (u0, v0, u1, v1) in boxes:
        window = components[v0:v1, u0:u1]
        inside = window == label
        fragment = textured_part(
            frame[v0:v1, u0:u1],
            model.background[v0:v1, u0:u1],
            model.noise_sigma_dn,
            inside,
            segmentation,
        )
        if fragment is not inside:
            window[inside & ~fragment] = SHADOW_LABEL
        if fragment.any():
            kept.append((label, (u0, v0, u1, v1)))
    return kept


def decide_component(
    frame: np.ndarray,
    model: BackgroundModel,
    components: np.ndarray,
    label: int,
    box: tuple[int, int, int, int],
    instances: Sequence[Instance],
    segmentation: SegmentationConfig,
    config: MaskRCNNConfig,
) -> list[dict[str, object]]:
    """The detections of one foreground component given the network's instances in its crop.

    Parameters
    ----------
    frame : (H, W) ndarray
    model : BackgroundModel
    components : (H, W) int32 ndarray
        Labels of the frame's foreground components.
    label : int
        The component.
    box : (u0, v0, u1, v1)
        The crop (:func:`crop_boxes`), end-exclusive.
    instances : sequence of Instance
        The network's instances in the crop (probabilities over the crop), best first.
    segmentation : SegmentationConfig
    config : MaskRCNNConfig

    Returns
    -------
    list of dict
        Detection rows: none (no instance: shadow or dust), the component's background rows
        (one instance covering it), or one row per instance (method ``maskrcnn``).
    """
    u0, v0, u1, v1 = box
    inside = components[v0:v1, u0:u1] == label
    if not instances:
        return []
    for inst in instances:
        if inst.probability.shape != inside.shape:
            raise InputError(
                f"has shape {inst.probability.shape}",
                field="instances.probability",
                expected=f"the crop's shape {inside.shape}",
            )
    masks = [inst.probability >= config.mask_threshold for inst in instances]
    if len(instances) == 1 and _iou(masks[0], inside) >= config.keep_iou:
        if _untextured(frame, model, inside, box, config):
            return []
        return measure_component(
            frame, model, components, label, mask_box(inside, u0, v0), segmentation
        )
    # Each pixel of the component goes to its most probable instance if that one's
    # probability is above the threshold; the rest is shadow or dust and goes to none.
    stack = np.stack([inst.probability for inst in instances])
    owner = np.argmax(stack, axis=0)
    fragment = inside & (stack.max(axis=0) >= config.mask_threshold)
    rows = []
    for k, inst in enumerate(instances):
        own = fragment & (owner == k)
        # the fragment's soft outer edge: component pixels below the mask threshold that the
        # network still gives to this instance (a shadow's pixels it gives to none)
        edge = inside & ~fragment & (inst.probability >= config.edge_probability)
        if _untextured(frame, model, own, box, config):
            continue
        row = _instance_row(frame, model, components, label, box, own, edge, segmentation)
        if row is not None:
            row["method"] = METHOD
            row["score"] = inst.score
            rows.append(row)
    return rows


def _untextured(
    frame: np.ndarray,
    model: BackgroundModel,
    pixels: np.ndarray,
    box: tuple[int, int, int, int],
    config: MaskRCNNConfig,
) -> bool:
    """With ``drop_untextured``, whether ``pixels`` (of the crop ``box``) have an interior with
    no texture of its own: a shadow or dust that the network took for a fragment."""
    if not config.drop_untextured or not pixels.any():
        return False
    evidence = component_evidence(frame, model, pixels, box, config.smooth_energy)
    return evidence.interior_px > 0 and evidence.smooth_fraction >= config.gate_smooth_fraction


def _instance_row(
    frame: np.ndarray,
    model: BackgroundModel,
    components: np.ndarray,
    label: int,
    box: tuple[int, int, int, int],
    own: np.ndarray,
    edge: np.ndarray,
    segmentation: SegmentationConfig,
) -> dict[str, object] | None:
    """One instance measured like a background component on its share ``own`` of the crop.

    The rest of the component but ``edge`` is relabelled as *another* component, so the
    measurement's 2 px ring reaches into the instance's soft edge (partly covered pixels) and
    nowhere else: the outline is background subtraction's sub-pixel edge where the instance
    meets the background, the network's pixel boundary where it meets another instance or a
    shadow."""
    if np.count_nonzero(own) < segmentation.min_pixels:
        return None
    u0, v0, u1, v1 = box
    sub = np.where(components != 0, 2, 0).astype(np.int32)
    window = sub[v0:v1, u0:u1]
    window[own] = 1
    window[edge & ~own] = 0
    rows = measure_component(frame, model, sub, 1, mask_box(own, u0, v0), segmentation, split=False)
    return rows[0] if rows else None


def network_from_weights(weights: MaskRCNNWeights) -> MaskRCNN:
    """The model of a weights file, in evaluation mode.

    Raises
    ------
    InputError
        The file is of another architecture or its parameters do not fit.
    """
    if weights.architecture != ARCHITECTURE:
        raise InputError(
            f"is {weights.architecture!r}", field="architecture", expected=repr(ARCHITECTURE)
        )
    model = build_model(weights.fpn_channels)
    try:
        model.load_state_dict(weights.state_dict)
    except RuntimeError as exc:
        raise InputError(
            f"do not fit the model ({str(exc).splitlines()[0]})",
            field="state_dict",
            expected=f"the parameters of {ARCHITECTURE} with {weights.fpn_channels} channels",
        ) from exc
    return model.eval()


def weights_of(model: MaskRCNN, fpn_channels: int, training: dict[str, object]) -> MaskRCNNWeights:
    """What :func:`fragtrack.io.maskrcnn_weights.write_weights` stores of a trained model."""
    return MaskRCNNWeights(
        architecture=ARCHITECTURE,
        fpn_channels=fpn_channels,
        state_dict=model.state_dict(),
        training=training,
    )
