"""``fragtrack run ARCHIVE --store DIR``: every experiment of an archive through every stage.

By default the archive flow runs on Prefect (its ephemeral mode needs no server; with
``PREFECT_API_URL`` set it reports to that server and its dashboard). ``--in-process`` runs the
same library steps in this process, without Prefect, with a progress bar.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from tqdm import tqdm

from fragtrack.config import PipelineConfig, config_to_dict, load_config
from fragtrack.errors import FragtrackError
from fragtrack.io.archive import discover_experiments, open_archive
from fragtrack.io.store import ArtifactStore
from fragtrack.pipeline import check_segmentation, save_tracking, track_experiment
from fragtrack.reconstruction import experiment_report, reconstruct_fragments

NAME = "run"
HELP = "run every experiment of an archive and write the results to a store"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("archive", help="archive folder (every folder with an experiment.yaml)")
    parser.add_argument("--store", required=True, help="artifact store: a folder or an fsspec URL")
    parser.add_argument("--config", type=Path, help="YAML file of settings that differ")
    parser.add_argument(
        "--in-process", action="store_true", help="run without Prefect, in this process"
    )
    parser.add_argument("--max-concurrent", type=int, help="experiments at once (Prefect)")
    parser.add_argument(
        "--maskrcnn",
        type=Path,
        metavar="WEIGHTS",
        help="segment with the Mask R-CNN of this weights file (`fragtrack train-maskrcnn`)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run_in_process(
    archive: str, store: ArtifactStore, config: PipelineConfig, *, quiet: bool = False
) -> list[tuple[str, str]]:
    """Run the archive here; returns ``(experiment, error)`` of every experiment that failed."""
    failed: list[tuple[str, str]] = []
    entries = open_archive(archive)
    for entry in entries:
        if not entry.ok or entry.experiment is None:
            failed.append((str(entry.folder), str(entry.error)))
            continue
        experiment = entry.experiment
        frames = len(experiment.frame_numbers) * min(2, len(experiment.camera_ids))
        try:
            durations: dict[str, float] = {}
            start = time.perf_counter()
            with tqdm(
                total=frames, unit="frame", desc=experiment.id, file=sys.stderr, disable=quiet
            ) as bar:
                result = track_experiment(
                    experiment,
                    config,
                    chunk_size=config.orchestration.frame_chunk,
                    progress=bar.update,
                )
            save_tracking(store, result)
            durations["tracking"] = time.perf_counter() - start
            start = time.perf_counter()
            n_tracks = int(result.tracks["track_id"].nunique()) if len(result.tracks) else 0
            with tqdm(
                total=n_tracks, unit="fragment", desc="shape", file=sys.stderr, disable=quiet
            ) as bar:
                fragments = reconstruct_fragments(store, experiment, config, progress=bar.update)
            durations["shape"] = time.perf_counter() - start
            store.write_text(
                store.experiment(experiment.id).report,
                experiment_report(experiment, fragments, result.problems, durations),
            )
        except FragtrackError as exc:  # one failing experiment never fails the archive run
            failed.append((experiment.id, str(exc)))
            continue
        for problem in result.problems:
            print(f"{experiment.id}: {problem}", file=sys.stderr)
    return failed


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config) if args.config else PipelineConfig()
    if args.max_concurrent is not None:
        config = dataclasses.replace(
            config,
            orchestration=dataclasses.replace(
                config.orchestration, max_concurrent_experiments=args.max_concurrent
            ),
        )
    if args.maskrcnn is not None:
        segmentation = dataclasses.replace(
            config.segmentation,
            method="maskrcnn",
            maskrcnn=dataclasses.replace(
                config.segmentation.maskrcnn, weights=str(args.maskrcnn.resolve())
            ),
        )
        config = dataclasses.replace(config, segmentation=segmentation)
    check_segmentation(config.segmentation)  # a bad weights file stops here, not per experiment
    if args.in_process:
        failed = run_in_process(args.archive, ArtifactStore(args.store), config, quiet=args.quiet)
        for name, error in failed:
            print(f"failed: {name}: {error}")
        print(f"results: {args.store}")
        return 1 if failed else 0

    from flows.archive import archive_flow, archive_path  # Prefect only where a command runs
    from flows.fanout import experiment_listener

    total = len(discover_experiments(archive_path(str(args.archive))))
    with (
        tqdm(
            total=total, unit="experiment", desc="archive", file=sys.stderr, disable=args.quiet
        ) as bar,
        experiment_listener(lambda row: bar.update(1)),
    ):
        summary = archive_flow(
            archive_url=str(args.archive),
            store_url=str(args.store),
            config=config_to_dict(config),
        )
        bar.update(max(total - bar.n, 0))  # experiments refused before they ran
    for row in summary["results"]:
        line = f"{row['experiment_id']}: {row['status']}"
        if row.get("cached"):
            line += " (cached)"
        if row.get("error"):
            line += f": {row['error']}"
        print(line)
    print(
        f"{summary['completed']} of {summary['experiments']} experiments completed; "
        f"results: {args.store}"
    )
    return 1 if summary["failed"] else 0
