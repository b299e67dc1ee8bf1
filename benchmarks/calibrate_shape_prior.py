"""Regenerate the shipped shape prior, ``fragtrack/data/shape_prior_v3.json``.

    .venv/bin/python -m benchmarks.calibrate_shape_prior [--train 400] [--boxes 150]
        [--precise-boxes 60] [--family-train 80] [--validate 100] [--validate-boxes 60]
        [--family-validate 60] [--rows DIR]

Calibration set (:mod:`benchmarks.shape_samples`): cells and rocks with seeds
1000 … 1000+train−1, and boxes (aligned, near-aligned and random orientations, a third each on
average, 40 % without cut corners) with seeds 2000 … 2000+boxes−1 in ``make_rig`` rigs and
seeds 2500 … in precise, paper-like rigs (:func:`benchmarks.shape_samples.precise_cameras`);
and every family of :data:`fragtrack.synth.shapes.SHAPE_KINDS` in varied rigs (250–1000 mm),
``--family-train`` each, seeds 30000 + 1000·k …; every group (a family, boxes by orientation
and rig) weighs the same in the fit (:func:`fit`). The interval margin is the one the
families need when each is left out of the fit in turn (:func:`family_margin`).
Held-out check: cells and rocks with seeds 5000 …, boxes with seeds 6000 … and 6500 …
(precise rigs), every family in varied rigs with seeds 20000 + 1000·k … (those of
:mod:`benchmarks.bench_prior_families`). The benchmark (:mod:`benchmarks.bench_shape`)
uses seeds below 1000, so none of its fragments was used here. Prints the held-out figures
(overall and per kind and orientation) and records them in the file's ``provenance``.
``--rows`` keeps the sample rows (CSV) so that a refit need not regenerate them;
``--subsample`` refits on a random part of the calibration set to see whether fewer samples
give the same quantiles.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np
import pandas as pd
import trimesh

from benchmarks.shape_samples import make_sample, sample_row
from fragtrack.io.atomic import write_text_atomic
from fragtrack.shape.hull import fragment_hull, rectangularity_gap_log
from fragtrack.shape.prior import FEATURES, ShapePrior, calibrate, prior_to_json, shipped_prior
from fragtrack.shape.volume import estimate_volume
from fragtrack.synth.shapes import SHAPE_KINDS
from tests.shape.scenes import contours_of, perpendicular_rig

VERSION = 3
"""The version this script calibrates (:data:`fragtrack.shape.prior.PRIOR_VERSION` once shipped)."""
OUTPUT = Path(__file__).resolve().parents[1] / "fragtrack" / "data" / f"shape_prior_v{VERSION}.json"
TRAIN_SEED = 1000
BOX_TRAIN_SEED = 2000
VALIDATE_SEED = 5000
BOX_VALIDATE_SEED = 6000
PRECISE_TRAIN_SEED = 2500
PRECISE_VALIDATE_SEED = 6500
FAMILY_TRAIN_SEED = 30_000
FAMILY_VALIDATE_SEED = 20_000
Job = tuple[int, str | None, str]


def _row(job: Job) -> dict:
    seed, kind, rig = job
    return sample_row(make_sample(seed, kind=kind, rig=rig))


def rows_for(jobs: list[Job], workers: int) -> pd.DataFrame:
    """Sample rows of ``(seed, kind, rig)`` jobs (kind None: a cell or a rock)."""
    if workers > 1:
        with Pool(workers) as pool:
            rows = pool.map(_row, jobs, chunksize=4)
    else:
        rows = [_row(job) for job in jobs]
    return pd.DataFrame(rows)


def _with_derived(frame: pd.DataFrame) -> pd.DataFrame:
    """Add features that are functions of others to rows cached before they existed
    (``rectangularity_gap_log``, as in :func:`fragtrack.shape.hull.hull_features`)."""
    if "feature_rectangularity_gap_log" not in frame and "feature_rectangularity" in frame:
        frame = frame.assign(
            feature_rectangularity_gap_log=frame["feature_rectangularity"].map(
                rectangularity_gap_log
            )
        )
    return frame


def _cached(path: Path | None, jobs: list[Job], workers: int) -> pd.DataFrame:
    if not jobs:
        return pd.DataFrame()
    if path is not None and os.path.exists(path):
        frame = _with_derived(pd.read_csv(path))
        if sorted(frame["seed"]) == sorted(job[0] for job in jobs) and all(
            f"feature_{name}" in frame for name in FEATURES
        ):
            return frame
    frame = rows_for(jobs, workers)
    if path is not None:
        frame.to_csv(path, index=False)
    return frame


def _group(frame: pd.DataFrame) -> pd.Series:
    """Kind of each row, boxes split by orientation (``box/aligned`` …) and precise rigs
    (``box/aligned/precise``)."""
    kind = frame["kind"].astype(str)
    orientation = frame.get("orientation", pd.Series("random", index=frame.index)).astype(str)
    rig = frame.get("rig", pd.Series("make_rig", index=frame.index)).astype(str)
    suffix = pd.Series(np.where(rig == "precise", "/precise", ""), index=frame.index)
    boxes = kind + "/" + orientation + suffix
    return kind.where(kind != "box", boxes)


def evaluate(prior: ShapePrior, frame: pd.DataFrame) -> dict[str, float]:
    """Held-out figures of a prior on sample rows."""
    errors, covered, bounded = [], [], []
    for _, row in frame[frame["status"] == "ok"].iterrows():
        ratios, extrapolated = prior.predict(
            {name: row[f"feature_{name}"] for name in prior.features}
        )
        volume = row["volume_bound_mm3"]
        estimate = ratios[len(ratios) // 2] * volume
        low = ratios[0] * row["volume_band_lo_mm3"]
        high = row["volume_band_hi_mm3"]
        if not extrapolated:
            high = min(ratios[-1] * high, high)
        truth = row["volume_true_mm3"]
        errors.append(abs(estimate / truth - 1.0) * 100.0)
        covered.append(low <= truth <= high)
        bounded.append(truth <= row["volume_band_hi_mm3"])
    if not errors:
        return {"fragments": 0}
    return {
        "fragments": len(errors),
        "estimate_median_abs_error_pct": float(np.median(errors)),
        "estimate_p90_abs_error_pct": float(np.percentile(errors, 90)),
        "interval_coverage": float(np.mean(covered)),
        "bound_holds": float(np.mean(bounded)),
    }


def evaluate_groups(prior: ShapePrior, frame: pd.DataFrame) -> dict[str, dict[str, float]]:
    """:func:`evaluate` overall and per kind (boxes per orientation)."""
    groups = _group(frame)
    figures = {"all": evaluate(prior, frame)}
    for name in sorted(groups.unique()):
        figures[name] = evaluate(prior, frame[groups == name])
    if (frame["kind"] == "box").any():
        figures["box"] = evaluate(prior, frame[frame["kind"] == "box"])
    return figures


def fit(
    train: pd.DataFrame,
    features: tuple[str, ...],
    provenance: dict | None = None,
    *,
    equal_groups: bool = True,
) -> ShapePrior:
    """Calibrate a prior on the ok rows of ``train``, every group of :func:`_group` (a family;
    boxes by orientation and rig, whose ratios differ most) with the same total weight, so
    that the many cells and rocks do not outvote the rarer forms (``equal_groups=False``:
    every fragment the same weight)."""
    ok = train[train["status"] == "ok"]
    groups = _group(ok)
    weights = (len(ok) / groups.nunique()) / groups.map(groups.value_counts())
    if not equal_groups:
        weights[:] = 1.0
    return calibrate(
        [{name: row[f"feature_{name}"] for name in features} for _, row in ok.iterrows()],
        (ok["volume_true_mm3"] / ok["volume_bound_mm3"]).to_numpy(),
        features=features,
        version=VERSION,
        provenance=provenance,
        weights=weights.to_numpy(),
    )


def needed_margin(prior: ShapePrior, frame: pd.DataFrame) -> np.ndarray:
    """(N,) the log margin each ok row's interval would need to cover its true volume (as
    :func:`fragtrack.shape.volume.estimate_volume` makes it: never above the bound ``V_hi``;
    infinite where the truth lies above the bound)."""
    margins = []
    for _, row in frame[frame["status"] == "ok"].iterrows():
        ratios, extrapolated = prior.predict(
            {name: row[f"feature_{name}"] for name in prior.features}
        )
        truth, top = row["volume_true_mm3"], row["volume_band_hi_mm3"]
        if truth > top:
            margins.append(np.inf)
            continue
        below = np.log(ratios[0] * row["volume_band_lo_mm3"] / truth)
        above = 0.0 if extrapolated else np.log(truth / (ratios[-1] * top))
        margins.append(max(0.0, below, above))
    return np.asarray(margins)


def family_margin(
    frame: pd.DataFrame,
    features: tuple[str, ...],
    level: float = 0.90,
    *,
    equal_groups: bool = True,
) -> float:
    """The log margin that makes the leave-one-family-out intervals of ``frame``'s families
    cover ``level`` of their fragments, every family weighted equally."""
    margins, weights = [], []
    for kind in sorted(frame["kind"].unique()):
        held = frame[frame["kind"] == kind]
        prior = fit(frame[frame["kind"] != kind], features, equal_groups=equal_groups)
        needed = needed_margin(prior, held)
        margins.append(needed)
        weights.append(np.full(len(needed), 1.0 / max(len(needed), 1)))
    margin, weight = np.concatenate(margins), np.concatenate(weights)
    order = np.argsort(margin)
    cumulative = np.cumsum(weight[order]) / weight.sum()
    return float(margin[order][np.searchsorted(cumulative, level)])


def paper_box_ratio(prior: ShapePrior) -> float:
    """Estimate / true volume of the paper's case (issue 5, as ``tests/shape/test_volume.py``):
    a 10×8×6 mm box facing both cameras of an exactly perpendicular rig at 300 mm, seen in 5
    frames of a 20 mm diagonal track."""
    cameras = perpendicular_rig(300.0, 1024 * 300.0 / 120.0)
    box = trimesh.creation.box((10.0, 8.0, 6.0))
    direction = np.ones(3) / np.sqrt(3.0)
    positions = {
        f: np.array([0.0, 0.0, 300.0]) + (f / 4 - 0.5) * 20.0 * direction for f in range(5)
    }
    hull = fragment_hull(contours_of(cameras, box, positions), cameras, positions)
    return float(estimate_volume(hull, prior).volume_mm3 / box.volume)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=int, default=400)
    parser.add_argument("--boxes", type=int, default=150)
    parser.add_argument("--precise-boxes", type=int, default=60)
    parser.add_argument("--validate", type=int, default=100)
    parser.add_argument("--validate-boxes", type=int, default=60)
    parser.add_argument("--validate-precise", type=int, default=24)
    parser.add_argument("--family-train", type=int, default=80)
    parser.add_argument("--family-validate", type=int, default=60)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--features", default=",".join(FEATURES))
    parser.add_argument("--rows", default="", help="folder for CSV caches of the sample rows")
    parser.add_argument(
        "--subsample", default="", help="comma-separated training sizes to refit on (checks)"
    )
    parser.add_argument(
        "--unweighted",
        action="store_true",
        help="every fragment the same weight (the comparison; write it elsewhere with --output)",
    )
    parser.add_argument("--output", default=str(OUTPUT))
    args = parser.parse_args(argv)
    start = time.perf_counter()
    features = tuple(name for name in args.features.split(",") if name)
    cache = Path(args.rows) if args.rows else None
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)

    def part(
        name: str, first: int, count: int, kind: str | None, rig: str = "make_rig"
    ) -> pd.DataFrame:
        jobs = [(seed, kind, rig) for seed in range(first, first + count)]
        return _cached(cache / f"{name}.csv" if cache else None, jobs, args.workers)

    def families(name: str, first: int, count: int) -> list[pd.DataFrame]:
        return [
            part(f"{name}_{kind}", first + 1000 * index, count, kind, "varied")
            for index, kind in enumerate(SHAPE_KINDS)
        ]

    train = pd.concat(
        [
            part("train", TRAIN_SEED, args.train, None),
            part("train_boxes", BOX_TRAIN_SEED, args.boxes, "box"),
            part("train_precise", PRECISE_TRAIN_SEED, args.precise_boxes, "box", "precise"),
            *families("family_train", FAMILY_TRAIN_SEED, args.family_train),
        ],
        ignore_index=True,
    )
    check = pd.concat(
        [
            part("validate", VALIDATE_SEED, args.validate, None),
            part("validate_boxes", BOX_VALIDATE_SEED, args.validate_boxes, "box"),
            part(
                "validate_precise", PRECISE_VALIDATE_SEED, args.validate_precise, "box", "precise"
            ),
            *families("family", FAMILY_VALIDATE_SEED, args.family_validate),
        ],
        ignore_index=True,
    )
    ok = train[train["status"] == "ok"]
    provenance = {
        "script": "benchmarks/calibrate_shape_prior.py",
        "date": datetime.date.today().isoformat(),
        "samples": "benchmarks/shape_samples.py: Voronoi cells and rocks (random orientation), "
        "lumpy bodies, flakes, shards and concave pieces (varied rigs, 250-1000 mm), "
        "and boxes with 0-4 cut corners/edges (aligned with the cameras, 2-10 deg off aligned, "
        "or random orientation, a third each on average), 100-20000 mm3, straight tracks of "
        "0-60 mm (1 or 5 frames), make_rig rigs (boxes also precise rigs: no distortion, "
        "exactly 90 deg, tracks within 5 mm of the working point), silhouettes as 0.5 "
        "iso-lines of exact pixel coverage, position noise 0.01 mm",
        "train_seeds": [TRAIN_SEED, TRAIN_SEED + args.train - 1],
        "train_box_seeds": [BOX_TRAIN_SEED, BOX_TRAIN_SEED + args.boxes - 1],
        "train_precise_box_seeds": [
            PRECISE_TRAIN_SEED,
            PRECISE_TRAIN_SEED + args.precise_boxes - 1,
        ],
        "train_fragments": len(ok),
        "train_fragments_by_kind": {k: int(v) for k, v in _group(ok).value_counts().items()},
        "train_family_seeds": [FAMILY_TRAIN_SEED, "+1000 per kind", args.family_train],
        "validate_family_seeds": [FAMILY_VALIDATE_SEED, "+1000 per kind", args.family_validate],
        "validate_seeds": [VALIDATE_SEED, VALIDATE_SEED + args.validate - 1],
        "validate_box_seeds": [BOX_VALIDATE_SEED, BOX_VALIDATE_SEED + args.validate_boxes - 1],
        "validate_precise_box_seeds": [
            PRECISE_VALIDATE_SEED,
            PRECISE_VALIDATE_SEED + args.validate_precise - 1,
        ],
    }
    equal = not args.unweighted
    margin = family_margin(ok, features, equal_groups=equal)
    provenance["interval_margin"] = "leave-one-family-out, every family weighted equally"
    prior = dataclasses.replace(
        fit(train, features, provenance, equal_groups=equal), interval_margin=margin
    )
    held_out = evaluate_groups(prior, check)
    in_sample = evaluate(prior, train)
    provenance.update(validation=held_out, training_fit=in_sample)
    prior = dataclasses.replace(prior, provenance=provenance)
    write_text_atomic(args.output, prior_to_json(prior))
    print(
        f"calibrated on {len(ok)} fragments ({features}); margin {margin:.3f}; wrote {args.output}"
    )
    print(f"training fit: {in_sample}")
    for name, figures in held_out.items():
        print(f"held out {name}: {figures}")
    print(f"paper box case (estimate / true volume): {paper_box_ratio(prior):.4f}")
    earlier = shipped_prior(VERSION - 1)
    for name, figures in evaluate_groups(earlier, check).items():
        print(
            f"held out {name}, version {earlier.version}: median |error| "
            f"{figures['estimate_median_abs_error_pct']:.1f} %, interval coverage "
            f"{figures['interval_coverage']:.2f}"
        )
    ratio = ok["volume_true_mm3"] / ok["volume_bound_mm3"]
    print(
        f"true/hull ratio: median {ratio.median():.3f}, 5-95 % {ratio.quantile(0.05):.3f}-"
        f"{ratio.quantile(0.95):.3f}; {time.perf_counter() - start:.0f} s"
    )
    rng = np.random.default_rng(0)
    for size in (int(s) for s in args.subsample.split(",") if s):
        index = rng.choice(len(ok), size=min(size, len(ok)), replace=False)
        smaller = fit(ok.iloc[index], features)
        print(f"refit on {len(index)} of {len(ok)}: held out {evaluate(smaller, check)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
