"""Segmentation mapped over (camera, frame chunk) on Prefect: a chunk that cannot be stored
fails alone and fails the experiment; once the cause is gone a rerun recomputes that chunk
only, and the tables equal the in-process path's."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pandas as pd
import pytest
from prefect.artifacts import Artifact

from flows.experiment import experiment_flow
from fragtrack.config import PipelineConfig
from fragtrack.io.manifest import read_manifest
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import archive_jobs, in_process_runner, run_archive
from fragtrack.synth.archive import synthesize_archive
from tests.flows.prefect_api import task_states
from tests.synth_small import small_synth

pytestmark = pytest.mark.xdist_group("prefect")

CHUNK = 10
FRAMES = 24  # chunks of 10, 10 and 4 frames per camera
CONFIG = {"orchestration": {"retries": 0, "frame_chunk": CHUNK}}


def _tables(store: ArtifactStore, experiment_id: str) -> dict[str, pd.DataFrame]:
    return {
        name: store.read_table(f"{experiment_id}/{name}.parquet")
        for name in ("detections", "matches", "points", "tracks")
    }


def test_chunks_fail_alone_rerun_recomputes_them_tables_equal_in_process(
    prefect_server, tmp_path: Path
) -> None:
    synth = small_synth(fragments=2, frames=FRAMES, size_px=256, seed=5)
    (folder,) = synthesize_archive(tmp_path / "archive", synth)
    store_url = str(tmp_path / "store")
    # A crash in one chunk: a folder stands where cam1's second chunk must be stored, so its
    # atomic rename fails (a real storage failure, not retried with retries: 0).
    blocker = tmp_path / "store" / "exp-000" / "segmentation" / "cam1" / "chunk-00001.parquet"
    blocker.mkdir(parents=True)

    state = experiment_flow(str(folder), store_url, "exp-000", config=CONFIG, return_state=True)
    assert state.is_failed()
    store = ArtifactStore(store_url)
    manifest = read_manifest(store, "exp-000")
    chunk_stages = [f"segment-{cam}-{i:05d}" for cam in ("cam0", "cam1") for i in range(3)]
    statuses = {stage: manifest.entry(stage).status for stage in chunk_stages}
    assert statuses == {
        stage: "failed" if stage == "segment-cam1-00001" else "completed" for stage in chunk_stages
    }
    assert "write_chunk" in manifest.entry("segment-cam1-00001").traceback
    assert manifest.entry("track") is None  # tracking never ran on missing detections
    before = {stage: manifest.entry(stage) for stage in chunk_stages if "cam1-00001" not in stage}

    shutil.rmtree(blocker)
    again = experiment_flow(str(folder), store_url, "exp-000", config=CONFIG, return_state=True)
    assert again.is_completed()
    states = task_states([again.state_details.flow_run_id], count=len(chunk_stages) + 6)
    recomputed = {name for name, value in states.items() if value == "Completed"}
    assert {"segment-cam1-00001-exp-000", "track-exp-000"} <= recomputed
    assert not {name for name in recomputed if name.startswith(("segment-", "background-"))} - {
        "segment-cam1-00001-exp-000"
    }
    assert states["background-cam0-exp-000"] == states["background-cam1-exp-000"] == "Cached"
    manifest = read_manifest(store, "exp-000")
    assert manifest.status == "completed"
    assert {stage: manifest.entry(stage) for stage in before} == before  # untouched
    progress = Artifact.get(key="exp-000-frame-chunks")
    assert progress is not None and float(progress.data) == pytest.approx(100.0)

    # the in-process executor (``fragtrack run --in-process``), with its default chunks,
    # gives the same tables
    inprocess = ArtifactStore(tmp_path / "store-inprocess")
    jobs, _ = archive_jobs(tmp_path / "archive", inprocess)
    (result,) = run_archive(
        jobs, inprocess, PipelineConfig(), in_process_runner(inprocess, quiet=True)
    )
    assert result.status == "completed"
    flow_tables, own_tables = _tables(store, "exp-000"), _tables(inprocess, "exp-000")
    assert len(flow_tables["detections"]) > 0 and flow_tables["tracks"]["track_id"].nunique() == 2
    for name, table in own_tables.items():
        pd.testing.assert_frame_equal(flow_tables[name], table, check_exact=True, obj=name)


def test_chunk_segmentation_processes_resolve_from_the_runner() -> None:
    from fragtrack.config import OrchestrationConfig
    from fragtrack.errors import InputError
    from fragtrack.steps.segment import segment_processes

    assert segment_processes(OrchestrationConfig()) == len(os.sched_getaffinity(0))
    assert segment_processes(OrchestrationConfig(task_runner="dask")) == 1
    assert segment_processes(OrchestrationConfig(segment_processes=3)) == 3
    with pytest.raises(InputError, match=r"segment_processes.*is -1"):
        segment_processes(OrchestrationConfig(segment_processes=-1))


def test_a_run_pinned_to_one_core_segments_in_one_process() -> None:
    import subprocess
    import sys

    code = (
        "from fragtrack.config import OrchestrationConfig;"
        "from fragtrack.steps.segment import segment_processes;"
        "print(segment_processes(OrchestrationConfig()))"
    )
    core = min(os.sched_getaffinity(0))
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        preexec_fn=lambda: os.sched_setaffinity(0, {core}),
    )
    assert done.stdout.strip() == "1"
