"""How well a component's own evidence tells which components need the Mask R-CNN.

For synthetic plans of each scenario, every foreground component of background subtraction is
classed from the renderer's true visible masks: ``single`` (one fragment, < 10 % of its pixels
not fragment), ``attached`` (one fragment plus ≥ 10 % shadow or dust), ``merged`` (two or more
fragments of ≥ 20 px) or ``none`` (shadow or dust alone). Its evidence
(:func:`fragtrack.segmentation.evidence.component_evidence`) and the gate's decision
(:func:`fragtrack.segmentation.auto.needs_network`) are tabulated per class: the gate should
pass ``single`` components (they keep background subtraction's result and cost nothing) and
send the others to the network.

Run: ``.venv/bin/python -m benchmarks.bench_auto_gate [--seed 70000] [--plans 3] [--frames 6]``.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import pandas as pd
from tqdm import tqdm

from benchmarks.bench_maskrcnn import _views
from fragtrack.config import SegmentationConfig
from fragtrack.segmentation.auto import needs_network
from fragtrack.segmentation.background import component_boxes, foreground_mask
from fragtrack.segmentation.evidence import component_evidence

_MIN_FRAGMENT_PX = 20


def truth_class(truth: np.ndarray) -> str:
    """The class of a component from the true labels of its pixels."""
    _, counts = np.unique(truth[truth > 0], return_counts=True)
    fragments = int(np.count_nonzero(counts >= _MIN_FRAGMENT_PX))
    other = float(np.count_nonzero(truth == 0)) / max(truth.size, 1)
    if fragments == 0:
        return "none"
    if fragments >= 2:
        return "merged"
    return "attached" if other >= 0.1 else "single"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=70_000)
    parser.add_argument("--plans", type=int, default=3)
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--scenarios", default="clean,overlap,shadow,dust")
    args = parser.parse_args(argv)
    segmentation = SegmentationConfig()
    rows = []
    for scenario in args.scenarios.split(","):
        for i in tqdm(range(args.plans), desc=scenario):
            for _, camera_id, model, rendered in _views(args.seed + i, scenario, args.frames):
                for r in rendered:
                    mask = foreground_mask(r.image, model, segmentation)
                    _, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
                    for label, (x, y, w, h) in component_boxes(mask, labels):
                        inside = labels[y : y + h, x : x + w] == label
                        if np.count_nonzero(inside) < segmentation.min_pixels:
                            continue
                        ev = component_evidence(
                            r.image,
                            model,
                            inside,
                            (x, y, x + w, y + h),
                            segmentation.maskrcnn.smooth_energy,
                        )
                        rows.append(
                            {
                                "scenario": scenario,
                                "camera_id": camera_id,
                                "truth": truth_class(r.mask[y : y + h, x : x + w][inside]),
                                "area_px": ev.area_px,
                                "smooth_fraction": ev.smooth_fraction,
                                "solidity": ev.solidity,
                                "blob": ev.smooth_blob_fraction,
                                "network": needs_network(ev, segmentation.maskrcnn),
                            }
                        )
    table = pd.DataFrame(rows)
    pd.set_option("display.width", 250)
    pd.set_option("display.max_columns", 20)
    summary = table.groupby(["scenario", "truth"]).agg(
        components=("area_px", "size"),
        area_median=("area_px", "median"),
        smooth_p10=("smooth_fraction", lambda s: s.quantile(0.1)),
        smooth_median=("smooth_fraction", "median"),
        smooth_p90=("smooth_fraction", lambda s: s.quantile(0.9)),
        blob_p10=("blob", lambda s: s.quantile(0.1)),
        blob_median=("blob", "median"),
        blob_p90=("blob", lambda s: s.quantile(0.9)),
        solidity_p10=("solidity", lambda s: s.quantile(0.1)),
        solidity_median=("solidity", "median"),
        to_network=("network", "mean"),
    )
    print(summary.round(3))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
