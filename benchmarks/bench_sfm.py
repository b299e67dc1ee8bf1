"""Rotating fragments: Structure-from-Motion against the two-view hull, through the whole chain.

Synthesizes ``rotating`` experiments (100–300 rad/s, texture fixed to the object; or reads an
existing archive), runs ``fragtrack run`` on them twice, with ``shape.sfm.mode`` ``auto`` (SfM
for a fragment that turns, the two-view hull when SfM fails) and ``never`` (the two-view hull for
every fragment), evaluates both with ``fragtrack evaluate --json`` and prints, per fragment, the
method used, the volume error, the IoU and Chamfer distance against the true mesh, the spin
rate against the truth, and per run the tracking figures (jitter, velocity and gravity error)
and the wall time.

Run: ``.venv/bin/python -m benchmarks.bench_sfm [--experiments N] [--fragments K]
[--frames F] [--seed S] [--volumes LOW,HIGH] [--archive DIR] [--work DIR] [--reuse]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from fragtrack.config import SynthConfig
from fragtrack.synth.archive import synthesize_archive

_FRAGTRACK = [sys.executable, "-m", "fragtrack.cli"]


def _run(arguments: list[str]) -> str:
    done = subprocess.run([*_FRAGTRACK, *arguments], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"fragtrack {' '.join(arguments)} failed:\n{done.stderr[-4000:]}")
    return done.stdout


def _chain(archive: Path, store: Path, mode: str, work: Path, reuse: bool) -> tuple[dict, float]:
    config = work / f"sfm-{mode}.yaml"
    config.write_text(f"shape:\n  sfm:\n    mode: {mode}\n")
    wall = float("nan")
    if not (reuse and any(store.glob("*/fragments.parquet"))):
        started = time.perf_counter()
        arguments = ["run", str(archive), "--store", str(store), "--in-process"]
        _run([*arguments, "--config", str(config)])
        wall = time.perf_counter() - started
    evaluation = ["evaluate", "--store", str(store), "--truth", str(archive), "--json"]
    report = json.loads(_run(evaluation))
    return report, wall


def _fragment_rows(report: dict, store: Path, archive: Path, mode: str) -> list[dict]:
    rows = []
    for experiment_id, block in report["experiments"].items():
        truth = pd.read_parquet(archive / experiment_id / "ground_truth" / "fragments.parquet")
        truth = truth.set_index("fragment_id")
        ours = pd.read_parquet(store / experiment_id / "fragments.parquet").set_index("track_id")
        tracking = {f["fragment_id"]: f for f in block.get("tracking_fragments", [])}
        for shape in block.get("shape_fragments", []):
            fragment = int(shape["fragment_id"])
            row = ours.loc[int(shape["track_id"])]
            true_volume = float(shape["true_volume_mm3"])
            spin = float(row["spin_rad_s"])
            true_spin = float(truth.loc[fragment, "spin_rad_s"])
            track = tracking.get(fragment, {})
            rows.append(
                {
                    "mode": mode,
                    "experiment": experiment_id,
                    "fragment": fragment,
                    "kind": truth.loc[fragment, "shape_kind"],
                    "d_eq_mm": float(truth.loc[fragment, "equivalent_diameter_mm"]),
                    "method": row["method"],
                    "frames_used": int(row["frames_used"]),
                    "volume_err_pct": 100.0 * (float(shape["volume_mm3"]) / true_volume - 1.0),
                    "iou": shape.get("iou"),
                    "chamfer_mm": shape.get("chamfer_mm"),
                    "spin_err_pct": 100.0 * (spin / true_spin - 1.0) if np.isfinite(spin) else None,
                    "jitter_mm": track.get("position_jitter_mm"),
                    "v_err_pct": track.get("velocity_error_pct"),
                    "g_err_pct": track.get("gravity_error_pct"),
                }
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=4)
    parser.add_argument("--fragments", type=int, default=3)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument(
        "--volumes",
        default=",".join(str(v) for v in SynthConfig().volume_range_mm3),
        help="fragment volumes LOW,HIGH (mm³) of the synthesized archive",
    )
    parser.add_argument("--workers", type=int, default=1, help="rendering processes")
    parser.add_argument("--archive", help="an existing rotating archive (skips synthesis)")
    parser.add_argument("--work", help="folder for the archive and the stores (default: temp)")
    parser.add_argument(
        "--reuse", action="store_true", help="evaluate a store the work folder already holds"
    )
    args = parser.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="bench-sfm-"))
    work.mkdir(parents=True, exist_ok=True)
    archive = Path(args.archive) if args.archive else work / "archive"
    if not args.archive:
        started = time.perf_counter()
        low, high = (float(v) for v in args.volumes.split(","))
        config = SynthConfig(
            experiments=args.experiments,
            fragments=args.fragments,
            scenario="rotating",
            frames=args.frames,
            seed=args.seed,
            volume_range_mm3=(low, high),
            workers=args.workers,
        )
        synthesize_archive(archive, config)
        print(f"synthesized {archive} in {time.perf_counter() - started:.0f} s", flush=True)
    rows, summary = [], []
    for mode in ("auto", "never"):
        report, wall = _chain(archive, work / f"store-{mode}", mode, work, args.reuse)
        rows += _fragment_rows(report, work / f"store-{mode}", archive, mode)
        overall = report["overall"]["tracking"]
        summary.append(
            {
                "mode": mode,
                "wall_s": wall,
                "jitter_mm": overall.get("position_jitter_mm"),
                "v_err_pct": overall.get("velocity_error_pct"),
                "g_err_pct": overall.get("gravity_error_pct"),
                "rmse_mm": overall.get("position_rmse_mm"),
            }
        )
        print(f"mode {mode}: {wall:.0f} s", flush=True)
    table = pd.DataFrame(rows)
    pd.set_option("display.width", 200)
    print(table.round(3).to_string(index=False))
    print(pd.DataFrame(summary).round(3).to_string(index=False))
    sfm = table[(table["mode"] == "auto") & (table["method"] == "sfm")]
    hull_same = table[(table["mode"] == "never")].set_index(["experiment", "fragment"])
    if len(sfm):
        paired = hull_same.loc[list(zip(sfm["experiment"], sfm["fragment"], strict=True))]
        print(
            f"SfM on {len(sfm)} of {len(table) // 2} fragments "
            f"(d_eq {sfm['d_eq_mm'].min():.1f}–{sfm['d_eq_mm'].max():.1f} mm); "
            f"median |volume error| {sfm['volume_err_pct'].abs().median():.1f} % "
            f"(two-view hull's estimate: {paired['volume_err_pct'].abs().median():.1f} %), "
            f"median IoU {sfm['iou'].median():.3f} (hull {paired['iou'].median():.3f}), "
            f"median |spin error| {sfm['spin_err_pct'].abs().median():.2f} %"
        )
    failed = table[(table["mode"] == "auto") & (table["method"] != "sfm")]
    if len(failed):
        print(f"two-view hull kept for d_eq {sorted(failed['d_eq_mm'].round(1).tolist())} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
