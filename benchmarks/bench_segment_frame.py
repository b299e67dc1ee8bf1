"""Time background subtraction frame by frame, with the frames already in memory.

Reads ``--frames`` frames of one camera of an experiment (any archive: a synthetic one, or the
MRAW recording of ``bench_scale``), builds the camera's background model as a run does, and
times :func:`fragtrack.segmentation.background.segment_frame` on each frame (after one warm-up
frame, which also compiles the numba loops), with OpenCV limited to ``--cv-threads`` threads.
Prints the time per frame, the whole-frame part (mask and outlines), the detections per frame
and the sizes of their boxes.

Run: ``.venv/bin/python -m benchmarks.bench_segment_frame EXPERIMENT_DIR [--camera cam0]
[--frames 100] [--cv-threads 1] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from fragtrack.config import SegmentationConfig
from fragtrack.io.archive import open_experiment
from fragtrack.segmentation.background import foreground_mask, segment_frame
from fragtrack.steps.segment import background_model


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment")
    parser.add_argument("--camera", default="cam0")
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--cv-threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    cv2.setNumThreads(args.cv_threads)
    experiment = open_experiment(args.experiment, require_calibration=False)
    config = SegmentationConfig()
    model = background_model(experiment, args.camera, config)
    source = experiment.frames(args.camera)
    numbers = list(experiment.frame_numbers)[: args.frames]
    frames = np.stack([source.read(number) for number in numbers])
    segment_frame(frames[0], model, config)  # warm-up (numba compiles here)
    for repeat in range(args.repeats):
        start = time.perf_counter()
        rows = [row for frame in frames for row in segment_frame(frame, model, config)]
        total = (time.perf_counter() - start) / len(frames)
        start = time.perf_counter()
        for frame in frames:
            mask = foreground_mask(frame, model, config)
            cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        whole = (time.perf_counter() - start) / len(frames)
        per_frame = len(rows) / len(frames)
        print(
            f"repeat {repeat}: {1e3 * total:.2f} ms a frame ({1e3 * whole:.2f} ms mask and "
            f"outlines, {1e3 * (total - whole) / max(per_frame, 1e-9):.2f} ms per detection), "
            f"{per_frame:.2f} detections a frame"
        )
    widths = np.array([row["bbox_u1"] - row["bbox_u0"] + 1 for row in rows])
    pixels = np.array([row["pixel_count"] for row in rows])
    print(
        f"boxes {np.percentile(widths, 10):.0f}–{np.percentile(widths, 90):.0f} px wide "
        f"(10–90 %), {np.median(pixels):.0f} px median; OpenCV threads {args.cv_threads}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
