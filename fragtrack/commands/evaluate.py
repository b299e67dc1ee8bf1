"""``fragtrack evaluate --store DIR --truth ARCHIVE``: a run's results against ground truth.

Where the truth archive holds true instance label images (``ground_truth/masks/<camera>/``),
the stored detections of those frames also get the mask and box AP of the paper
(``mask_ap50``, ``mask_ap``, ``box_ap50``, ``box_ap`` in each experiment's ``detection``, and
over the frames of all experiments together in the overall one).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np
import pandas as pd
import trimesh

from fragtrack.errors import ArchiveError, StoreError
from fragtrack.evaluate import (
    DetectionCounts,
    detection_counts,
    detection_frames,
    evaluate_tracking,
    mesh_agreement,
    mot_summary,
    quaternion_to_rotation,
    shape_pairs,
    summarize_fragments,
)
from fragtrack.io.annotations import LabelImages, truth_masks
from fragtrack.io.archive import discover_experiments, open_experiment
from fragtrack.io.experiment import Experiment
from fragtrack.io.ground_truth import GroundTruth, read_ground_truth
from fragtrack.io.meshes import mesh_from_glb
from fragtrack.io.store import ArtifactStore
from fragtrack.schema import DETECTIONS, FRAGMENTS, TRACKS
from fragtrack.segmentation.average_precision import FrameAnnotations, score
from fragtrack.shape.metrics import volume_scores

NAME = "evaluate"
HELP = "compare the results in a store with the ground truth of a synthetic archive"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--store", required=True, help="artifact store of the run (folder or URL)")
    parser.add_argument("--truth", required=True, help="the synthetic archive the run read")
    parser.add_argument("--min-area-px", type=float, default=20.0, help="smallest counted area")
    parser.add_argument("--json", action="store_true", help="print JSON")


def _detection_block(counts: list[DetectionCounts]) -> dict[str, Any]:
    tp = sum(c.true_positives for c in counts)
    detections = sum(c.detections for c in counts)
    truths = sum(c.truths for c in counts)
    return {
        "precision": tp / detections if detections else math.nan,
        "recall": tp / truths if truths else math.nan,
        "per_camera": {
            c.camera_id: {"precision": c.precision, "recall": c.recall}
            for c in _pooled_by_camera(counts)
        },
    }


def _pooled_by_camera(counts: list[DetectionCounts]) -> list[DetectionCounts]:
    """One DetectionCounts per camera, summed over experiments (in first-seen order)."""
    pooled: dict[str, list[int]] = {}
    for c in counts:
        total = pooled.setdefault(c.camera_id, [0, 0, 0])
        total[0] += c.true_positives
        total[1] += c.detections
        total[2] += c.truths
    return [DetectionCounts(camera_id, *totals) for camera_id, totals in pooled.items()]


def _true_label_images(experiment: Experiment) -> LabelImages:
    """The true label images of the experiment's frames (none without ``ground_truth/masks``)."""
    paths, shapes = {}, {}
    frames = set(experiment.frame_numbers)
    for camera_id in experiment.camera_ids:
        masks = {
            n: path for n, path in truth_masks(experiment.folder, camera_id).items() if n in frames
        }
        if masks:
            shapes[camera_id] = experiment.frames(camera_id).read(next(iter(masks))).shape[:2]
            paths.update({(camera_id, n): path for n, path in masks.items()})
    return LabelImages(paths, shapes)


def _average_precision_block(*parts: FrameAnnotations) -> dict[str, Any]:
    ap = score(*parts)
    return {
        "mask_ap50": ap.mask_ap50,
        "mask_ap": ap.mask_ap,
        "box_ap50": ap.box_ap50,
        "box_ap": ap.box_ap,
        "ap_frames": ap.frames,
        "ap_fragments": ap.fragments,
    }


def _tracking_block(mot: pd.Series, fragments: pd.DataFrame) -> dict[str, Any]:
    block = {
        "mota": float(mot["mota"]),
        "idf1": float(mot["idf1"]),
        "id_switches": int(mot["num_switches"]),
    }
    block.update(summarize_fragments(fragments))
    return block


def _shape_rows(
    store: ArtifactStore, experiment_id: str, truth: GroundTruth, tracks: pd.DataFrame, owner
) -> pd.DataFrame | None:
    keys = store.experiment(experiment_id)
    if not store.exists(keys.fragments):
        return None
    pairs = shape_pairs(store.read_table(keys.fragments, FRAGMENTS), truth.fragments, owner)
    ious, chamfers = [], []
    poses = truth.poses.set_index(["fragment_id", "frame"])
    for row in pairs.itertuples():
        iou = chamfer = float("nan")
        if row.status == "ok" and row.mesh_file and store.exists(keys.mesh(row.track_id)):
            hull, _ = mesh_from_glb(store.read_bytes(keys.mesh(row.track_id)))
            track = tracks[
                (tracks.track_id == row.track_id) & (tracks.frame == row.reference_frame)
            ]
            pose = poses.loc[(row.fragment_id, row.reference_frame)]
            rig_from_object = np.eye(4)
            rig_from_object[:3, :3] = quaternion_to_rotation(pose.qw, pose.qx, pose.qy, pose.qz)
            rig_from_object[:3, 3] = [pose.tx_mm, pose.ty_mm, pose.tz_mm]
            origin = track[["x_smooth_mm", "y_smooth_mm", "z_smooth_mm"]].to_numpy()[0]
            true_mesh = trimesh.load(truth.mesh_path(row.fragment_id), force="mesh")
            iou, chamfer = mesh_agreement(hull, origin, true_mesh, rig_from_object)
        ious.append(iou)
        chamfers.append(chamfer)
    pairs["iou"] = ious
    pairs["chamfer_mm"] = chamfers
    return pairs


def _shape_block(pairs: pd.DataFrame) -> dict[str, Any]:
    block: dict[str, Any] = volume_scores(
        pairs["true_volume_mm3"].to_numpy(),
        pairs["volume_bound_mm3"].to_numpy(),
        pairs["volume_bound_hi_mm3"].to_numpy(),
        pairs["volume_mm3"].to_numpy(),
        pairs["volume_lo_mm3"].to_numpy(),
        pairs["volume_hi_mm3"].to_numpy(),
    )
    block["median_iou"] = float(np.nanmedian(pairs["iou"])) if pairs["iou"].notna().any() else None
    block["median_chamfer_mm"] = (
        float(np.nanmedian(pairs["chamfer_mm"])) if pairs["chamfer_mm"].notna().any() else None
    )
    return block


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {key: _clean(item) for key, item in value.items()}
    if isinstance(value, float | np.floating):
        return None if not np.isfinite(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def evaluate_archive(
    store: ArtifactStore, truth_archive: str, *, min_area_px: float = 20.0
) -> dict[str, Any]:
    """Per experiment and overall figures (the keys of ``fragtrack evaluate --json``)."""
    experiments: dict[str, Any] = {}
    all_counts: list[DetectionCounts] = []
    accumulators, names, all_fragments = [], [], []
    all_shapes: list[pd.DataFrame] = []
    all_frames: list[FrameAnnotations] = []
    for folder in discover_experiments(truth_archive):
        experiment = open_experiment(folder, require_calibration=False)
        keys = store.experiment(experiment.experiment_id)
        try:
            detections = store.read_table(keys.detections, DETECTIONS)
            tracks = store.read_table(keys.tracks, TRACKS)
        except StoreError as exc:
            experiments[experiment.experiment_id] = {"error": str(exc)}
            continue
        truth = read_ground_truth(folder)
        counts = detection_counts(detections, truth.projections, min_area_px=min_area_px)
        results = (
            store.read_table(keys.fragments, FRAGMENTS) if store.exists(keys.fragments) else None
        )
        tracking = evaluate_tracking(
            tracks,
            truth.poses,
            truth.projections,
            truth.fragments,
            experiment.gravity_rig_mm_s2,
            min_area_px=min_area_px,
            results=results,
        )
        all_counts += counts
        accumulators.append(tracking.accumulator)
        names.append(experiment.experiment_id)
        all_fragments.append(tracking.fragments)
        experiments[experiment.experiment_id] = {
            "detection": _detection_block(counts),
            "tracking_fragments": tracking.fragments.to_dict("records"),
        }
        true_labels = _true_label_images(experiment)
        if len(true_labels):
            frames = detection_frames(detections, true_labels, min_area_px=min_area_px)
            all_frames.append(frames)
            experiments[experiment.experiment_id]["detection"].update(
                _average_precision_block(frames)
            )
        pairs = _shape_rows(store, experiment.experiment_id, truth, tracks, tracking.owner)
        if pairs is not None:
            all_shapes.append(pairs)
            experiments[experiment.experiment_id]["shape"] = _shape_block(pairs)
            experiments[experiment.experiment_id]["shape_fragments"] = pairs[
                ["track_id", "fragment_id", "status", "true_volume_mm3", "volume_bound_mm3",
                 "volume_mm3", "volume_lo_mm3", "volume_hi_mm3", "iou", "chamfer_mm"]
            ].to_dict("records")  # fmt: skip
    if not names:
        raise ArchiveError(
            "no experiment of the archive has results in the store",
            path=truth_archive,
            expected=f"tables under {store.url}",
        )
    mot = mot_summary(accumulators, names)
    for name, fragments in zip(names, all_fragments, strict=True):
        experiments[name]["tracking"] = _tracking_block(mot.loc[name], fragments)
    pooled = pd.concat(all_fragments, ignore_index=True)
    overall = {
        "experiments": len(names),
        "detection": _detection_block(all_counts),
        "tracking": _tracking_block(mot.loc["OVERALL"], pooled),
    }
    if all_frames:
        overall["detection"].update(_average_precision_block(*all_frames))
    if all_shapes:
        overall["shape"] = _shape_block(pd.concat(all_shapes, ignore_index=True))
    return _clean({"overall": overall, "experiments": experiments})


def _print_table(result: dict[str, Any]) -> None:
    rows = [("overall", result["overall"])] + [
        (name, block) for name, block in result["experiments"].items() if "tracking" in block
    ]
    header = (
        f"{'experiment':<12} {'prec':>6} {'recall':>6} {'MOTA':>6} {'IDF1':>6} {'IDsw':>4} "
        f"{'RMSE mm':>8} {'jitter mm':>9} {'offset %':>8} {'v err %':>7} {'g err %':>7} "
        f"{'flight v %':>10} {'launch ±2σ':>10} {'mask AP50':>9} {'mask AP':>7} "
        f"{'box AP50':>8} {'box AP':>6}"
    )
    print(header)

    def f(value: Any, digits: int = 3) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    for name, block in rows:
        d, t = block["detection"], block["tracking"]
        print(
            f"{name:<12} {f(d['precision']):>6} {f(d['recall']):>6} {f(t['mota']):>6} "
            f"{f(t['idf1']):>6} {t['id_switches']:>4} {f(t['position_rmse_mm']):>8} "
            f"{f(t['position_jitter_mm'], 4):>9} {f(t['centroid_offset_pct'], 2):>8} "
            f"{f(t['velocity_error_pct'], 2):>7} {f(t['gravity_error_pct'], 2):>7} "
            f"{f(t.get('flight_velocity_error_pct'), 3):>10} "
            f"{f(t.get('launch_within_2_sigma'), 2):>10} {f(d.get('mask_ap50')):>9} "
            f"{f(d.get('mask_ap')):>7} {f(d.get('box_ap50')):>8} {f(d.get('box_ap')):>6}"
        )
    shape = result["overall"].get("shape")
    if shape:
        print(
            f"shape: {shape['fragments']} fragments, bound coverage "
            f"{f(shape['bound_coverage'], 3)}, bound error "
            f"{f(shape['bound_median_error_pct'], 1)} %, estimate |error| "
            f"{f(shape['estimate_median_abs_error_pct'], 1)} %, interval coverage "
            f"{f(shape['interval_coverage'], 3)}, IoU {f(shape['median_iou'], 3)}, "
            f"Chamfer {f(shape['median_chamfer_mm'], 2)} mm"
        )
    for name, block in result["experiments"].items():
        if "error" in block:
            print(f"{name}: {block['error']}")


def run(args: argparse.Namespace) -> int:
    result = evaluate_archive(ArtifactStore(args.store), args.truth, min_area_px=args.min_area_px)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        _print_table(result)
    return 0
