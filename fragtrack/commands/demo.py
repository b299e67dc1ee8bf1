"""``fragtrack demo``: synthesize a small archive and run every stage on it."""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
from pathlib import Path

from tqdm import tqdm

from fragtrack.config import PipelineConfig, SynthConfig
from fragtrack.io.archive import open_archive
from fragtrack.io.store import ArtifactStore
from fragtrack.pipeline import save_tracking, track_experiment
from fragtrack.synth.archive import synthesize_archive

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
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    archive = out / "archive"
    store_dir = out / "store"
    for folder in (archive, store_dir):
        if folder.exists():
            shutil.rmtree(folder)
    synth = dataclasses.replace(DEMO_SYNTH, seed=args.seed)
    total = synth.experiments * synth.cameras * synth.frames
    with tqdm(total=total, unit="frame", desc="synth", file=sys.stderr, disable=args.quiet) as bar:
        synthesize_archive(archive, synth, progress=bar.update)

    store = ArtifactStore(str(store_dir))
    config = PipelineConfig()
    failed = []
    entries = open_archive(archive)
    for entry in entries:
        if not entry.ok:
            failed.append(f"{entry.folder}: {entry.error}")
            continue
        experiment = entry.experiment
        assert experiment is not None
        frames = len(experiment.frame_numbers) * len(experiment.camera_ids)
        with tqdm(
            total=frames, unit="frame", desc=experiment.id, file=sys.stderr, disable=args.quiet
        ) as bar:
            result = track_experiment(experiment, config, progress=bar.update)
        save_tracking(store, result)
        for problem in result.problems:
            print(f"{experiment.id}: {problem}", file=sys.stderr)
    print(f"archive: {archive.resolve()}")
    print(f"results: {store_dir.resolve()}")
    for line in failed:
        print(f"failed: {line}")
    return 1 if failed else 0
