"""Segmentation method ``auto``: background subtraction, with the Mask R-CNN asked only about
the components that need it.

A component keeps background subtraction's detection (its sub-pixel outline, at no cost) when
its own evidence (:mod:`fragtrack.segmentation.evidence`) says it is one fragment: its outline
is convex, as the silhouette of a convex body is, and its interior has texture of its own. The
network (:mod:`fragtrack.segmentation.maskrcnn`) decides the rest:

- a non-convex outline (solidity below ``gate_solidity``): two fragments overlapping in the
  view, or a fragment and its cast shadow;
- an interior that is mostly smooth at the sensor noise's level (``gate_smooth_fraction``): a
  shadow or a dust veil, which has no texture of its own;
- a component too thin to have an interior (a speck of dust, a sliver of shadow).

On a clean scene few components are asked, so ``auto`` costs little more than background
subtraction and gives its detections.
"""

from __future__ import annotations

import math

import numpy as np

from fragtrack.config import MaskRCNNConfig, SegmentationConfig
from fragtrack.segmentation.background import BackgroundModel
from fragtrack.segmentation.evidence import ComponentEvidence, component_evidence
from fragtrack.segmentation.maskrcnn import MaskRCNN, segment_frame_maskrcnn

METHOD = "auto"


def needs_network(evidence: ComponentEvidence, config: MaskRCNNConfig) -> bool:
    """Whether the network should decide a component of this evidence (see the module)."""
    if evidence.interior_px == 0 or math.isnan(evidence.smooth_fraction):
        return True
    return (
        evidence.solidity < config.gate_solidity
        or evidence.smooth_fraction >= config.gate_smooth_fraction
    )


def segment_frame_auto(
    frame: np.ndarray,
    model: BackgroundModel,
    network: MaskRCNN,
    segmentation: SegmentationConfig,
    config: MaskRCNNConfig,
) -> list[dict[str, object]]:
    """Detections of one (H, W) frame as row mappings (without the identifying columns).

    Parameters
    ----------
    frame : (H, W) uint8/uint16 ndarray
    model : BackgroundModel
    network : MaskRCNN
        From :func:`fragtrack.segmentation.maskrcnn.network_from_weights`.
    segmentation : SegmentationConfig
    config : MaskRCNNConfig
        Its ``gate_*`` settings choose the components the network decides.
    """

    def ask(
        frame: np.ndarray, model: BackgroundModel, inside: np.ndarray, box: tuple[int, ...]
    ) -> bool:
        evidence = component_evidence(frame, model, inside, box, config.smooth_energy)
        return needs_network(evidence, config)

    return segment_frame_maskrcnn(frame, model, network, segmentation, config, ask=ask)
