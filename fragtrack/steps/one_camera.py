"""The steps of an experiment filmed by one camera: image tracks, and motion scaled by gravity.

The track step links the camera's detections in the image (:func:`fragtrack.tracking.view.
link_view`); its tracks table holds each track's frames and detections, with the 3D columns
NaN. Each fragment's shape step fits the free flight to its silhouette centroids
(:func:`fragtrack.tracking.monocular.fit_monocular`: depth and scale from gravity) and writes
the 3D track rows and the fragment's row: launch velocity, speed and their uncertainties. Its
shape columns stay NaN (a two-view hull needs two cameras); its status says so
(``one_camera``), or that the depth is unobservable (``depth_unobservable``: a track too short
for its curvature to show; no 3D value is reported) or that too few frames were measured
(``no_frames``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fragtrack.camera import pixels_to_normalized
from fragtrack.config import TrackingConfig
from fragtrack.io.archive import Experiment
from fragtrack.io.experiment_store import TrackingTables
from fragtrack.records import Camera
from fragtrack.schema import TRACKS, conform, empty
from fragtrack.shape.reconstruct import failed_row
from fragtrack.shape.uncertainty import uncertainty_columns
from fragtrack.tracking.free_flight import FLIGHT_VELOCITY, FreeFlight, launch_columns
from fragtrack.tracking.monocular import MonocularConfig, MonocularFit, fit_monocular
from fragtrack.tracking.view import link_view

ONE_CAMERA = "one camera: scale from gravity"
"""What the run says of an experiment with one camera."""
METHOD = "one_camera_gravity"
"""The fragments table's ``method`` of a one-camera fragment."""
NO_SHAPE = "no shape: a two-view hull needs two cameras"
_POSITION = ["x_mm", "y_mm", "z_mm"]
_VELOCITY = ["vx_mm_s", "vy_mm_s", "vz_mm_s"]


def single_camera(experiment: Experiment) -> Camera | None:
    """The camera of an experiment whose rig has exactly one; None otherwise."""
    rig = experiment.rig
    if rig is None or len(rig.cameras) != 1:
        return None
    return rig.cameras[0]


def view_tracks(
    experiment: Experiment,
    detections: pd.DataFrame,
    camera: Camera,
    tracking: TrackingConfig,
    partial: set[tuple[str, int, int]],
) -> pd.DataFrame:
    """The :data:`~fragtrack.schema.TRACKS` table of the camera's image tracks: frames,
    statuses and detections (in ``detection_id_a``); every length column NaN."""
    linked = link_view(detections, camera.camera_id, tracking, fps=experiment.fps, partial=partial)
    if len(linked) == 0:
        return empty(TRACKS)
    table = pd.DataFrame(
        {
            name: np.nan
            for name, dtype in TRACKS.dtypes.items()
            if dtype == "float64" and name != "t_s"
        },
        index=linked.index,
    )
    table["experiment_id"] = experiment.experiment_id
    table["track_id"] = linked["track_id"].astype(np.int64)
    table["frame"] = linked["frame"].astype(np.int64)
    table["t_s"] = linked["t_s"]
    table["status"] = linked["status"]
    table["detection_id_a"] = linked["detection_id"].astype(np.int64)
    table["detection_id_b"] = -1
    table["centre_source"] = "silhouette"
    return conform(table, TRACKS)


def fit_track(
    rows: pd.DataFrame,
    detections: pd.DataFrame,
    camera: Camera,
    gravity_mm_s2: np.ndarray,
    config: MonocularConfig | None = None,
) -> tuple[pd.DataFrame, MonocularFit]:
    """The monocular fit of one track's measured rows, and the rows with its 3D values.

    Parameters
    ----------
    rows : pandas.DataFrame
        One track's :data:`~fragtrack.schema.TRACKS` rows (:func:`view_tracks`).
    detections : pandas.DataFrame
        The camera's :data:`~fragtrack.schema.DETECTIONS`: their centroids are fitted (not
        those cut by the image border), their median area gives the systematic allowance.
    camera : Camera
    gravity_mm_s2 : (3,) ndarray
        Gravity in the rig frame.
    config : MonocularConfig

    Returns
    -------
    rows : pandas.DataFrame
        The rows with the fit's positions, velocities and their uncertainties, the observed
        rays at the fitted depth as raw points, and the free-flight velocity (NaN unless the
        fit's status is ``ok``).
    fit : MonocularFit
    """
    config = config or MonocularConfig()
    out = rows.sort_values("frame", kind="stable").reset_index(drop=True)
    seen = detections[detections["camera_id"] == camera.camera_id]
    measured = out["status"].to_numpy() == "measured"
    keys = list(zip(out["frame"][measured], out["detection_id_a"][measured], strict=True))
    picked = seen.set_index(["frame", "detection_id"]).reindex(keys)
    uv = picked[["u_px", "v_px"]].to_numpy(np.float64, copy=True)
    uv[picked["touches_border"].eq(True).to_numpy()] = np.nan  # cut by the border
    area = picked["area_px"].to_numpy(np.float64)
    size = 2.0 * np.sqrt(np.nanmedian(area) / np.pi) if np.isfinite(area).any() else None
    t = out["t_s"].to_numpy(np.float64)
    fit = fit_monocular(t[measured], uv, camera, gravity_mm_s2, config, size_px=size)
    if fit.flight is not None:
        _fill(out, fit.flight, camera, np.flatnonzero(measured), uv)
    return conform(out, TRACKS), fit


def _fill(
    out: pd.DataFrame, flight: FreeFlight, camera: Camera, measured: np.ndarray, uv: np.ndarray
) -> None:
    """Write the fit's values into a track's rows (in place)."""
    t = out["t_s"].to_numpy(np.float64)
    position, velocity = flight.position(t), flight.velocity(t)
    tau = t - flight.t0_s
    covariance = flight.covariance
    spread = [
        np.trace(covariance[:3, :3] + step * (covariance[:3, 3:] + covariance[3:, :3]))
        + step**2 * np.trace(covariance[3:, 3:])
        for step in tau
    ]
    out[_POSITION] = position
    out[["x_smooth_mm", "y_smooth_mm", "z_smooth_mm"]] = position
    out[_VELOCITY] = velocity
    out[["vx_smooth_mm_s", "vy_smooth_mm_s", "vz_smooth_mm_s"]] = velocity
    out[FLIGHT_VELOCITY] = velocity
    out[["ax_smooth_mm_s2", "ay_smooth_mm_s2", "az_smooth_mm_s2"]] = flight.acceleration_mm_s2
    out["position_sigma_mm"] = np.sqrt(np.maximum(spread, 0.0) / 3.0)
    out["velocity_sigma_mm_s"] = float(np.sqrt(np.trace(covariance[3:, 3:]) / 3.0))
    fitted = np.all(np.isfinite(uv), axis=1)
    rows, uv = measured[fitted], uv[fitted]
    depth = (position[rows] @ camera.rotation_cam_from_rig.T + camera.translation_cam_from_rig_mm)[
        :, 2
    ]
    rays = np.column_stack([pixels_to_normalized(camera, uv), np.ones(len(uv))]) * depth[:, None]
    raw = (rays - camera.translation_cam_from_rig_mm) @ camera.rotation_cam_from_rig
    for index, name in enumerate(("x", "y", "z")):
        out.loc[rows, f"{name}_raw_mm"] = raw[:, index]
        out.loc[rows, f"{name}_centre_mm"] = raw[:, index]


def fragment_row(
    experiment: Experiment, track_id: int, rows: pd.DataFrame, fit: MonocularFit, min_frames: int
) -> dict[str, object]:
    """The :data:`~fragtrack.schema.FRAGMENTS` row of a one-camera fragment: motion from the
    fit, shape NaN, status and ``error`` saying why (:data:`ONE_CAMERA`, :data:`NO_SHAPE`)."""
    if fit.status == "ok":
        status = "one_camera"
        note = f"{ONE_CAMERA} (depth {fit.depth_mm:.1f} ± {fit.depth_sigma_mm:.1f} mm); {NO_SHAPE}"
    elif fit.status == "depth_unobservable":
        status = "depth_unobservable"
        note = (
            f"{ONE_CAMERA}: depth unobservable (relative depth uncertainty "
            f"{fit.relative_depth_sigma:.3g} above the bound: the track's curvature does not "
            f"stand out of the noise); {NO_SHAPE}"
        )
    else:
        status = "no_frames"
        note = f"{ONE_CAMERA}: fewer than {min_frames} measured frames; {NO_SHAPE}"
    row = failed_row(experiment.experiment_id, track_id, experiment.density_g_cm3, note, METHOD)
    row["status"] = status
    row["frames_used"] = int(fit.inliers.sum())
    row.update(launch_columns(fit.flight))
    measured = rows[rows["status"] == "measured"]
    speeds = np.linalg.norm(measured[FLIGHT_VELOCITY].to_numpy(np.float64), axis=1)
    speeds = speeds[np.isfinite(speeds)]
    row["speed_mm_s"] = float(np.mean(speeds)) if len(speeds) else float("nan")
    row.update(uncertainty_columns(row))
    return row


def one_camera_fragment(
    experiment: Experiment,
    tables: TrackingTables,
    track_id: int,
    camera: Camera,
    gravity_mm_s2: np.ndarray,
    config: MonocularConfig | None = None,
) -> tuple[dict[str, object], pd.DataFrame]:
    """One fragment of a one-camera experiment: its fragments row and its 3D track rows."""
    config = config or MonocularConfig()
    rows = tables.tracks[tables.tracks["track_id"] == track_id]
    rows, fit = fit_track(rows, tables.detections, camera, gravity_mm_s2, config)
    return fragment_row(experiment, track_id, rows, fit, config.min_frames), rows
