"""The archive, experiment and rerun flows on a real Prefect server over a real tiny archive.

One experiment folder fails validation (camera cam1 has no frames): it is recorded failed
with the reason and the others complete; a second run recomputes nothing (Prefect reports
the step Cached and the manifest entries are untouched); after the folder is fixed, the rerun
flow recomputes exactly that experiment.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import pytest
from prefect import flow
from prefect.artifacts import Artifact

from flows.archive import archive_flow
from flows.experiment import experiment_flow
from flows.fanout import experiment_listener
from flows.rerun import rerun_flow
from fragtrack.config import OrchestrationConfig, PipelineConfig
from fragtrack.errors import ArchiveError, StoreError
from fragtrack.io.manifest import read_entry, read_manifest
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.declared import Step, StepContext
from tasks.executor import PrefectExecutor
from tests.flows.prefect_api import child_flow_runs, task_states
from tests.flows.tiny_archive import FRAMES, write_experiment, write_frames

pytestmark = pytest.mark.xdist_group("prefect")


@pytest.fixture
def archive(tmp_path: Path) -> Path:
    root = tmp_path / "archive"
    write_experiment(root / "2026-01" / "exp-a", "exp-a")
    write_experiment(root / "2026-01" / "exp-b", "exp-b")
    write_experiment(root / "2026-02" / "exp-bad", "exp-bad", frames=False)
    return root


def test_archive_rerun_and_cache(prefect_server, archive, tmp_path):
    store_url = str(tmp_path / "store")
    state = archive_flow(
        archive_url=str(archive), store_url=store_url, max_concurrent=2, return_state=True
    )
    # the failed experiment does not fail the archive run, but the run says it is partial
    assert state.is_completed() and state.name == "Partial"
    result = state.result()
    assert (result["experiments"], result["completed"], result["failed"]) == (3, 2, 1)
    rows = {row["experiment_id"]: row for row in result["results"]}
    assert rows["exp-a"]["status"] == rows["exp-b"]["status"] == "completed"
    bad = rows["exp-bad"]
    assert bad["status"] == "failed"
    assert "ArchiveError" in bad["error"] and "cameras[1].frames" in bad["error"]

    store = ArtifactStore(store_url)
    summary = store.read_json("exp-a/experiment.json")
    assert summary["id"] == "exp-a" and summary["frames"] == FRAMES
    assert [camera["id"] for camera in summary["cameras"]] == ["cam0", "cam1"]
    first_a = read_entry(store, "exp-a", "validate")
    assert first_a is not None and first_a.status == "completed"
    assert first_a.outputs == {"exp-a/experiment.json": store.digest("exp-a/experiment.json")}
    assert first_a.input_digests["experiment"].startswith("stat:")
    # the tracking step ran on the validated experiments (noise frames: no fragment, empty
    # tables with the schema's columns), never on the failed one
    tracked = read_entry(store, "exp-a", "track")
    assert tracked is not None and tracked.status == "completed"
    # its tracks go to tracking/tracks.parquet; the export step writes tracks.parquet
    names = ("detections", "matches", "points", "tracking/tracks")
    assert sorted(tracked.outputs) == sorted(f"exp-a/{name}.parquet" for name in names)
    summary_key = "exp-a/experiment.json"
    assert tracked.input_digests[summary_key] == first_a.outputs[summary_key]
    for name in (*names, "tracks"):
        assert len(store.read_table(f"exp-a/{name}.parquet")) == 0
    assert read_entry(store, "exp-bad", "track") is None
    segmentation = Artifact.get(key="exp-a-frame-chunks")
    assert segmentation is not None and float(segmentation.data) == pytest.approx(100.0)
    failed = read_entry(store, "exp-bad", "validate")
    assert failed is not None and failed.status == "failed"
    assert "cameras/cam1/frames not found" in (failed.error or "")
    assert "open_experiment" in (failed.traceback or "")
    assert store.read_json("exp-bad/manifest.json")["status"] == "failed"

    # the dashboard: archive table, experiment summaries, progress at 100 %
    table = Artifact.get(key="archive-experiments")
    assert table is not None and "exp-bad" in str(table.data)
    markdown = Artifact.get(key="experiment-exp-bad")
    assert markdown is not None and "cameras[1].frames" in str(markdown.data)
    progress = Artifact.get(key="archive-progress")
    assert progress is not None and float(progress.data) == pytest.approx(100.0)

    # the child experiment runs: exp-bad Failed, the others Completed
    children = child_flow_runs(state.state_details.flow_run_id)
    by_name = {run.name: run.state.type.value for run in children}
    assert by_name == {
        "experiment-exp-a": "COMPLETED",
        "experiment-exp-b": "COMPLETED",
        "experiment-exp-bad": "FAILED",
    }

    # a second run of the unchanged archive recomputes nothing: the finished experiments
    # start no flow run at all (their run entries are fresh), their entries are untouched
    heard: list[tuple[str, bool]] = []  # what the command line's progress bar hears
    with experiment_listener(lambda result: heard.append((result.experiment_id, result.cached))):
        second = archive_flow(
            archive_url=str(archive), store_url=store_url, max_concurrent=2, return_state=True
        )
    assert sorted(heard) == [("exp-a", True), ("exp-b", True), ("exp-bad", False)]
    rows = {row["experiment_id"]: row for row in second.result()["results"]}
    assert {k: (r["status"], r["cached"]) for k, r in rows.items()} == {
        "exp-a": ("completed", True),
        "exp-b": ("completed", True),
        "exp-bad": ("failed", False),
    }
    children = child_flow_runs(second.state_details.flow_run_id)
    assert [run.name for run in children] == ["experiment-exp-bad"]
    assert read_entry(store, "exp-a", "validate") == first_a
    # run exp-a's flow itself again: Prefect serves its step from the cache (state Cached)
    again = experiment_flow(
        str(archive / "2026-01" / "exp-a"), store_url, "exp-a", return_state=True
    )
    steps = task_states([again.state_details.flow_run_id], count=7)
    names = ("validate", "background-cam0", "background-cam1", "segment-cam0-00000")
    names += ("segment-cam1-00000", "track", "export")
    assert steps == {f"{name}-exp-a": "Cached" for name in names}
    assert read_entry(store, "exp-a", "validate") == first_a

    # fix the broken experiment, rerun what failed: only exp-bad runs, and now completes
    write_frames(archive / "2026-02" / "exp-bad", "cam1", seed=1)
    rerun = rerun_flow(store_url=store_url, return_state=True)
    rerun_result = rerun.result()
    assert [row["experiment_id"] for row in rerun_result["results"]] == ["exp-bad"]
    assert rerun_result["completed"] == 1 and rerun_result["failed"] == 0
    assert read_manifest(store, "exp-bad").status == "completed"
    assert read_entry(store, "exp-a", "validate") == first_a
    assert [run.name for run in child_flow_runs(rerun.state_details.flow_run_id)] == [
        "experiment-exp-bad"
    ]
    # nothing left to rerun
    assert rerun_flow(store_url=store_url)["experiments"] == 0


def test_duplicate_ids_and_missing_archive(prefect_server, tmp_path):
    root = tmp_path / "archive"
    write_experiment(root / "one", "same-id")
    write_experiment(root / "two", "same-id")
    write_experiment(root / "three", "other")
    result = archive_flow(archive_url=str(root), store_url=str(tmp_path / "store"))
    rows = sorted((r["experiment_id"], r["status"]) for r in result["results"])
    assert rows == [("other", "completed"), ("same-id", "failed"), ("same-id", "failed")]
    assert all(
        "used by several experiments" in r["error"]
        for r in result["results"]
        if r["status"] == "failed"
    )
    (tmp_path / "empty").mkdir()
    empty = archive_flow(archive_url=f"file://{tmp_path / 'empty'}", store_url=str(tmp_path / "e"))
    assert (empty["experiments"], empty["completed"], empty["failed"]) == (0, 0, 0)
    with pytest.raises(ArchiveError, match="archive folder not found"):
        archive_flow(archive_url=str(tmp_path / "nowhere"), store_url=str(tmp_path / "s"))


_ATTEMPTS: dict[str, int] = {}


def flaky_action(context: StepContext, *, token: str, error: str) -> dict[str, str]:
    """Fails on its first call for ``token`` (a transient store error, or bad input)."""
    _ATTEMPTS[token] = _ATTEMPTS.get(token, 0) + 1
    if _ATTEMPTS[token] == 1:
        if error == "transient":
            raise StoreError("s3://bucket: cannot write 'x': connection reset")
        raise ArchiveError("is broken", path="experiment.yaml", field="fps")
    return context.outputs.write_report(token)


FLAKY = Step("flaky", "experiment", (), flaky_action)


@flow
def _one_step(store_url: str, token: str, error: str) -> dict:
    store = ArtifactStore(store_url)
    settings = PipelineConfig(orchestration=OrchestrationConfig(retries=2, retry_backoff_s=0.0))
    unit = FLAKY.work("exp-r", store_url, {}, token=token, error=error)
    (outcome,) = PrefectExecutor(store, settings).run([unit], label="flaky")
    return {"error": outcome.error, "outputs": outcome.reference and outcome.reference.outputs}


def test_transient_store_errors_are_retried_bad_input_is_not(prefect_server, tmp_path):
    store_url = str(tmp_path / "store")
    token = uuid.uuid4().hex
    reference = _one_step(store_url, token, "transient")
    assert reference["error"] is None and _ATTEMPTS[token] == 2
    entry = read_entry(ArtifactStore(store_url), "exp-r", "flaky")
    assert entry is not None and entry.status == "completed"
    assert reference["outputs"] == entry.outputs

    token = uuid.uuid4().hex
    outcome = _one_step(str(tmp_path / "store2"), token, "input")
    assert outcome["error"].startswith("ArchiveError") and _ATTEMPTS[token] == 1  # not retried
    entry = read_entry(ArtifactStore(tmp_path / "store2"), "exp-r", "flaky")
    assert entry is not None and entry.status == "failed"
    assert entry.error.startswith("ArchiveError: experiment.yaml: field 'fps'")


def test_archive_on_an_s3_store(prefect_server, s3_endpoint, s3_bucket, tmp_path):
    """The same archive flow with the store on a real S3 API (moto): results, manifests and a
    rerun that starts nothing, with the endpoint from storage_options."""
    root = tmp_path / "archive"
    write_experiment(root / "exp-s1", "exp-s1")
    write_experiment(root / "exp-s2", "exp-s2", frames=False)
    store_url = f"s3://{s3_bucket}/fragtrack"
    options = {"endpoint_url": s3_endpoint}
    first = archive_flow(archive_url=str(root), store_url=store_url, storage_options=options)
    assert (first["completed"], first["failed"]) == (1, 1)
    store = ArtifactStore(store_url, storage_options=options)
    assert read_manifest(store, "exp-s1").status == "completed"
    assert store.read_json("exp-s1/experiment.json")["id"] == "exp-s1"
    assert len(store.read_table("exp-s1/tracks.parquet")) == 0
    assert "cameras[1].frames" in read_entry(store, "exp-s2", "validate").error
    second = archive_flow(archive_url=str(root), store_url=store_url, storage_options=options)
    cached = {row["experiment_id"]: row["cached"] for row in second["results"]}
    assert cached == {"exp-s1": True, "exp-s2": False}
