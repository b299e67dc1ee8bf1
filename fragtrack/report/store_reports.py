"""The HTML reports written into the store: one per experiment (by the export step), one per
archive run (beside the run's summary), and plotly's script once beside them.

Layout in the store::

    _assets/plotly-<version>.min.js     loaded by every report through a relative path
    <experiment_id>/report.html
    _archive/<name>/report.html          one per archive (its folder's name) or rerun

What a report cannot show (a frame that cannot be read, a mesh that cannot be decoded) is
listed among its problems; the report is still written.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import PurePosixPath
from typing import Any

import numpy as np
import pandas as pd
import trimesh

from fragtrack.errors import FragtrackError
from fragtrack.io.archive import Experiment
from fragtrack.io.experiment_store import ExperimentStore, Outputs
from fragtrack.io.meshes import mesh_from_glb
from fragtrack.io.store import ArtifactStore
from fragtrack.report.archive_html import ArchiveExperiment, archive_html
from fragtrack.report.experiment_html import ExperimentReport, experiment_html
from fragtrack.report.figures_scene import overlay_frame
from fragtrack.report.html import plotly_asset
from fragtrack.schema import FRAGMENTS

ARCHIVE_REPORTS = "_archive"


def write_plotly(store: ArtifactStore) -> str:
    """Write plotly's script into the store unless it is there; its key."""
    key, data = plotly_asset()
    if not store.exists(key):
        store.write_bytes(key, data)
    return key


def relative(from_key: str, to_key: str) -> str:
    """The relative URL from the document at ``from_key`` to ``to_key`` (store keys)."""
    depth = len(PurePosixPath(from_key).parts) - 1
    return "../" * depth + to_key


def _meshes(outputs: ExperimentStore, fragments: pd.DataFrame) -> tuple[dict, list[str]]:
    meshes: dict[int, trimesh.Trimesh] = {}
    problems = []
    for row in fragments.itertuples():
        if not row.mesh_file:
            continue
        key = f"{outputs.experiment_id}/{row.mesh_file}"
        try:
            meshes[int(row.track_id)] = mesh_from_glb(outputs.store.read_bytes(key))[0]
        except FragtrackError as exc:
            problems.append(f"report: the mesh of fragment {row.track_id} is not shown: {exc}")
    return meshes, problems


def _frames(experiment: Experiment, tracks: pd.DataFrame) -> tuple[dict, list[str]]:
    frame = overlay_frame(tracks)
    if frame is None:
        return {}, []
    frames: dict[str, tuple[int, np.ndarray]] = {}
    problems = []
    for camera_id in experiment.camera_ids:
        try:
            frames[camera_id] = (frame, experiment.read_frame(camera_id, frame))
        except FragtrackError as exc:
            problems.append(f"report: frame {frame} of camera {camera_id} is not shown: {exc}")
    return frames, problems


def write_experiment_report(
    outputs: ExperimentStore,
    experiment: Experiment,
    fragments: pd.DataFrame,
    tracks: pd.DataFrame,
    problems: Sequence[str],
    durations_s: Mapping[str, float],
    status: str,
) -> Outputs:
    """Write the experiment's ``report.html`` (and plotly's script when the store lacks it);
    ``{key: sha256}`` of the report (the shared script is no output of one experiment)."""
    meshes, mesh_problems = _meshes(outputs, fragments)
    frames, frame_problems = _frames(experiment, tracks)
    cameras = {c.camera_id: c for c in experiment.rig.cameras} if experiment.rig else {}
    report = ExperimentReport(
        experiment=experiment,
        fragments=fragments,
        tracks=tracks,
        detections=outputs.read_tracking().detections,
        meshes=meshes,
        frames=frames,
        cameras=cameras,
        problems=[*problems, *mesh_problems, *frame_problems],
        durations_s=durations_s,
        status=status,
    )
    script = write_plotly(outputs.store)
    key = f"{outputs.experiment_id}/report.html"
    return outputs.write_html_report(experiment_html(report, relative(key, script)))


def archive_report_key(archive: str | None) -> str:
    """The store key of an archive's report: named after its folder (``rerun`` without)."""
    name = PurePosixPath(str(archive).rstrip("/")).name if archive else "rerun"
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", name).lstrip("._-") or "archive"
    return f"{ARCHIVE_REPORTS}/{safe}/report.html"


def write_archive_report(store: ArtifactStore, outcome: Mapping[str, Any]) -> str:
    """Write the report of an archive run (``outcome``: :func:`fragtrack.steps.archive.summary`
    of it) into the store; its key. An experiment without a fragments table is a row only."""
    key = archive_report_key(outcome.get("archive"))
    experiments = []
    for row in outcome["results"]:
        experiment_id = str(row["experiment_id"])
        fragments_key = f"{experiment_id}/fragments.parquet"
        fragments = None
        if store.exists(fragments_key):
            try:
                fragments = store.read_table(fragments_key, FRAGMENTS)
            except FragtrackError:
                fragments = None  # an older schema: shown as a row without figures
        report_key = f"{experiment_id}/report.html"
        experiments.append(
            ArchiveExperiment(
                experiment_id=experiment_id,
                status=str(row["status"]),
                error=str(row.get("error") or ""),
                fragments=fragments,
                report_href=relative(key, report_key) if store.exists(report_key) else "",
            )
        )
    script = write_plotly(store)
    document = archive_html(
        str(outcome.get("archive") or "rerun"), experiments, relative(key, script)
    )
    store.write_text(key, document)
    return key
