"""Per-fragment steps: one failing fragment is recorded and the flow completes; once the
cause is gone, a rerun computes that fragment only (the others are Prefect cache hits)."""

from __future__ import annotations

from pathlib import Path

import pytest
from prefect import flow

from fragtrack.errors import GeometryError
from fragtrack.io.manifest import read_manifest
from fragtrack.io.store import ArtifactStore
from tasks.steps import gather_fragments, map_fragments
from tests.flows.prefect_api import task_states

pytestmark = pytest.mark.xdist_group("prefect")


def mesh_step(store: ArtifactStore, *, fragment_id: int, broken: str) -> dict[str, str]:
    """Writes fragment ``fragment_id``'s artifact; fails while file ``broken`` names it."""
    marker = Path(broken)
    if marker.exists() and str(fragment_id) in marker.read_text().split():
        raise GeometryError(f"fragment {fragment_id}: the two silhouettes do not intersect")
    key = store.experiment("exp-f").mesh(fragment_id)
    return {key: store.write_bytes(key, f"mesh {fragment_id}".encode())}


@flow
def reconstruct_flow(store_url: str, broken: str) -> dict:
    store = ArtifactStore(store_url)
    futures = map_fragments(
        mesh_step,
        stage="reconstruct",
        store=store,
        experiment_id="exp-f",
        fragment_ids=[1, 2, 3, 4],
        input_digests=lambda fragment_id: {"track": f"digest-of-track-{fragment_id}"},
        inputs=lambda fragment_id: {"broken": broken},
    )
    completed, failed = gather_fragments(futures)
    return {"completed": sorted(completed), "failed": failed}


def test_one_fragment_fails_the_rest_completes_rerun_recomputes_it(prefect_server, tmp_path):
    store_url = str(tmp_path / "store")
    broken = tmp_path / "broken.txt"
    broken.write_text("3")
    state = reconstruct_flow(store_url, str(broken), return_state=True)
    assert state.is_completed()
    result = state.result()
    assert result["completed"] == [1, 2, 4]
    assert result["failed"] == {
        3: "GeometryError: fragment 3: the two silhouettes do not intersect"
    }
    store = ArtifactStore(store_url)
    manifest = read_manifest(store, "exp-f")
    assert manifest.status == "failed"
    entry = manifest.entry("reconstruct", 3)
    assert entry.status == "failed" and "mesh_step" in entry.traceback
    assert not store.exists("exp-f/meshes/3.glb")
    before = {f: manifest.entry("reconstruct", f) for f in (1, 2, 4)}

    broken.write_text("")  # the cause is gone
    state = reconstruct_flow(store_url, str(broken), return_state=True)
    assert state.result() == {"completed": [1, 2, 3, 4], "failed": {}}
    assert task_states([state.state_details.flow_run_id], count=4) == {
        "reconstruct-exp-f-f1": "Cached",
        "reconstruct-exp-f-f2": "Cached",
        "reconstruct-exp-f-f3": "Completed",
        "reconstruct-exp-f-f4": "Cached",
    }
    manifest = read_manifest(store, "exp-f")
    assert manifest.status == "completed"
    assert {f: manifest.entry("reconstruct", f) for f in (1, 2, 4)} == before
    assert store.read_bytes("exp-f/meshes/3.glb") == b"mesh 3"
