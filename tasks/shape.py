"""The shape steps: one task per fragment (hull, volume, mass, GLB), then the merge.

A fragment's task raises on an unexpected error, so that Prefect and the manifest record it
as failed (with its traceback) and ``fragtrack rerun`` recomputes exactly that fragment; the
merge step writes such a fragment into ``fragments.parquet`` with status ``failed``.

A fragment with a hull also saves its track rows re-smoothed from the hull's centres of mass
(``centred_tracks/<id>.parquet``, one of its outputs); the export step, which runs after every
fragment, puts them into ``tracks.parquet`` and lists that table among its outputs.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from fragtrack.config import PipelineConfig, config_from_dict
from fragtrack.io.store import ArtifactStore
from fragtrack.reconstruction import (
    centred_track_key,
    experiment_report,
    fragment_row_key,
    load_tracking_tables,
    merge_centred_tracks,
    merge_fragment_rows,
    reconstruct_one,
)
from fragtrack.schema import FRAGMENTS, TRACKS, from_records
from fragtrack.shape.prior import shipped_prior
from tasks.experiments import open_for_step

STAGE = "shape"
EXPORT_STAGE = "export"
RESULT_SECTIONS = ("shape", "motion")  # motion: the re-smoothing from the hull centres


def shape_config(settings: PipelineConfig) -> dict[str, Any]:
    """The part of ``settings`` the shape step depends on."""
    return {name: asdict(getattr(settings, name)) for name in RESULT_SECTIONS}


def track_ids(store: ArtifactStore, experiment_id: str) -> list[int]:
    """The fragments (track ids) of an experiment's tracks table."""
    tracks = store.read_table(store.experiment(experiment_id).tracked, TRACKS)
    return sorted(int(t) for t in tracks["track_id"].unique())


def shape_fragment_step(
    store: ArtifactStore,
    *,
    experiment_dir: str,
    experiment_id: str,
    fragment_id: int,
    config: dict[str, Any],
) -> dict[str, str]:
    """Reconstruct one fragment; write its row (and GLB when it has a hull)."""
    experiment = open_for_step(experiment_dir)
    settings = config_from_dict(PipelineConfig, config, source="shape step config")
    tables = load_tracking_tables(store, experiment_id)
    row = reconstruct_one(
        store, experiment, tables, fragment_id, settings, shipped_prior(), raise_errors=True
    )
    key = fragment_row_key(experiment_id, fragment_id)
    outputs = {key: store.write_table(key, from_records([row], FRAGMENTS), FRAGMENTS)}
    mesh = store.experiment(experiment_id).mesh(fragment_id)
    if row["mesh_file"] and store.exists(mesh):
        outputs[mesh] = store.digest(mesh)
    centred = centred_track_key(experiment_id, fragment_id)
    if row["mesh_file"] and store.exists(centred):
        outputs[centred] = store.digest(centred)
    return outputs


def export_step(
    store: ArtifactStore,
    *,
    experiment_dir: str,
    experiment_id: str,
    row_keys: list[str],
    failed: dict[str, str],
    method: str,
) -> dict[str, str]:
    """Merge the fragments' rows into fragments.parquet, their hull-centred track rows into
    tracks.parquet, and write report.md."""
    experiment = open_for_step(experiment_dir)
    fragments = merge_fragment_rows(
        store, experiment, row_keys, {int(k): v for k, v in failed.items()}, method
    )
    merge_centred_tracks(store, experiment_id, fragments)
    keys = store.experiment(experiment_id)
    problems = [f"fragment {tid} failed: {error}" for tid, error in sorted(failed.items())]
    store.write_text(keys.report, experiment_report(experiment, fragments, problems, {}))
    return {
        keys.fragments: store.digest(keys.fragments),
        keys.tracks: store.digest(keys.tracks),
        keys.report: store.digest(keys.report),
    }
