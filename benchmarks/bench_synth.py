"""Speed of the synthetic experiment generator (issue 2, item 4).

Target: a two-camera, 500-frame, 1024² ``clean`` experiment with 5 fragments renders in
≤ 180 s on the 2-core machine. Prints the wall time of the frames (render + PNG frames and
masks), per frame, and of the whole experiment (with background frames, 2 × 16 board images,
the sphere target and ground truth), and — with ``--compare`` — the ray throughput of Embree
against trimesh's pure-numpy ray/triangle intersector on one fragment's screen box.

Run: ``.venv/bin/python -m benchmarks.bench_synth [--workers 2] [--frames 500] [--compare]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fragtrack.config import SynthConfig
from fragtrack.synth.experiment import plan_experiment
from fragtrack.synth.writer import write_experiment


def _compare_ray_casting(config: SynthConfig) -> None:
    import trimesh.ray.ray_triangle

    plan = plan_experiment("bench", config, 1)
    model = max(plan.fragments, key=lambda m: m.shape.volume_mm3)
    camera = plan.rig.cameras[0]
    view = plan.views[camera.camera_id]
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, config.working_distance_mm]
    obj_from_cam = np.linalg.inv(pose) @ camera.rig_from_cam
    rays = view.directions_cam[312:712, 312:712].reshape(-1, 3) @ obj_from_cam[:3, :3].T
    rays = rays.astype(np.float32)
    origin = obj_from_cam[:3, 3]
    start = time.perf_counter()
    hit, *_ = model.intersect(origin, rays)
    embree_s = time.perf_counter() - start
    sample = slice(0, 20_000)
    native = trimesh.ray.ray_triangle.RayMeshIntersector(model.shape.mesh)
    start = time.perf_counter()
    native.intersects_first(np.tile(origin, (20_000, 1)), rays[sample].astype(np.float64))
    native_s = time.perf_counter() - start
    print(
        f"ray casting, {model.shape.kind} of {len(model.shape.mesh.faces)} faces, "
        f"{len(rays)} rays ({hit.mean():.0%} hit):"
    )
    print(f"  embree (embreex):            {len(rays) / embree_s / 1e6:6.2f} Mrays/s")
    print(f"  trimesh ray_triangle (numpy): {20_000 / native_s / 1e6:6.3f} Mrays/s")


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process and its finished children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--fragments", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--compare", action="store_true", help="also compare ray casters")
    parser.add_argument("--keep", type=Path, default=None, help="write here and keep it")
    args = parser.parse_args(argv)
    config = dataclasses.replace(
        SynthConfig(),
        frames=args.frames,
        size_px=args.size,
        fragments=args.fragments,
        cameras=2,
        scenario="clean",
        workers=args.workers,
    )
    if args.compare:
        _compare_ray_casting(config)
    folder = args.keep or Path(tempfile.mkdtemp(prefix="bench-synth-"))
    marks: list[float] = []
    load_before = os.getloadavg()[0]
    cpu_before = _cpu_seconds()
    start = time.perf_counter()
    try:
        write_experiment(
            folder / "exp-000",
            "exp-000",
            config,
            args.seed,
            progress=lambda count: marks.append(time.perf_counter()),
        )
        total_s = time.perf_counter() - start
        frames_s = marks[-1] - start
        cpu_s = _cpu_seconds() - cpu_before
        load_after = os.getloadavg()[0]
        images = 2 * args.frames
        size_mb = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) / 1e6
    finally:
        if args.keep is None:
            shutil.rmtree(folder, ignore_errors=True)
    print(
        f"synth clean, 2 cameras × {args.frames} frames, {args.size}², {args.fragments} "
        f"fragments, {args.workers} worker(s):"
    )
    print(f"  plan + frames + masks: {frames_s:7.1f} s  ({frames_s / images * 1e3:.0f} ms/image)")
    print(f"  whole experiment:      {total_s:7.1f} s  ({size_mb:.0f} MB written)")
    print(
        f"  CPU time, all processes: {cpu_s:7.1f} s  ({cpu_s / images * 1e3:.0f} ms/image); "
        f"on {os.cpu_count()} idle cores ≥ {cpu_s / max(os.cpu_count() or 1, 1):.0f} s wall"
    )
    print(f"  load average (1 min) before/after: {load_before:.1f} / {load_after:.1f}")
    print(f"  target ≤ 180 s wall: {'met' if total_s <= 180.0 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
