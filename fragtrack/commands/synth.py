"""``fragtrack synth OUT``: write an archive of synthetic experiments with ground truth."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import typing
from pathlib import Path

from tqdm import tqdm

from fragtrack.config import Scenario, ShapeKind, SynthConfig

NAME = "synth"
SCENARIOS = typing.get_args(Scenario)
SHAPE_KINDS = typing.get_args(ShapeKind)
HELP = "write synthetic experiments (frames, calibration, targets and ground truth) to OUT"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = SynthConfig()
    parser.add_argument("out", type=Path, help="archive folder to write")
    parser.add_argument("--experiments", type=int, default=defaults.experiments)
    parser.add_argument("--fragments", type=int, default=defaults.fragments)
    parser.add_argument("--scenario", choices=SCENARIOS, default=defaults.scenario)
    parser.add_argument("--frames", type=int, default=defaults.frames)
    parser.add_argument("--size", type=int, default=defaults.size_px, help="image size, px")
    parser.add_argument("--cameras", type=int, choices=(1, 2), default=defaults.cameras)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--bit-depth", type=int, choices=(8, 12, 16), default=defaults.bit_depth)
    parser.add_argument(
        "--shapes",
        type=_shape_kinds,
        default=defaults.shape_kinds,
        help=f"comma-separated shape families, of {','.join(SHAPE_KINDS)} "
        f"(default {','.join(defaults.shape_kinds)})",
    )
    parser.add_argument(
        "--working-distance-mm",
        type=float,
        default=defaults.working_distance_mm,
        help="camera to working point (the lens follows the field of view)",
    )
    parser.add_argument(
        "--field-of-view-mm",
        type=float,
        default=defaults.field_of_view_mm,
        help="width seen at the working distance",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=defaults.workers,
        help="processes rendering frames (results do not depend on it)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _shape_kinds(text: str) -> tuple[str, ...]:
    kinds = tuple(kind.strip() for kind in text.split(",") if kind.strip())
    unknown = [kind for kind in kinds if kind not in SHAPE_KINDS]
    if not kinds or unknown:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected comma-separated names of {', '.join(SHAPE_KINDS)}"
        )
    return kinds


def config_from_args(args: argparse.Namespace) -> SynthConfig:
    """The :class:`SynthConfig` of the command-line arguments."""
    return dataclasses.replace(
        SynthConfig(),
        experiments=args.experiments,
        fragments=args.fragments,
        scenario=args.scenario,
        frames=args.frames,
        size_px=args.size,
        cameras=args.cameras,
        seed=args.seed,
        bit_depth=args.bit_depth,
        shape_kinds=args.shapes,
        working_distance_mm=args.working_distance_mm,
        field_of_view_mm=args.field_of_view_mm,
        workers=args.workers,
    )


def run(args: argparse.Namespace) -> int:
    from fragtrack.synth.archive import synthesize_archive  # heavy: only when it runs

    config = config_from_args(args)
    total = config.experiments * config.cameras * config.frames
    with tqdm(total=total, unit="frame", file=sys.stderr, disable=args.quiet, desc="synth") as bar:
        folders = synthesize_archive(args.out, config, progress=bar.update)
    for folder in folders:
        print(folder)
    return 0
