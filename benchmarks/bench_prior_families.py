"""The two-view shape prior on shape families and rigs it was not fitted on.

    .venv/bin/python -m benchmarks.bench_prior_families [--per-family 60] [--workers 2]
        [--rows DIR] [--json FILE]

Samples (:mod:`benchmarks.shape_samples`, ``rig="varied"``: working distance 250–1000 mm,
field of view 80–200 mm, a new rig per sample): every kind of
:data:`fragtrack.synth.shapes.SHAPE_KINDS`, ``--per-family`` each, seeds 20000 + 1000·k + i
(none shared with the calibration's 1000–6999 or ``bench_shape``'s < 1000). Three figures per
family, each the median |error| of the estimate, the 90 % interval's coverage and how often the
true volume is ≤ the bound:

- ``shipped``: the shipped prior as it is;
- ``lofo``: a prior fitted on the other families only (leave one family out);
- ``lofo+widening``: that prior with its interval widened by the margin that the *other*
  families need when each of them is left out in turn (nested, so the held-out family never
  sets its own margin).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import time
from pathlib import Path

import pandas as pd

from benchmarks.calibrate_shape_prior import evaluate, family_margin, fit, rows_for
from fragtrack.shape.prior import FEATURES, ShapePrior, shipped_prior
from fragtrack.synth.shapes import SHAPE_KINDS

FAMILY_SEED = 20_000


def family_rows(per_family: int, workers: int, cache: Path | None) -> pd.DataFrame:
    """Sample rows of every family in varied rigs (cached as CSV in ``cache``)."""
    frames = []
    for index, kind in enumerate(SHAPE_KINDS):
        first = FAMILY_SEED + 1000 * index
        jobs = [(seed, kind, "varied") for seed in range(first, first + per_family)]
        path = cache / f"family_{kind}.csv" if cache else None
        if path is not None and path.exists():
            frame = pd.read_csv(path)
            if sorted(frame["seed"]) == [job[0] for job in jobs]:
                frames.append(frame)
                continue
        frame = rows_for(jobs, workers)
        if path is not None:
            frame.to_csv(path, index=False)
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def widened(prior: ShapePrior, margin: float) -> ShapePrior:
    """``prior`` with its interval widened by ``margin`` (log) at both ends."""
    return dataclasses.replace(prior, interval_margin=float(margin))


def run(frame: pd.DataFrame, features: tuple[str, ...]) -> dict[str, dict[str, dict]]:
    shipped = shipped_prior()
    figures: dict[str, dict[str, dict]] = {}
    for kind in SHAPE_KINDS:
        held = frame[frame["kind"] == kind]
        others = frame[frame["kind"] != kind]
        lofo = fit(others, features)
        margin = family_margin(others, features)
        figures[kind] = {
            "shipped": evaluate(shipped, held),
            "lofo": evaluate(lofo, held),
            "lofo+widening": {**evaluate(widened(lofo, margin), held), "margin": margin},
        }
    return figures


def _line(name: str, figures: dict) -> str:
    def cell(f: dict) -> str:
        if not f.get("fragments"):
            return "—"
        return (
            f"{f['estimate_median_abs_error_pct']:.1f} % / {f['interval_coverage']:.0%}"
            f" / {f['bound_holds']:.0%}"
        )

    return (
        f"| {name} | {figures['shipped'].get('fragments', 0)} | {cell(figures['shipped'])} | "
        f"{cell(figures['lofo'])} | {cell(figures['lofo+widening'])} |"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-family", type=int, default=60)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rows", default="", help="folder for CSV caches of the sample rows")
    parser.add_argument("--json", default="", help="write the figures here too")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    cache = Path(args.rows) if args.rows else None
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
    frame = family_rows(args.per_family, args.workers, cache)
    figures = run(frame, FEATURES)
    print(
        f"# bench_prior_families {datetime.date.today()} on {platform.node()} "
        f"({os.cpu_count()} cores), {args.per_family} per family, "
        f"{time.perf_counter() - start:.0f} s"
    )
    print("| held-out family | n | shipped | leave family out | + family margin |")
    print("| --- | --- | --- | --- | --- |")
    for kind, per_kind in figures.items():
        print(_line(kind, per_kind))
    print("cells: median |estimate error| / 90 % interval coverage / true volume ≤ bound")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
