"""``fragtrack demo``: synthesize a small archive and run every stage on it.

The chain a user runs on a real archive: calibrate each experiment's rig from its board and
sphere-target images (``fragtrack calibrate rig``), run the archive on Prefect (ephemeral
mode: no server needed) through segmentation, stereo, tracking and shape (``fragtrack run``),
then compare with the ground truth (``fragtrack evaluate``).
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
from pathlib import Path

from tqdm import tqdm

from fragtrack.config import SynthConfig
from fragtrack.io.archive import discover_experiments

NAME = "demo"
HELP = "synthesize a small archive (3 experiments) and run every stage on it"

DEMO_SYNTH = dataclasses.replace(
    SynthConfig(), experiments=3, fragments=3, frames=60, size_px=512, board_views=8
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", type=Path, default=Path("demo-output"), help="folder for the archive and store"
    )
    parser.add_argument("--seed", type=int, default=DEMO_SYNTH.seed)
    parser.add_argument("--in-process", action="store_true", help="run the stages without Prefect")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from fragtrack.cli import main  # the demo runs the same commands a user would
    from fragtrack.synth.archive import synthesize_archive  # heavy: only when it runs

    out: Path = args.out
    archive = out / "archive"
    store = out / "store"
    for folder in (archive, store):
        if folder.exists():
            shutil.rmtree(folder)
    synth = dataclasses.replace(DEMO_SYNTH, seed=args.seed)
    total = synth.experiments * synth.cameras * synth.frames
    with tqdm(total=total, unit="frame", desc="synth", file=sys.stderr, disable=args.quiet) as bar:
        synthesize_archive(archive, synth, progress=bar.update)

    status = 0
    for folder in discover_experiments(archive):
        print(f"== calibrate rig {folder.name}", flush=True)
        status |= main(["calibrate", "rig", str(folder)])
    print("== run", flush=True)
    run_args = ["run", str(archive), "--store", str(store)]
    status |= main(run_args + (["--in-process"] if args.in_process else []))
    print("== evaluate", flush=True)
    status |= main(["evaluate", "--store", str(store), "--truth", str(archive)])
    print(f"archive: {archive.resolve()}")
    print(
        f"results: {store.resolve()}  (tables, meshes/*.glb, scene.glb, report.html and "
        "report.md per experiment)"
    )
    return status
