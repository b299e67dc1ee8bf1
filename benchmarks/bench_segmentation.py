"""Segmentation alone: time per frame beyond the read, and detection precision / recall.

For every experiment of a synthetic archive and each of its cameras, the frames are read once
into memory, then :func:`fragtrack.segmentation.background.segment_frame` runs over them
``--repeats`` times; the best pass gives the CPU and wall time per frame (the read is not
counted). The detections of the first pass are scored with
:func:`fragtrack.evaluate.detection_counts` (pooled per camera over the experiments).

OpenCV runs on ``--threads`` threads (default 1: the figure is per core, as a segmentation
process of the pool uses it).

Run: ``.venv/bin/python -m benchmarks.bench_segmentation --archive ARCHIVE [--every N]``.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
import pandas as pd

from fragtrack.config import SegmentationConfig
from fragtrack.evaluate import detection_counts
from fragtrack.io.archive import discover_experiments, open_experiment
from fragtrack.io.ground_truth import read_ground_truth
from fragtrack.segmentation.background import segment_frame
from fragtrack.steps.segment import background_model


def _camera(experiment, camera_id: str, every: int, repeats: int, config: SegmentationConfig):
    model = background_model(experiment, camera_id, config)
    source = experiment.frames(camera_id)
    numbers = list(experiment.frame_numbers)[::every]
    frames = [source.read(n) for n in numbers]
    best_cpu = best_wall = np.inf
    rows: list[dict[str, object]] = []
    for attempt in range(repeats):
        cpu, wall = time.process_time(), time.perf_counter()
        found = [(n, segment_frame(f, model, config)) for n, f in zip(numbers, frames, strict=True)]
        best_cpu = min(best_cpu, time.process_time() - cpu)
        best_wall = min(best_wall, time.perf_counter() - wall)
        if attempt == 0:
            rows = [dict(r, camera_id=camera_id, frame=n) for n, rs in found for r in rs]
    return rows, best_cpu / len(frames), best_wall / len(frames), len(frames)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--archive", required=True, help="a synthetic archive")
    parser.add_argument("--every", type=int, default=1, help="segment every N-th frame")
    parser.add_argument("--repeats", type=int, default=2, help="passes; the best is kept")
    parser.add_argument("--threads", type=int, default=1, help="OpenCV threads")
    args = parser.parse_args()
    cv2.setNumThreads(args.threads)
    config = SegmentationConfig()
    totals: dict[str, list[float]] = {}
    for folder in discover_experiments(args.archive):
        experiment = open_experiment(folder, require_calibration=False)
        truth = read_ground_truth(folder)
        rows = []
        for camera_id in experiment.camera_ids[:2]:
            found, cpu, wall, n = _camera(experiment, camera_id, args.every, args.repeats, config)
            rows.extend(found)
            total = totals.setdefault(camera_id, [0.0, 0.0, 0, 0, 0, 0])
            total[0] += cpu * n
            total[1] += wall * n
            total[2] += n
        detections = pd.DataFrame(rows, columns=["camera_id", "frame", "u_px", "v_px"])
        segmented = set(list(experiment.frame_numbers)[:: args.every])
        kept = truth.projections[truth.projections["frame"].isin(segmented)]
        for c in detection_counts(detections, kept):
            totals[c.camera_id][3] += c.true_positives
            totals[c.camera_id][4] += c.detections
            totals[c.camera_id][5] += c.truths
    print("| camera | frames | CPU ms / frame | wall ms / frame | precision | recall |")
    print("| --- | --- | --- | --- | --- | --- |")
    for camera_id, (cpu, wall, n, tp, det, true) in totals.items():
        print(
            f"| {camera_id} | {n} | {1e3 * cpu / n:.1f} | {1e3 * wall / n:.1f} | "
            f"{tp / det:.4f} ({tp}/{det}) | {tp / true:.4f} ({tp}/{true}) |"
        )


if __name__ == "__main__":
    main()
