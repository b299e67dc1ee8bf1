"""The ``fragtrack`` command: the top floor.

Each sub-command lives in :mod:`fragtrack.commands` as a module with ``NAME``, ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``. This module only dispatches and turns
fragtrack's exceptions into messages and exit codes; it is the one place that prints errors.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from fragtrack import __version__
from fragtrack.errors import FragtrackError, InputError

COMMAND_MODULES = (
    "fragtrack.commands.info",
    "fragtrack.commands.synth",
    "fragtrack.commands.demo",
    "fragtrack.commands.calibrate",
    "fragtrack.commands.run",
    "fragtrack.commands.rerun",
    "fragtrack.commands.evaluate",
    "fragtrack.commands.export",
    "fragtrack.commands.train_maskrcnn",
)

EXIT_INPUT_ERROR = 2
EXIT_FAILURE = 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fragtrack",
        description="3D tracking, shape, volume and mass of impact fragments.",
    )
    parser.add_argument("--version", action="version", version=f"fragtrack {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module_name in COMMAND_MODULES:
        module = importlib.import_module(module_name)
        command = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(command)
        command.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # The temporary Prefect server that a run without PREFECT_API_URL starts would otherwise
    # try to send usage telemetry (and log an error on machines without internet); a user who
    # wants it sets the variable.
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.verbose:  # a progress bar, not a log line per task run (the UI has the logs)
        os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args._run(args) or 0)
    except InputError as exc:
        print(f"fragtrack: error: {exc}", file=sys.stderr)
        return EXIT_INPUT_ERROR
    except FragtrackError as exc:
        print(f"fragtrack: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("fragtrack: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
