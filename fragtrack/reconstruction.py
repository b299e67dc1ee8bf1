"""The shape stage of one experiment: tracking tables in, fragments table and meshes out.

The step beside :mod:`fragtrack.pipeline` (which makes the tracking tables): for every track
it builds the two-view hull, the volume bound and estimate, the mass and the motion figures
(:mod:`fragtrack.shape.reconstruct`), writes ``meshes/<track_id>.glb`` and one row of
``fragments.parquet``, and a human ``report.md``. One failing fragment never fails the
experiment: it gets status ``failed`` and the error in its row.

Unless ``shape.hull_centre`` is ``off``, a fragment with a hull also gets its silhouette
centroids corrected by the hull (:func:`fragtrack.tracking.centre.registered_centres`, the hull
re-cut along the corrected path; the row's volume and mesh stay the first hull's): its track
rows, re-smoothed
from those centres, are saved as ``centred_tracks/<track_id>.parquet`` and its speed and
kinetic energy come from them; :func:`merge_centred_tracks` then puts those rows into
``tracks.parquet`` (whose raw points stay as they were).

A fragment that turns (``shape.sfm``, :func:`fragtrack.shape.rotating.reconstruct.spin_evidence`) is
reconstructed by SfM instead (:mod:`fragtrack.shape.rotating`, ``docs/sfm.md``): its carved
mesh, and its track centred on the mesh's centre of mass. When SfM fails, it gets the
two-view hull of one instant: the hulls of several instants of a turning fragment would cut
each other below it, and the hull-centre correction assumes that it does not turn.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from fragtrack.config import PipelineConfig
from fragtrack.errors import FrameReadError, GeometryError, InputError
from fragtrack.io.archive import Experiment
from fragtrack.io.meshes import mesh_to_glb
from fragtrack.io.store import ArtifactStore
from fragtrack.records import Camera
from fragtrack.schema import DETECTIONS, FRAGMENTS, POINTS, TRACKS, from_records
from fragtrack.shape.prior import ShapePrior, shipped_prior
from fragtrack.shape.reconstruct import (
    FragmentInputs,
    failed_row,
    fragment_inputs,
    reconstruct_fragment,
)
from fragtrack.shape.rotating.reconstruct import (
    RotatingResult,
    reconstruct_rotating,
    rotating_row,
    sfm_centre_rows,
    spin_evidence,
)
from fragtrack.tracking.centre import registered_centres
from fragtrack.tracking.motion import kinetic_energy_j, smooth_tracks

log = logging.getLogger(__name__)

FragmentProgress = Callable[[int], None]
"""Called with 1 after each fragment (a progress bar)."""


@dataclass(frozen=True, eq=False)
class TrackingTables:
    """The tables the shape stage reads."""

    tracks: pd.DataFrame
    detections: pd.DataFrame
    points: pd.DataFrame


def load_tracking_tables(store: ArtifactStore, experiment_id: str) -> TrackingTables:
    """Read an experiment's tracks, detections and points from the store."""
    keys = store.experiment(experiment_id)
    return TrackingTables(
        tracks=store.read_table(keys.tracked, TRACKS),
        detections=store.read_table(keys.detections, DETECTIONS),
        points=store.read_table(keys.points, POINTS),
    )


def reconstruct_one(
    store: ArtifactStore,
    experiment: Experiment,
    tables: TrackingTables,
    track_id: int,
    config: PipelineConfig,
    prior: ShapePrior,
    *,
    raise_errors: bool = False,
) -> dict[str, object]:
    """Reconstruct one fragment, write its GLB, return its FRAGMENTS row.

    An unexpected error becomes a row with status ``failed`` (one failing fragment never
    fails the experiment), unless ``raise_errors`` (an orchestrator that records and reruns
    failed fragments itself).
    """
    if experiment.rig is None or len(experiment.rig.cameras) < 2:
        raise InputError(
            "needs a calibrated rig of two cameras", path=experiment.yaml_path, field="cameras"
        )
    cam_a, cam_b = experiment.rig.cameras[:2]
    cameras = {cam_a.camera_id: cam_a, cam_b.camera_id: cam_b}
    try:
        inputs = fragment_inputs(
            track_id, tables.tracks, tables.detections, tables.points, tuple(cameras)
        )
        evidence = _turns(inputs, cameras, config)
        turning = bool(np.isfinite(evidence) and evidence > config.shape.sfm.spin_evidence)
        rotating = _rotating(experiment, inputs, cameras, config, track_id, evidence)
        if rotating is not None:
            row = rotating_row(
                rotating,
                experiment.density_g_cm3,
                inputs.speed_mm_s,
                experiment_id=experiment.experiment_id,
                track_id=track_id,
            )
            mesh = rotating.mesh
        else:
            # the hulls of several instants of a turning fragment cut each other below it
            shape = replace(config.shape, max_frames=1) if turning else config.shape
            row, mesh = reconstruct_fragment(
                inputs,
                cameras,
                experiment.density_g_cm3,
                experiment_id=experiment.experiment_id,
                track_id=track_id,
                config=shape,
                prior=prior,
            )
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
                    sfm_camera=rotating.camera_id,
                    spin_rad_s=rotating.spin_rad_s,
                    sfm_views=rotating.attempted,
                    reprojection_error_px=rotating.reprojection_error_px,
                    scale_residual_mm=rotating.scale_residual_mm,
                )
            glb = mesh_to_glb(
                mesh,
                fragment_id=track_id,
                experiment_id=experiment.experiment_id,
                method="sfm_carving" if rotating is not None else f"visual_hull_{row['method']}",
                extras=extras,
            )
            store.write_bytes(store.experiment(experiment.experiment_id).mesh(track_id), glb)
        centred = centred_track_key(experiment.experiment_id, track_id)
        registered = None
        track_rows = tables.tracks[tables.tracks["track_id"] == track_id]
        if rotating is not None:
            registered = (smooth_tracks(sfm_centre_rows(track_rows, rotating), config.motion),)
        elif mesh is not None and config.shape.hull_centre != "off" and not turning:
            registered = registered_centres(
                track_rows,
                inputs.contours_by_frame,
                inputs.positions_mm,
                cameras,
                shape=config.shape,
                motion=config.motion,
                rounds=config.shape.centre_rounds,
                relaxation=config.shape.centre_relaxation,
                level="hull" if config.shape.hull_centre == "full" else "silhouette",
                mesh=mesh,
            )
        if registered is not None:
            store.write_table(centred, registered[0], TRACKS)
            _update_motion(row, registered[0])
        elif store.exists(centred):  # from an earlier run that had a hull
            store.delete(centred)
        return row
    except Exception as exc:  # one failing fragment never fails the experiment
        if raise_errors:
            raise
        log.exception("fragment %s of %s failed", track_id, experiment.experiment_id)
        return failed_row(
            experiment.experiment_id,
            track_id,
            experiment.density_g_cm3,
            f"{type(exc).__name__}: {exc}",
            config.shape.method,
        )


def _turns(inputs: FragmentInputs, cameras: dict[str, Camera], config: PipelineConfig) -> float:
    """The fragment's spin evidence, NaN when SfM is off or there are too few frames."""
    if config.shape.sfm.mode == "never":
        return float("nan")
    return spin_evidence(inputs.contours_by_frame, inputs.positions_mm, cameras)


def _rotating(
    experiment: Experiment,
    inputs: FragmentInputs,
    cameras: dict[str, Camera],
    config: PipelineConfig,
    track_id: int,
    evidence: float,
) -> RotatingResult | None:
    """SfM of a fragment that turns (``shape.sfm``); None for one that does not, or when SfM
    fails (the reason is logged)."""
    sfm = config.shape.sfm
    if not np.isfinite(evidence) or evidence <= sfm.spin_evidence:
        return None
    sources = {camera_id: experiment.frames(camera_id) for camera_id in cameras}
    try:
        return reconstruct_rotating(
            inputs.contours_by_frame,
            inputs.positions_mm,
            cameras,
            lambda camera_id, frame: sources[camera_id].read(frame),
            min(source.bit_depth for source in sources.values()),
            experiment.fps,
            sfm,
            pixel_band_px=config.shape.pixel_band_px,
        )
    except (GeometryError, FrameReadError) as exc:
        log.warning(
            "fragment %s of %s turns (area spread %.2f) but SfM failed; it gets the two-view "
            "hull of one instant: %s",
            track_id,
            experiment.experiment_id,
            evidence,
            exc,
        )
        return None


def centred_track_key(experiment_id: str, track_id: int) -> str:
    """Store key of one fragment's track rows re-smoothed from its hull centres."""
    return f"{experiment_id}/centred_tracks/{int(track_id)}.parquet"


def _update_motion(row: dict[str, object], rows: pd.DataFrame) -> None:
    """Speed (mean over the measured frames) and kinetic energy of a row from track rows."""
    measured = rows[rows["status"] == "measured"]
    velocity = measured[["vx_smooth_mm_s", "vy_smooth_mm_s", "vz_smooth_mm_s"]]
    speeds = np.linalg.norm(velocity.to_numpy(np.float64), axis=1)
    speeds = speeds[np.isfinite(speeds)]
    speed = float(np.mean(speeds)) if len(speeds) else float("nan")
    row["speed_mm_s"] = speed
    mass = float(row["mass_g"])  # type: ignore[arg-type]
    finite = np.isfinite(mass) and np.isfinite(speed)
    row["kinetic_energy_j"] = float(kinetic_energy_j(mass, speed)) if finite else float("nan")


def merge_centred_tracks(
    store: ArtifactStore, experiment_id: str, fragments: pd.DataFrame
) -> pd.DataFrame:
    """Write ``tracks.parquet``: the track stage's table with the hull-centred rows of every
    fragment with a hull.

    The rows of fragments without a hull (or ``failed``) are left as tracking wrote them,
    with their silhouette centre. The track stage's own table (``tracking/tracks.parquet``)
    is read, never changed, so merging again gives the same file. Returns the table written.
    """
    keys = store.experiment(experiment_id)
    tracks = store.read_table(keys.tracked, TRACKS)
    with_hull = fragments[(fragments["status"] == "ok") & (fragments["mesh_file"] != "")]
    replaced = []
    for track_id in sorted(int(t) for t in with_hull["track_id"]):
        key = centred_track_key(experiment_id, track_id)
        if store.exists(key):
            replaced.append(store.read_table(key, TRACKS))
    if replaced:
        ids = {int(t) for table in replaced for t in table["track_id"].unique()}
        kept = tracks[~tracks["track_id"].isin(ids)]
        tracks = pd.concat([kept, *replaced], ignore_index=True)
        tracks = tracks.sort_values(["track_id", "frame"], kind="stable").reset_index(drop=True)
    store.write_table(keys.tracks, tracks, TRACKS)
    return tracks


def reconstruct_fragments(
    store: ArtifactStore,
    experiment: Experiment,
    config: PipelineConfig,
    *,
    track_ids: Iterable[int] | None = None,
    prior: ShapePrior | None = None,
    progress: FragmentProgress | None = None,
) -> pd.DataFrame:
    """Reconstruct every (or the given) track of an experiment; write ``fragments.parquet``.

    With ``track_ids``, only those fragments are recomputed and merged into the existing
    fragments table (a rerun of the ones that failed).
    """
    prior = prior or shipped_prior()
    tables = load_tracking_tables(store, experiment.experiment_id)
    wanted = (
        sorted(int(t) for t in tables.tracks["track_id"].unique())
        if track_ids is None
        else sorted(int(t) for t in track_ids)
    )
    rows = []
    for track_id in wanted:
        rows.append(reconstruct_one(store, experiment, tables, track_id, config, prior))
        if progress is not None:
            progress(1)
    fragments = from_records(rows, FRAGMENTS)
    keys = store.experiment(experiment.experiment_id)
    if track_ids is not None and store.exists(keys.fragments):
        earlier = store.read_table(keys.fragments, FRAGMENTS)
        earlier = earlier[~earlier["track_id"].isin(wanted)]
        fragments = pd.concat([earlier, fragments], ignore_index=True)
    fragments = fragments.sort_values("track_id", kind="stable").reset_index(drop=True)
    store.write_table(keys.fragments, fragments, FRAGMENTS)
    merge_centred_tracks(store, experiment.experiment_id, fragments)
    return fragments


def fragment_row_key(experiment_id: str, track_id: int) -> str:
    """Store key of one fragment's row (before the rows are merged into fragments.parquet)."""
    return f"{experiment_id}/fragment_rows/{int(track_id)}.parquet"


def merge_fragment_rows(
    store: ArtifactStore,
    experiment: Experiment,
    row_keys: Iterable[str],
    failed: dict[int, str],
    method: str,
) -> pd.DataFrame:
    """Merge per-fragment rows and failed fragments into ``fragments.parquet``."""
    tables = [store.read_table(key, FRAGMENTS) for key in row_keys]
    rows = [
        failed_row(experiment.experiment_id, tid, experiment.density_g_cm3, error, method)
        for tid, error in sorted(failed.items())
    ]
    tables.append(from_records(rows, FRAGMENTS))
    tables = [table for table in tables if len(table)]
    fragments = (
        pd.concat(tables, ignore_index=True) if tables else from_records([], FRAGMENTS)
    ).sort_values("track_id", kind="stable")
    fragments = fragments.reset_index(drop=True)
    store.write_table(store.experiment(experiment.experiment_id).fragments, fragments, FRAGMENTS)
    return fragments


def experiment_report(
    experiment: Experiment,
    fragments: pd.DataFrame,
    problems: Iterable[str],
    durations_s: dict[str, float],
) -> str:
    """A human summary of one experiment's run (markdown)."""
    lines = [
        f"# Experiment {experiment.experiment_id}",
        "",
        f"- folder: `{experiment.folder}`",
        f"- frames {experiment.frame_range[0]}–{experiment.frame_range[1]} at "
        f"{experiment.fps:g} fps, cameras {', '.join(experiment.camera_ids)}",
        f"- density {experiment.density_g_cm3:g} g/cm³",
        f"- written {time.strftime('%Y-%m-%d %H:%M:%S %Z')}",
        "",
        "## Stages",
        "",
        "| stage | seconds |",
        "| --- | --- |",
        *[f"| {stage} | {seconds:.2f} |" for stage, seconds in durations_s.items()],
        "",
        "## Fragments",
        "",
        "| track | status | volume bound mm³ | volume mm³ (90 %) | mass g | speed m/s | note |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in fragments.itertuples():
        lines.append(
            f"| {row.track_id} | {row.status} | {row.volume_bound_mm3:.0f} | "
            f"{row.volume_mm3:.0f} ({row.volume_lo_mm3:.0f}–{row.volume_hi_mm3:.0f}) | "
            f"{row.mass_g:.3f} | {row.speed_mm_s / 1000:.3f} | {row.error} |"
        )
    problems = list(problems)
    if problems:
        lines += ["", "## Problems", "", *[f"- {line}" for line in problems]]
    lines += [
        "",
        "Volumes: the two-view hull is an upper bound; the estimate corrects it with the shape "
        "prior and its 90 % interval. Mesh files are GLB in metres.",
        "",
        "Positions: a fragment's centre is its triangulated silhouette centroids, their "
        "displacements registered by the silhouettes' epipolar tangencies (`centre_source` in "
        "tracks.parquet). Two silhouettes do not fix where the volume lies in depth, so a "
        "fragment that does not rotate carries a constant offset from its centre of mass: "
        "3.7 % of its equivalent diameter in the median, 6.3 % at the 90th percentile, on "
        "synthetic fragments (benchmarks/RESULTS.md). Velocities and accelerations do not "
        "carry it.",
        "",
    ]
    return "\n".join(lines)
