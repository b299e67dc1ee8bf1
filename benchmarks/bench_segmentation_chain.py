"""The whole chain on the scenes where segmentation is hard, by segmentation method.

For each scenario a synthetic archive is made (one experiment, 5 fragments, 500 frames, 1024²
by default; a seed outside the Mask R-CNN's training seeds), then ``fragtrack run
--in-process`` runs it once per method (``background``, ``auto``, ``maskrcnn``; with
``+sheets``, ``segmentation.remove_sheets`` on: ``background+sheets``) into a store of its
own, and ``fragtrack evaluate`` scores it: detection precision and recall, MOTA, IDF1, velocity,
gravity and jitter, the mask AP of the stored detections, and the run's time.

Run: ``.venv/bin/python -m benchmarks.bench_segmentation_chain --out DIR
[--scenarios clean,shadow,dust,overlap] [--methods background,auto] [--seed 0]
[--frames 500] [--weights default]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import time
from pathlib import Path

import pandas as pd

from fragtrack.commands.evaluate import evaluate_archive
from fragtrack.config import PipelineConfig, SynthConfig
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import run_archive_in_process
from fragtrack.synth.archive import synthesize_archive

_COLUMNS = {
    "detection.precision": "precision",
    "detection.recall": "recall",
    "detection.mask_ap50": "mask AP50",
    "tracking.mota": "MOTA",
    "tracking.idf1": "IDF1",
    "tracking.id_switches": "ID sw",
    "tracking.position_rmse_mm": "RMSE mm",
    "tracking.position_jitter_mm": "jitter mm",
    "tracking.velocity_error_pct": "v err %",
    "tracking.flight_velocity_error_pct": "flight v err %",
    "tracking.gravity_error_pct": "g err %",
}


def _flat(block: dict, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in block.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        elif not isinstance(value, list):
            out[f"{prefix}{key}"] = value
    return out


def run_method(archive: Path, store_dir: Path, method: str, weights: str) -> dict[str, object]:
    """Run and evaluate one archive with one segmentation method; the flat figures."""
    base = PipelineConfig()
    name, _, extra = method.partition("+")
    segmentation = dataclasses.replace(
        base.segmentation,
        method=name,
        maskrcnn=dataclasses.replace(base.segmentation.maskrcnn, weights=weights),
        remove_sheets=extra == "sheets",
    )
    settings = dataclasses.replace(base, segmentation=segmentation)
    store = ArtifactStore(str(store_dir))
    start = time.perf_counter()
    results = run_archive_in_process(archive, store, settings)
    seconds = time.perf_counter() - start
    evaluation = evaluate_archive(store, str(archive))
    figures = _flat(evaluation["overall"])
    for experiment in evaluation["experiments"].values():  # one experiment: its AP
        for key in ("mask_ap50", "mask_ap", "box_ap50"):
            figures[f"detection.{key}"] = experiment.get("detection", {}).get(key)
    figures["run s"] = seconds
    figures["status"] = ",".join(r.status for r in results)
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="archives and stores go here")
    parser.add_argument("--scenarios", default="clean,shadow,dust,overlap")
    parser.add_argument("--methods", default="background,auto")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fragments", type=int, default=5)
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--weights", default="default")
    args = parser.parse_args(argv)
    rows = []
    for scenario in args.scenarios.split(","):
        archive = args.out / f"{scenario}-s{args.seed}" / "archive"
        made = archive.parent / "archive-complete"
        if not made.exists():  # a half-made archive (a killed run) is made anew
            shutil.rmtree(archive, ignore_errors=True)
            synth = dataclasses.replace(
                SynthConfig(),
                fragments=args.fragments,
                frames=args.frames,
                size_px=args.size,
                seed=args.seed,
                scenario=scenario,
                workers=min(2, os.cpu_count() or 1),
            )
            synthesize_archive(archive, synth)
            made.touch()
        for method in args.methods.split(","):
            store = args.out / f"{scenario}-s{args.seed}" / f"store-{method}"
            figures = run_method(archive, store, method, args.weights)
            row = {"scenario": scenario, "method": method}
            row.update({label: figures.get(key) for key, label in _COLUMNS.items()})
            row["run s"] = figures["run s"]
            row["status"] = figures["status"]
            rows.append(row)
            print(json.dumps(row), flush=True)
    table = pd.DataFrame(rows)
    print("| " + " | ".join(table.columns) + " |")
    print("|" + " --- |" * len(table.columns))
    for _, row in table.iterrows():
        cells = [f"{v:.4g}" if isinstance(v, float) else str(v) for v in row]
        print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
