"""``fragtrack run ARCHIVE --store DIR``: every experiment of an archive through every stage.

By default the archive flow runs on Prefect (without ``PREFECT_API_URL`` on a temporary
server that ends with the command; with it, on that server and its dashboard). ``--in-process`` runs
the same steps in this process, without Prefect, with progress bars. Either way the store,
manifest and cache are the same, so one can continue what the other began. An archive whose
experiments are all fresh is answered from the store, with no server started.
Exit codes: :mod:`fragtrack.commands.outcome`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from tqdm import tqdm

from fragtrack.commands.outcome import exit_code, result_lines, run_here
from fragtrack.commands.prefect_run import call_flow, quiet_run_logs, run_guarded
from fragtrack.config import PipelineConfig, config_to_dict, load_config
from fragtrack.errors import InputError
from fragtrack.io.maskrcnn_weights import DEFAULT as DEFAULT_WEIGHTS
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import archive_jobs, fresh_results, summary
from fragtrack.steps.segment import check_segmentation

NAME = "run"
HELP = "run every experiment of an archive and write the results to a store"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("archive", help="archive folder (every folder with an experiment.yaml)")
    parser.add_argument("--store", required=True, help="artifact store: a folder or an fsspec URL")
    parser.add_argument("--config", type=Path, help="YAML file of settings that differ")
    parser.add_argument(
        "--in-process", action="store_true", help="run without Prefect, in this process"
    )
    parser.add_argument(
        "--max-concurrent", type=positive_int, help="experiments at once (Prefect), at least 1"
    )
    parser.add_argument(
        "--maskrcnn",
        metavar="WEIGHTS",
        help="segment with the Mask R-CNN of this weights file (`fragtrack train-maskrcnn`), "
        "or 'default' for the shipped weights",
    )
    parser.add_argument(
        "--segmentation",
        choices=("background", "maskrcnn", "auto"),
        help="segmentation method (default: the settings'; --maskrcnn alone means maskrcnn)",
    )
    parser.add_argument(
        "--remove-shadows",
        action="store_true",
        help="take cast shadows out of the foreground (segmentation.remove_sheets)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def positive_int(text: str) -> int:
    """An argparse type: an integer of at least 1 (else a usage error, exit code 2)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"is {value}; expected at least 1")
    return value


def settings_of(args: argparse.Namespace) -> PipelineConfig:
    """The run's settings: defaults, the YAML file, then the options."""
    config = load_config(args.config) if args.config else PipelineConfig()
    if args.max_concurrent is not None:
        if args.max_concurrent < 1:
            raise InputError(
                f"is {args.max_concurrent}", field="--max-concurrent", expected="at least 1"
            )
        config = dataclasses.replace(
            config,
            orchestration=dataclasses.replace(
                config.orchestration, max_concurrent_experiments=args.max_concurrent
            ),
        )
    segmentation = config.segmentation
    if args.maskrcnn is not None:
        weights = (
            DEFAULT_WEIGHTS
            if args.maskrcnn == DEFAULT_WEIGHTS
            else str(Path(args.maskrcnn).expanduser().resolve())
        )
        segmentation = dataclasses.replace(
            segmentation,
            method="maskrcnn",
            maskrcnn=dataclasses.replace(segmentation.maskrcnn, weights=weights),
        )
    if args.segmentation is not None:
        segmentation = dataclasses.replace(segmentation, method=args.segmentation)
    if args.remove_shadows:
        segmentation = dataclasses.replace(segmentation, remove_sheets=True)
    config = dataclasses.replace(config, segmentation=segmentation)
    check_segmentation(config.segmentation)  # a bad weights file stops here, not per experiment
    return config


def run(args: argparse.Namespace) -> int:
    settings = settings_of(args)
    store = ArtifactStore(args.store)
    jobs, refused = archive_jobs(args.archive, store)
    if not jobs and not refused:
        raise InputError("holds no experiment", path=args.archive, expected="experiment.yaml")
    fresh = fresh_results(jobs, store, settings)
    if len(fresh) == len(jobs) and not refused:  # nothing to do: no server, no flow
        outcome = summary(str(args.archive), store.url, list(fresh.values()))
    elif args.in_process:
        outcome = run_guarded(
            lambda: run_here(
                jobs,
                refused,
                store,
                settings,
                archive=str(args.archive),
                quiet=args.quiet,
                fresh=fresh,
            ),
            store=store.url,
        )
    else:
        outcome = _on_prefect(args, settings, len(jobs) + len(refused))
    for line in result_lines(outcome, store):
        print(line)
    return exit_code(outcome)


def _on_prefect(args: argparse.Namespace, settings: PipelineConfig, total: int) -> dict:
    from flows.archive import archive_flow  # Prefect only where a command runs on it
    from flows.fanout import experiment_listener

    quiet_run_logs(verbose=getattr(args, "verbose", False))

    with (
        tqdm(
            total=total, unit="experiment", desc="archive", file=sys.stderr, disable=args.quiet
        ) as bar,
        experiment_listener(lambda _: bar.update(1)),
    ):
        state = call_flow(
            lambda: archive_flow(
                archive_url=str(args.archive),
                store_url=str(args.store),
                config=config_to_dict(settings),
                max_concurrent=args.max_concurrent,
                return_state=True,
            ),
            store=str(args.store),
        )
    return state.result()
