"""deploy.yaml against a real ``prefect server start`` on 127.0.0.1: the deployments exist
with their schedules, parameters, work pools and images, and a process worker runs the
archive deployment on a tiny archive to completion."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from tests.reliability.processes import fragtrack_env, prefect_server

# One worker runs both tests, so the module's server starts once.
pytestmark = pytest.mark.xdist_group("prefect-deploy")

REPO = Path(__file__).resolve().parents[2]
PREFECT = Path(sys.executable).with_name("prefect")
POOLS = {
    "fragtrack-process": "process",
    "fragtrack-docker": "docker",
    "fragtrack-kubernetes": "kubernetes",
}


@pytest.fixture(scope="module")
def prefect_api(tmp_path_factory):
    """A ``prefect server start`` of its own (temporary home and database); always killed."""
    home = tmp_path_factory.mktemp("prefect-server") / "prefect-home"
    with prefect_server(home) as (api, _):
        yield api, fragtrack_env(home, api)


def _prefect(env: dict[str, str], *args: str) -> str:
    done = subprocess.run(
        [str(PREFECT), *args], env=env, cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, f"prefect {' '.join(args)} failed:\n{done.stdout}\n{done.stderr}"
    return done.stdout


async def _create_pools(api: str) -> None:
    """The work pools of deploy.yaml, with the default job template of their type (what
    ``prefect work-pool create NAME --type TYPE`` does, without three CLI start-ups)."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.actions import WorkPoolCreate
    from prefect.settings import PREFECT_API_URL, temporary_settings
    from prefect.workers.utilities import get_default_base_job_template_for_infrastructure_type

    with temporary_settings({PREFECT_API_URL: api}):
        async with get_client() as client:
            for name, kind in POOLS.items():
                template = await get_default_base_job_template_for_infrastructure_type(kind)
                assert template, f"no default job template for work pool type {kind!r}"
                await client.create_work_pool(
                    WorkPoolCreate(name=name, type=kind, base_job_template=template)
                )


async def _deployments(api: str) -> dict:
    from prefect.client.orchestration import get_client
    from prefect.settings import PREFECT_API_URL, temporary_settings

    with temporary_settings({PREFECT_API_URL: api}):
        async with get_client() as client:
            deployments = await client.read_deployments()
            flows = {d.flow_id: (await client.read_flow(d.flow_id)).name for d in deployments}
            pools = {name: (await client.read_work_pool(name)).type for name in POOLS}
    return {"deployments": deployments, "flows": flows, "pools": pools}


@pytest.fixture(scope="module")
def deployed(prefect_api, tmp_path_factory):
    """The work pools created and ``prefect deploy --all`` run; yields (api, env, archive)."""
    api, env = prefect_api
    archive = tmp_path_factory.mktemp("deployed") / "archive"
    env = {
        **env,
        "FRAGTRACK_ARCHIVE": str(archive),
        "FRAGTRACK_STORE": "s3://results/fragtrack",
        "FRAGTRACK_PROJECT_DIR": str(REPO),
        "FRAGTRACK_S3_ENDPOINT": "http://minio.local:9000",
    }
    asyncio.run(_create_pools(api))
    _prefect(env, "--no-prompt", "deploy", "--all", "--prefect-file", "deploy.yaml")
    return api, env, archive


def test_deploy_yaml_on_a_real_server(deployed):
    api, _, archive = deployed
    found = asyncio.run(_deployments(api))
    assert found["pools"] == POOLS
    by_name = {d.name: d for d in found["deployments"]}
    assert set(by_name) == {
        "archive-nightly",
        "rerun-failed",
        "archive-docker",
        "archive-kubernetes-gpu",
    }
    archive_parameters = {
        "archive_url": str(archive),
        "store_url": "s3://results/fragtrack",
        "max_concurrent": 4,
    }
    nightly = by_name["archive-nightly"]
    assert found["flows"][nightly.flow_id] == "fragtrack-archive"
    assert nightly.entrypoint == "flows/archive.py:archive_flow"
    assert nightly.work_pool_name == "fragtrack-process"
    assert nightly.parameters == archive_parameters
    assert [(s.schedule.cron, s.schedule.timezone, s.active) for s in nightly.schedules] == [
        ("0 2 * * *", "UTC", True)
    ]
    assert nightly.pull_steps == [
        {"prefect.deployments.steps.set_working_directory": {"directory": str(REPO)}}
    ]
    rerun = by_name["rerun-failed"]
    assert found["flows"][rerun.flow_id] == "fragtrack-rerun"
    assert rerun.parameters == {"store_url": "s3://results/fragtrack", "failed_only": True}
    assert rerun.schedules == []

    version = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    docker = by_name["archive-docker"]
    kubernetes = by_name["archive-kubernetes-gpu"]
    assert docker.work_pool_name == "fragtrack-docker"
    assert kubernetes.work_pool_name == "fragtrack-kubernetes"
    assert docker.job_variables["image"] == f"fragtrack/worker-cpu:{version}"
    assert kubernetes.job_variables["image"] == f"fragtrack/worker-gpu:{version}"
    for deployment in (docker, kubernetes):
        assert deployment.parameters == archive_parameters
        assert deployment.job_variables["env"] == {
            "FRAGTRACK_S3_ENDPOINT": "http://minio.local:9000",
            "OPENBLAS_NUM_THREADS": "1",
        }
        assert deployment.pull_steps == [
            {"prefect.deployments.steps.set_working_directory": {"directory": "/opt/fragtrack"}}
        ]
    assert [s.active for s in docker.schedules] == [False]  # one nightly schedule is on


async def _run_and_wait(api: str, deployment: str, parameters: dict, timeout_s: float) -> dict:
    """Run ``deployment`` through the worker, wait until final; the run and the latest
    version of every keyed artifact (newest first, so the rerun's replace the first run's)."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.sorting import ArtifactSort
    from prefect.deployments import run_deployment
    from prefect.settings import PREFECT_API_URL, temporary_settings

    with temporary_settings({PREFECT_API_URL: api}):
        async with get_client() as client:
            run = await run_deployment(
                deployment, client=client, parameters=parameters, timeout=0, as_subflow=False
            )
            deadline = time.monotonic() + timeout_s
            while True:
                run = await client.read_flow_run(run.id)
                if run.state is not None and run.state.is_final():
                    break
                if time.monotonic() > deadline:
                    raise AssertionError(f"flow run still {run.state} after {timeout_s} s")
                await asyncio.sleep(1)
            artifacts: dict = {}
            for artifact in await client.read_artifacts(sort=ArtifactSort.CREATED_DESC):
                if artifact.flow_run_id is not None and artifact.key is not None:
                    artifacts.setdefault(artifact.key, artifact)
    return {"run": run, "artifacts": artifacts}


async def _experiment_task_states(api: str, rerun_id: Any, timeout_s: float = 30.0) -> dict:
    """``{task run name: state name}`` of the experiment flow runs under the rerun's run
    (task states reach the API asynchronously: poll until all are final)."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import (
        FlowRunFilter,
        FlowRunFilterId,
        FlowRunFilterParentFlowRunId,
    )
    from prefect.settings import PREFECT_API_URL, temporary_settings

    with temporary_settings({PREFECT_API_URL: api}):
        async with get_client() as client:
            children = await client.read_flow_runs(
                flow_run_filter=FlowRunFilter(
                    parent_flow_run_id=FlowRunFilterParentFlowRunId(any_=[rerun_id])
                )
            )
            ids = [child.id for child in children]
            deadline = time.monotonic() + timeout_s
            while True:
                runs = await client.read_task_runs(
                    flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=ids))
                )
                if runs and all(r.state is not None and r.state.is_final() for r in runs):
                    return {run.name: run.state.name for run in runs}
                if time.monotonic() > deadline:
                    raise AssertionError(f"task runs not final: {[r.name for r in runs]}")
                await asyncio.sleep(0.5)


def test_process_worker_runs_the_archive_and_rerun_deployments(deployed, tmp_path):
    """A real ``prefect worker start`` runs the archive deployment on a synthetic
    two-experiment archive (two fragments each) plus a broken experiment, with a storage
    failure injected into one fragment; the run completes with that fragment failed. Once
    the obstacle is gone, the rerun deployment recomputes that fragment only."""
    from fragtrack.config import SynthConfig
    from fragtrack.io.manifest import read_manifest
    from fragtrack.io.store import ArtifactStore
    from fragtrack.io.tables import read_table
    from fragtrack.synth.archive import synthesize_archive
    from tests.flows.tiny_archive import write_experiment

    api, env, _ = deployed
    archive = tmp_path / "archive"
    synthetic = SynthConfig(
        experiments=2,
        fragments=2,
        frames=12,
        size_px=256,
        board_views=1,
        sphere_views=1,
        background_frames=3,
    )
    synthesize_archive(archive, synthetic)
    write_experiment(archive / "exp-broken", "exp-broken", frames=False)  # fails validation
    store = tmp_path / "store"
    # A real storage failure in one fragment: a folder stands where exp-001's fragment 1 GLB
    # must be written, so its atomic rename fails (retries off: it is not transient here).
    blocker = store / "exp-001" / "meshes" / "1.glb"
    blocker.mkdir(parents=True)
    parameters = {
        "archive_url": str(archive),
        "store_url": str(store),
        "config": {"orchestration": {"retries": 0}},
    }
    with _worker(env, tmp_path) as log_path:
        found = _run(api, "fragtrack-archive/archive-nightly", parameters, log_path)
        results = ArtifactStore(store)
        first = read_manifest(results, "exp-001")
        # every entry but the failed fragment's and those that depend on it (the merge, the
        # run): the rerun must leave them, and what they wrote, as they are
        kept = {
            (e.stage, e.fragment_id): e
            for e in first.entries
            if (e.stage, e.fragment_id) != ("shape", 1) and e.stage not in ("export", "run")
        }
        mtimes = {
            key: (store / key).stat().st_mtime_ns
            for entry in kept.values()
            for key in entry.outputs
        }
        shutil.rmtree(blocker)
        rerun = _run(
            api,
            "fragtrack-rerun/rerun-failed",
            {"store_url": str(store)},  # the settings recorded in the manifests
            log_path,
        )

    # the archive run: completed, the two synthetic experiments tracked, the broken one and
    # exp-001's fragment 1 recorded failed
    for experiment_id in ("exp-000", "exp-001"):
        assert results.read_json(f"{experiment_id}/experiment.json")["id"] == experiment_id
        truth = read_table(archive / experiment_id / "ground_truth" / "fragments.parquet")
        tracks = results.read_table(f"{experiment_id}/tracks.parquet")
        # each true fragment is one track (2 fragments crossing a 256 px view in 12 frames)
        assert tracks["track_id"].nunique() == len(truth) == 2
    assert read_manifest(results, "exp-000").status == "completed"
    assert first.status == "partial"
    assert first.entry("shape", 1).status == "failed"
    assert "reconstruct_one" in (first.entry("shape", 1).traceback or "")
    assert ("shape", 2) in kept and all(entry.status == "completed" for entry in kept.values())
    failed = read_manifest(results, "exp-broken")
    assert failed.status == "failed"
    assert "cameras[1].frames" in failed.entry("validate").error
    assert {"archive-experiments", "experiment-exp-000", "exp-001-frame-chunks"} <= set(
        found["artifacts"]
    )

    # the rerun: exp-001's fragment 1 recomputed and stored, its other fragment untouched
    manifest = read_manifest(results, "exp-001")
    assert manifest.status == "completed"
    assert manifest.entry("shape", 1).status == "completed"
    assert (store / "exp-001" / "meshes" / "1.glb").is_file()
    assert {where: manifest.entry(*where) for where in kept} == kept  # same timings, keys
    assert mtimes and all((store / key).stat().st_mtime_ns == t for key, t in mtimes.items())
    fragments = results.read_table("exp-001/fragments.parquet").set_index("track_id")
    assert (fragments["status"] != "failed").all()
    # Prefect ran that fragment and the merge again; every other step of exp-001 is a cache
    # hit (their records were written as each step completed, the failed fragment did not
    # roll them back: flows.fanout)
    states = asyncio.run(_experiment_task_states(api, rerun["run"].id))
    exp_001 = {name: state for name, state in states.items() if "-exp-001" in name}
    assert len(exp_001) == 9
    assert {name for name, state in exp_001.items() if state != "Cached"} == {
        "shape-exp-001-f1",
        "export-exp-001",
    }
    # the dashboard through the API: the rerun's table and exp-001's new fragments table
    artifacts = rerun["artifacts"]
    rows = {row["experiment_id"]: row for row in _rows(artifacts["rerun-experiments"])}
    assert rows["exp-001"]["status"] == "completed"
    assert rows["exp-broken"]["status"] == "failed" and "exp-000" not in rows
    table = _rows(artifacts["fragments-exp-001"])
    assert sorted(row["status"] != "failed" for row in table) == [True, True]
    assert {"volume lo (mm³)", "volume hi (mm³)", "speed (mm/s)"} <= set(table[0])

    # what the rerun left equals a clean run's: same ids, values and meshes, no duplicates
    from fragtrack.config import PipelineConfig
    from fragtrack.steps.archive import run_archive_in_process

    clean = ArtifactStore(tmp_path / "clean")
    run_archive_in_process(archive, clean, PipelineConfig())
    for name in ("fragments", "tracks"):
        key = f"exp-001/{name}.parquet"
        assert results.read_table(key).equals(clean.read_table(key)), key
    meshes = clean.list("exp-001/meshes")
    assert meshes and results.list("exp-001/meshes") == meshes
    assert all(results.read_bytes(key) == clean.read_bytes(key) for key in meshes)


@contextmanager
def _worker(env: dict[str, str], tmp_path: Path) -> Iterator[Path]:
    """A ``prefect worker start`` on the process pool, always stopped; yields its log."""
    worker_env = {
        **env,
        "PREFECT_WORKER_QUERY_SECONDS": "1",
        "PREFECT_WORKER_PREFETCH_SECONDS": "5",
    }
    log_path = tmp_path / "worker.log"
    log = log_path.open("wb")
    worker = subprocess.Popen(
        [str(PREFECT), "worker", "start", "--pool", "fragtrack-process", "--type", "process"],
        env=worker_env,
        cwd=tmp_path,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        yield log_path
    finally:
        try:
            os.killpg(worker.pid, signal.SIGTERM)
            worker.wait(timeout=15)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(worker.pid, signal.SIGKILL)
            worker.wait(timeout=15)
        log.close()


def _run(api: str, deployment: str, parameters: dict, log_path: Path) -> dict:
    found = asyncio.run(_run_and_wait(api, deployment, parameters, timeout_s=150))
    assert found["run"].state.is_completed(), log_path.read_text()[-4000:]
    return found


def _rows(artifact: Any) -> list[dict]:
    """The rows of a table artifact read from the API."""
    return json.loads(artifact.data) if isinstance(artifact.data, str) else artifact.data
