"""The whole chain on synthetic experiments: synth → run (in-process) → evaluate.

Prints the tracking and shape figures of ``fragtrack evaluate`` over every fragment of the
archive, so that the shape targets of issue 5 are measured end to end (rendered frames,
background segmentation, stereo, tracking, hull) rather than from analytic silhouettes.

Run: ``.venv/bin/python -m benchmarks.bench_pipeline [--experiments 10] [--fragments 5]
[--frames 120] [--size 1024] [--seed 100] [--workers 2] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

from fragtrack.commands.evaluate import evaluate_archive
from fragtrack.config import PipelineConfig, SynthConfig
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import run_archive_in_process
from fragtrack.synth.archive import synthesize_archive


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=10)
    parser.add_argument("--fragments", type=int, default=5)
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--scenario", default="clean")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, help="keep the archive and store here")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="bench-pipeline-"))
    archive, store_dir = out / "archive", out / "store"
    synth = dataclasses.replace(
        SynthConfig(),
        experiments=args.experiments,
        fragments=args.fragments,
        frames=args.frames,
        size_px=args.size,
        seed=args.seed,
        scenario=args.scenario,
        workers=args.workers,
    )
    start = time.perf_counter()
    if not archive.exists():
        synthesize_archive(archive, synth)
    synth_s = time.perf_counter() - start
    start = time.perf_counter()
    store = ArtifactStore(str(store_dir))
    results = run_archive_in_process(archive, store, PipelineConfig())
    failed = [(r.experiment_id, r.status, r.error) for r in results if r.status != "completed"]
    run_s = time.perf_counter() - start
    result = evaluate_archive(store, str(archive))
    overall = result["overall"]
    print(f"archive {archive} ({args.experiments} × {args.fragments} fragments, {args.frames}")
    print(f"frames, {args.size}², {args.scenario}); synth {synth_s:.0f} s, run {run_s:.0f} s")
    print(f"failed experiments: {failed}")
    print(json.dumps({k: overall[k] for k in ("detection", "tracking", "shape") if k in overall},
                     indent=2))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
