"""Fragment detection by background subtraction.

A background model (per-pixel median of background frames, or of the first frames of the
recording) and a robust estimate of the sensor noise give a threshold of ``k`` noise sigmas
(at least a minimum contrast). Pixels that differ from the background by more than the
threshold (darker, brighter or either: the polarity) are cleaned by a morphological opening
and closing and grouped into 8-connected components. Each component becomes a detection with a
sub-pixel contour (:mod:`fragtrack.segmentation.contours`) and coverage moments for its area and
centroid. A component whose pieces meet only through a thin band below half contrast
(fragments touching in the image) is split into one detection per piece; a wide region below
half contrast (a fragment's shaded or textured face) does not split it.

Frames stay in their recorded bit depth (uint8 or uint16 holding 8 to 16 significant bits); the
whole-frame work is integer OpenCV arithmetic, only the pixels around each component are
converted to floating point.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd

from fragtrack.compiled import compiled
from fragtrack.config import SegmentationConfig
from fragtrack.errors import InputError
from fragtrack.schema import DETECTIONS, from_records
from fragtrack.segmentation.contours import outer_contour
from fragtrack.segmentation.morphology import disk, fill_holes
from fragtrack.segmentation.sheets import Sheet, split_sheet

METHOD = "background"
SHADOW_LABEL = -1
"""Label of the pixels of a shadow taken out of a component (``remove_sheets``)."""
_MAD_TO_SIGMA = 1.4826
_ROI_PAD_PX = 3
_MEDIAN_SAMPLES = 4096
_SUPPORTED_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16))


@dataclass(frozen=True, eq=False)
class BackgroundModel:
    """The static background of one camera and its noise.

    Parameters
    ----------
    background : (H, W) float32 ndarray
        Per-pixel median of the background stack (DN).
    background_dn : (H, W) ndarray
        The same rounded to the recorded dtype, for integer differences.
    noise_sigma_dn : float
        Robust standard deviation of the sensor noise (DN).
    bit_depth : int
        Significant bits of the recording; full scale is ``2**bit_depth − 1``.
    n_frames : int
        Frames in the stack the model was built from.
    """

    background: np.ndarray
    background_dn: np.ndarray
    noise_sigma_dn: float
    bit_depth: int
    n_frames: int

    @property
    def full_scale(self) -> int:
        return 2**self.bit_depth - 1

    @property
    def shape(self) -> tuple[int, int]:
        return self.background.shape  # type: ignore[return-value]


def _check_stack(frames: np.ndarray, name: str, *, allow_empty: bool = False) -> np.ndarray:
    stack = np.asarray(frames)
    if stack.ndim == 2:
        stack = stack[None]
    if stack.ndim != 3 or (stack.shape[0] == 0 and not allow_empty):
        raise InputError(f"has shape {stack.shape}", field=name, expected="shape (N, H, W), N ≥ 1")
    if stack.dtype not in _SUPPORTED_DTYPES:
        raise InputError(f"has dtype {stack.dtype}", field=name, expected="uint8 or uint16")
    return stack


def estimate_noise_sigma(frames: np.ndarray) -> float:
    """Robust sensor-noise sigma (DN) of a stack of frames of a static scene.

    With two or more frames, the noise is the MAD of the differences of consecutive frames
    divided by √2 (unbiased for white noise whatever the scene, robust to the few pixels where
    something moved). With a single frame, the differences of horizontally neighbouring pixels
    are used instead (biased upwards by image structure; the MAD keeps edges from dominating).

    Parameters
    ----------
    frames : (N, H, W) or (H, W) uint8/uint16 ndarray

    Returns
    -------
    float
        Sigma in DN; at least 0.5 (the quantization of an integer recording, so that a
        noise-free rendering still gets a finite threshold).
    """
    stack = _check_stack(frames, "frames").astype(np.int32)
    diffs = np.diff(stack, axis=0) if len(stack) >= 2 else np.diff(stack[0], axis=1)
    diffs = diffs.ravel()
    if diffs.size > 4_000_000:
        diffs = diffs[:: diffs.size // 4_000_000 + 1]
    mad = _grouped_median(np.abs(diffs))
    return max(_MAD_TO_SIGMA * mad / np.sqrt(2.0), 0.5)


def _grouped_median(values: np.ndarray) -> float:
    """Median of non-negative integers read as rounded continuous values.

    The plain median of integer data is itself an integer, biased by up to half a unit
    (3 % for a MAD of 15 DN); interpolating within the bin that holds the middle rank
    removes that. Bin k ≥ 1 stands for [k − ½, k + ½), bin 0 for [0, ½) (folded |d|).
    """
    counts = np.bincount(values)
    cumulative = np.cumsum(counts)
    half = values.size / 2.0
    k = int(np.searchsorted(cumulative, half))
    below = float(cumulative[k - 1]) if k > 0 else 0.0
    lower, width = (0.0, 0.5) if k == 0 else (k - 0.5, 1.0)
    return lower + width * (half - below) / counts[k]


def build_background(frames: np.ndarray, *, bit_depth: int | None = None) -> BackgroundModel:
    """Background model from background frames or the first frames of a recording.

    Parameters
    ----------
    frames : (N, H, W) or (H, W) uint8/uint16 ndarray
        Frames of the empty scene, or frames in which fragments move (the per-pixel median
        ignores a fragment that covers a pixel in fewer than half of them).
    bit_depth : int, optional
        Significant bits of the recording (8 for uint8; default for uint16: the smallest of 10,
        12, 14, 16 that holds the largest value).

    Returns
    -------
    BackgroundModel
    """
    stack = _check_stack(frames, "frames")
    if bit_depth is None:
        if stack.dtype == np.uint8:
            bit_depth = 8
        else:
            top = int(stack.max())
            bit_depth = next(b for b in (10, 12, 14, 16) if top < 2**b)
    if not 1 <= bit_depth <= 8 * stack.dtype.itemsize:
        raise InputError(
            f"is {bit_depth} for {stack.dtype} frames",
            field="bit_depth",
            expected=f"1..{8 * stack.dtype.itemsize}",
        )
    background = np.median(stack, axis=0).astype(np.float32)
    background_dn = np.rint(background).astype(stack.dtype)
    background.setflags(write=False)
    background_dn.setflags(write=False)
    return BackgroundModel(
        background=background,
        background_dn=background_dn,
        noise_sigma_dn=estimate_noise_sigma(stack),
        bit_depth=int(bit_depth),
        n_frames=len(stack),
    )


def threshold_dn(model: BackgroundModel, config: SegmentationConfig) -> float:
    """Foreground threshold in DN: ``max(k σ, min_contrast × full scale)``."""
    return max(config.k_sigma * model.noise_sigma_dn, config.min_contrast * model.full_scale)


def foreground_mask(
    frame: np.ndarray, model: BackgroundModel, config: SegmentationConfig
) -> np.ndarray:
    """(H, W) uint8 mask (0/255) of the pixels that differ from the background, cleaned."""
    if config.polarity == "dark":
        diff = cv2.subtract(model.background_dn, frame)
    elif config.polarity == "bright":
        diff = cv2.subtract(frame, model.background_dn)
    else:
        diff = cv2.absdiff(frame, model.background_dn)
    # diff > threshold ⇔ diff > floor(threshold) for integer differences.
    mask = cv2.compare(diff, float(np.floor(threshold_dn(model, config))), cv2.CMP_GT)
    if config.opening_radius_px > 0:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, disk(config.opening_radius_px))
    if config.closing_radius_px > 0:
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, disk(config.closing_radius_px))
    return mask


_DILATE = np.ones((3, 3), np.uint8)


@compiled
def _cored(labels: np.ndarray, cores: np.ndarray, n: int, min_pixels: int) -> np.ndarray:
    """(n,) bool: the labels (not 0) with at least ``min_pixels`` pixels, one of them a core."""
    area = np.zeros(n, np.int64)
    cored = np.zeros(n, np.bool_)
    for row in range(labels.shape[0]):
        for col in range(labels.shape[1]):
            label = labels[row, col]
            area[label] += 1
            if cores[row, col]:
                cored[label] = True
    for label in range(n):
        cored[label] = cored[label] and area[label] >= min_pixels
    cored[0] = False
    return cored


def _pieces(
    coverage: np.ndarray, region: np.ndarray, inside: np.ndarray, config: SegmentationConfig
) -> list[np.ndarray]:
    """Split a component's region where its pieces meet through a thin band below half contrast.

    Two fragments that touch in the image join into one thresholded component through a few
    faint pixels: their two blurred edges and the gap between them, a band a few px wide that
    is below the contour level (half contrast) all along. A textured or shaded fragment also
    falls apart at half contrast, into islands on a face turned towards the light, but that
    face is a wide region of the component (counting the holes where its contrast drops below
    the threshold). So the faint pixels of the filled component that are wider than
    ``2 · touching_band_px`` (those that survive an opening of that radius) join the
    half-contrast pieces they touch. A piece is a fragment when it has at least
    ``min_pixels`` and a pixel whose 3 × 3 neighbourhood is all above half contrast (a line
    of bright rim pixels or a speck of texture has none); each gets the region pixels nearest
    to it.

    Parameters
    ----------
    coverage : (h, w) float ndarray
        Background difference / fragment contrast on the region, 0 elsewhere.
    region, inside : (h, w) bool ndarray
        The component with its ring of background, and the component alone.

    Returns
    -------
    list of (h, w) bool ndarray
        The region of every piece (one piece: the whole region).
    """
    half = coverage >= config.contour_level
    half &= region
    half_u8 = half.view(np.uint8)
    cores = cv2.erode(half_u8, _DILATE)
    # The cores of different pieces are apart: with fewer than two connected sets of core
    # pixels there are fewer than two cored pieces (the common case, decided cheaply).
    if cv2.connectedComponents(cores, connectivity=8)[0] < 3:
        return [region]
    # (the statistics pass of connectedComponentsWithStats costs 4× the labelling here)
    n, labels = cv2.connectedComponents(half_u8, connectivity=8, ltype=cv2.CV_32S)
    cored = _cored(labels, cores, n, config.min_pixels)
    if np.count_nonzero(cored) < 2:
        return [region]
    if config.touching_band_px > 0:
        faint = (fill_holes(inside) & ~half).view(np.uint8)
        wide = cv2.morphologyEx(faint, cv2.MORPH_OPEN, disk(config.touching_band_px))
        joined = half_u8 | wide
        n, joined_labels = cv2.connectedComponents(joined, connectivity=8)
        # A joined piece is a fragment when it holds a cored half-contrast piece.
        owner = np.zeros(n, dtype=bool)
        owner[joined_labels[cored[labels]]] = True
        owner[0] = False
        labels = joined_labels
    else:
        owner = cored
    big = np.flatnonzero(owner)
    if len(big) < 2:
        return [region]
    seeds = owner[labels]
    _, nearest = cv2.distanceTransformWithLabels(
        (~seeds).view(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_CCOMP
    )
    out = []
    for k in big:
        ids = np.unique(nearest[labels == k])
        out.append(region & np.isin(nearest, ids))
    return out


def _subsample(values: np.ndarray) -> np.ndarray:
    """A regular subsample of at most ~2 × ``_MEDIAN_SAMPLES`` values: plenty for a median."""
    if len(values) > _MEDIAN_SAMPLES:
        return values[:: len(values) // _MEDIAN_SAMPLES]
    return values


def _median_sign(values: np.ndarray) -> float:
    """The sign (+1 or −1, +1 for 0) of the median of :func:`_subsample` of ``values``,
    decided by counting the negative values unless the two middle values straddle zero."""
    sample = _subsample(values)
    negative, n = int(np.count_nonzero(sample < 0)), len(sample)
    if 2 * negative < n - 1 or (n % 2 and 2 * negative == n - 1):
        return 1.0
    if 2 * negative > n:
        return -1.0
    return 1.0 if float(np.median(sample)) >= 0 else -1.0


def measure_component(
    frame: np.ndarray,
    model: BackgroundModel,
    labels: np.ndarray,
    label: int,
    box: tuple[int, int, int, int],
    config: SegmentationConfig,
    *,
    split: bool = True,
) -> list[dict[str, object]]:
    """Detections (usually one) of the component ``label`` with bounding box ``(x, y, w, h)``;
    none when it has fewer than ``min_pixels``. ``split=False`` keeps the component one
    detection (an instance's share of a component, :mod:`.maskrcnn`). Pixels labelled
    :data:`SHADOW_LABEL` are a shadow taken out of a component (:mod:`.sheets`)."""
    rx0, ry0, rx1, ry1 = _roi(box, frame.shape)
    labels_roi = labels[ry0:ry1, rx0:rx1]
    # (shadows are labelled only where remove_sheets took them out: no search otherwise)
    shadow = (labels_roi == SHADOW_LABEL) if config.remove_sheets else None
    return _measure(
        frame,
        model,
        labels_roi == label,
        labels_roi == 0,
        (rx0, ry0),
        box,
        config,
        split=split,
        shadow=shadow if shadow is not None and shadow.any() else None,
    )


def _roi(box: tuple[int, int, int, int], shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)`` of a component's box ``(x, y, w, h)`` padded, within the frame."""
    x0, y0, w, h = box
    return (
        max(x0 - _ROI_PAD_PX, 0),
        max(y0 - _ROI_PAD_PX, 0),
        min(x0 + w + _ROI_PAD_PX, shape[1]),
        min(y0 + h + _ROI_PAD_PX, shape[0]),
    )


def _measure(
    frame: np.ndarray,
    model: BackgroundModel,
    inside: np.ndarray,
    free: np.ndarray,
    corner: tuple[int, int],
    box: tuple[int, int, int, int],
    config: SegmentationConfig,
    *,
    split: bool,
    shadow: np.ndarray | None = None,
) -> list[dict[str, object]]:
    """:func:`measure_component` of the component ``inside`` (bool, on the padded box whose
    top-left pixel is ``corner``), ``free`` marking the box's pixels of no component;
    ``shadow``: the pixels of the shadow taken out of it (:mod:`.sheets`), against which its
    edge pixels' coverage is measured."""
    height, width = frame.shape
    x0, y0, w, h = box
    rx0, ry0 = corner
    ry1, rx1 = ry0 + inside.shape[0], rx0 + inside.shape[1]
    count = int(np.count_nonzero(inside))
    if count < config.min_pixels:
        return []
    component = inside.view(np.uint8)
    # The component and a 2 px ring of background around it (never another component).
    region = cv2.dilate(component, _DILATE, iterations=2).view(bool) & (inside | free)
    frame_roi = frame[ry0:ry1, rx0:rx1]
    signed = cv2.subtract(frame_roi, model.background[ry0:ry1, rx0:rx1], dtype=cv2.CV_32F)
    inside_values = signed[inside]
    if config.polarity == "dark":
        diff = -signed
    elif config.polarity == "bright":
        diff = signed
    else:
        # Either polarity: |difference| on the component, which may be partly darker and
        # partly brighter; outside it the difference with the component's dominant sign, so
        # that the noise of the background ring stays zero-mean in the moments below.
        diff = signed.copy() if _median_sign(inside_values) >= 0 else -signed
        np.abs(diff, out=diff, where=inside)
    # The fragment's own contrast: the median over its core (the component less its rim), so
    # that edge pixels, which are partly background, do not pull it down.
    core = cv2.erode(component, _DILATE).view(bool)
    core_values = _subsample(diff[core])
    level = float(np.median(core_values)) if len(core_values) else float(diff[inside].max())
    if level > 0:
        coverage = np.zeros_like(diff)
        np.divide(diff, level, out=coverage, where=region)
        if shadow is not None:
            _cover_against_shadow(coverage, inside, core, shadow)
        pieces = _pieces(coverage, region, inside, config) if split else [region]
        # Area and centroid are the moments of the coverage estimate: the core counts as
        # covered, the rim and the ring with their unclipped difference / level (zero-mean
        # noise stays unbiased). Exact for a silhouette of uniform contrast, where the
        # polygon of the iso-line, cutting convex edge pixels, comes out slightly small.
        coverage[core] = 1.0
    else:
        coverage, pieces = np.where(inside, 1.0, 0.0), [region]
    rows = []
    for piece in pieces:
        # The coverage is zero outside the region already: the whole region needs no copy.
        mine = coverage if piece is region else np.where(piece, coverage, 0.0)
        contour = (
            outer_contour(np.clip(mine, 0.0, 1.0), config.contour_level) if level > 0 else None
        )
        pixels = inside if piece is region else inside & piece
        if len(pieces) == 1:
            box = (x0, y0, x0 + w - 1, y0 + h - 1)
            n_pixels = count
        else:
            rr, cc = np.nonzero(pixels)
            if len(rr) == 0:
                continue
            box = (cc.min() + rx0, rr.min() + ry0, cc.max() + rx0, rr.max() + ry0)
            n_pixels = len(rr)
        area = float(mine.sum())
        if area > 0:
            u = float(mine.sum(axis=0) @ np.arange(mine.shape[1]) / area) + rx0
            v = float(mine.sum(axis=1) @ np.arange(mine.shape[0]) / area) + ry0
        else:
            rr, cc = np.nonzero(pixels)
            area, u, v = float(n_pixels), float(cc.mean() + rx0), float(rr.mean() + ry0)
        if contour is not None and len(contour) >= 3:
            contour = contour + np.array([rx0, ry0], dtype=np.float64)
        else:
            contour = np.empty((0, 2))
        contrast = float((inside_values if pixels is inside else signed[pixels]).mean())
        rows.append(
            {
                "u_px": u,
                "v_px": v,
                "area_px": area,
                "pixel_count": int(n_pixels),
                "bbox_u0": int(box[0]),
                "bbox_v0": int(box[1]),
                "bbox_u1": int(box[2]),
                "bbox_v1": int(box[3]),
                "mean_intensity": cv2.mean(frame_roi, pixels.view(np.uint8))[0],
                "contrast": contrast,
                "touches_border": bool(
                    box[0] == 0 or box[1] == 0 or box[2] == width - 1 or box[3] == height - 1
                ),
                "method": METHOD,
                "score": abs(contrast) / model.noise_sigma_dn,
                "contour_uv_px": contour.ravel().tolist(),
            }
        )
    return rows


def _cover_against_shadow(
    coverage: np.ndarray, inside: np.ndarray, core: np.ndarray, shadow: np.ndarray
) -> None:
    """Coverage, in place, of a component's edge pixels that touch its shadow: one half.

    Against the lit background they would count as covered (the shadow darkens them too), and
    a fragment's texture leaves its own share of such a pixel unknown; the pixels at the
    boundary of what the shadow left straddle the fragment's edge, covered by half of it on
    average.
    """
    contact = inside & ~core & cv2.dilate(shadow.view(np.uint8), _DILATE).view(bool)
    coverage[contact] = 0.5


def segment_frame(
    frame: np.ndarray, model: BackgroundModel, config: SegmentationConfig
) -> list[dict[str, object]]:
    """Detections of one (H, W) frame as row mappings (without the identifying columns)."""
    mask = foreground_mask(frame, model, config)
    outlines, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    found = []
    for outline, link in zip(outlines, hierarchy[0] if hierarchy is not None else [], strict=True):
        box = tuple(int(b) for b in cv2.boundingRect(outline))
        if link[3] >= 0 or box[2] * box[3] < config.min_pixels:  # a hole, or too small
            continue
        # A component lies in its box: labelling the padded box alone finds all of it.
        rx0, ry0, rx1, ry1 = _roi(box, frame.shape)
        mask_roi = mask[ry0:ry1, rx0:rx1]
        _, labels = cv2.connectedComponents(mask_roi, connectivity=8, ltype=cv2.CV_32S)
        u, v = outline[0, 0]
        inside = labels == labels[v - ry0, u - rx0]
        order = _label_order(inside, box[1], (rx0, ry0))
        found.append((order, box, inside, mask_roi == 0, (rx0, ry0)))
    found.sort(key=lambda item: item[0])
    rows = []
    for _, box, inside, free, corner in found:
        sheet = None
        if config.remove_sheets:
            inside, box, sheet = _without_sheets(frame, model, inside, corner, box, config)
            if box is None:
                continue
        rows.extend(
            _measure(
                frame,
                model,
                inside,
                free,
                corner,
                box,
                config,
                split=True,
                shadow=None if sheet is None else sheet.pixels,
            )
        )
    return rows


def _without_sheets(
    frame: np.ndarray,
    model: BackgroundModel,
    inside: np.ndarray,
    corner: tuple[int, int],
    box: tuple[int, int, int, int],
    config: SegmentationConfig,
) -> tuple[np.ndarray, tuple[int, int, int, int] | None, Sheet | None]:
    """A component's pixels (on its padded box, top-left ``corner``) and box ``(x, y, w, h)``
    without its cast shadow (:mod:`.sheets`), and the shadow; box None when nothing is
    left."""
    rx0, ry0 = corner
    ry1, rx1 = ry0 + inside.shape[0], rx0 + inside.shape[1]
    kept, sheet = split_sheet(
        frame[ry0:ry1, rx0:rx1],
        model.background[ry0:ry1, rx0:rx1],
        model.noise_sigma_dn,
        inside,
        config,
    )
    if sheet is None:
        return inside, box, None
    if not kept.any():
        return kept, None, sheet
    return kept, mask_box(kept, rx0, ry0), sheet


def mask_box(pixels: np.ndarray, u0: int, v0: int) -> tuple[int, int, int, int]:
    """``(x, y, w, h)`` in the frame of the pixels ``pixels`` (bool, not empty) of a crop
    whose top-left pixel is ``(u0, v0)``."""
    rows = np.flatnonzero(pixels.any(axis=1))
    cols = np.flatnonzero(pixels.any(axis=0))
    return (
        int(cols[0] + u0),
        int(rows[0] + v0),
        int(cols[-1] - cols[0] + 1),
        int(rows[-1] - rows[0] + 1),
    )


def _label_order(inside: np.ndarray, top_row: int, corner: tuple[int, int]) -> tuple[int, int]:
    """The rank of a component (``inside``, its box's top row ``top_row``, the padded box's
    top-left pixel ``corner``) in the labels of ``cv2.connectedComponents`` on the whole
    frame: the raster order of its first 2 × 2 block of pixels (rows 2k, 2k + 1, columns
    2j, 2j + 1), the labelling's unit of scan. Detections keep that order."""
    rx0, ry0 = corner
    block_row = top_row // 2
    top = inside[top_row - ry0 : 2 * block_row + 2 - ry0]
    return block_row, (int(np.flatnonzero(top.any(axis=0))[0]) + rx0) // 2


def component_boxes(
    mask: np.ndarray, labels: np.ndarray
) -> list[tuple[int, tuple[int, int, int, int]]]:
    """``(label, (x, y, w, h))`` of every 8-connected component, by label (raster order).

    The box of a component is that of its outer boundary (``cv2.findContours``, which follows
    8-connected foreground like the labelling); this costs a fraction of the statistics pass of
    ``cv2.connectedComponentsWithStats`` over every pixel of the frame.
    """
    outlines, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return []
    boxes = []
    for outline, link in zip(outlines, hierarchy[0], strict=True):
        if link[3] >= 0:  # the boundary of a hole
            continue
        u, v = outline[0, 0]
        boxes.append((int(labels[v, u]), tuple(int(b) for b in cv2.boundingRect(outline))))
    boxes.sort()
    return boxes


def segment_frames(
    frames: np.ndarray,
    frame_numbers: np.ndarray | list[int],
    background_model: BackgroundModel,
    config: SegmentationConfig,
    *,
    camera_id: str,
    experiment_id: str,
    fps: float,
    segment: Callable[[np.ndarray], list[dict[str, object]]] | None = None,
) -> pd.DataFrame:
    """Detect the fragments in a chunk of frames of one camera.

    Parameters
    ----------
    frames : (N, H, W) uint8/uint16 ndarray
        Consecutive or scattered frames of one camera, in their recorded bit depth.
    frame_numbers : (N,) array_like of int
        The recording's frame number of each frame.
    background_model : BackgroundModel
        From :func:`build_background`, with the frames' shape and dtype.
    config : SegmentationConfig
    camera_id, experiment_id : str
        Written into every row.
    fps : float
        Frame rate; ``t_s = frame / fps``.
    segment : callable, optional
        The detections (row mappings) of one frame; default :func:`segment_frame` with
        ``background_model`` and ``config`` (:func:`fragtrack.segmentation.maskrcnn.
        segment_frame_maskrcnn` lets the network decide the components).

    Returns
    -------
    pandas.DataFrame
        The :data:`fragtrack.schema.DETECTIONS` table, ordered by frame and, within a frame,
        by the component's first pixel in raster order; ``detection_id`` counts from 0 in
        every frame.
    """
    records = detection_records(
        frames,
        frame_numbers,
        background_model,
        config,
        camera_id=camera_id,
        experiment_id=experiment_id,
        fps=fps,
        segment=segment,
    )
    return from_records(records, DETECTIONS)


def detection_records(
    frames: np.ndarray,
    frame_numbers: np.ndarray | list[int],
    background_model: BackgroundModel,
    config: SegmentationConfig,
    *,
    camera_id: str,
    experiment_id: str,
    fps: float,
    segment: Callable[[np.ndarray], list[dict[str, object]]] | None = None,
) -> list[dict[str, object]]:
    """:func:`segment_frames`' rows as mappings, before they become a table: a caller that
    segments many small batches builds one table of them all (a table's construction costs
    about as much as segmenting a frame)."""
    stack = _check_stack(frames, "frames", allow_empty=True)
    numbers = np.asarray(frame_numbers, dtype=np.int64 if len(frame_numbers) == 0 else None)
    if numbers.shape != (len(stack),) or not np.issubdtype(numbers.dtype, np.integer):
        raise InputError(
            f"has shape {numbers.shape} and dtype {numbers.dtype}",
            field="frame_numbers",
            expected=f"{len(stack)} integers",
        )
    if stack.shape[1:] != background_model.shape:
        raise InputError(
            f"frames are {stack.shape[1:]}",
            field="frames",
            expected=f"the background's shape {background_model.shape}",
        )
    if stack.dtype != background_model.background_dn.dtype:
        raise InputError(
            f"has dtype {stack.dtype}",
            field="frames",
            expected=f"the background's dtype {background_model.background_dn.dtype}",
        )
    if not fps > 0:
        raise InputError(f"is {fps}", field="fps", expected="a positive frame rate")
    records: list[dict[str, object]] = []
    for frame, number in zip(stack, numbers, strict=True):
        if segment is None:
            found = segment_frame(frame, background_model, config)
        else:
            found = segment(frame)
        for index, row in enumerate(found):
            row.update(
                experiment_id=experiment_id,
                camera_id=camera_id,
                frame=int(number),
                t_s=int(number) / fps,
                detection_id=index,
            )
            records.append(row)
    return records
