"""What the HTML reports cost: the experiment report of a synthetic experiment (figures,
camera frames, meshes; what the export step adds) and the archive report, timed in this
process on a store that ``fragtrack run --in-process`` filled.

Usage::

    python -m benchmarks.bench_report [--fragments 5] [--frames 60] [--size 1024] [--repeats 3]

Prints a markdown block (date, machine, load, command, timings, report sizes) for
``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

from fragtrack import cli
from fragtrack.io.archive import open_experiment
from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.store import ArtifactStore
from fragtrack.report.store_reports import write_archive_report, write_experiment_report


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fragments", type=int, default=5)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="fragtrack-bench-report-") as tmp:
        root = Path(tmp)
        archive, store_dir = root / "archive", root / "store"
        synth = ["synth", str(archive), "--experiments", "1", "--fragments", str(args.fragments)]
        synth += ["--frames", str(args.frames), "--size", str(args.size), "--seed", str(args.seed)]
        with contextlib.redirect_stdout(io.StringIO()):
            if cli.main([*synth, "--quiet"]) != 0:
                raise SystemExit("synth failed")
            run = ["run", str(archive), "--store", str(store_dir), "--in-process", "--quiet"]
            if cli.main(run) != 0:
                raise SystemExit("run failed")
        store = ArtifactStore(str(store_dir))
        outputs = ExperimentStore(store, "exp-000")
        experiment = open_experiment(archive / "exp-000")
        fragments, tracks = outputs.read_fragments(), outputs.read_tracks()
        loads, experiment_s, archive_s = [], [], []
        outcome = {"archive": str(archive), "results": [{"experiment_id": "exp-000"}]}
        outcome["results"][0]["status"] = "completed"
        for _ in range(args.repeats):
            loads.append(os.getloadavg()[0])
            start = time.perf_counter()
            write_experiment_report(outputs, experiment, fragments, tracks, [], {}, "completed")
            experiment_s.append(time.perf_counter() - start)
            start = time.perf_counter()
            archive_key = write_archive_report(store, outcome)
            archive_s.append(time.perf_counter() - start)
        size_mb = (store_dir / "exp-000" / "report.html").stat().st_size / 1e6
        archive_kb = (store_dir / archive_key).stat().st_size / 1e3
        plotly_mb = sum(p.stat().st_size for p in (store_dir / "_assets").iterdir()) / 1e6
    command = "python -m benchmarks.bench_report " + " ".join(argv or sys.argv[1:])
    print(f"- date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"- machine: {_cpu()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"- load average (1 min) while timing: {', '.join(f'{x:.2f}' for x in loads)}")
    print(f"- command: `{command.strip()}`")
    print(
        f"- experiment: {len(fragments)} fragments, {args.frames} frames, {args.size} px, 2 cameras"
    )
    print(
        f"- experiment report: median {statistics.median(experiment_s):.2f} s "
        f"(runs {', '.join(f'{x:.2f}' for x in experiment_s)}), {size_mb:.1f} MB"
    )
    print(
        f"- archive report (1 experiment): median {statistics.median(archive_s):.2f} s, "
        f"{archive_kb:.0f} kB; plotly's script once in the store: {plotly_mb:.1f} MB"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
