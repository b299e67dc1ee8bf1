"""The real shape stage on Prefect: a fragment whose mesh cannot be stored fails alone, the
experiment completes with that fragment marked failed, and a rerun recomputes only it."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest

from flows.experiment import experiment_flow
from flows.rerun import rerun_flow
from fragtrack.config import SynthConfig
from fragtrack.io.manifest import read_manifest
from fragtrack.io.store import ArtifactStore
from fragtrack.schema import FRAGMENTS
from fragtrack.synth.archive import synthesize_archive
from tests.flows.prefect_api import task_states

pytestmark = pytest.mark.xdist_group("prefect")

NO_RETRIES = {"orchestration": {"retries": 0}}


def test_failed_fragment_is_marked_and_rerun_alone(prefect_server, tmp_path: Path) -> None:
    archive = tmp_path / "archive"
    synth = dataclasses.replace(
        SynthConfig(), experiments=1, fragments=2, frames=40, size_px=384, seed=3, board_views=4
    )
    (folder,) = synthesize_archive(archive, synth)
    store_url = str(tmp_path / "store")
    # A real storage failure for fragment 1 only: a folder stands where its GLB must go, so
    # the atomic rename onto meshes/1.glb fails.
    blocker = tmp_path / "store" / "exp-000" / "meshes" / "1.glb"
    blocker.mkdir(parents=True)

    state = experiment_flow(str(folder), store_url, "exp-000", config=NO_RETRIES, return_state=True)
    # one failing fragment never fails the experiment, nor passes as plain success
    assert state.is_completed() and state.name == "Partial"
    store = ArtifactStore(store_url)
    fragments = store.read_table("exp-000/fragments.parquet", FRAGMENTS).set_index("track_id")
    assert len(fragments) >= 2
    assert fragments.loc[1, "status"] == "failed"
    assert fragments.loc[1, "error"]
    others = fragments.drop(index=1)
    assert (others["status"] != "failed").all()
    manifest = read_manifest(store, "exp-000")
    assert manifest.status == "partial"
    assert manifest.entry("shape", 1).status == "failed"
    assert "reconstruct_one" in (manifest.entry("shape", 1).traceback or "")

    shutil.rmtree(blocker)
    rerun = rerun_flow(store_url, return_state=True)  # with the recorded settings
    assert rerun.is_completed() and rerun.name == "Completed"
    fragments = store.read_table("exp-000/fragments.parquet", FRAGMENTS).set_index("track_id")
    assert fragments.loc[1, "status"] != "failed"
    assert store.exists("exp-000/meshes/1.glb") or fragments.loc[1, "mesh_file"] == ""
    assert read_manifest(store, "exp-000").status == "completed"
    # Only fragment 1 (and the merge that depends on it) ran again: the others were cached.
    summary = rerun.result()
    (row,) = summary["results"]
    assert row["status"] == "completed"
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterName

    with get_client(sync_client=True) as client:
        runs = client.read_flow_runs(
            flow_run_filter=FlowRunFilter(name=FlowRunFilterName(any_=["experiment-exp-000"]))
        )
    latest = max(runs, key=lambda run: run.created)
    states = task_states([latest.id], count=3)
    assert states["shape-exp-000-f1"] == "Completed"
    for track_id in others.index:
        assert states[f"shape-exp-000-f{track_id}"] == "Cached"
    assert states["validate-exp-000"] == "Cached"
    assert states["track-exp-000"] == "Cached"
