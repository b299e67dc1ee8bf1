"""What a finished archive and a rerun cost: the whole ``fragtrack run`` command (Prefect,
ephemeral server) on a fresh store, again on the finished store, and after one mesh was
deleted (only that fragment's shape and the export run again); and the command line's own
start-up (``fragtrack --help``), the floor of any of them.

Usage::

    python -m benchmarks.bench_rerun [--experiments 2] [--fragments 3] [--frames 60]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _command(*args: str) -> float:
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "fragtrack.cli", *args], capture_output=True, text=True
    )
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"fragtrack {' '.join(args)} failed:\n{done.stdout}\n{done.stderr}")
    return seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--experiments", type=int, default=2)
    parser.add_argument("--fragments", type=int, default=3)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--size", type=int, default=384)
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args(argv)
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("DO_NOT_TRACK", "1")
    os.environ.pop("PREFECT_API_URL", None)
    with tempfile.TemporaryDirectory(prefix="fragtrack-bench-rerun-") as tmp:
        root = Path(tmp)
        os.environ["PREFECT_HOME"] = str(root / "prefect-home")
        archive, store = root / "archive", root / "store"
        _command(
            "synth", str(archive), "--experiments", str(args.experiments), "--fragments",
            str(args.fragments), "--frames", str(args.frames), "--size", str(args.size),
            "--seed", str(args.seed), "--quiet",
        )  # fmt: skip
        load = os.getloadavg()[0]
        first = _command("run", str(archive), "--store", str(store), "--quiet")
        finished = _command("run", str(archive), "--store", str(store), "--quiet")
        meshes = sorted((store / "exp-000" / "meshes").glob("*.glb"))
        meshes[0].unlink()
        one_mesh = _command("run", str(archive), "--store", str(store), "--quiet")
        restored = meshes[0].is_file()
        start_up = _command("--help")
    print(
        f"archive: {args.experiments} experiments × {args.fragments} fragments, "
        f"{args.frames} frames, {args.size}² (seed {args.seed}); load before: {load:.2f}"
    )
    print(f"first run (Prefect, ephemeral):  {first:6.1f} s")
    print(f"finished archive, whole command: {finished:6.1f} s ({100 * finished / first:.1f} %)")
    print(f"one mesh deleted, run again:     {one_mesh:6.1f} s (mesh made again: {restored})")
    print(f"`fragtrack --help` (start-up):   {start_up:6.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
