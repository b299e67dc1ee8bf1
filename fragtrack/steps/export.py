"""The export step: every fragment's row into ``fragments.parquet``, their re-centred track rows
into ``tracks.parquet``, the meshes into an animated ``scene.glb``, and ``report.md`` with the
stages, problems and failures, and ``report.html`` (:mod:`fragtrack.report.store_reports`)."""

from __future__ import annotations

import pandas as pd

from fragtrack.config import ShapeConfig
from fragtrack.exports.scene import experiment_scene
from fragtrack.io.experiment_store import ExperimentStore, Outputs
from fragtrack.io.manifest import Manifest, read_manifest
from fragtrack.report.experiment import experiment_report
from fragtrack.report.store_reports import write_experiment_report
from fragtrack.schema import FRAGMENTS, from_records
from fragtrack.shape.reconstruct import failed_row
from fragtrack.steps.declared import Step, StepContext
from fragtrack.steps.shape import fragment_rows


def merge_centred_tracks(outputs: ExperimentStore, fragments: pd.DataFrame) -> pd.DataFrame:
    """The track stage's table with each fragment's rows from its shape step (re-centred
    where it has a hull or SfM, with the free-flight velocity).

    The rows of ``failed`` fragments stay as tracking wrote them; the track stage's own table
    is read, never changed.
    """
    tracks = outputs.read_tracking().tracks
    done = fragments[fragments["status"] != "failed"]
    replaced = [
        table
        for track_id in sorted(int(t) for t in done["track_id"])
        if (table := outputs.read_centred_track(track_id)) is not None
    ]
    if replaced:
        ids = {int(t) for table in replaced for t in table["track_id"].unique()}
        kept = tracks[~tracks["track_id"].isin(ids)]
        tracks = pd.concat([kept, *replaced], ignore_index=True)
        tracks = tracks.sort_values(["track_id", "frame"], kind="stable").reset_index(drop=True)
    return tracks


def _durations(manifest: Manifest) -> dict[str, float]:
    """Seconds per step of the manifest (a camera's or chunk's stage summed into its step)."""
    durations: dict[str, float] = {}
    for entry in manifest.entries:
        if entry.stage in ("run", "export") or entry.duration_s is None:
            continue
        step = entry.stage.split("-", 1)[0]
        durations[step] = durations.get(step, 0.0) + entry.duration_s
    return durations


def export_action(
    context: StepContext, *, fragment_ids: list[int], failed: dict[str, str], shape: ShapeConfig
) -> Outputs:
    """Merge the completed fragments' rows and the failed ones into ``fragments.parquet``,
    the re-centred track rows into ``tracks.parquet``, and write ``report.md`` and
    ``report.html``."""
    outputs = context.outputs
    experiment = context.experiment()
    failures = {int(tid): error for tid, error in failed.items()}
    rows = fragment_rows(outputs, fragment_ids)
    lost = from_records(
        [
            failed_row(experiment.experiment_id, tid, experiment.density_g_cm3, err, shape.method)
            for tid, err in sorted(failures.items())
        ],
        FRAGMENTS,
    )
    tables = [table for table in (rows, lost) if len(table)]
    fragments = pd.concat(tables, ignore_index=True) if tables else from_records([], FRAGMENTS)
    fragments = fragments.sort_values("track_id", kind="stable").reset_index(drop=True)
    written = outputs.write_fragments(fragments)
    tracks = merge_centred_tracks(outputs, fragments)
    written.update(outputs.write_tracks(tracks))
    scene = experiment_scene(outputs, fragments, experiment.fps)
    if scene is not None:
        written.update(outputs.write_scene(scene))
    manifest = read_manifest(outputs.store, outputs.experiment_id)
    problems = [
        *manifest.problems,
        *(f"fragment {tid} failed: {error}" for tid, error in sorted(failures.items())),
    ]
    status = "partial" if failures else "completed"
    durations = _durations(manifest)
    report = experiment_report(experiment, fragments, problems, durations, status=status)
    written.update(outputs.write_report(report))
    written.update(
        write_experiment_report(outputs, experiment, fragments, tracks, problems, durations, status)
    )
    return written


EXPORT = Step("export", "experiment", ("shape",), export_action)
