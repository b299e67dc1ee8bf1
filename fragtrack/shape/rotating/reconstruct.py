"""A rotating fragment from one camera: SfM poses, scale from its track, carved mesh, spin.

The chain of the paper's section 4.2, for one track:

1. **Is it turning?** Decided before (:mod:`.turning`); here, the camera that sees the most
   turning out of its image plane (:func:`area_spreads`) is tried first.
2. **Views**: ``views`` frames evenly spaced over the track in the camera with the most whole
   silhouettes, each an undistorted pinhole crop (:func:`.sfm.pinhole_crop`).
3. **Poses** by SfM (:func:`.sfm.solve_poses`), in SfM's model frame and units.
4. **Scale**: the track's measured positions ``c_k`` (camera frame, mm) follow one point ``p``
   of the object, so ``s (R_k p + t_k) = c_k`` for every registered frame ``k``; that is linear
   in ``s`` and ``q = s p`` (:func:`scale_from_track`). The silhouette-centroid point of a
   turning fragment wanders over the object by a few % of its size, which the least squares
   averages; the scale rests on the fragment's depth (~300 mm), not on that wander.
5. **Shape**: the silhouettes carved with the scaled poses (:mod:`.carving`),
   a closed mesh; its volume and the pixel band's ∓ volume.
6. **Motion**: the mesh's centre of mass in every registered frame (rig frame, mm), the
   fragment's orientation ``rig_from_object`` per frame, and its spin rate.

The mesh is returned in the rig's axes at the reference frame (the first registered one) with
its origin at its centre of mass there, which is where the fragment's re-centred track
(:func:`sfm_centre_rows`) puts it: the two-view hull's convention, origin at the track
position of the reference frame.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
import trimesh
from scipy.spatial.transform import Rotation

from fragtrack.camera import rig_to_camera
from fragtrack.config import SfmConfig
from fragtrack.errors import GeometryError, InputError
from fragtrack.records import Camera
from fragtrack.schema import SFM_POSES, TRACKS, conform
from fragtrack.shape.hull import HullResult
from fragtrack.shape.rotating.carving import MIN_FILL, carve, point_support
from fragtrack.shape.rotating.sfm import SfmPoses, pinhole_crop, solve_poses
from fragtrack.shape.rotating.spin import SpinEstimate, estimate_spin, spin_columns
from fragtrack.shape.rotating.tangency import TangencyMotion
from fragtrack.shape.volume import VolumeEstimate, fragment_properties
from fragtrack.tracking.motion import (
    CENTRE,
    SOURCE_SFM,
    SOURCE_SILHOUETTE,
    SOURCE_TANGENCY,
    kinetic_energy_j,
)

log = logging.getLogger(__name__)

ReadFrame = Callable[[str, int], np.ndarray]
"""``read_frame(camera_id, frame)``: the frame's image in its recorded bit depth."""


@dataclass(frozen=True, eq=False)
class RotatingResult:
    """One rotating fragment reconstructed by SfM.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        Closed carved mesh (mm; rig axes at ``reference_frame``, origin at its centre of
        mass, which is the SfM-centred track's position there: :func:`sfm_centre_rows`).
    camera_id : str
        The camera whose images made it.
    reference_frame : int
    frames : (N,) ndarray of int
        Registered frames.
    centres_rig_mm : (N, 3) ndarray
        The mesh's centre of mass in each registered frame (rig frame).
    rig_from_object : (N, 3, 3) ndarray
        The fragment's orientation per registered frame (object axes = the mesh's axes).
    spin : SpinEstimate or None
        Rate and axis of the constant angular velocity fitted to the orientations, with their
        uncertainties (None where the registered frames are too far apart to unwrap).
    spin_rad_s : float
        ``spin``'s rate (NaN without it).
    scale_mm : float
        Millimetres per SfM model unit.
    scale_residual_mm : float
        RMS misfit of the track to the scaled poses (the silhouette point's wander).
    band_mm3 : float
        Volume change for outlines offset by the pixel band (the ∓ half-width).
    silhouettes : int
        Silhouettes carved (both cameras).
    silhouettes_dropped : int
        Silhouettes left out: by SfM, because its surface points fell outside them
        (``SfmConfig.min_support``); by the tangency fit, because they disagree with the
        motion (``TangencyConfig.disagree_px``).
    reprojection_error_px : float
    attempted : int
        Views given to SfM (tangency: views in the motion fit).
    method : str
        ``sfm`` (poses from SfM in ``camera_id``) or ``tangency`` (poses from both cameras'
        epipolar tangencies, :mod:`.tangency`; ``scale_mm`` is then 1, ``scale_residual_mm``
        and ``reprojection_error_px`` the tangency residuals).
    motion : TangencyMotion or None
        The tangency fit (its covariance gives the launch velocity's uncertainty).
    """

    mesh: trimesh.Trimesh
    camera_id: str
    reference_frame: int
    frames: np.ndarray
    centres_rig_mm: np.ndarray
    rig_from_object: np.ndarray
    spin: SpinEstimate | None
    spin_rad_s: float
    scale_mm: float
    scale_residual_mm: float
    band_mm3: float
    silhouettes: int
    silhouettes_dropped: int
    reprojection_error_px: float
    attempted: int
    method: str = "sfm"
    motion: TangencyMotion | None = None


def _scaled_area(contour: np.ndarray, depth_mm: float) -> float:
    x, y = contour[:, 0], contour[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    return area * depth_mm**2


def area_spreads(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    cameras: Mapping[str, Camera],
) -> dict[str, float]:
    """Per camera, the spread of the depth-scaled silhouette area along a track.

    The spread is the 10th-to-90th percentile range over the median; NaN for a camera with
    fewer than five frames. A turn about the line of sight leaves it unchanged, so it is
    also how much a camera sees the fragment turn out of its image plane, which SfM needs.

    Parameters
    ----------
    contours_by_frame : mapping of int to mapping of str to (N, 2) ndarray
        Per frame, per camera id, the silhouette's contour (pixels).
    positions_mm : mapping of int to (3,) ndarray
        The track's position per frame (rig frame).
    cameras : mapping of str to Camera
    """
    spreads = {}
    for camera_id, camera in cameras.items():
        areas = []
        for frame, views in contours_by_frame.items():
            contour = views.get(camera_id)
            position = positions_mm.get(frame)
            if contour is None or position is None or not np.all(np.isfinite(position)):
                continue
            depth = float(rig_to_camera(camera, np.asarray(position)[None])[0, 2])
            areas.append(_scaled_area(np.asarray(contour, np.float64), depth))
        spreads[camera_id] = float("nan")
        if len(areas) >= 5:
            p10, p50, p90 = np.percentile(areas, [10, 50, 90])
            spreads[camera_id] = float((p90 - p10) / p50)
    return spreads


def scale_from_track(poses: SfmPoses, track_cam_mm: np.ndarray) -> tuple[float, np.ndarray, float]:
    """Scale of an SfM model from the measured track of one of the object's points.

    Solves ``s t_k + R_k q = c_k`` (least squares) for ``s`` and ``q = s p``.

    Parameters
    ----------
    poses : SfmPoses
    track_cam_mm : (N, 3) ndarray
        The track's position in each registered frame, in the camera's frame (mm).

    Returns
    -------
    scale : float
        Millimetres per model unit.
    point_mm : (3,) ndarray
        ``q``: the tracked point in the model's axes, scaled to mm.
    residual_mm : float
        RMS of the misfit.
    """
    track_cam_mm = np.asarray(track_cam_mm, dtype=np.float64)
    count = len(poses.frames)
    if track_cam_mm.shape != (count, 3):
        raise InputError(
            f"has shape {track_cam_mm.shape}", field="track_cam_mm", expected=f"({count}, 3)"
        )
    design = np.concatenate([poses.translations[:, :, None], poses.rotations], axis=2)
    solution, *_ = np.linalg.lstsq(design.reshape(-1, 4), track_cam_mm.ravel(), rcond=None)
    scale, point = float(solution[0]), solution[1:]
    if not np.isfinite(scale) or scale <= 0:
        raise GeometryError(f"the track gives SfM a scale of {scale}")
    misfit = design.reshape(-1, 4) @ solution - track_cam_mm.ravel()
    return scale, point, float(np.sqrt(np.mean(misfit**2)))


def _spin(rotations: np.ndarray, frames: np.ndarray, fps: float) -> SpinEstimate | None:
    try:
        return estimate_spin(rotations, np.asarray(frames, dtype=np.float64) / fps)
    except (GeometryError, InputError) as exc:
        log.warning("no spin from the SfM poses: %s", exc)
        return None


def _usable_frames(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    camera_id: str,
) -> list[int]:
    return sorted(
        frame
        for frame, views in contours_by_frame.items()
        if camera_id in views and frame in positions_mm and np.all(np.isfinite(positions_mm[frame]))
    )


def _sfm_in_camera(
    camera: Camera,
    usable: list[int],
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    read_frame: ReadFrame,
    bit_depth: int,
    config: SfmConfig,
) -> SfmPoses:
    if len(usable) < config.min_registered:
        raise GeometryError(
            f"{len(usable)} whole silhouettes in {camera.camera_id}; SfM needs "
            f"{config.min_registered}"
        )
    picks = np.unique(np.round(np.linspace(0, len(usable) - 1, config.views)).astype(int))
    views = [
        pinhole_crop(
            camera,
            read_frame(camera.camera_id, usable[i]),
            contours_by_frame[usable[i]][camera.camera_id],
            pad_px=config.pad_px,
            bit_depth=bit_depth,
            frame=usable[i],
            min_size_px=config.min_crop_px,
        )
        for i in picks
    ]
    poses = solve_poses(views, config)
    if poses.reprojection_error_px > config.max_reprojection_px:
        raise GeometryError(
            f"SfM's mean reprojection error in {camera.camera_id} is "
            f"{poses.reprojection_error_px:.2f} px (> {config.max_reprojection_px} px)"
        )
    return poses


def silhouette_views(
    frames: np.ndarray,
    rig_from_object: np.ndarray,
    centres_rig_mm: np.ndarray,
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    cameras: Mapping[str, Camera],
    pad_px: int,
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
    """Outline distances, intrinsics and ``cam_from_object`` poses of every camera's
    silhouette in the registered frames (object frame: SfM's, scaled to mm)."""
    distances, intrinsics, rotations, translations = [], [], [], []
    blank = np.zeros((1, 1), dtype=np.uint16)
    for k, frame in enumerate(frames.tolist()):
        for camera_id, camera in cameras.items():
            contour = contours_by_frame.get(frame, {}).get(camera_id)
            if contour is None:
                continue
            view = pinhole_crop(camera, blank, contour, pad_px=pad_px, bit_depth=16, frame=frame)
            distances.append(view.distance)
            intrinsics.append(view.intrinsics)
            rotations.append(camera.rotation_cam_from_rig @ rig_from_object[k])
            rotated = camera.rotation_cam_from_rig @ centres_rig_mm[k]
            translations.append(rotated + camera.translation_cam_from_rig_mm)
    return distances, np.array(intrinsics), np.array(rotations), np.array(translations)


def reconstruct_rotating(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    cameras: Mapping[str, Camera],
    read_frame: ReadFrame,
    bit_depth: int,
    fps: float,
    config: SfmConfig | None = None,
    *,
    pixel_band_px: float = 0.5,
) -> RotatingResult:
    """Reconstruct a rotating fragment by SfM (see the module docstring).

    SfM runs in the camera that sees the fragment turn most out of its image plane
    (:func:`area_spreads`), and in the next when it fails there or its reconstruction fails
    the checks below. The silhouettes of every
    camera in the registered frames are then carved with the poses it gives, the other
    camera's through the rig calibration.

    Parameters
    ----------
    contours_by_frame : mapping of int to mapping of str to (N, 2) ndarray
        Per frame, per camera id, the whole silhouette's distorted contour (pixels).
    positions_mm : mapping of int to (3,) ndarray
        The track's position per frame (rig frame, mm).
    cameras : mapping of str to Camera
    read_frame : callable
        ``read_frame(camera_id, frame)``.
    bit_depth : int
        Bit depth of the frames.
    fps : float
        Frame rate (for the spin rate).
    config : SfmConfig, optional
    pixel_band_px : float
        Outline uncertainty for the volume band.

    Raises
    ------
    GeometryError
        SfM registers too few views in every camera, or the scale or the carving fails.
    """
    config = config or SfmConfig()
    if not np.isfinite(fps) or fps <= 0:
        raise InputError(f"is {fps}", field="fps", expected="> 0 frames per second")
    if not cameras:
        raise InputError("is empty", field="cameras", expected="≥ 1 camera")
    spreads = area_spreads(contours_by_frame, positions_mm, cameras)
    ranked = sorted(cameras, key=lambda cid: -np.nan_to_num(spreads[cid], nan=-1.0))
    failures = []
    for camera_id in ranked:
        try:
            return _reconstruct_in(
                camera_id,
                contours_by_frame,
                positions_mm,
                cameras,
                read_frame,
                bit_depth,
                fps,
                config,
                pixel_band_px,
            )
        except GeometryError as exc:
            failures.append(f"{camera_id}: {exc}")
    raise GeometryError("; ".join(failures))


def _reconstruct_in(
    camera_id: str,
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    cameras: Mapping[str, Camera],
    read_frame: ReadFrame,
    bit_depth: int,
    fps: float,
    config: SfmConfig,
    pixel_band_px: float,
) -> RotatingResult:
    """:func:`reconstruct_rotating` with SfM in one camera. A reconstruction the other
    camera's silhouettes disagree with (a depth-reversed one, as a small fragment through a
    long lens allows) raises, so that the next camera is tried."""
    camera = cameras[camera_id]
    usable = _usable_frames(contours_by_frame, positions_mm, camera_id)
    poses = _sfm_in_camera(camera, usable, contours_by_frame, read_frame, bit_depth, config)
    track_cam = rig_to_camera(camera, np.stack([positions_mm[int(f)] for f in poses.frames]))
    scale, point_mm, residual = scale_from_track(poses, track_cam)
    translations = scale * poses.translations
    rig_from_cam = camera.rotation_cam_from_rig.T
    # every registered frame's object pose in the rig: model axes, origin at the model's
    rig_from_model = np.einsum("ij,njk->nik", rig_from_cam, poses.rotations)
    origins_rig = (translations - camera.translation_cam_from_rig_mm) @ rig_from_cam.T
    points = scale * poses.points
    if len(points) >= 10:
        low, high = np.percentile(points, [1, 99], axis=0)
    else:
        low, high = point_mm - 1.0, point_mm + 1.0
    margin = 0.5 * float(np.max(high - low)) + 1.0
    distances, intrinsics, rotations, cam_translations = silhouette_views(
        poses.frames, rig_from_model, origins_rig, contours_by_frame, cameras, config.pad_px
    )
    support = point_support(
        points, distances, intrinsics, rotations, cam_translations, config.support_tolerance_px
    )
    keep = ~(support < config.min_support)  # NaN (no points): nothing to judge by, kept
    if keep.mean() < 1.0 - config.max_dropped:
        # the track's outlines are not all this object's (a swap, a merged blob), or SfM's
        # poses are not its motion: carving the rest would be carving a guess
        raise GeometryError(
            f"only {int(keep.sum())} of {len(keep)} silhouettes hold SfM's surface points"
        )
    distances = [d for d, k in zip(distances, keep, strict=True) if k]
    intrinsics, rotations, cam_translations = (
        intrinsics[keep],
        rotations[keep],
        cam_translations[keep],
    )
    mesh = carve(
        distances,
        intrinsics,
        rotations,
        cam_translations,
        low - margin,
        high + margin,
        config.voxels,
    )
    diameter = float(np.cbrt(6.0 * mesh.volume / np.pi))
    if residual > config.max_track_misfit * diameter:
        raise GeometryError(
            f"the track misses SfM's motion by {residual:.2f} mm RMS "
            f"(> {config.max_track_misfit:.0%} of the fragment's {diameter:.1f} mm)"
        )
    centre = np.asarray(mesh.center_mass, dtype=np.float64)
    centres_rig = np.einsum("nij,j->ni", rig_from_model, centre) + origins_rig
    reference = int(poses.frames[0])
    vertices_rig = np.asarray(mesh.vertices) @ rig_from_model[0].T + origins_rig[0]
    placed = trimesh.Trimesh(vertices_rig - centres_rig[0], mesh.faces, process=False)
    # orientation relative to the reference frame's, in which the mesh is placed
    rig_from_object = np.einsum("nij,kj->nik", rig_from_model, rig_from_model[0])
    depth = float(np.median(track_cam[:, 2]))
    band = float(mesh.area) * pixel_band_px * depth / camera.fx
    spin = _spin(rig_from_object, poses.frames, fps)
    return RotatingResult(
        mesh=placed,
        camera_id=camera_id,
        reference_frame=reference,
        frames=poses.frames,
        centres_rig_mm=centres_rig,
        rig_from_object=rig_from_object,
        spin=spin,
        spin_rad_s=spin.rate_rad_s if spin is not None else float("nan"),
        scale_mm=scale,
        scale_residual_mm=residual,
        band_mm3=band,
        silhouettes=int(keep.sum()),
        silhouettes_dropped=int((~keep).sum()),
        reprojection_error_px=poses.reprojection_error_px,
        attempted=poses.attempted,
    )


_RAW = ["x_raw_mm", "y_raw_mm", "z_raw_mm"]


def sfm_centre_rows(rows: pd.DataFrame, result: RotatingResult) -> pd.DataFrame:
    """One track's rows with the carved mesh's centre of mass as their centre.

    At a registered frame the centre is the mesh's centre of mass there; between two, the
    raw point plus the centre's offset from it, interpolated (the offset turns with the
    fragment, a few degrees between registered frames). Measured rows outside the registered
    range, and coasted or weak rows, keep the raw point (``centre_source`` ``silhouette``).
    Re-smooth with :func:`fragtrack.tracking.motion.smooth_tracks`.

    Parameters
    ----------
    rows : pandas.DataFrame
        :data:`~fragtrack.schema.TRACKS` rows of one track.
    result : RotatingResult
    """
    out = conform(rows, TRACKS).sort_values("frame", kind="stable").reset_index(drop=True)
    raw = out[_RAW].to_numpy(np.float64)
    out[CENTRE] = raw
    out["centre_source"] = SOURCE_SILHOUETTE
    frames = out["frame"].to_numpy(np.int64)
    measured = (out["status"].to_numpy() == "measured") & np.all(np.isfinite(raw), axis=1)
    raw_of = {int(f): raw[i] for i, f in enumerate(frames) if measured[i]}
    known = [k for k, f in enumerate(result.frames.tolist()) if int(f) in raw_of]
    if len(known) < 2:
        return out
    at = result.frames[known].astype(np.float64)
    offsets = result.centres_rig_mm[known] - np.stack([raw_of[int(f)] for f in at])
    within = measured & (frames >= at[0]) & (frames <= at[-1])
    if not within.any():
        return out
    shift = np.column_stack([np.interp(frames[within], at, offsets[:, i]) for i in range(3)])
    index = np.flatnonzero(within)
    out.loc[index, CENTRE] = raw[within] + shift
    out.loc[index, "centre_source"] = SOURCE_SFM if result.method == "sfm" else SOURCE_TANGENCY
    return out


def rotating_row(
    result: RotatingResult,
    density_g_cm3: float,
    speed_mm_s: float,
    *,
    experiment_id: str,
    track_id: int,
    bound: HullResult | None = None,
) -> dict[str, object]:
    """The FRAGMENTS row of a fragment reconstructed by SfM or by its tangencies.

    The estimate is the carved mesh's volume (a many-view hull of a convex fragment is its
    convex hull; a non-convex one's concavities stay filled, measured in
    ``benchmarks/RESULTS.md``). Its interval reaches up by the pixel band's volume and down to
    :data:`~fragtrack.shape.rotating.carving.MIN_FILL` of it, less the band: the carved hull
    lies between the body and its convex hull. The bound is ``bound``'s, a two-view hull of
    one instant, which holds whatever the poses' errors; without it, the carved mesh.
    """
    volume = float(result.mesh.volume)
    low, high = MIN_FILL * volume - result.band_mm3, volume + result.band_mm3
    limits = (volume, low, high)
    if bound is not None and bound.ok:
        limits = (bound.volume_bound_mm3, bound.volume_band_lo_mm3, bound.volume_band_hi_mm3)
    estimate = VolumeEstimate(
        status="ok",
        reason="",
        volume_bound_mm3=limits[0],
        volume_bound_lo_mm3=limits[1],
        volume_bound_hi_mm3=limits[2],
        volume_mm3=volume,
        volume_lo_mm3=low,
        volume_hi_mm3=high,
        ratio_lo=1.0,
        ratio_median=1.0,
        ratio_hi=1.0,
        prior_version=0,
        extrapolated=False,
    )
    row: dict[str, object] = {
        "experiment_id": experiment_id,
        "track_id": int(track_id),
        "method": result.method,
        "frames_used": len(result.frames),
        "reference_frame": result.reference_frame,
    }
    row.update(fragment_properties(result.mesh, density_g_cm3, estimate))
    mass = float(row["mass_g"])  # type: ignore[arg-type]
    row["speed_mm_s"] = speed_mm_s
    finite = np.isfinite(mass) and np.isfinite(speed_mm_s)
    row["kinetic_energy_j"] = float(kinetic_energy_j(mass, speed_mm_s)) if finite else np.nan
    row["mesh_file"] = f"meshes/{int(track_id)}.glb"
    tumble = result.motion is not None and result.motion.inertia is not None
    row.update(spin_columns(result.spin, source="tumble" if tumble else result.method))
    row["rotation_note"] = ""
    return row


def sfm_poses_table(result: RotatingResult, experiment_id: str, track_id: int) -> pd.DataFrame:
    """The :data:`~fragtrack.schema.SFM_POSES` rows of a reconstruction: per registered frame,
    the rig-from-object pose of the mesh's frame."""
    quaternions = Rotation.from_matrix(result.rig_from_object).as_quat()  # x, y, z, w
    frame = pd.DataFrame(
        {
            "experiment_id": experiment_id,
            "track_id": int(track_id),
            "camera_id": result.camera_id,
            "frame": np.asarray(result.frames, dtype=np.int64),
            "tx_mm": result.centres_rig_mm[:, 0],
            "ty_mm": result.centres_rig_mm[:, 1],
            "tz_mm": result.centres_rig_mm[:, 2],
            "qw": quaternions[:, 3],
            "qx": quaternions[:, 0],
            "qy": quaternions[:, 1],
            "qz": quaternions[:, 2],
        }
    )
    return conform(frame, SFM_POSES)
