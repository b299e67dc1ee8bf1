"""Prefect overhead: an archive of small synthetic experiments in-process, on Prefect, re-run.

The archive is written by :func:`fragtrack.synth.archive.synthesize_archive` (default 26
experiments, 2 fragments, 40 frames of 256×256 px): small, but every stage does real work
(background, segmentation, matching, triangulation, tracking, hull/volume/GLB per fragment,
export). The same archive runs

1. in-process: :func:`fragtrack.steps.archive.run_archive_in_process`, what ``fragtrack run
   --in-process`` calls (no Prefect), before and after the Prefect runs (their mean is the
   baseline: the load of a shared machine drifts);
2. as the archive flow, into a fresh store, either on a local Prefect server (SQLite,
   ``--mode server``; its start is not counted) or in Prefect's ephemeral mode, what
   ``fragtrack run`` does (``--mode ephemeral``: the temporary server's start is counted; its
   database exists already, as it does after a user's first run);
3. as the archive flow again, unchanged (everything cached).

Besides wall times it reports CPU seconds: of this process and its finished children
(in-process work, with its camera worker processes; the Prefect client and the flows' work)
and of the Prefect server process (live, read with psutil). BLAS runs one thread per
caller (``OPENBLAS_NUM_THREADS=1`` unless set): the Prefect path runs tasks in threads, and
several multi-threaded BLAS calls at once on two cores, or next to other load, slowed either
path by up to 4× at random (measured 2026-12-13).

Two more modes measure the archive on two workers against its experiments run one after the
other (in-process, before and after; their mean divided by two is what two workers could do):

* ``--mode dask``: the archive flow on a local Prefect server with every experiment's tasks on
  one ``distributed.LocalCluster`` of two single-threaded worker processes
  (``orchestration.task_runner: dask``, ``dask_address`` the cluster's scheduler);
* ``--mode process-pool``: a Prefect process work pool with two ``prefect worker start
  --limit 1`` workers; every experiment is a flow run of a deployment of the experiment flow
  (each starts a Python process of its own, as a worker does), all submitted at once. Each
  worker being one core's share, a flow run segments in its own process
  (``orchestration.segment_processes: 1``, as on Dask); ``--pool-processes`` leaves the
  default, a segmentation pool of a process per core in every flow run.

Both report the CPU seconds of every process taking part: the workers (with the flow runs
and pools they reaped), this process (the archive flow, Dask's scheduler), the Prefect server.

"One after the other" (``--baseline``) is by default ``fragtrack run --in-process`` of the
whole archive in a process pinned to one core: what one worker does. ``in-process`` runs
:func:`~fragtrack.steps.archive.run_archive_in_process` here on both cores instead: its
segmentation pool already uses the second core, so half of it understates what two workers
could do.

Usage: ``.venv/bin/python -m benchmarks.bench_orchestration [--experiments 26] [--archive DIR]
[--distinct N] [--mode server|ephemeral|dask|process-pool|two-workers] [--baseline
one-core|in-process]`` (``--archive`` keeps the synthesized archive in DIR and reuses it on
the next call; ``--distinct N`` synthesizes N experiments and fills the archive with
hard-linked copies under ids of their own).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import resource
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path


def _archive(folder: Path, args: argparse.Namespace) -> float:
    """Synthesize the archive into ``folder`` unless it is there; returns the seconds spent."""
    from fragtrack.config import SynthConfig
    from fragtrack.io.archive import discover_experiments
    from fragtrack.synth.archive import synthesize_archive

    if folder.is_dir() and len(discover_experiments(folder)) == args.experiments:
        return 0.0
    shutil.rmtree(folder, ignore_errors=True)
    synth = dataclasses.replace(
        SynthConfig(),
        experiments=args.experiments,
        fragments=args.fragments,
        frames=args.frames,
        size_px=args.size,
        seed=11,
        board_views=1,
        sphere_views=1,
        background_frames=3,
    )
    distinct = min(args.distinct or args.experiments, args.experiments)
    start = time.perf_counter()
    synthesize_archive(folder, dataclasses.replace(synth, experiments=distinct))
    _copy_experiments(folder, args.experiments)
    return time.perf_counter() - start


def _copy_experiments(folder: Path, total: int) -> None:
    """Fill the archive up to ``total`` experiments with hard-linked copies of the ones there
    (each under an id of its own): the work of an experiment, not its data, is measured."""
    originals = sorted(p.parent for p in folder.glob("*/experiment.yaml"))
    for index in range(len(originals), total):
        source = originals[index % len(originals)]
        target = folder / f"exp-{index:03d}"
        shutil.copytree(source, target, copy_function=os.link)
        manifest = target / "experiment.yaml"
        text = manifest.read_text()
        manifest.unlink()  # a link: the original keeps its id
        manifest.write_text(text.replace(f"id: {source.name}", f"id: {target.name}", 1))


def _cpu_self() -> float:
    """CPU seconds of this process and of its finished children (the in-process path
    segments the two cameras of a long experiment in two worker processes)."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        usage = resource.getrusage(who)
        total += usage.ru_utime + usage.ru_stime
    return total


def _cpu_children() -> float:
    """CPU seconds of the live child processes (the Prefect server), 0 without psutil."""
    try:
        import psutil
    except ImportError:
        return 0.0
    total = 0.0
    for child in psutil.Process().children(recursive=True):
        try:
            times = child.cpu_times()
        except psutil.Error:
            continue
        total += times.user + times.system
    return total


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=26)
    parser.add_argument("--fragments", type=int, default=2)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--max-concurrent", type=int, default=4)
    parser.add_argument("--archive", type=Path, help="keep (and reuse) the archive here")
    parser.add_argument(
        "--distinct",
        type=int,
        default=0,
        help="synthesize this many experiments and fill the archive with copies (0: all)",
    )
    parser.add_argument(
        "--pool-processes",
        action="store_true",
        help="process-pool mode: each flow run segments in a pool of a process per core (the "
        "default segment_processes), not in its own process",
    )
    parser.add_argument(
        "--baseline-runs",
        type=int,
        choices=(0, 1, 2),
        default=2,
        help="two-worker modes: the sequential run before and after (2), before only (1), or "
        "none (0: no ratio, the CPU split only)",
    )
    parser.add_argument(
        "--baseline",
        choices=("one-core", "in-process"),
        default="one-core",
        help="two-worker modes: what 'one after the other' is (module docstring)",
    )
    parser.add_argument(
        "--mode",
        choices=("server", "ephemeral", "dask", "process-pool", "two-workers"),
        default="server",
        help="two-workers: dask, then process-pool, between the same two sequential runs",
    )
    args = parser.parse_args(argv)
    load = os.getloadavg()
    if args.mode in ("dask", "process-pool", "two-workers"):
        return _two_workers(args, load)
    home = tempfile.mkdtemp(prefix="fragtrack-bench-prefect-")
    _prefect_env(home)

    from prefect.server.api.server import SubprocessASGIServer
    from prefect.testing.utilities import prefect_test_harness

    from flows.archive import archive_flow
    from fragtrack.config import PipelineConfig
    from fragtrack.io.manifest import read_manifest
    from fragtrack.io.store import ArtifactStore
    from fragtrack.steps.archive import run_archive_in_process

    try:
        with tempfile.TemporaryDirectory(prefix="fragtrack-bench-") as tmp:
            root = Path(tmp)
            archive = args.archive or root / "archive"
            synth_s = _archive(archive, args)

            def in_process_run(name: str) -> tuple[float, float]:
                start, cpu = time.perf_counter(), _cpu_self()
                results = run_archive_in_process(
                    archive, ArtifactStore(root / name), PipelineConfig()
                )
                failed = [r for r in results if r.status != "completed"]
                assert not failed, failed
                return time.perf_counter() - start, _cpu_self() - cpu

            # in-process before and after the Prefect runs: the machine's load drifts, the
            # mean of the two is the baseline
            before, cpu_before = in_process_run("store-inprocess-1")

            start = time.perf_counter()
            if args.mode == "server":
                harness = prefect_test_harness(server_startup_timeout=120)
            else:  # create the database once, as a user's first run did, then stop
                ephemeral = SubprocessASGIServer()
                ephemeral.start(timeout=120)
                ephemeral.stop()
                harness = contextlib.nullcontext()
            with harness:
                server = time.perf_counter() - start
                store_url = str(root / "store-prefect")
                start, cpu, cpu_server = time.perf_counter(), _cpu_self(), _cpu_children()
                first = archive_flow(
                    archive_url=str(archive),
                    store_url=store_url,
                    max_concurrent=args.max_concurrent,
                )
                first_s = time.perf_counter() - start
                cpu = _cpu_self() - cpu
                cpu_server = _cpu_children() - cpu_server
                start = time.perf_counter()
                second = archive_flow(
                    archive_url=str(archive),
                    store_url=store_url,
                    max_concurrent=args.max_concurrent,
                )
                second_s = time.perf_counter() - start
                if args.mode == "ephemeral":
                    SubprocessASGIServer().stop()
            after, cpu_after = in_process_run("store-inprocess-2")
            in_process = (before + after) / 2
            cpu_in_process = (cpu_before + cpu_after) / 2
            store = ArtifactStore(store_url)
            manifest = read_manifest(store, "exp-000")
            tasks = len(manifest.entries) - 1  # the run's own entry is no task
    finally:
        shutil.rmtree(home, ignore_errors=True)
    n = args.experiments
    assert first["completed"] == n, first
    assert second["completed"] == n and all(row["cached"] for row in second["results"])
    print(
        f"experiments: {n} ({args.fragments} fragments, {args.frames} frames of "
        f"{args.size}² px), max_concurrent: {args.max_concurrent}, tasks per experiment: "
        f"{tasks}" + (f", synthesized in {synth_s:.1f} s" if synth_s else "")
    )
    print(
        f"in-process:             {in_process:7.2f} s  ({in_process / n:6.3f} s/experiment; "
        f"before {before:.2f} s, after {after:.2f} s)"
    )
    print(
        f"in-process CPU:         {cpu_in_process:7.2f} s  ({cpu_in_process / n:6.3f} s/experiment)"
    )
    if args.mode == "server":
        print(f"prefect server start:   {server:7.2f} s  (once, not counted below)")
    else:
        print(f"ephemeral database:     {server:7.2f} s  (created once, not counted below)")
    print(
        f"prefect first run:      {first_s:7.2f} s  ({first_s / n:6.3f} s/experiment; "
        f"{args.mode} mode)"
    )
    print(
        f"prefect first run CPU:  {cpu + cpu_server:7.2f} s  (this process {cpu:.2f} s, "
        f"server {cpu_server:.2f} s; {(cpu + cpu_server - cpu_in_process) / n:+.3f} s/experiment "
        "against in-process)"
    )
    print(f"prefect rerun (cached): {second_s:7.2f} s  ({second_s / n:6.3f} s/experiment)")
    print(
        f"prefect overhead:       {100 * (first_s - in_process) / in_process:7.1f} %  "
        f"({(first_s - in_process) / n:+.3f} s/experiment wall)"
    )
    print(
        f"prefect CPU overhead:   "
        f"{100 * (cpu + cpu_server - cpu_in_process) / cpu_in_process:7.1f} %"
    )
    print(f"rerun / first run:      {100 * second_s / first_s:7.1f} %")
    print(f"load average at the start: {load[0]:.1f}, at the end: {os.getloadavg()[0]:.1f}")
    return 0


def _prefect_env(home: str) -> None:
    os.environ["PREFECT_HOME"] = home
    os.environ.pop("PREFECT_API_URL", None)
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("DO_NOT_TRACK", "1")
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy is imported


def _tree_cpu() -> dict[str, float]:
    """CPU seconds so far of this process with its reaped children (``here``), of the live
    Prefect server (``server``) and of every other live descendant with its reaped children
    (``workers``: Dask workers, process workers and their flow runs, pools)."""
    import psutil

    cpu = {"here": _cpu_self(), "server": 0.0, "workers": 0.0}
    for child in psutil.Process().children(recursive=True):
        try:
            times = child.cpu_times()
            command = " ".join(child.cmdline())
        except psutil.Error:
            continue
        total = times.user + times.system + times.children_user + times.children_system
        cpu["server" if "uvicorn" in command else "workers"] += total
    return cpu


def _on_dask(
    archive: Path, store_url: str, max_concurrent: int, measure: Callable[[], None] | None = None
) -> dict:
    """The archive flow with every experiment's tasks on one two-worker Dask cluster;
    ``measure()`` is called before the cluster closes."""
    from distributed import LocalCluster

    from flows.archive import archive_flow

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        config = {
            "orchestration": {"task_runner": "dask", "dask_address": cluster.scheduler_address}
        }
        result = archive_flow(
            archive_url=str(archive),
            store_url=store_url,
            config=config,
            max_concurrent=max_concurrent,
        )
        if measure is not None:
            measure()
        return result


async def _deploy_experiment_flow(pool: str) -> str:
    """A process work pool and a deployment of the experiment flow from this checkout."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.actions import WorkPoolCreate
    from prefect.workers.utilities import get_default_base_job_template_for_infrastructure_type

    repo = str(Path(__file__).resolve().parents[1])
    async with get_client() as client:
        template = await get_default_base_job_template_for_infrastructure_type("process")
        await client.create_work_pool(
            WorkPoolCreate(name=pool, type="process", base_job_template=template)
        )
        flow_id = await client.create_flow_from_name("fragtrack-experiment")
        await client.create_deployment(
            flow_id=flow_id,
            name="bench",
            work_pool_name=pool,
            entrypoint="flows/experiment.py:experiment_flow",
            path=repo,
            pull_steps=[{"prefect.deployments.steps.set_working_directory": {"directory": repo}}],
        )
    return "fragtrack-experiment/bench"


async def _run_deployments(deployment: str, runs: list[dict], timeout_s: float) -> list[str]:
    """Submit one flow run per parameter set at once; wait until all are final."""
    import asyncio

    from prefect.client.orchestration import get_client
    from prefect.deployments import run_deployment

    async with get_client() as client:
        submitted = [
            await run_deployment(
                deployment, client=client, parameters=p, timeout=0, as_subflow=False
            )
            for p in runs
        ]
        deadline = time.monotonic() + timeout_s
        while True:
            states = [(await client.read_flow_run(run.id)).state for run in submitted]
            if all(state is not None and state.is_final() for state in states):
                return [state.name for state in states]
            if time.monotonic() > deadline:
                raise AssertionError(f"flow runs not final after {timeout_s} s: {states}")
            await asyncio.sleep(0.5)


def _on_process_pool(
    archive: Path,
    store_url: str,
    log_dir: Path,
    measure: Callable[[], None] | None = None,
    *,
    one_process: bool = True,
) -> dict:
    """Every experiment a flow run on a process work pool served by two workers;
    ``measure()`` is called before the workers stop."""
    import asyncio
    import signal
    import subprocess

    from prefect.settings import PREFECT_API_URL

    from fragtrack.io.archive import discover_experiments

    pool = "bench-process"
    deployment = asyncio.run(_deploy_experiment_flow(pool))
    env = {
        **os.environ,
        "PREFECT_API_URL": str(PREFECT_API_URL.value()),
        "PREFECT_WORKER_QUERY_SECONDS": "1",
        "PREFECT_WORKER_PREFETCH_SECONDS": "5",
    }
    prefect = str(Path(sys.executable).with_name("prefect"))
    workers = [
        subprocess.Popen(
            [prefect, "worker", "start", "--pool", pool, "--type", "process", "--limit", "1"],
            env=env,
            stdout=(log_dir / f"worker-{index}.log").open("wb"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        for index in range(2)
    ]
    try:
        # each worker is one core's share: its flow run segments in its own process, as a
        # Dask worker does (a pool of a process per core in each would double the processes)
        config = {"orchestration": {"segment_processes": 1}} if one_process else None
        runs = [
            {
                "experiment_dir": str(folder),
                "store_url": store_url,
                "experiment_id": folder.name,
                "config": config,
            }
            for folder in discover_experiments(archive)
        ]
        start = time.perf_counter()
        states = asyncio.run(_run_deployments(deployment, runs, timeout_s=3600))
        wall = time.perf_counter() - start
        if measure is not None:
            measure()
    finally:
        for worker in workers:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(worker.pid, signal.SIGTERM)
        for worker in workers:
            try:
                worker.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(worker.pid, signal.SIGKILL)
                worker.wait(timeout=20)
    return {"completed": states.count("Completed"), "states": states, "wall_s": wall}


def _on_one_core(archive: Path, store: Path, log: Path) -> float:
    """``fragtrack run --in-process`` on the archive, pinned to one core (a worker's share)."""
    import subprocess

    core = min(os.sched_getaffinity(0))
    command = [sys.executable, "-m", "fragtrack.cli", "run", str(archive)]
    command += ["--store", str(store), "--in-process", "--quiet"]
    start = time.perf_counter()
    with log.open("wb") as out:
        done = subprocess.run(
            command,
            stdout=out,
            stderr=subprocess.STDOUT,
            preexec_fn=lambda: os.sched_setaffinity(0, {core}),
        )
    wall = time.perf_counter() - start
    assert done.returncode == 0, log.read_text()[-2000:]
    return wall


def _two_workers(args: argparse.Namespace, load: tuple[float, float, float]) -> int:
    """``--mode dask`` and ``--mode process-pool`` (module docstring)."""
    home = tempfile.mkdtemp(prefix="fragtrack-bench-prefect-")
    _prefect_env(home)
    from prefect.testing.utilities import prefect_test_harness

    from fragtrack.config import PipelineConfig
    from fragtrack.io.store import ArtifactStore
    from fragtrack.steps.archive import run_archive_in_process

    try:
        with tempfile.TemporaryDirectory(prefix="fragtrack-bench-") as tmp:
            root = Path(tmp)
            archive = args.archive or root / "archive"
            synth_s = _archive(archive, args)

            def one_after_the_other(name: str) -> float:
                if args.baseline == "one-core":
                    return _on_one_core(archive, root / name, root / f"{name}.log")
                start = time.perf_counter()
                results = run_archive_in_process(
                    archive, ArtifactStore(root / name), PipelineConfig()
                )
                assert all(r.status == "completed" for r in results), results
                return time.perf_counter() - start

            cpu_start = _cpu_self()
            before = one_after_the_other("store-sequential-1") if args.baseline_runs else 0.0
            cpu_sequential = _cpu_self() - cpu_start
            modes = ("dask", "process-pool") if args.mode == "two-workers" else (args.mode,)
            walls, cpus = {}, {}
            for mode in modes:
                store_url = str(root / f"store-{mode}")
                with prefect_test_harness(server_startup_timeout=120):
                    first = _tree_cpu()

                    def measure(mode: str = mode, first: dict = first) -> None:
                        last = _tree_cpu()
                        cpus[mode] = {key: last[key] - first[key] for key in first}

                    start = time.perf_counter()
                    if mode == "dask":
                        result = _on_dask(archive, store_url, args.max_concurrent, measure)
                        walls[mode] = time.perf_counter() - start
                    else:
                        result = _on_process_pool(
                            archive, store_url, root, measure, one_process=not args.pool_processes
                        )
                        walls[mode] = result["wall_s"]
                assert result["completed"] == args.experiments, result
            after = one_after_the_other("store-sequential-2") if args.baseline_runs > 1 else before
    finally:
        shutil.rmtree(home, ignore_errors=True)
    n = args.experiments
    sequential = (before + after) / 2
    print(
        f"experiments: {n} ({args.fragments} fragments, {args.frames} frames of "
        f"{args.size}² px)" + (f", synthesized in {synth_s:.1f} s" if synth_s else "")
    )
    how = (
        "`fragtrack run --in-process` on one core"
        if args.baseline == "one-core"
        else ("in-process, both cores")
    )
    print(
        f"one after the other ({how}): {sequential:7.2f} s (before {before:.2f} s, after "
        f"{after:.2f} s); divided by two: {sequential / 2:.2f} s"
    )
    where = {
        "dask": f"two-worker Dask cluster, max_concurrent {args.max_concurrent}",
        "process-pool": "process work pool, two workers (limit 1 each), one flow run each"
        + (", segmentation pools" if args.pool_processes else ", segment_processes 1"),
    }
    print(f"  CPU of the first: {cpu_sequential:7.1f} s ({cpu_sequential / n:.2f} s/experiment)")
    for mode, wall in walls.items():
        ratio = f", {wall / (sequential / 2):.2f}× the sequential / 2" if sequential else ""
        print(f"{where[mode]}: {wall:7.2f} s{ratio}")
        cpu = cpus.get(mode, {})
        if cpu:
            total = sum(cpu.values())
            print(
                f"  CPU: {total:7.1f} s ({total / n:.2f} s/experiment): workers "
                f"{cpu['workers']:.1f} s, this process {cpu['here']:.1f} s, Prefect server "
                f"{cpu['server']:.1f} s"
            )
    print(f"load average at the start: {load[0]:.1f}, at the end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
