"""Prefect overhead: an archive of small experiments in-process, on Prefect, and re-run.

The work per experiment is what the experiment flow runs today: digest the folder, validate it
(``open_experiment``, store its description), track it (``fragtrack.pipeline.track_experiment``,
store the four tables), record the manifest entries. The same step functions run in-process
(``tasks.steps.execute_step``) and as the archive flow on a local Prefect test server; then
the unchanged archive runs again (everything cached).

Usage: ``.venv/bin/python -m benchmarks.bench_orchestration [--experiments 26]``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=26)
    parser.add_argument("--max-concurrent", type=int, default=4)
    args = parser.parse_args(argv)
    home = tempfile.mkdtemp(prefix="fragtrack-bench-prefect-")
    os.environ.setdefault("PREFECT_HOME", home)
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("DO_NOT_TRACK", "1")
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")

    from prefect.testing.utilities import prefect_test_harness

    from flows.archive import archive_flow
    from flows.experiment import experiment_id_of
    from fragtrack.config import PipelineConfig
    from fragtrack.io.archive import discover_experiments
    from fragtrack.io.manifest import digest_path
    from fragtrack.io.store import ArtifactStore
    from tasks.steps import execute_step
    from tasks.track import track_step, tracking_config
    from tasks.validate import validate_experiment
    from tests.flows.tiny_archive import write_experiment

    with tempfile.TemporaryDirectory(prefix="fragtrack-bench-") as tmp:
        root = Path(tmp)
        archive = root / "archive"
        for index in range(args.experiments):
            write_experiment(archive / f"exp-{index:03d}", f"exp-{index:03d}")
        folders = discover_experiments(archive)

        store = ArtifactStore(root / "store-inprocess")
        start = time.perf_counter()
        config = tracking_config(PipelineConfig())
        for folder in folders:
            experiment_id = experiment_id_of(folder)
            digests = {"experiment": digest_path(folder)}
            validated = execute_step(
                validate_experiment,
                stage="validate",
                store=store,
                experiment_id=experiment_id,
                input_digests=digests,
                source=str(folder),
                inputs={"experiment_dir": str(folder), "experiment_id": experiment_id},
            )
            execute_step(
                track_step,
                stage="track",
                store=store,
                experiment_id=experiment_id,
                config=config,
                input_digests={**digests, **validated["outputs"]},
                source=str(folder),
                inputs={
                    "experiment_dir": str(folder),
                    "experiment_id": experiment_id,
                    "config": config,
                    "chunk_size": 100,
                },
            )
        in_process = time.perf_counter() - start

        start = time.perf_counter()
        with prefect_test_harness(server_startup_timeout=120):
            server = time.perf_counter() - start
            store_url = str(root / "store-prefect")
            start = time.perf_counter()
            first = archive_flow(
                archive_url=str(archive), store_url=store_url, max_concurrent=args.max_concurrent
            )
            first_s = time.perf_counter() - start
            start = time.perf_counter()
            second = archive_flow(
                archive_url=str(archive), store_url=store_url, max_concurrent=args.max_concurrent
            )
            second_s = time.perf_counter() - start
    assert first["completed"] == second["completed"] == args.experiments
    n = args.experiments
    print(f"experiments: {n}, max_concurrent: {args.max_concurrent}")
    print(
        f"in-process:            {in_process:7.2f} s  ({1000 * in_process / n:6.1f} ms/experiment)"
    )
    print(f"prefect server start:  {server:7.2f} s  (once per session, not counted below)")
    print(f"prefect first run:     {first_s:7.2f} s  ({1000 * first_s / n:6.1f} ms/experiment)")
    print(f"prefect rerun (cached):{second_s:7.2f} s  ({1000 * second_s / n:6.1f} ms/experiment)")
    overhead = (first_s - in_process) / n
    print(f"prefect overhead:      {1000 * overhead:7.1f} ms/experiment")
    print(f"rerun / first run:     {100 * second_s / first_s:7.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
