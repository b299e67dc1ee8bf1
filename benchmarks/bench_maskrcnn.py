"""Train the fragment Mask R-CNN on synthetic frames and score it against background subtraction.

Training frames come from synthetic experiment plans (:mod:`fragtrack.synth`, 5 fragments,
1024² with sensor noise), rendered in memory: ``--train-plans`` plans cycling through the
``overlap``, ``shadow``, ``dust`` and ``clean`` scenarios, each with its rig, bit depth and
shape family drawn by :func:`varied_config`, ``--frames`` evenly spaced frames of each camera
(kept in ``--crops-cache`` for the next run). Crops and targets are those of
:func:`fragtrack.segmentation.maskrcnn.training_crops` (the true instance masks of the
renderer). Held-out plans (other seeds) of the ``overlap``,
``shadow``, ``dust`` and ``clean`` scenarios are then segmented by each method, frame by frame,
and every detection's contour is filled (a pixel whose centre lies inside) and matched to the
true visible masks (Hungarian on IoU, a match needs IoU ≥ 0.5): precision, recall and mean
IoU per scenario and method, for the fragments of ≥ 20 px visible area (and how many of the
missed ones touch another fragment in the view); next to them the
paper's mask and box AP@0.5 and AP@[.5:.95] (``pycocotools``,
:mod:`fragtrack.segmentation.average_precision`; smaller fragments are crowd regions there).

The test plans are on the generator's default rig and shapes, or (``--test-rig unseen``) on
:func:`unseen_config`'s rig, bit depth and shape families, none of which training saw; each
method's time per frame is printed too.

Run: ``.venv/bin/python -m benchmarks.bench_maskrcnn [--weights W.pt] [--iterations N]
[--train-plans P] [--test-plans Q] [--skip-train] [--test-rig unseen]
[--init W0.pt --train-seed S]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import torch
from scipy.optimize import linear_sum_assignment
from tqdm import tqdm

from fragtrack.commands.train_maskrcnn import loss_reporter
from fragtrack.config import MaskRCNNConfig, MaskRCNNTrainConfig, SegmentationConfig, SynthConfig
from fragtrack.errors import GeometryError
from fragtrack.io.maskrcnn_weights import read_weights, write_weights
from fragtrack.segmentation import build_background
from fragtrack.segmentation.auto import segment_frame_auto
from fragtrack.segmentation.average_precision import average_precision, contour_mask
from fragtrack.segmentation.background import BackgroundModel, segment_frame
from fragtrack.segmentation.maskrcnn import (
    TrainingCrop,
    build_model,
    network_from_weights,
    segment_frame_maskrcnn,
    train,
    training_crops,
    weights_of,
)
from fragtrack.synth.experiment import plan_experiment, render_background, render_frame

_SCENARIOS = ("overlap", "shadow", "dust", "clean")
_TRAIN_SCENARIOS = ("overlap", "shadow", "dust", "clean")
_TRAIN_SHAPES = ("voronoi_cell", "rock", "lumpy", "shard")
"""Training shape families; ``flake`` and ``concave`` are kept for testing on unseen shapes."""
_MIN_AREA_PX = 20
_TRAIN_SEED = 50_000
_TEST_SEED = 70_000


def _frames(plan_frames: int, count: int, offset: int) -> list[int]:
    step = plan_frames / count
    return [int(step * i + offset % max(1, int(step))) for i in range(count)]


def varied_config(seed: int, scenario: str) -> SynthConfig:
    """A training plan's settings: the rig, bit depth and shape family drawn from ``seed``, so
    that the network does not learn one working distance, lens or sensor."""
    rng = np.random.default_rng(seed)
    field_of_view = float(rng.uniform(90.0, 200.0))
    volume_scale = (field_of_view / SynthConfig().field_of_view_mm) ** 3
    return SynthConfig(
        fragments=5,
        frames=500,
        size_px=1024,
        scenario=scenario,
        bit_depth=int(rng.choice([8, 12, 16])),
        working_distance_mm=float(rng.uniform(250.0, 700.0)),
        field_of_view_mm=field_of_view,
        volume_range_mm3=(100.0 * volume_scale, 20_000.0 * volume_scale),
        shape_kinds=(str(rng.choice(_TRAIN_SHAPES)),),
    )


def _views(seed: int, scenario: str, frames: int, config: SynthConfig | None = None):  # type: ignore[no-untyped-def]
    """(plan, camera_id, background model, [rendered frames])."""
    if config is None:
        config = SynthConfig(fragments=5, frames=500, size_px=1024, scenario=scenario)
    for attempt in range(5):  # a draw whose fragments do not fit is drawn again, a seed apart
        try:
            plan = plan_experiment(f"m{seed}", config, seed + 1_000_000 * attempt)
            break
        except GeometryError:
            if attempt == 4:
                raise
    for camera in plan.rig.cameras:
        background = np.stack([render_background(plan, camera.camera_id, i) for i in range(4)])
        model = build_background(background, bit_depth=plan.config.bit_depth)
        rendered = [render_frame(plan, camera.camera_id, f) for f in _frames(500, frames, seed)]
        yield plan, camera.camera_id, model, rendered


def _varied_views(seed: int, scenario: str, frames: int):  # type: ignore[no-untyped-def]
    """:func:`_views` of a varied plan; a draw whose fragments do not fit its working volume
    is drawn again (the rig and shapes only; the plan's seed stays)."""
    for attempt in range(5):
        synth = varied_config(seed + 1_000_000 * attempt, scenario)
        try:
            plan_experiment(f"m{seed}", synth, seed)
        except GeometryError:
            continue
        yield from _views(seed, scenario, frames, synth)
        return
    raise GeometryError(f"no varied plan of seed {seed} fits its working volume")


def build_crops(
    plans: int,
    frames: int,
    config: MaskRCNNConfig,
    first_seed: int = _TRAIN_SEED,
    scenarios: tuple[str, ...] = _TRAIN_SCENARIOS,
) -> tuple[list, dict]:
    crops, counts = [], {s: 0 for s in scenarios}
    for i in tqdm(range(plans), desc="training plans"):
        scenario = scenarios[i % len(scenarios)]
        for _, _, model, rendered in _varied_views(first_seed + i, scenario, frames):
            for r in rendered:
                new = training_crops(r.image, r.mask, model, SegmentationConfig(), config)
                counts[scenario] += len(new)
                crops.extend(new)
    return crops, counts


def cached_crops(
    cache: Path | None,
    plans: int,
    frames: int,
    config: MaskRCNNConfig,
    first_seed: int,
    scenarios: tuple[str, ...],
) -> tuple[list, dict]:
    """:func:`build_crops`, kept in ``cache`` (a torch file of tensors only) and read back
    from it when it was made with the same arguments."""
    key = {"plans": plans, "frames": frames, "seed": first_seed, "scenarios": list(scenarios)}
    if cache is not None and cache.is_file():
        saved = torch.load(cache, weights_only=True)
        if saved["key"] == key:
            crops = [TrainingCrop(*parts) for parts in saved["crops"]]
            return crops, saved["counts"]
    crops, counts = build_crops(plans, frames, config, first_seed, scenarios)
    if cache is not None:
        payload = {
            "key": key,
            "counts": counts,
            "crops": [(c.image, c.masks, c.boxes) for c in crops],
        }
        torch.save(payload, cache)
    return crops, counts


Segmenter = Callable[[np.ndarray, BackgroundModel], list[dict]]
"""A method under test: (frame, background model) → the frame's detection rows."""


def score_frame(rows: list[dict], truth: np.ndarray) -> tuple[int, int, int, list[float]]:
    """(true positives, detections, true fragments, IoUs of the matches)."""
    ids = [int(k) for k in np.unique(truth) if k > 0 and np.count_nonzero(truth == k) >= 20]
    masks = [truth == k for k in ids]
    shapes = [contour_mask(r["contour_uv_px"], truth.shape) for r in rows]
    # detections on fragments too small to count are neither right nor wrong
    small = truth > 0
    for k in ids:
        small &= truth != k
    kept = [s for s in shapes if not (s.any() and np.count_nonzero(s & small) > 0.5 * s.sum())]
    if not ids or not kept:
        return 0, len(kept), len(ids), []
    iou = np.zeros((len(kept), len(ids)))
    for i, s in enumerate(kept):
        for j, m in enumerate(masks):
            inter = np.count_nonzero(s & m)
            if inter:
                iou[i, j] = inter / np.count_nonzero(s | m)
    r, c = linear_sum_assignment(-iou)
    good = iou[r, c] >= 0.5
    return int(good.sum()), len(kept), len(ids), list(iou[r, c][good])


def missed_fragments(rows: list[dict], truth: np.ndarray) -> dict[int, bool]:
    """The true fragments (of ≥ 20 px) that no detection matches at IoU ≥ 0.5, each with
    whether its visible pixels touch another fragment's in the view (an overlap)."""
    ids = [int(k) for k in np.unique(truth) if k > 0 and np.count_nonzero(truth == k) >= 20]
    shapes = [contour_mask(r["contour_uv_px"], truth.shape) for r in rows]
    missed = {}
    for k in ids:
        mask = truth == k
        best = max(
            (np.count_nonzero(s & mask) / np.count_nonzero(s | mask) for s in shapes),
            default=0.0,
        )
        if best < 0.5:
            ring = cv2.dilate(mask.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool) & ~mask
            missed[k] = bool(np.any(truth[ring] > 0))
    return missed


def unseen_config(scenario: str) -> SynthConfig:
    """Test plans on what training never saw: a 900 mm rig with a 220 mm field of view (training
    drew 250–700 mm and 90–200 mm), 8-bit frames and the flake and concave shape families."""
    field_of_view = 220.0
    volume_scale = (field_of_view / SynthConfig().field_of_view_mm) ** 3
    return SynthConfig(
        fragments=5,
        frames=500,
        size_px=1024,
        scenario=scenario,
        bit_depth=8,
        working_distance_mm=900.0,
        field_of_view_mm=field_of_view,
        volume_range_mm3=(100.0 * volume_scale, 20_000.0 * volume_scale),
        shape_kinds=("flake", "concave"),
    )


def evaluate(
    methods: Mapping[str, Segmenter],
    plans: int,
    frames: int,
    scenarios: tuple[str, ...],
    test_config: Callable[[str], SynthConfig] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Each method on held-out frames of each scenario (the generator's default rig and shapes,
    or ``test_config(scenario)``).

    Returns
    -------
    counts : DataFrame
        One row per scenario, method, camera and frame: true positives, detections, true
        fragments and the sum of the matches' IoU (:func:`score_frame`).
    ap : DataFrame
        One row per scenario and method: mask and box AP@0.5 and AP@[.5:.95] over its frames.
    """
    rows, ap_rows = [], []
    for scenario in scenarios:
        truth: dict[tuple, np.ndarray] = {}
        found: dict[str, dict[tuple, list[dict]]] = {method: {} for method in methods}
        for i in tqdm(range(plans), desc=f"test {scenario}"):
            synth = test_config(scenario) if test_config is not None else None
            for _, camera_id, model, rendered in _views(_TEST_SEED + i, scenario, frames, synth):
                for n, r in enumerate(rendered):
                    key = (i, camera_id, n)
                    truth[key] = r.mask.astype(np.uint16)
                    for method, segment in methods.items():
                        start = time.perf_counter()
                        found[method][key] = segment(r.image, model)
                        seconds = time.perf_counter() - start
                        tp, n_det, n_true, ious = score_frame(found[method][key], r.mask)
                        missed = missed_fragments(found[method][key], r.mask)
                        rows.append(
                            {
                                "scenario": scenario,
                                "method": method,
                                "camera_id": camera_id,
                                "tp": tp,
                                "detections": n_det,
                                "fragments": n_true,
                                "iou_sum": float(np.sum(ious)),
                                "missed_touching": sum(missed.values()),
                                "missed_alone": len(missed) - sum(missed.values()),
                                "seconds": seconds,
                            }
                        )
        for method, detections in found.items():
            ap = average_precision(detections, truth, min_area_px=_MIN_AREA_PX)
            ap_rows.append(
                {
                    "scenario": scenario,
                    "method": method,
                    "mask_ap50": ap.mask_ap50,
                    "mask_ap": ap.mask_ap,
                    "box_ap50": ap.box_ap50,
                    "box_ap": ap.box_ap,
                }
            )
    return pd.DataFrame(rows), pd.DataFrame(ap_rows)


def summarize(counts: pd.DataFrame, ap: pd.DataFrame) -> pd.DataFrame:
    """Precision, recall, mean IoU and the four APs per scenario and method."""
    summary = counts.groupby(["scenario", "method"]).sum(numeric_only=True)
    summary["precision"] = summary.tp / summary.detections
    summary["recall"] = summary.tp / summary.fragments
    summary["mean_iou"] = summary.iou_sum / summary.tp
    frames = counts.groupby(["scenario", "method"]).size()
    summary["ms_per_frame"] = 1000.0 * summary.seconds / frames
    summary = summary.join(ap.set_index(["scenario", "method"]))
    columns = ["fragments", "detections", "tp", "precision", "recall", "mean_iou"]
    tail = ["mask_ap50", "mask_ap", "box_ap50", "box_ap", "ms_per_frame"]
    return summary[[*columns, *tail, "missed_touching", "missed_alone"]]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--weights",
        default=str(Path(tempfile.gettempdir()) / "fragtrack-bench-maskrcnn.pt"),
        help="weights file to write (or to read with --skip-train)",
    )
    parser.add_argument("--iterations", type=int, default=1500)
    parser.add_argument("--train-plans", type=int, default=24)
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--test-plans", type=int, default=3)
    parser.add_argument("--test-frames", type=int, default=10)
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (more than the free cores thrash)"
    )
    parser.add_argument("--skip-train", action="store_true")
    parser.add_argument("--init", help="continue training these weights")
    parser.add_argument("--learning-rate", type=float, default=MaskRCNNTrainConfig().learning_rate)
    parser.add_argument("--train-seed", type=int, default=_TRAIN_SEED)
    parser.add_argument("--score", type=float, default=MaskRCNNConfig().score)
    parser.add_argument("--scenarios", default=",".join(_SCENARIOS))
    parser.add_argument(
        "--methods",
        default="background,maskrcnn,auto",
        help="of background, maskrcnn, auto, sheets (background subtraction with cast shadows "
        "taken out: segmentation.remove_sheets), auto+sheets",
    )
    parser.add_argument("--train-scenarios", default=",".join(_TRAIN_SCENARIOS))
    parser.add_argument(
        "--test-rig",
        choices=("default", "unseen"),
        default="default",
        help="test on the generator's default rig and shapes, or on unseen_config's",
    )
    parser.add_argument("--crops-cache", type=Path, help="keep the training crops in this file")
    parser.add_argument("--max-crop-px", type=int, default=MaskRCNNTrainConfig().max_crop_px)
    parser.add_argument(
        "--random-window-fraction",
        type=float,
        default=MaskRCNNTrainConfig().random_window_fraction,
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    config = replace(MaskRCNNConfig(), score=args.score)
    if not args.skip_train:
        start = time.time()
        if args.train_seed + args.train_plans > _TEST_SEED:
            parser.error("training seeds would reach the test seeds")
        crops, counts = cached_crops(
            args.crops_cache,
            args.train_plans,
            args.frames,
            config,
            args.train_seed,
            tuple(args.train_scenarios.split(",")),
        )
        print(
            f"{len(crops)} crops ({counts}), {sum(len(c.masks) for c in crops)} instances, "
            f"{time.time() - start:.0f} s"
        )
        train_config = MaskRCNNTrainConfig(
            iterations=args.iterations,
            learning_rate=args.learning_rate,
            max_crop_px=args.max_crop_px,
            random_window_fraction=args.random_window_fraction,
        )
        if args.init:
            earlier = read_weights(args.init)
            model = network_from_weights(earlier)
        else:
            model = build_model(train_config.fpn_channels)
        start = time.time()
        with tqdm(total=args.iterations, desc="training") as bar:
            losses = train(model, crops, train_config, progress=loss_reporter(bar))
        print(
            f"trained {args.iterations} iterations in {time.time() - start:.0f} s; "
            f"loss first 50 {np.mean(losses[:50]):.3f}, last 50 {np.mean(losses[-50:]):.3f}"
        )
        training = {
            "source": "synthetic plans (benchmarks.bench_maskrcnn.varied_config)",
            "scenarios": args.train_scenarios,
            "initial_weights": f"{args.init} (sha256 {earlier.digest})" if args.init else "none",
            "plans": args.train_plans,
            "seed_first": args.train_seed,
            "frames_per_camera": args.frames,
            "crops": len(crops),
            "iterations": args.iterations,
            "max_crop_px": args.max_crop_px,
            "random_window_fraction": args.random_window_fraction,
            "learning_rate": args.learning_rate,
            "command": "python -m benchmarks.bench_maskrcnn " + " ".join(sys.argv[1:]),
            "training_s": round(time.time() - start),
            "final_loss": float(np.mean(losses[-50:])),
        }
        write_weights(
            args.weights, weights_of(model, train_config.fpn_channels, training), half=True
        )
    network = network_from_weights(read_weights(args.weights))
    segmentation = SegmentationConfig()
    without_sheets = replace(segmentation, remove_sheets=True)
    methods: dict[str, Segmenter] = {
        "background": lambda image, model: segment_frame(image, model, segmentation),
        "maskrcnn": lambda image, model: segment_frame_maskrcnn(
            image, model, network, segmentation, config
        ),
        "auto": lambda image, model: segment_frame_auto(
            image, model, network, segmentation, config
        ),
        "sheets": lambda image, model: segment_frame(image, model, without_sheets),
        "auto+sheets": lambda image, model: segment_frame_auto(
            image, model, network, without_sheets, config
        ),
    }
    methods = {name: methods[name] for name in args.methods.split(",")}
    start = time.time()
    scenarios = tuple(args.scenarios.split(","))
    test_config = unseen_config if args.test_rig == "unseen" else None
    counts, ap = evaluate(methods, args.test_plans, args.test_frames, scenarios, test_config)
    print(f"evaluated in {time.time() - start:.0f} s")
    with pd.option_context("display.width", 200, "display.max_columns", 24):
        print(summarize(counts, ap).round(4))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
