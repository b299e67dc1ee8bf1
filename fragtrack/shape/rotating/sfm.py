"""Structure-from-Motion of one rotating fragment seen by one fixed camera (pycolmap).

The paper's method for rotating fragments (section 4.2): while a fragment turns in front of a
fixed camera, its images are those a camera moving around a still object would take, so SfM
over the masked image sequence gives, per frame, the pose of the camera in the object's frame
(``cam_from_object``) and a sparse point cloud on the object's surface, up to one similarity.
:mod:`fragtrack.shape.rotating` fixes the scale from the fragment's measured track and carves
the silhouettes with these poses (:mod:`fragtrack.shape.rotating.carving`).

Each view is an undistorted pinhole crop around the fragment (:func:`pinhole_crop`) with its
own intrinsics, which are known and held fixed: the calibration, not SfM, knows the lens.
Features are taken inside the silhouette only, shrunk by a few pixels so that no feature
straddles the outline (where the static backdrop would make it move with the camera, not
with the object). pycolmap works on files; this module writes the crops to a temporary folder
it deletes again, which is why it is the one compute module that touches the disk.
"""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from fragtrack.camera import distort_points, undistort_points
from fragtrack.config import SfmConfig
from fragtrack.errors import GeometryError, InputError
from fragtrack.records import Camera

if TYPE_CHECKING:
    import pycolmap

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class SfmView:
    """One frame of a fragment for SfM: an undistorted pinhole crop and the silhouette in it.

    Attributes
    ----------
    frame : int
        Frame number.
    image : (H, W) ndarray of uint8
        The crop, contrast-stretched.
    mask : (H, W) ndarray of bool
        The fragment's silhouette in the crop.
    distance : (H, W) ndarray of float32
        Signed distance (pixels, positive inside) to the silhouette's outline
        (:func:`outline_distance`).
    intrinsics : (4,) ndarray
        ``fx, fy, cx, cy`` (pixels) of the crop's pinhole camera (no distortion).
    """

    frame: int
    image: np.ndarray
    mask: np.ndarray
    distance: np.ndarray
    intrinsics: np.ndarray


@dataclass(frozen=True, eq=False)
class SfmPoses:
    """What SfM recovered, in its own model frame and units (one similarity away from mm).

    Attributes
    ----------
    frames : (N,) ndarray of int
        The registered frames, in order.
    rotations : (N, 3, 3) ndarray
        ``cam_from_model`` rotation per registered frame.
    translations : (N, 3) ndarray
        ``cam_from_model`` translation per registered frame (model units).
    points : (P, 3) ndarray
        Triangulated surface points (model frame and units).
    reprojection_error_px : float
        Mean reprojection error of the points (pixels).
    attempted : int
        Views given to SfM.
    """

    frames: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    points: np.ndarray
    reprojection_error_px: float
    attempted: int


def pinhole_crop(
    camera: Camera,
    image: np.ndarray,
    contour_uv: np.ndarray,
    *,
    pad_px: int,
    bit_depth: int,
    frame: int,
    min_size_px: int = 0,
) -> SfmView:
    """Cut an undistorted pinhole crop around a silhouette.

    Parameters
    ----------
    camera : Camera
        The recording camera (its distortion is removed).
    image : (H, W) ndarray
        The frame, in its recorded bit depth.
    contour_uv : (N, 2) ndarray
        The silhouette's distorted sub-pixel contour (pixels).
    pad_px : int
        Backdrop kept around the silhouette's box.
    bit_depth : int
        The frame's bit depth (its full scale).
    frame : int
        Frame number, carried into the view.
    min_size_px : int
        A crop whose longer side is shorter is resampled up to it (a small fragment gives
        SIFT too few features at its own size); its intrinsics scale with it.
    """
    contour_uv = np.asarray(contour_uv, dtype=np.float64)
    if contour_uv.ndim != 2 or contour_uv.shape[1] != 2 or len(contour_uv) < 3:
        raise InputError(
            f"has shape {contour_uv.shape}", field="contour_uv", expected="(N ≥ 3, 2) pixels"
        )
    if pad_px < 0:
        raise InputError(f"is {pad_px}", field="pad_px", expected="≥ 0 pixels")
    ideal = undistort_points(camera, contour_uv)
    low = np.floor(ideal.min(axis=0)).astype(int) - pad_px
    high = np.ceil(ideal.max(axis=0)).astype(int) + pad_px
    zoom = max(1.0, float(min_size_px) / float(np.max(high - low + 1)))
    width, height = np.ceil((high - low + 1) * zoom).astype(int).tolist()
    grid_u, grid_v = np.meshgrid(
        np.arange(width, dtype=np.float64) / zoom + low[0],
        np.arange(height, dtype=np.float64) / zoom + low[1],
    )
    source = distort_points(camera, np.column_stack([grid_u.ravel(), grid_v.ravel()]))
    map_u = source[:, 0].reshape(height, width).astype(np.float32)
    map_v = source[:, 1].reshape(height, width).astype(np.float32)
    crop = cv2.remap(
        np.asarray(image, dtype=np.float32) / float(2**bit_depth - 1),
        map_u,
        map_v,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    distance = outline_distance((ideal - low) * zoom, (height, width))
    mask = distance > 0
    inside = crop[mask > 0]
    lo, hi = np.percentile(inside, [1.0, 99.0]) if inside.size else (0.0, 1.0)
    stretched = np.clip((crop - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    intrinsics = zoom * np.array(
        [camera.fx, camera.fy, camera.cx - low[0], camera.cy - low[1]], dtype=np.float64
    )
    return SfmView(
        frame=int(frame),
        image=np.round(stretched * 255).astype(np.uint8),
        mask=mask,
        distance=distance,
        intrinsics=intrinsics,
    )


_FINE = 8
"""Supersampling of a silhouette's rasterization: cv2.fillPoly fills every pixel its outline
touches, half a pixel of area outside it all round; at 1/8 pixel that bias is 0.07 px."""


def outline_distance(polygon: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Signed distance (pixels, positive inside) of each pixel centre to a polygon's outline.

    The polygon is rasterized at 1/8 pixel, its distance transform taken there and averaged
    back to whole pixels: near the outline the distance is linear, so the average is the
    distance at the pixel centre, to a tenth of a pixel rather than the half pixel of a
    whole-pixel mask.

    Parameters
    ----------
    polygon : (N, 2) ndarray
        Vertices ``(u, v)`` in the image's pixel-centre coordinates.
    shape : (int, int)
        ``(H, W)`` of the image.

    Returns
    -------
    (H, W) ndarray of float32
    """
    polygon = np.asarray(polygon, dtype=np.float64)
    if polygon.ndim != 2 or polygon.shape[1] != 2 or len(polygon) < 3:
        raise InputError(f"has shape {polygon.shape}", field="polygon", expected="(N ≥ 3, 2)")
    height, width = shape
    fine = (polygon + 0.5) * _FINE - 0.5  # the fine grid's pixel centres
    canvas = np.zeros((height * _FINE, width * _FINE), dtype=np.uint8)
    shift = 4
    cv2.fillPoly(canvas, [np.round(fine * (1 << shift)).astype(np.int32)], 1, shift=shift)
    inside = cv2.distanceTransform(canvas, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    outside = cv2.distanceTransform(1 - canvas, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    signed = np.where(canvas > 0, inside - 0.5, 0.5 - outside) / _FINE
    return cv2.resize(signed, (width, height), interpolation=cv2.INTER_AREA).astype(np.float32)


def _calibrated_focal_lengths(section: object) -> None:
    # A crop's focal length is many times its size (a small fragment through a long lens):
    # COLMAP takes a ratio above 10 for failed self-calibration and drops the views. Here
    # the intrinsics are calibrated and held fixed.
    section.min_focal_length_ratio = 1e-3  # type: ignore[attr-defined]
    section.max_focal_length_ratio = 1e4  # type: ignore[attr-defined]


def _mapping_options(config: SfmConfig) -> pycolmap.IncrementalPipelineOptions:
    import pycolmap

    options = pycolmap.IncrementalPipelineOptions()
    options.ba_refine_focal_length = False
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = False
    options.mapper.abs_pose_refine_focal_length = False
    options.mapper.abs_pose_refine_extra_params = False
    options.mapper.init_min_tri_angle = config.init_min_angle_deg
    for section in (options, options.mapper, options.triangulation):
        _calibrated_focal_lengths(section)
    options.min_model_size = config.min_registered
    options.multiple_models = False
    options.extract_colors = False
    options.num_threads = config.threads
    options.random_seed = config.seed
    options.mapper.random_seed = config.seed
    options.triangulation.random_seed = config.seed
    return options


def _global_options(config: SfmConfig) -> pycolmap.GlobalPipelineOptions:
    import pycolmap

    options = pycolmap.GlobalPipelineOptions()
    adjustment = options.mapper.bundle_adjustment
    adjustment.refine_focal_length = False
    adjustment.refine_principal_point = False
    adjustment.refine_extra_params = False
    options.min_model_size = config.min_registered
    options.multiple_models = False
    options.num_threads = config.threads
    options.mapper.num_threads = config.threads
    options.random_seed = config.seed
    options.mapper.random_seed = config.seed
    options.mapper.global_positioning.use_gpu = False
    adjustment.ceres.use_gpu = False
    _calibrated_focal_lengths(options.mapper.retriangulation)
    return options


def solve_poses(views: Sequence[SfmView], config: SfmConfig | None = None) -> SfmPoses:
    """Poses of the camera in the fragment's frame, one per view that SfM registers.

    Parameters
    ----------
    views : sequence of SfmView
        The fragment's views in frame order (at least ``config.min_registered``).
    config : SfmConfig, optional
        Feature, matching and mapping settings.

    Raises
    ------
    GeometryError
        When SfM registers fewer than ``config.min_registered`` views (too little texture, too
        little rotation, or too few views).
    """
    import pycolmap

    config = config or SfmConfig()
    if len(views) < config.min_registered:
        raise InputError(
            f"has {len(views)} views", field="views", expected=f"≥ {config.min_registered}"
        )
    quiet = pycolmap.logging.minloglevel
    # COLMAP narrates every step; its failures become ours unless its log is asked for
    pycolmap.logging.minloglevel = 0 if config.colmap_log else 3
    try:
        return _solve(views, config)
    finally:
        pycolmap.logging.minloglevel = quiet


def _solve(views: Sequence[SfmView], config: SfmConfig) -> SfmPoses:
    import pycolmap

    erode = cv2.getStructuringElement(
        cv2.MORPH_ELLIPSE, (2 * config.feature_margin_px + 1, 2 * config.feature_margin_px + 1)
    )
    with tempfile.TemporaryDirectory(prefix="fragtrack-sfm-") as folder:
        root = Path(folder)
        images, masks = root / "images", root / "masks"
        images.mkdir()
        masks.mkdir()
        names = []
        for view in views:
            name = f"{view.frame:06d}.png"
            names.append(name)
            cv2.imwrite(str(images / name), view.image)
            feature_mask = cv2.erode(view.mask.astype(np.uint8), erode) * 255
            cv2.imwrite(str(masks / f"{name}.png"), feature_mask)
        database_path = root / "database.db"
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = "PINHOLE"
        reader.mask_path = str(masks)
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.num_threads = config.threads
        extraction.sift.max_num_features = config.max_features
        extraction.sift.peak_threshold = config.peak_threshold
        pycolmap.extract_features(
            database_path,
            images,
            image_names=names,
            camera_mode=pycolmap.CameraMode.PER_IMAGE,
            reader_options=reader,
            extraction_options=extraction,
            device=pycolmap.Device.cpu,
        )
        by_name = {name: view for name, view in zip(names, views, strict=True)}
        with pycolmap.Database.open(database_path) as database:
            for image in database.read_all_images():
                camera = database.read_camera(image.camera_id)
                # COLMAP puts (0, 0) at the top-left pixel's corner, OpenCV at its centre
                camera.params = by_name[image.name].intrinsics + np.array([0, 0, 0.5, 0.5])
                camera.has_prior_focal_length = True
                database.update_camera(camera)
        matching = pycolmap.FeatureMatchingOptions()
        matching.num_threads = config.threads
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = config.match_overlap
        pairing.quadratic_overlap = True
        verification = pycolmap.TwoViewGeometryOptions()
        verification.detect_watermark = False
        # an object of a few mm seen through a long lens: a homography fits most matches of
        # two views nearly as well as the essential matrix, which is still the true geometry
        verification.max_H_inlier_ratio = config.max_homography_ratio
        verification.ransac.random_seed = config.seed
        pycolmap.match_sequential(
            database_path,
            matching_options=matching,
            pairing_options=pairing,
            verification_options=verification,
            device=pycolmap.Device.cpu,
        )
        if config.mapper == "global":
            models = pycolmap.global_mapping(
                database_path, images, root / "sparse", options=_global_options(config)
            )
        else:
            models = pycolmap.incremental_mapping(
                database_path, images, root / "sparse", options=_mapping_options(config)
            )
    if not models:
        raise GeometryError(f"SfM registered no views of {len(views)}")
    model = max(models.values(), key=lambda m: m.num_reg_images())
    registered = sorted(
        (int(Path(image.name).stem), image) for image in model.images.values() if image.has_pose
    )
    if len(registered) < config.min_registered:
        raise GeometryError(
            f"SfM registered {len(registered)} of {len(views)} views; needs "
            f"{config.min_registered} (too little texture or rotation?)"
        )
    rotations = np.stack([image.cam_from_world().rotation.matrix() for _, image in registered])
    translations = np.stack([image.cam_from_world().translation for _, image in registered])
    points = np.array([p.xyz for p in model.points3D.values()], dtype=np.float64).reshape(-1, 3)
    return SfmPoses(
        frames=np.array([frame for frame, _ in registered], dtype=np.int64),
        rotations=rotations.astype(np.float64),
        translations=translations.astype(np.float64),
        points=points,
        reprojection_error_px=float(model.compute_mean_reprojection_error()),
        attempted=len(views),
    )
