"""The shape step of one fragment: hull (or carved poses), volume, mass, GLB, centred track rows.

For one track it builds the two-view hull, the volume bound and estimate, the mass and the
motion figures (:mod:`fragtrack.shape.reconstruct`) and writes the fragment's mesh, its row of
the fragments table and, where a hull or SfM gives its centre of mass, its track rows
re-smoothed from those centres (:mod:`fragtrack.tracking.centre`; the row's volume and mesh
stay the first hull's).

A fragment that turns (:func:`fragtrack.shape.rotating.turning.rigid_margin`: one rigid body
that does not turn cannot explain all its silhouettes) gets its poses another way: its free
flight fitted to both cameras' epipolar tangencies (``shape.tangency``,
:mod:`fragtrack.shape.rotating.tangency`), or SfM from one camera (``shape.sfm``), in the order
their modes say (``docs/sfm.md``). The poses carve its mesh and give its spin and its centre
of mass in every frame. Without poses, the spin rate comes from the period of its silhouettes
where they repeat within the track (:mod:`fragtrack.shape.rotating.period`), and it gets the
smallest hull of one instant: the hulls of several instants of a turning fragment would cut
each other below it, and the hull-centre correction assumes that it does not turn.

A fragment of an experiment with one camera gets its motion scaled by gravity and no shape
(:mod:`fragtrack.steps.one_camera`).

An error in a fragment fails that fragment's unit only (recorded with its traceback); the
export writes it into the fragments table with status ``failed``.
"""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from fragtrack.config import MotionConfig, ShapeConfig, TrackingConfig
from fragtrack.errors import FrameReadError, GeometryError
from fragtrack.io.archive import Experiment
from fragtrack.io.experiment_store import ExperimentStore, Outputs, TrackingTables
from fragtrack.io.meshes import mesh_to_glb
from fragtrack.records import Camera
from fragtrack.schema import FRAGMENTS, from_records
from fragtrack.shape.hull import fragment_hull
from fragtrack.shape.prior import ShapePrior, shipped_prior
from fragtrack.shape.reconstruct import FragmentInputs, fragment_inputs, reconstruct_fragment
from fragtrack.shape.rotating.period import period_columns, silhouette_period
from fragtrack.shape.rotating.reconstruct import (
    RotatingResult,
    reconstruct_rotating,
    rotating_row,
    sfm_centre_rows,
    sfm_poses_table,
)
from fragtrack.shape.rotating.tangency_shape import reconstruct_by_tangency
from fragtrack.shape.rotating.texture import vertex_grey
from fragtrack.shape.rotating.turning import (
    area_screened,
    instant_frames,
    rigid_margin,
    smallest_instant_hull,
)
from fragtrack.shape.uncertainty import uncertainty_columns
from fragtrack.steps.declared import Step, StepContext
from fragtrack.steps.one_camera import one_camera_fragment, single_camera
from fragtrack.steps.track import tracking_cameras
from fragtrack.tracking.centre import registered_centres
from fragtrack.tracking.free_flight import FLIGHT_VELOCITY, flight_of_track, launch_columns
from fragtrack.tracking.motion import kinetic_energy_j, smooth_tracks

log = logging.getLogger(__name__)


def reconstruct_one(
    outputs: ExperimentStore,
    experiment: Experiment,
    tables: TrackingTables,
    track_id: int,
    shape: ShapeConfig,
    motion: MotionConfig,
    prior: ShapePrior,
    gravity_mm_s2: np.ndarray,
) -> tuple[dict[str, object], Outputs]:
    """Reconstruct one fragment; write its GLB and its track rows (re-centred where a hull
    or SfM gives the centre of mass) with the free-flight fit's velocity.

    Returns
    -------
    row : dict
        The fragment's :data:`~fragtrack.schema.FRAGMENTS` row.
    written : dict
        ``{key: sha256}`` of the mesh and track rows written.
    """
    cam_a, cam_b = tracking_cameras(experiment)
    cameras = {cam_a.camera_id: cam_a, cam_b.camera_id: cam_b}
    written: Outputs = {}
    inputs = fragment_inputs(
        track_id, tables.tracks, tables.detections, tables.points, tuple(cameras)
    )
    hull = fragment_hull(inputs.contours_by_frame, cameras, inputs.positions_mm, shape)
    margin = rigid_margin(
        hull, inputs.contours_by_frame, inputs.positions_mm, cameras, shape.pixel_band_px
    )
    turning = margin < 0.0 or area_screened(hull)
    rotating, failures = (
        _rotating(experiment, inputs, cameras, shape, track_id, gravity_mm_s2)
        if turning
        else (None, [])
    )
    frames = instant_frames(inputs.contours_by_frame, 2 * shape.max_frames)
    if rotating is not None:
        row = rotating_row(
            rotating,
            experiment.density_g_cm3,
            inputs.speed_mm_s,
            experiment_id=experiment.experiment_id,
            track_id=track_id,
            bound=smallest_instant_hull(
                inputs.contours_by_frame, cameras, inputs.positions_mm, frames, shape
            ),
        )
        mesh = rotating.mesh
    else:
        if turning:  # the hulls of several instants of a turning fragment cut each other
            log.warning(
                "turns (%s) without SfM: it gets the smallest hull of one instant",
                f"one rigid body leaves {-100.0 * margin:.1f} % of a silhouette unexplained"
                if margin < 0.0
                else "its silhouette areas disagree",
            )
            hull = smallest_instant_hull(
                inputs.contours_by_frame, cameras, inputs.positions_mm, frames, shape
            )
        row, mesh = reconstruct_fragment(
            inputs,
            cameras,
            experiment.density_g_cm3,
            experiment_id=experiment.experiment_id,
            track_id=track_id,
            config=shape,
            prior=prior,
            hull=hull,
        )
        if turning:
            row["rotation_note"] = "; ".join(failures) or (
                "no method for a turning fragment is on (shape.tangency.mode, shape.sfm.mode)"
            )
    if turning and row["spin_source"] not in ("sfm", "tangency", "tumble"):
        period = silhouette_period(
            inputs.contours_by_frame, inputs.positions_mm, cameras, experiment.fps
        )
        if period is not None:
            row.update(period_columns(period))
    if mesh is not None:
        extras: dict[str, object] = {
            "frames_used": row["frames_used"],
            "volume_bound_mm3": row["volume_bound_mm3"],
            "volume_mm3": row["volume_mm3"],
            "object_frame": "origin at the track position of reference_frame",
            "reference_frame": row["reference_frame"],
        }
        if rotating is not None:
            extras.update(
                rotation_method=rotating.method,
                spin_rad_s=rotating.spin_rad_s,
                views=rotating.attempted,
                residual_px=rotating.reprojection_error_px,
                silhouettes_left_out=rotating.silhouettes_dropped,
            )
            if rotating.motion is not None:
                inertia = rotating.motion.inertia
                extras["rotation_model"] = "steady" if inertia is None else "tumble"
                if inertia is not None:
                    moments = np.linalg.eigvalsh(inertia)
                    extras["inertia_ratios"] = [float(m / moments[0]) for m in moments]
            if rotating.method == "sfm":
                extras.update(
                    sfm_camera=rotating.camera_id,
                    scale_residual_mm=rotating.scale_residual_mm,
                )
        glb = mesh_to_glb(
            mesh,
            fragment_id=track_id,
            experiment_id=experiment.experiment_id,
            method=f"{rotating.method}_carving"
            if rotating is not None
            else f"visual_hull_{row['method']}",
            extras=extras,
            vertex_grey=_surface_grey(experiment, rotating, cameras) if rotating else None,
        )
        written.update(outputs.write_mesh(track_id, glb))
    if rotating is not None:
        poses = sfm_poses_table(rotating, experiment.experiment_id, track_id)
        written.update(outputs.write_sfm_poses(track_id, poses))
    registered = None
    track_rows = tables.tracks[tables.tracks["track_id"] == track_id]
    if rotating is not None:
        registered = (smooth_tracks(sfm_centre_rows(track_rows, rotating), motion),)
    elif mesh is not None and shape.hull_centre != "off" and not turning:
        registered = registered_centres(
            track_rows,
            inputs.contours_by_frame,
            inputs.positions_mm,
            cameras,
            shape=shape,
            motion=motion,
            rounds=shape.centre_rounds,
            relaxation=shape.centre_relaxation,
            level="hull" if shape.hull_centre == "full" else "silhouette",
            mesh=mesh,
        )
    rows = registered[0] if registered is not None else track_rows
    rows, flight = flight_of_track(rows, gravity_mm_s2, experiment.fps)
    if rotating is not None and rotating.motion is not None and flight is not None:
        # the tangency fit is the centre of mass's free flight, with its own covariance
        motion = rotating.motion
        flight = motion.free_flight(
            flight.t0_s, _frame_time(rows, motion.reference_frame, motion.fps)
        )
        rows[FLIGHT_VELOCITY] = flight.velocity(rows["t_s"].to_numpy(np.float64))
    written.update(outputs.write_centred_track(track_id, rows))
    _update_motion(row, rows)
    row.update(launch_columns(flight))
    row.update(uncertainty_columns(row))
    return row, written


def _frame_time(rows: pd.DataFrame, frame: int, fps: float) -> float:
    """The track clock's time of a frame."""
    offset = rows["t_s"].to_numpy(np.float64) - rows["frame"].to_numpy(np.float64) / fps
    return float(np.median(offset)) + frame / fps


def _surface_grey(
    experiment: Experiment, rotating: RotatingResult, cameras: dict[str, Camera]
) -> np.ndarray | None:
    """The carved mesh's per-vertex grey from the SfM camera's images; None (logged) when a
    frame cannot be read."""
    source = experiment.frames(rotating.camera_id)
    try:
        return vertex_grey(rotating, cameras[rotating.camera_id], source.read, source.bit_depth)
    except FrameReadError as exc:
        log.warning("no surface grey for the SfM mesh: %s", exc)
        return None


def _rotating(
    experiment: Experiment,
    inputs: FragmentInputs,
    cameras: dict[str, Camera],
    shape: ShapeConfig,
    track_id: int,
    gravity_mm_s2: np.ndarray,
) -> tuple[RotatingResult | None, list[str]]:
    """The motion and carved shape of a fragment that turns: by SfM (``shape.sfm.mode``) and
    by its epipolar tangencies (``shape.tangency.mode``), in the order the modes say; None
    when both are off or fail. The second item: ``"method: reason"`` of each failure (also
    logged: a problem of the fragment's step)."""
    failures: list[str] = []
    methods = []
    if shape.tangency.mode == "first":
        methods.append("tangency")
    if shape.sfm.mode == "auto":
        methods.append("sfm")
    if shape.tangency.mode == "auto":
        methods.append("tangency")
    for method in methods:
        try:
            if method == "tangency":
                result = reconstruct_by_tangency(
                    inputs.contours_by_frame,
                    inputs.positions_mm,
                    cameras,
                    experiment.fps,
                    gravity_mm_s2,
                    shape.tangency,
                    voxels=shape.sfm.voxels,
                    pad_px=shape.sfm.pad_px,
                    pixel_band_px=shape.pixel_band_px,
                )
                return result, failures
            sources = {camera_id: experiment.frames(camera_id) for camera_id in cameras}
            result = reconstruct_rotating(
                inputs.contours_by_frame,
                inputs.positions_mm,
                cameras,
                lambda camera_id, frame, sources=sources: sources[camera_id].read(frame),
                min(source.bit_depth for source in sources.values()),
                experiment.fps,
                shape.sfm,
                pixel_band_px=shape.pixel_band_px,
            )
            return result, failures
        except (GeometryError, FrameReadError) as exc:
            log.warning("%s failed (track %s): %s", method, track_id, exc)
            failures.append(f"{method}: {exc}")
    return None, failures


def _update_motion(row: dict[str, object], rows: pd.DataFrame) -> None:
    """Speed (mean over the measured frames, of the free-flight fit where there is one) and
    kinetic energy of a row from its track rows."""
    measured = rows[rows["status"] == "measured"]
    flight = measured[FLIGHT_VELOCITY].to_numpy(np.float64)
    smooth = measured[["vx_smooth_mm_s", "vy_smooth_mm_s", "vz_smooth_mm_s"]].to_numpy(np.float64)
    velocity = flight if np.all(np.isfinite(flight)) and len(flight) else smooth
    speeds = np.linalg.norm(velocity, axis=1)
    speeds = speeds[np.isfinite(speeds)]
    speed = float(np.mean(speeds)) if len(speeds) else float("nan")
    row["speed_mm_s"] = speed
    mass = float(row["mass_g"])  # type: ignore[arg-type]
    finite = np.isfinite(mass) and np.isfinite(speed)
    row["kinetic_energy_j"] = float(kinetic_energy_j(mass, speed)) if finite else float("nan")


def shape_fragment_action(
    context: StepContext,
    *,
    fragment_id: int,
    shape: ShapeConfig,
    motion: MotionConfig,
    tracking: TrackingConfig,
) -> Outputs:
    """Reconstruct one fragment; write its row, mesh and track rows."""
    outputs = context.outputs
    experiment = context.experiment()
    gravity = np.asarray(tracking.gravity_mm_s2 or experiment.gravity_rig_mm_s2, np.float64)
    camera = single_camera(experiment)
    if camera is not None:  # motion scaled by gravity, no shape
        row, rows = one_camera_fragment(
            experiment, outputs.read_tracking(), fragment_id, camera, gravity
        )
        written = outputs.write_centred_track(fragment_id, rows)
    else:
        row, written = reconstruct_one(
            outputs,
            experiment,
            outputs.read_tracking(),
            fragment_id,
            shape,
            motion,
            shipped_prior(),
            gravity,
        )
    outputs.delete_fragment_outputs(fragment_id, keep=written)  # an earlier run's, not ours
    return {**written, **outputs.write_fragment_row(fragment_id, from_records([row], FRAGMENTS))}


SHAPE = Step("shape", "fragment", ("shape", "motion", "tracking"), shape_fragment_action)


def fragment_rows(outputs: ExperimentStore, fragment_ids: list[int]) -> pd.DataFrame:
    """The stored rows of these fragments, one table."""
    tables = [t for t in outputs.read_fragment_rows(fragment_ids) if len(t)]
    return pd.concat(tables, ignore_index=True) if tables else from_records([], FRAGMENTS)
