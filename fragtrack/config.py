"""Frozen, typed, per-stage configuration with defaults, loadable from YAML.

Each stage has a frozen dataclass of its settings; :class:`PipelineConfig` gathers them. A YAML
file needs to give only what differs from the defaults; an unknown key or a value of the wrong
type is a :class:`~fragtrack.errors.ConfigError` naming the file and the dotted key.
"""

from __future__ import annotations

import dataclasses
import os
import types
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, TypeVar

from fragtrack.errors import ConfigError

T = TypeVar("T")


Bounds = tuple[float | None, float | None]
"""Inclusive lower and upper bound of a setting (None: unbounded on that side)."""


class Checked:
    """Base of every config section: the bounds in ``RANGES`` are checked when one is made,
    so a setting out of range fails where it is given (file and key), not deep in a stage."""

    RANGES: ClassVar[dict[str, Bounds]] = {}

    def __post_init__(self) -> None:
        for name, (low, high) in self.RANGES.items():
            value = getattr(self, name)
            if value is None or isinstance(value, bool):
                continue
            if (low is not None and value < low) or (high is not None and value > high):
                if high is None:
                    expected = f"≥ {low:g}"
                elif low is None:
                    expected = f"≤ {high:g}"
                else:
                    expected = f"from {low:g} to {high:g}"
                raise ConfigError(f"is {value!r}", field=name, expected=expected)


Scenario = Literal["clean", "overlap", "shadow", "dust", "rotating", "tumbling"]
ShapeKind = Literal["voronoi_cell", "rock", "box", "lumpy", "flake", "shard", "concave"]
"""The generator's shape families (:data:`fragtrack.synth.shapes.SHAPE_KINDS`)."""


@dataclass(frozen=True)
class SynthConfig(Checked):
    """Settings of the synthetic experiment generator (:mod:`fragtrack.synth`)."""

    RANGES: ClassVar[dict[str, Bounds]] = {
        "experiments": (1, None),
        "fragments": (1, None),
        "frames": (2, None),
        "size_px": (32, None),
        "cameras": (1, 2),
        "fps": (1e-06, None),
        "pixel_size_mm": (1e-06, None),
        "noise_sigma": (0, 1),
        "background_frames": (1, None),
        "workers": (1, None),
        "working_distance_mm": (50.0, 10_000.0),
        "field_of_view_mm": (5.0, 5_000.0),
    }

    experiments: int = 1
    fragments: int = 5
    scenario: Scenario = "clean"
    frames: int = 500
    size_px: int = 1024
    cameras: int = 2
    seed: int = 0
    fps: float = 12_500.0
    pixel_size_mm: float = 0.020
    bit_depth: Literal[8, 12, 16] = 12
    noise_sigma: float = 0.004
    """Sensor noise as a fraction of full scale."""
    background_frames: int = 10
    board_views: int = 36
    """Calibration-board images per camera (the paper's 36 images of its calibration field)."""
    sphere_views: int = 1
    """Images of the 12-sphere target per camera."""
    volume_range_mm3: tuple[float, float] = (100.0, 20_000.0)
    shape_kinds: tuple[ShapeKind, ...] = ("voronoi_cell", "rock")
    """Families the fragments are drawn from, equally likely."""
    density_range_g_cm3: tuple[float, float] = (2.3, 2.8)
    speed_range_m_s: tuple[float, float] = (0.5, 5.0)
    spin_range_rad_s: tuple[float, float] | None = None
    """Spin rates drawn uniformly (default: the scenario's, 100–300 rad/s in ``rotating``)."""
    clean_gap_px: float = 8.0
    """``clean``: smallest distance between two fragments' silhouettes in either camera in any
    frame, in pixels of a 1024-pixel image (scaled with ``size_px``, so the scene in mm does not
    depend on the resolution)."""
    working_distance_mm: float = 300.0
    """Distance from camera 0 to the point both cameras look at."""
    field_of_view_mm: float = 120.0
    """Field of view across the image at the working distance (sets the focal length)."""
    workers: int = 1
    """Processes rendering frames in parallel (``fragtrack synth --workers``)."""


@dataclass(frozen=True)
class MaskRCNNConfig(Checked):
    """Settings of the Mask R-CNN that decides the components background subtraction found
    (:mod:`fragtrack.segmentation.maskrcnn`)."""

    RANGES: ClassVar[dict[str, Bounds]] = {
        "score": (0, 1),
        "mask_threshold": (0, 1),
        "edge_probability": (0, 1),
        "keep_iou": (0, 1),
        "gate_solidity": (0, 1),
        "gate_smooth_fraction": (0, 1),
        "smooth_energy": (1, None),
        "crop_pad_px": (0, None),
        "batch_size": (1, None),
        "threads": (1, None),
    }

    weights: str | None = None
    """The weights file written by ``fragtrack train-maskrcnn``; unset or ``default``: the
    weights shipped with fragtrack (``docs/maskrcnn.md``)."""
    score: float = 0.5
    """Smallest instance score kept."""
    mask_threshold: float = 0.5
    """Mask probability above which a pixel belongs to an instance."""
    edge_probability: float = 0.1
    """Component pixels below ``mask_threshold`` but at least this probable for an instance
    are its soft outer edge (measured with their coverage, as background subtraction does)."""
    keep_iou: float = 0.85
    """One instance whose mask covers the component at least this well (IoU) keeps the
    component's background detection."""
    gate_solidity: float = 0.95
    """Method ``auto``: a component whose outline is less convex than this (area over convex
    hull area) goes to the network (overlap, or a fragment with its shadow)."""
    gate_smooth_fraction: float = 0.9
    """Method ``auto``: a component whose interior is at least this much smooth (no texture of
    its own) goes to the network (shadow or dust)."""
    drop_untextured: bool = False
    """Drop an instance of the network whose interior is ``gate_smooth_fraction`` smooth (no
    texture of its own: a shadow or dust, but also a fragment seen through dust); off by
    default, as it loses as many fragments in dust as it removes shadows."""
    smooth_energy: float = 3.0
    """Local pixel-to-pixel variation of frame / background, in units of what the sensor noise
    gives, below which a pixel has no texture of its own."""
    crop_pad_px: int = 16
    """Background around each component's box in the network's crop."""
    batch_size: int = 8
    """Crops per forward pass."""
    threads: int = 1
    """Torch threads per segmenting process (processes already run one per camera or core)."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """Where the network runs: ``auto`` takes the GPU where torch sees one."""


@dataclass(frozen=True)
class MaskRCNNTrainConfig(Checked):
    """Settings of training the Mask R-CNN (``fragtrack train-maskrcnn``)."""

    RANGES: ClassVar[dict[str, Bounds]] = {
        "iterations": (1, None),
        "batch_size": (1, None),
        "learning_rate": (0, None),
        "weight_decay": (0, None),
        "fpn_channels": (8, None),
        "frames_per_camera": (1, None),
        "max_crop_px": (32, None),
        "random_window_fraction": (0, 1),
        "threads": (1, None),
    }

    iterations: int = 3000
    batch_size: int = 4
    learning_rate: float = 0.02
    weight_decay: float = 1e-4
    seed: int = 0
    fpn_channels: int = 64
    frames_per_camera: int = 40
    """Frames drawn (evenly spaced) from each camera of each training experiment."""
    max_crop_px: int = 256
    """Crops larger than this are cut to a window of this size around one of their fragments
    for each iteration (the network is convolutional: it sees whole crops at inference)."""
    random_window_fraction: float = 0.3
    """Share of those windows placed anywhere in the crop rather than around a fragment, so
    that the network also sees the parts of large crops that hold no fragment (the far end of
    a long shadow, a dust veil) as it will at inference."""
    threads: int = 2
    device: Literal["auto", "cpu", "cuda"] = "auto"


@dataclass(frozen=True)
class SegmentationConfig(Checked):
    """Settings of segmentation by background subtraction (:mod:`fragtrack.segmentation`)."""

    RANGES: ClassVar[dict[str, Bounds]] = {
        "background_frames": (1, None),
        "k_sigma": (0, None),
        "min_contrast": (0, 1),
        "opening_radius_px": (0, None),
        "closing_radius_px": (0, None),
        "min_pixels": (1, None),
        "contour_level": (0.01, 0.99),
        "touching_band_px": (0, None),
        "sheet_energy": (0, None),
        "sheet_radius_px": (1, None),
    }

    method: Literal["background", "maskrcnn", "auto"] = "background"
    """``maskrcnn``: background subtraction's components are decided by the trained network
    (overlapping fragments split, shadows dropped); ``auto``: only the components that look
    merged, shadowed or dusty are (:mod:`fragtrack.segmentation.auto`)."""
    maskrcnn: MaskRCNNConfig = field(default_factory=MaskRCNNConfig)

    background_frames: int = 10
    """Frames for the background model when the archive has no background frames: the first N."""
    k_sigma: float = 5.0
    """Foreground threshold in units of the background noise sigma (robust, from the stack)."""
    min_contrast: float = 0.0
    """Lower bound of the threshold as a fraction of full scale (2**bit_depth − 1)."""
    polarity: Literal["both", "dark", "bright"] = "both"
    """Fragments darker than, brighter than, or different from the background."""
    opening_radius_px: int = 1
    """Morphological opening of the foreground mask (0: none)."""
    closing_radius_px: int = 1
    """Morphological closing of the foreground mask (0: none)."""
    min_pixels: int = 6
    """Smallest connected component kept (pixels above threshold)."""
    contour_level: float = 0.5
    """Iso-level of the soft foreground map (difference / fragment contrast) for the contour."""
    touching_band_px: int = 2
    """A component splits into its pieces at the contour level only where they meet through a
    band of fainter pixels at most ``2 × touching_band_px`` px wide (two blurred edges, ≤ 1 px
    each, and a gap of ~2 px between touching fragments); a wider faint region is a fragment's
    own low-contrast face and keeps its pieces one detection (0: any faint band splits)."""
    remove_sheets: bool = False
    """Take cast shadows out of every component: a smooth sheet of one frame / background
    ratio, varying by no more than the sensor noise, is no fragment
    (:mod:`fragtrack.segmentation.sheets`)."""
    sheet_energy: float = 3.0
    """Texture energy (in units of what the sensor noise alone gives) below which a pixel has
    no texture of its own."""
    sheet_radius_px: int = 3
    """Smooth pixels are a sheet where a disk of this radius fits in them (a fragment's smooth
    specks are smaller)."""


@dataclass(frozen=True)
class StereoConfig(Checked):
    """Settings of epipolar correspondence between two cameras
    (:mod:`fragtrack.stereo.matching`)."""

    RANGES: ClassVar[dict[str, Bounds]] = {
        "max_epipolar_px": (0, None),
        "min_extent_iou": (0, 1),
        "epipolar_scale_px": (0, None),
        "epipolar_size_fraction": (0, None),
        "extent_weight": (0, None),
        "ambiguity_margin": (0, None),
    }

    max_epipolar_px: float = 6.0
    """Gate: largest symmetric epipolar distance of two centroids (undistorted pixels), for
    small detections; it grows with their size like ``epipolar_scale_px`` below."""
    min_extent_iou: float = 0.3
    """Gate: smallest overlap of the two silhouettes' pencils of epipolar planes."""
    epipolar_scale_px: float = 1.0
    """Epipolar distance that costs as much as ``extent_weight`` × (1 − IoU) of 1 ..."""
    epipolar_size_fraction: float = 0.02
    """... plus this fraction of sqrt(area) of the smaller detection: silhouette centroids are
    off the projection of one 3D point by a few % of the fragment's size."""
    pair_border_detections: bool = False
    """Pair detections that touch the image border (cut silhouettes: biased centroids)."""
    extent_weight: float = 4.0
    """Weight of the extent (epipolar-plane interval) mismatch in the cost."""
    ambiguity_margin: float = 1.0
    """A second candidate within this cost of the chosen one makes a pair ambiguous."""


@dataclass(frozen=True)
class TrackingConfig(Checked):
    """Settings of the 3D Kalman tracker (:mod:`fragtrack.tracking.kalman`)."""

    RANGES: ClassVar[dict[str, Bounds]] = {
        "measurement_sigma_mm": (0, None),
        "min_measurement_sigma_mm": (0, None),
        "initial_speed_sigma_mm_s": (0, None),
        "gate_mm": (0, None),
        "birth_hits": (1, None),
        "birth_window": (1, None),
        "max_coast_frames": (0, None),
        "merged_point_sigma_mm": (0, None),
        "outlier_mm": (0, None),
        "link_max_gap_frames": (0, None),
        "link_fit_frames": (3, None),
        "link_offset_sigma_mm": (0, None),
        "link_velocity_sigma_mm_s": (0, None),
    }

    gravity_mm_s2: tuple[float, float, float] | None = None
    """Gravity in the rig frame; None: the caller (rig / experiment) must give it."""
    accel_noise_mm_s2: float = 2000.0
    """Std of the unmodelled acceleration (drag, ...): white-noise process noise."""
    measurement_sigma_mm: float | None = None
    """Std of a triangulated point per axis; None: estimated from the ray residuals."""
    min_measurement_sigma_mm: float = 0.001
    """Floor of the estimated measurement sigma."""
    initial_speed_sigma_mm_s: float = 10_000.0
    """Std of the velocity of a newborn track (its velocity is unknown)."""
    gate: Literal["mahalanobis", "euclidean"] = "mahalanobis"
    gate_chi2: float = 25.0
    """Mahalanobis gate: squared distance (3 degrees of freedom; 25 ≈ p 1.5e-5)."""
    gate_mm: float = 2.0
    """Euclidean gate (mm) when ``gate`` is euclidean, and a hard cap for either gate."""
    birth_hits: int = 3
    """A tentative track is confirmed after this many hits ..."""
    birth_window: int = 5
    """... within this many frames from its first hit (m of n)."""
    max_coast_frames: int = 25
    """A confirmed track survives this many consecutive missed frames, then dies (the
    ballistic prediction drifts by ~0.01 mm over 25 frames at 12 500 fps)."""
    merged_points: Literal["weak", "full", "skip"] = "weak"
    """Points of merged silhouettes (``split`` and ``ambiguous`` pairs, and pairs that share a
    detection with another pair of the frame: a blob of two fragments in one view) are off by
    10–20 % of the fragment's size. ``weak``: they keep a confirmed track alive as
    measurements of std ``merged_point_sigma_mm`` (rows of status ``weak``, not used for
    motion) and start no track; ``full``: ordinary measurements; ``skip``: ignored."""
    merged_point_sigma_mm: float = 3.0
    """Per-axis std of a point of a merged silhouette (``merged_points: weak``)."""
    outlier_mm: float = 0.25
    """A measured point farther than this (and 4 robust sigmas) from its track's fitted
    parabola becomes ``weak`` (:func:`fragtrack.tracking.linking.demote_outliers`); 0: off."""
    link_max_gap_frames: int = 250
    """Track segments up to this many frames apart on one ballistic parabola are joined into
    one track (:mod:`fragtrack.tracking.linking`); 0 turns re-linking off."""
    link_fit_frames: int = 30
    """Measured points at each segment's end fitted for the link test."""
    link_chi2: float = 40.0
    """Gate on the squared Mahalanobis distance of the two segments' states (6 d.o.f.)."""
    link_offset_sigma_mm: float = 1.0
    """Systematic position difference allowed between two segments of one fragment."""
    link_velocity_sigma_mm_s: float = 150.0
    """Systematic velocity difference allowed between two segments of one fragment."""


@dataclass(frozen=True)
class MotionConfig(Checked):
    """Settings of motion smoothing (:mod:`fragtrack.tracking.motion`)."""

    RANGES: ClassVar[dict[str, Bounds]] = {"window_frames": (3, None), "polyorder": (1, 5)}

    window_frames: int = 31
    """Width of the local polynomial fit in frames (odd)."""
    polyorder: int = 2
    """Degree of the local polynomial (2: exact for ballistic motion)."""


@dataclass(frozen=True)
class OrchestrationConfig(Checked):
    """How the Prefect flows (``flows/``) run the stages; the library itself ignores it."""

    RANGES: ClassVar[dict[str, Bounds]] = {
        "max_concurrent_experiments": (1, None),
        "retries": (0, None),
        "retry_backoff_s": (0, None),
        "frame_chunk": (1, None),
        "dask_workers": (1, None),
        "segment_processes": (0, None),
    }

    max_concurrent_experiments: int = 4
    """Experiments of an archive run at the same time."""
    retries: int = 3
    """Retries of a task after a transient I/O error of the store."""
    retry_backoff_s: float = 2.0
    """First retry delay; each further retry waits twice as long."""
    frame_chunk: int = 100
    """Frames per segmentation task (tasks are chunks, never single frames)."""
    digest_mode: Literal["stat", "head", "content"] = "stat"
    """How frame sources are digested for cache keys (see fragtrack.io.manifest)."""
    task_runner: Literal["threads", "dask"] = "threads"
    """Task runner of an experiment: threads in the flow's process, or a Dask cluster (each
    worker thread one core's share: OpenCV runs one thread in its tasks)."""
    dask_address: str = ""
    """Address of a running Dask scheduler; empty starts a local cluster."""
    dask_workers: int = 2
    """Worker processes of the local Dask cluster when no address is given."""
    segment_processes: int = 0
    """Processes that segment the frame chunks (one pool per run, shared by its tasks): 0 is
    one per CPU core this process may use (its affinity) with the ``threads`` runner and none
    with ``dask`` (its workers are processes already); 1 segments in the task's own thread.
    Segmentation holds the GIL for much of its time, so chunk tasks in threads slow each other
    (benchmarks/RESULTS.md). Workers that share a machine want 1 each."""


@dataclass(frozen=True)
class SfmConfig(Checked):
    """Settings of Structure-from-Motion for rotating fragments (:mod:`fragtrack.shape.rotating`:
    ``sfm``, ``carving``, ``reconstruct``)."""

    RANGES: ClassVar[dict[str, Bounds]] = {
        "views": (3, None),
        "min_registered": (3, None),
        "pad_px": (0, None),
        "min_crop_px": (16, None),
        "feature_margin_px": (0, None),
        "max_features": (1, None),
        "peak_threshold": (0, None),
        "match_overlap": (1, None),
        "max_homography_ratio": (0, 1),
        "init_min_angle_deg": (0, 180),
        "min_support": (0, 1),
        "max_dropped": (0, 1),
        "max_track_misfit": (0, None),
        "support_tolerance_px": (0, None),
        "voxels": (8, None),
        "max_reprojection_px": (0, None),
        "threads": (1, None),
    }

    mode: Literal["auto", "never"] = "auto"
    """``auto``: a fragment that turns (one rigid body does not explain all its silhouettes,
    :mod:`fragtrack.shape.rotating.turning`) is reconstructed by SfM from one camera, and gets
    the smallest hull of one instant when SfM fails; ``never``: that hull without SfM. (Not
    ``off``: YAML reads a bare off as false.)"""
    views: int = 48
    """Frames of the track given to SfM, evenly spaced among the usable ones."""
    min_registered: int = 12
    """Fewest registered views that make a reconstruction."""
    pad_px: int = 8
    """Backdrop kept around the silhouette in each crop."""
    min_crop_px: int = 240
    """A crop smaller than this (longer side) is resampled up to it for SfM: a small
    fragment gives SIFT too few features at its own size."""
    feature_margin_px: int = 3
    """Features are taken this far inside the outline (none straddles the static backdrop)."""
    max_features: int = 4000
    peak_threshold: float = 0.004
    """SIFT's contrast threshold (COLMAP's default 0.0067 finds too few on a small fragment)."""
    match_overlap: int = 8
    """Sequential matching: each view against the next this many (and at doubling steps)."""
    max_homography_ratio: float = 0.99
    """Two views count as a homography (no baseline) only when it explains this share of
    their essential matrix's inliers (COLMAP's 0.8 drops most pairs of a small fragment)."""
    mapper: Literal["incremental", "global"] = "global"
    """COLMAP's incremental mapper, or the global one (GLOMAP: rotation averaging, then
    positions)."""
    init_min_angle_deg: float = 8.0
    """Smallest triangulation angle of SfM's first pair (incremental)."""
    min_support: float = 0.9
    """A silhouette is carved only if at least this share of SfM's surface points project
    inside it: one outline of something else (a merged blob, a wrong match) would cut the
    fragment away."""
    max_dropped: float = 0.25
    """A reconstruction whose poses leave more than this share of the silhouettes without
    SfM's surface points is rejected (the track mixes fragments, or SfM failed quietly)."""
    max_track_misfit: float = 0.08
    """A reconstruction is rejected when the track misses the scaled SfM motion by more than
    this fraction of the fragment's equivalent diameter (RMS). The silhouette point of a
    turning fragment wanders over it by a few %."""
    support_tolerance_px: float = 1.5
    """How far outside an outline a surface point may project and still count as inside
    (SfM's reprojection error plus the outline's)."""
    voxels: int = 96
    """Carving grid cells along the longest side of the object's box."""
    max_reprojection_px: float = 1.5
    """A reconstruction whose mean reprojection error exceeds this is rejected."""
    threads: int = 1
    seed: int = 0
    colmap_log: bool = False
    """Let COLMAP print its own log (to stderr): why a reconstruction failed, step by step."""


@dataclass(frozen=True)
class TangencyConfig(Checked):
    """Settings of the free-flight fit of a turning fragment to its epipolar tangencies
    (:mod:`fragtrack.shape.rotating.tangency`) and of carving with its poses."""

    RANGES: ClassVar[dict[str, Bounds]] = {
        "min_frames": (10, None),
        "frames": (3, None),
        "grid_frames": (2, None),
        "carve_frames": (2, None),
        "min_rate_rad_s": (1e-06, None),
        "max_rate_rad_s": (1e-06, None),
        "rates": (1, None),
        "directions": (8, None),
        "candidates": (1, None),
        "window_turn_rad": (1e-03, 3.0),
        "keep_cost_ratio": (1, None),
        "jackknife_blocks": (3, None),
        "smoothing": (0, None),
        "huber_px": (1e-03, None),
        "max_rms_px": (0, None),
        "max_half_angle_deg": (1, 89),
        "max_span_deg": (1, 89),
        "min_baseline_mm": (0, None),
        "min_margin": (None, None),
        "inertia_axes_sigma_rad": (1e-06, None),
        "inertia_ratio_sigma": (1e-06, None),
        "tumble_measured_share": (1e-06, 1),
        "tumble_spin_step": (0, None),
        "tumble_spin_steps": (0, None),
        "disagree_px": (1e-03, None),
        "disagree_share": (0, 1),
    }

    mode: Literal["first", "auto", "never"] = "first"
    """``first``: a turning fragment gets its motion from the tangencies and is carved with
    it, and SfM (``shape.sfm``) is tried only when that fails; ``auto``: tried only when SfM
    fails; ``never``: not used."""
    min_frames: int = 20
    """Fewest frames with both silhouettes that make a fit."""
    frames: int = 24
    """Frames (both cameras each) in each stage of the fit, evenly spaced in its window."""
    grid_frames: int = 8
    """Frames of the first window, where the grid of ω is searched."""
    carve_frames: int = 32
    """Frames whose two silhouettes are carved with the fitted poses."""
    min_rate_rad_s: float = 30.0
    max_rate_rad_s: float = 1500.0
    """The range of spin rates searched."""
    rates: int = 12
    """Rates of the starting grid (geometric steps)."""
    directions: int = 200
    """Axis directions of the starting grid (over the whole sphere: ω and −ω differ)."""
    candidates: int = 4
    """Best distinct grid points followed through the growing windows."""
    window_turn_rad: float = 1.0
    """The first window is as long as the fastest rate takes to turn this far."""
    keep_cost_ratio: float = 3.0
    """After each window, candidates whose robust cost exceeds the best's by this are
    dropped."""
    jackknife_blocks: int = 8
    """Runs of consecutive frames left out in turn to measure the fit's spread; the
    covariance is scaled up to it where it is wider."""
    smoothing: int = 2
    """Passes of a (1, 2, 1) / 4 filter along each contour (as for the frontier)."""
    huber_px: float = 0.5
    """Scale of the robust loss, pixels at the fragment's depth."""
    max_rms_px: float = 1.0
    """A fit whose robust residual scale exceeds this (pixels at the fragment's depth) is
    rejected: the tangencies of a rigid body in free flight match to the contour noise."""
    max_half_angle_deg: float = 60.0
    max_span_deg: float = 30.0
    min_baseline_mm: float = 2.0
    """Conditioning of a pair of views (:mod:`fragtrack.tracking.frontier`)."""
    min_margin: float = -0.05
    """The carved body must explain every carved silhouette: its projection may fall short of
    one by at most this fraction of its area beyond the pixel band
    (:func:`fragtrack.shape.rotating.turning.rigid_margin`'s measure)."""
    tumble: bool = True
    """Also fit a torque-free tumble (constant angular momentum, :mod:`fragtrack.rigid_body`)
    from the steady fit and the inertia of the body carved with it; it replaces a steady spin
    that passes the checks where the information criterion over the views prefers it."""
    inertia_axes_sigma_rad: float = 0.5
    inertia_ratio_sigma: float = 0.5
    """Prior widths of the tumble's principal axes (rad) and of the log ratios of its second
    moments of mass, about the carved body's: wide, they only hold what the tangencies leave
    free."""
    tumble_measured_share: float = 0.5
    """A tumble is believed only where the tangencies measure three combinations of its five
    inertia parameters (what it adds to a steady spin over a short arc is the angular
    acceleration of Euler's equations, three components): their standard uncertainty at most
    this share of the prior's. Less, and its extra freedom only trades with the velocity."""
    tumble_spin_step: float = 0.125
    tumble_spin_steps: int = 4
    """A tumble's fit starts from the steady fit and, where that holds over part of the
    track only, from ``2 × tumble_spin_steps`` more starts, its ω shifted by multiples of
    ``tumble_spin_step × |ω|`` along the carved body's axis of least moment (the spin about
    it is what an elongated body's silhouettes show least); the best ``candidates`` of one
    quick round go on."""
    disagree_px: float = 2.0
    disagree_share: float = 0.5
    """A silhouette is left out of the fit, the carving and the check where more than
    ``disagree_share`` of its pairs miss the fitted motion by over ``disagree_px`` (pixels at
    the fragment's depth) while the other camera's silhouette of the same instant agrees: a
    wrong pose moves both views of an instant, another fragment merged into one view (or
    covering it) spoils that view alone."""


@dataclass(frozen=True)
class ShapeConfig(Checked):
    """Settings of the two-view visual hull and its volume (:mod:`fragtrack.shape`)."""

    RANGES: ClassVar[dict[str, Bounds]] = {
        "pixel_band_px": (0, None),
        "depth_margin": (0, None),
        "max_frames": (1, None),
        "area_tolerance": (0, None),
        "border_margin_px": (0, None),
        "min_area_px": (0, None),
        "simplify_px": (0, None),
        "frontier_references": (1, None),
        "centre_rounds": (0, None),
        "centre_relaxation": (0, None),
    }

    method: Literal["cones", "parallel"] = "cones"
    """Viewing cones through each camera centre (true perspective), or the paper's parallel
    extrusion of each contour along the optical axis, scaled at the object's depth."""
    pixel_band_px: float = 0.5
    """Contour uncertainty: the bound's band comes from contours offset by ∓ this (pixels)."""
    depth_margin: float = 2.0
    """Cones are truncated at the object's depth ∓ this × its largest silhouette radius."""
    max_frames: int = 5
    """Frames of a track whose hulls are intersected (evenly spaced among the usable ones, the
    first and last included). A fragment that does not rotate shows new sides only as its
    viewing direction changes along the track; nearby frames add sliver faces and noise."""
    area_tolerance: float = 0.1
    """A frame whose silhouette area (mm², scaled by depth) differs from the track's median
    in that camera by more than this fraction is left out (occluded, merged or noisy). A
    fragment that does not rotate changes it by ≤ 5 % over a 60 mm track (measured)."""
    border_margin_px: float = 1.0
    """A contour within this distance of the image border is truncated and left out."""
    min_area_px: float = 12.0
    """Smallest contour area (pixels²) that makes a hull."""
    simplify_px: float = 0.1
    """Contour vertices closer than this to the line through their neighbours are dropped."""
    band: Literal["linear", "exact"] = "linear"
    """The ±band volumes: first order in the offset (hull area × depth / f per pixel, one
    boolean) or from hulls of the offset contours (three booleans)."""
    hull_centre: Literal["off", "drift", "full", "frontier"] = "frontier"
    """With a hull, correct a fragment's triangulated silhouette centroids and re-smooth its
    motion: ``drift`` removes the change along the track of the bias that the hull predicts
    for them (:mod:`fragtrack.tracking.centre`; the mean offset stays the silhouette's), ``full``
    moves the centres to the hull's centroid, ``frontier`` replaces the displacements by those
    of the silhouettes' epipolar tangencies (:mod:`fragtrack.tracking.frontier`, no hull needed;
    the mean offset stays the silhouette's), ``off`` keeps the silhouette centre."""
    frontier_references: int = 20
    """``frontier``: frames of a track registered jointly; the others are placed against them."""
    centre_rounds: int = 4
    """Re-cuts of the hull along its own corrected path before the final correction (each
    removes part of the drift the first hull inherits from the silhouette track)."""
    centre_relaxation: float = 2.0
    """Step factor of those rounds (1 converges slowly; 4 oscillated on measured tracks)."""
    sfm: SfmConfig = field(default_factory=SfmConfig)
    """Rotating fragments: Structure-from-Motion from one camera."""
    tangency: TangencyConfig = field(default_factory=TangencyConfig)
    """Rotating fragments: free flight from both cameras' epipolar tangencies."""


@dataclass(frozen=True)
class PipelineConfig:
    """All stage settings of one run. Stages add their sections here as they land."""

    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    stereo: StereoConfig = field(default_factory=StereoConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    orchestration: OrchestrationConfig = field(default_factory=OrchestrationConfig)
    shape: ShapeConfig = field(default_factory=ShapeConfig)


def _check_value(value: Any, annotation: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, dict):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="a mapping")
        return _build(annotation, value, source, key)
    if origin is Literal:
        if value not in args:
            raise ConfigError(
                f"is {value!r}", path=source, field=key, expected=f"one of {list(args)}"
            )
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _check_value(value, arg, key, source)
            except ConfigError as exc:
                errors.append(exc)
        raise errors[0]
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check_value(v, args[0], key, source) for v in value)
        if len(value) != len(args):
            raise ConfigError(
                f"has {len(value)} items", path=source, field=key, expected=f"{len(args)} items"
            )
        return tuple(_check_value(v, a, key, source) for v, a in zip(value, args, strict=True))
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="a number")
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="an integer")
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="true or false")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="a string")
        return value
    return value


def _build(cls: type[T], data: dict[str, Any], source: str, prefix: str = "") -> T:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        where = f"{prefix}." if prefix else ""
        raise ConfigError(
            f"unknown keys {[where + k for k in unknown]}",
            path=source,
            field=prefix or None,
            expected=f"keys among {sorted(names)}",
        )
    values = {
        name: _check_value(value, hints[name], f"{prefix}.{name}" if prefix else name, source)
        for name, value in data.items()
    }
    try:
        return cls(**values)
    except ConfigError as exc:  # a bound of the section: name the file and the full key
        key = f"{prefix}.{exc.field}" if prefix and exc.field else (exc.field or prefix)
        raise ConfigError(exc.message, path=source, field=key, expected=exc.expected) from exc


def config_from_dict(cls: type[T], data: dict[str, Any], *, source: str = "<config>") -> T:
    """Build the frozen config ``cls`` from a (partial) mapping, checking keys and types."""
    return _build(cls, data, source)


def load_config(path: str | os.PathLike[str]) -> PipelineConfig:
    """Read a :class:`PipelineConfig` from a YAML file (absent keys keep their defaults)."""
    from fragtrack.io.yamlfile import read_yaml_mapping

    return config_from_dict(PipelineConfig, read_yaml_mapping(path, ConfigError), source=str(path))


def config_to_dict(config: Any) -> dict[str, Any]:
    """A plain mapping of a config (for manifests and cache keys)."""
    return dataclasses.asdict(config)
