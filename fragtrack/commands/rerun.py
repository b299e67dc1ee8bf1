"""``fragtrack rerun STORE``: run again what a store's manifests record as failed or partial.

Each experiment reruns with the settings its run recorded (the Mask R-CNN weights, a
``--config`` file's values): to change a setting, start a new ``fragtrack run`` with it. Units
whose entries are fresh come from the store, so only what failed, and what reads it, runs.
A path that is not a fragtrack store is refused, never created.
Exit codes: :mod:`fragtrack.commands.outcome`.
"""

from __future__ import annotations

import argparse

from fragtrack.commands.outcome import exit_code, result_lines, run_here
from fragtrack.commands.prefect_run import call_flow, quiet_run_logs, run_guarded
from fragtrack.config import PipelineConfig
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import rerun_jobs

NAME = "rerun"
HELP = "rerun the experiments and fragments of a store that failed, with their recorded settings"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("store", help="artifact store of earlier runs (folder or fsspec URL)")
    parser.add_argument(
        "--failed",
        action="store_true",
        default=True,
        help="only what failed or is partial (the default; finished work comes from the store)",
    )
    parser.add_argument(
        "--all", dest="failed", action="store_false", help="every experiment in the store"
    )
    parser.add_argument(
        "--include-unfinished",
        action="store_true",
        help="also entries left running or pending by a crashed worker",
    )
    parser.add_argument(
        "--in-process", action="store_true", help="run without Prefect, in this process"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    store = ArtifactStore(args.store, create=False)
    jobs, unknown = rerun_jobs(
        store, failed_only=args.failed, include_unfinished=args.include_unfinished
    )
    if args.in_process or not jobs:
        outcome = run_guarded(
            lambda: run_here(
                jobs, unknown, store, PipelineConfig(), archive=None, quiet=args.quiet
            ),
            store=store.url,
        )
    else:
        from flows.rerun import rerun_flow  # Prefect only where a command runs on it

        quiet_run_logs(verbose=getattr(args, "verbose", False))

        state = call_flow(
            lambda: rerun_flow(
                store_url=str(args.store),
                failed_only=args.failed,
                include_unfinished=args.include_unfinished,
                return_state=True,
            ),
            store=str(args.store),
        )
        outcome = state.result()
    for line in result_lines(outcome, store):
        print(line)
    return exit_code(outcome)
