"""Regenerate the shipped shape prior, ``fragtrack/data/shape_prior_v1.json``.

    .venv/bin/python -m benchmarks.calibrate_shape_prior [--train 400] [--validate 100]

Calibration set: samples (:mod:`benchmarks.shape_samples`) with seeds 1000 … 1000+train−1;
held-out check: seeds 5000 … 5000+validate−1. The benchmark (:mod:`benchmarks.bench_shape`)
uses seeds below 1000, so none of its fragments was used here. Prints the held-out figures
and records them in the file's ``provenance``. ``--rows`` keeps the sample rows (CSV) so that
a refit need not regenerate them.
"""

from __future__ import annotations

import argparse
import datetime
import os
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np
import pandas as pd

from benchmarks.shape_samples import make_sample, sample_row
from fragtrack.io.atomic import write_text_atomic
from fragtrack.shape.prior import FEATURES, PRIOR_VERSION, calibrate, prior_to_json

OUTPUT = Path(__file__).resolve().parents[1] / "fragtrack" / "data" / "shape_prior_v1.json"
TRAIN_SEED = 1000
VALIDATE_SEED = 5000


def _row(seed: int) -> dict:
    return sample_row(make_sample(seed))


def rows_for(seeds: list[int], workers: int) -> pd.DataFrame:
    if workers > 1:
        with Pool(workers) as pool:
            rows = pool.map(_row, seeds, chunksize=4)
    else:
        rows = [_row(seed) for seed in seeds]
    return pd.DataFrame(rows)


def _cached(path: str | None, seeds: list[int], workers: int) -> pd.DataFrame:
    if path and os.path.exists(path):
        frame = pd.read_csv(path)
        if sorted(frame["seed"]) == sorted(seeds):
            return frame
    frame = rows_for(seeds, workers)
    if path:
        frame.to_csv(path, index=False)
    return frame


def evaluate(prior, frame: pd.DataFrame) -> dict[str, float]:
    """Held-out figures of a prior on sample rows."""
    errors, covered = [], []
    for _, row in frame[frame["status"] == "ok"].iterrows():
        ratios, _ = prior.predict({name: row[f"feature_{name}"] for name in prior.features})
        volume = row["volume_bound_mm3"]
        estimate = ratios[len(ratios) // 2] * volume
        low = ratios[0] * row["volume_band_lo_mm3"]
        high = min(ratios[-1] * row["volume_band_hi_mm3"], row["volume_band_hi_mm3"])
        truth = row["volume_true_mm3"]
        errors.append(abs(estimate / truth - 1.0) * 100.0)
        covered.append(low <= truth <= high)
    return {
        "fragments": len(errors),
        "estimate_median_abs_error_pct": float(np.median(errors)),
        "estimate_p90_abs_error_pct": float(np.percentile(errors, 90)),
        "interval_coverage": float(np.mean(covered)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=int, default=400)
    parser.add_argument("--validate", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rows", default="", help="folder for CSV caches of the sample rows")
    parser.add_argument("--output", default=str(OUTPUT))
    args = parser.parse_args(argv)
    start = time.perf_counter()
    train_seeds = list(range(TRAIN_SEED, TRAIN_SEED + args.train))
    check_seeds = list(range(VALIDATE_SEED, VALIDATE_SEED + args.validate))
    cache = Path(args.rows) if args.rows else None
    train = _cached(str(cache / "train.csv") if cache else None, train_seeds, args.workers)
    check = _cached(str(cache / "validate.csv") if cache else None, check_seeds, args.workers)
    ok = train[train["status"] == "ok"]
    provenance = {
        "script": "benchmarks/calibrate_shape_prior.py",
        "date": datetime.date.today().isoformat(),
        "samples": "benchmarks/shape_samples.py: Voronoi cells and rocks, 100-20000 mm3, random "
        "orientation, straight tracks of 0-60 mm (1 or 5 frames), make_rig rigs, "
        "silhouettes as 0.5 iso-lines of exact pixel coverage, position noise 0.01 mm",
        "train_seeds": [train_seeds[0], train_seeds[-1]],
        "train_fragments": len(ok),
        "validate_seeds": [check_seeds[0], check_seeds[-1]],
    }
    prior = calibrate(
        [{name: row[f"feature_{name}"] for name in FEATURES} for _, row in ok.iterrows()],
        (ok["volume_true_mm3"] / ok["volume_bound_mm3"]).to_numpy(),
        version=PRIOR_VERSION,
        provenance=provenance,
    )
    held_out = evaluate(prior, check)
    in_sample = evaluate(prior, train)
    provenance["validation"] = held_out
    provenance["training_fit"] = in_sample
    write_text_atomic(args.output, prior_to_json(prior))
    print(f"calibrated on {len(ok)} fragments; wrote {args.output}")
    print(f"training fit: {in_sample}")
    print(f"held out ({check_seeds[0]}…{check_seeds[-1]}): {held_out}")
    ratio = ok["volume_true_mm3"] / ok["volume_bound_mm3"]
    print(
        f"true/hull ratio: median {ratio.median():.3f}, 5-95 % {ratio.quantile(0.05):.3f}-"
        f"{ratio.quantile(0.95):.3f}; {time.perf_counter() - start:.0f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
