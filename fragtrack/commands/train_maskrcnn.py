"""``fragtrack train-maskrcnn ARCHIVE... --out W.pt``: train the fragment Mask R-CNN.

Every experiment below the archive folders that has labels (label images or COCO files in
``annotations/<camera>/``, or a synthetic experiment's ``ground_truth/masks/<camera>/``,
:mod:`fragtrack.io.annotations`) gives training crops from up to ``--frames-per-camera`` of
its labelled frames per camera; the others are listed and skipped, and so is a camera whose
label files cannot be read (the error names the file and field). Use the weights with
``fragtrack run --maskrcnn W.pt`` (or ``segmentation: {method: maskrcnn, maskrcnn: {weights:
W.pt}}`` in the run's YAML).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fragtrack.config import MaskRCNNTrainConfig, PipelineConfig, load_config
from fragtrack.errors import FragtrackError, InputError
from fragtrack.io.archive import discover_experiments, open_experiment
from fragtrack.io.maskrcnn_weights import read_weights, write_weights
from fragtrack.steps.segment import maskrcnn_training_crops

NAME = "train-maskrcnn"
HELP = "train the Mask R-CNN on labelled frames of experiments and write its weights"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = MaskRCNNTrainConfig()
    parser.add_argument("archives", nargs="+", help="archive or experiment folders")
    parser.add_argument("--out", type=Path, required=True, help="weights file to write (.pt)")
    parser.add_argument("--config", type=Path, help="YAML of the run settings (segmentation)")
    parser.add_argument(
        "--init",
        type=Path,
        metavar="WEIGHTS",
        help="start from these weights (fine-tune, e.g. synthetic-trained on your own labels)",
    )
    parser.add_argument("--iterations", type=int, default=defaults.iterations)
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size)
    parser.add_argument("--learning-rate", type=float, default=defaults.learning_rate)
    parser.add_argument("--frames-per-camera", type=int, default=defaults.frames_per_camera)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--threads", type=int, default=defaults.threads, help="torch threads")
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), default=defaults.device)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def loss_reporter(bar: tqdm, every: int = 20) -> Callable[[int, float], None]:
    """A training progress callback: advances ``bar`` and shows the mean loss of the last
    ``every`` iterations."""
    recent: list[float] = []

    def progress(step: int, loss: float) -> None:
        recent.append(loss)
        bar.update(1)
        if step % every == 0:
            bar.set_postfix(loss=f"{np.mean(recent[-every:]):.3f}")

    return progress


def _train_config(args: argparse.Namespace) -> MaskRCNNTrainConfig:
    config = dataclasses.replace(
        MaskRCNNTrainConfig(),
        iterations=args.iterations,
        batch_size=args.batch_size,
        learning_rate=args.learning_rate,
        frames_per_camera=args.frames_per_camera,
        seed=args.seed,
        threads=args.threads,
        device=args.device,
    )
    for name in ("iterations", "batch_size", "frames_per_camera", "threads"):
        if getattr(config, name) < 1:
            raise InputError(
                f"is {getattr(config, name)}", field=name.replace("_", "-"), expected="≥ 1"
            )
    if not config.learning_rate > 0:
        raise InputError(f"is {config.learning_rate}", field="learning-rate", expected="> 0")
    return config


def run(args: argparse.Namespace) -> int:
    import torch

    from fragtrack.segmentation.maskrcnn import (
        build_model,
        network_from_weights,
        train,
        weights_of,
    )

    settings = load_config(args.config) if args.config else PipelineConfig()
    config = _train_config(args)
    start_from = read_weights(args.init) if args.init is not None else None
    torch.set_num_threads(config.threads)
    folders = [folder for archive in args.archives for folder in discover_experiments(archive)]
    crops: list = []
    used: list[str] = []
    for folder in tqdm(folders, desc="labelled frames", file=sys.stderr, disable=args.quiet):
        try:
            experiment = open_experiment(folder)
        except FragtrackError as exc:  # one bad experiment does not stop the training
            print(f"skipped: {folder}: {exc}", file=sys.stderr)
            continue
        frames = 0
        for camera_id in experiment.camera_ids:
            try:
                new, picks = maskrcnn_training_crops(
                    experiment, camera_id, config.frames_per_camera, settings.segmentation
                )
            except FragtrackError as exc:  # nor does a bad label file of one camera
                print(f"skipped: {folder} camera {camera_id}: {exc}", file=sys.stderr)
                continue
            crops.extend(new)
            frames += len(picks)
        if frames:
            used.append(f"{experiment.id} ({frames} frames)")
        else:
            print(f"skipped: {folder}: no label images", file=sys.stderr)
    if not crops:
        raise InputError(
            "hold no labelled frames",
            field="archives",
            expected="experiments with annotations/<camera>/ or ground_truth/masks/<camera>/",
        )
    instances = sum(len(c.masks) for c in crops)
    print(f"{len(crops)} crops with {instances} fragments from {len(used)} experiments")
    if start_from is not None:
        model = network_from_weights(start_from)
        fpn_channels = start_from.fpn_channels
    else:
        model = build_model(config.fpn_channels)
        fpn_channels = config.fpn_channels
    start = time.perf_counter()
    with tqdm(total=config.iterations, desc="training", file=sys.stderr, disable=args.quiet) as bar:
        losses = train(model, crops, config, progress=loss_reporter(bar))
    tail = float(np.mean(losses[-min(50, len(losses)) :]))
    training = {
        "initial_weights": f"{args.init} (sha256 {start_from.digest})" if start_from else "none",
        "experiments": ", ".join(used),
        "crops": len(crops),
        "instances": instances,
        "iterations": config.iterations,
        "batch_size": config.batch_size,
        "learning_rate": config.learning_rate,
        "seed": config.seed,
        "final_loss": tail,
        "seconds": time.perf_counter() - start,
    }
    write_weights(args.out, weights_of(model.cpu(), fpn_channels, training))
    print(f"loss {np.mean(losses[: min(50, len(losses))]):.3f} → {tail:.3f}; weights: {args.out}")
    return 0
