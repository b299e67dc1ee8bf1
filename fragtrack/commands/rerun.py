"""``fragtrack rerun STORE [--failed]``: run again what the store's manifests record as failed."""

from __future__ import annotations

import argparse

NAME = "rerun"
HELP = "rerun the experiments and fragments of a store that failed (Prefect)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("store", help="artifact store of earlier runs (folder or fsspec URL)")
    parser.add_argument(
        "--failed",
        action="store_true",
        default=True,
        help="only what failed (the default; finished work comes from the cache)",
    )
    parser.add_argument(
        "--all", dest="failed", action="store_false", help="every experiment in the store"
    )
    parser.add_argument(
        "--include-unfinished",
        action="store_true",
        help="also entries left running or pending by a crashed worker",
    )


def run(args: argparse.Namespace) -> int:
    from flows.rerun import rerun_flow  # Prefect only where a command runs on it

    summary = rerun_flow(
        store_url=str(args.store),
        failed_only=args.failed,
        include_unfinished=args.include_unfinished,
    )
    for row in summary["results"]:
        line = f"{row['experiment_id']}: {row['status']}"
        if row.get("error"):
            line += f": {row['error']}"
        print(line)
    print(f"{summary['completed']} of {summary['experiments']} rerun experiments completed")
    return 1 if summary["failed"] else 0
