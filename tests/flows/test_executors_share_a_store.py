"""The two executors share one store, manifest and cache: a store made in-process is continued
on Prefect with every task ``Cached``, and the other way round with no entry touched. Nothing
is unpickled from the store: a planted Prefect result record is never loaded."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from flows.experiment import experiment_flow
from fragtrack.config import PipelineConfig
from fragtrack.io.manifest import read_manifest
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import run_archive_in_process
from fragtrack.synth.archive import synthesize_archive
from tests.flows.prefect_api import task_states
from tests.synth_small import small_synth

pytestmark = pytest.mark.xdist_group("prefect")


class Payload:
    """Writes a marker file when unpickled."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (Path(self.marker), "unpickled"))


def _entries(store: ArtifactStore) -> dict:
    return {(e.stage, e.fragment_id): e for e in read_manifest(store, "exp-000").entries}


def test_in_process_then_prefect_and_back_recomputes_nothing(prefect_server, tmp_path):
    synth = small_synth(fragments=2, frames=24, size_px=256, seed=7)
    (folder,) = synthesize_archive(tmp_path / "archive", synth)
    store = ArtifactStore(tmp_path / "store")
    (result,) = run_archive_in_process(tmp_path / "archive", store, PipelineConfig())
    assert result.status == "completed"
    marker = tmp_path / "pwned"
    planted = tmp_path / "store" / ".prefect-results"
    planted.mkdir()
    for name in ("record", "a" * 64):
        (planted / name).write_bytes(pickle.dumps(Payload(str(marker))))
    before = _entries(store)

    state = experiment_flow(str(folder), str(store.root), "exp-000", return_state=True)
    assert state.is_completed() and state.name == "Completed"
    units = len(before) - 1  # every unit's entry but the run's own
    states = task_states([state.state_details.flow_run_id], count=units)
    assert len(states) == units and set(states.values()) == {"Cached"}, states
    after = _entries(store)
    assert {k: v for k, v in after.items() if k != ("run", None)} == {
        k: v for k, v in before.items() if k != ("run", None)
    }
    assert not marker.exists()

    # the other way round: a store made on Prefect, continued in this process
    other = ArtifactStore(tmp_path / "store-prefect")
    made = experiment_flow(str(folder), str(other.root), "exp-000", return_state=True)
    assert made.is_completed()
    before = _entries(other)
    (again,) = run_archive_in_process(tmp_path / "archive", other, PipelineConfig())
    assert again.status == "completed" and again.cached  # its run entry is fresh
    assert _entries(other) == before
    assert other.read_bytes("exp-000/fragments.parquet") == store.read_bytes(
        "exp-000/fragments.parquet"
    )
