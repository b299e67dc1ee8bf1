"""Scale: a long two-camera 1024² Photron MRAW recording runs in bounded memory.

The recording is built from a synthetic experiment (``fragtrack synth``'s renderer) of
``--distinct`` frames: its frames are written again and again into one 12-bit packed ``.mraw``
with a ``.cih`` header per camera, forward then backward (recording frame k is distinct frame
``triangle(k)``), so that ``--frames`` frames show fragments that move continuously but turn
back every ``--distinct`` frames. Background frames, calibration targets and rig are the
synthetic experiment's.

Two measurements, each in a child process whose whole process tree is polled for its resident
memory (``psutil``, every 0.1 s; the peak of the sum is reported, with the largest
``ru_maxrss`` of a single process):

``segment``
    The segmentation step alone over all ``--frames`` frames: each camera's chunks
    (:func:`fragtrack.steps.segment.segment_chunk`, each chunk's detections written to a store
    and dropped, as a run's chunk units do) in a process of its own, as a run does on two
    cores. Reports the wall time, the CPU time per frame and camera with the read, and the
    read alone (every 10th frame read again).
``run``
    ``fragtrack run --in-process`` on the first ``--chain-frames`` frames (the whole chain).

Run: ``.venv/bin/python -m benchmarks.bench_scale --work DIR [--frames 5000] [--distinct 100]
[--chain-frames 5000] [--modes segment,run]``. DIR keeps the synthetic experiment (reused) and
the recording (rebuilt when its frame count differs).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import yaml

from fragtrack.config import SegmentationConfig, SynthConfig
from fragtrack.io.archive import discover_experiments, open_experiment
from fragtrack.io.frames import open_frame_source
from fragtrack.io.store import ArtifactStore
from fragtrack.schema import DETECTIONS
from fragtrack.steps.segment import DEFAULT_CHUNK, background_model, frame_chunks, segment_chunk
from fragtrack.synth.archive import synthesize_archive

POLL_S = 0.1


def _pack12(frame: np.ndarray) -> bytes:
    """12-bit packed pixels: two in three bytes, most significant bits first."""
    pairs = frame.reshape(-1, 2).astype(np.uint32)
    packed = np.empty((pairs.shape[0], 3), np.uint8)
    packed[:, 0] = pairs[:, 0] >> 4
    packed[:, 1] = ((pairs[:, 0] & 0xF) << 4) | (pairs[:, 1] >> 8)
    packed[:, 2] = pairs[:, 1] & 0xFF
    return packed.tobytes()


def _header(path: Path, frames: int, width: int, height: int, fps: float, exposure_s: float):
    lines = [
        "#Camera Information Header",
        f"Record Rate(fps) : {fps:g}",
        f"Shutter Speed(s) : 1/{round(1.0 / exposure_s)}",
        f"Total Frame : {frames}",
        f"Image Width : {width}",
        f"Image Height : {height}",
        "Color Type : Mono",
        "Color Bit : 12",
        "File Format : MRaw",
        "EffectiveBit Depth : 12",
        "EffectiveBit Side : Lower",
    ]
    path.write_text("\n".join(lines) + "\n")


def triangle(frame: int, distinct: int) -> int:
    """The distinct frame shown at recording frame ``frame``: 0 … n−1, n−2 … 1, 0 … again."""
    if distinct == 1:
        return 0
    period = 2 * (distinct - 1)
    phase = frame % period
    return phase if phase < distinct else period - phase


def build_recording(work: Path, frames: int, distinct: int, seed: int) -> Path:
    """The experiment folder of the long MRAW recording under ``work`` (built when missing)."""
    source_archive = work / f"synth-{distinct}"
    if not source_archive.exists():
        config = dataclasses.replace(SynthConfig(), frames=distinct, seed=seed, workers=1)
        synthesize_archive(source_archive, config)
    source = discover_experiments(source_archive)[0]
    target = work / f"mraw-{frames}" / source.name
    done = target / "experiment.yaml"
    if done.exists():
        return target
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(source, target, ignore=shutil.ignore_patterns("frames", "ground_truth"))
    spec = yaml.safe_load((source / "experiment.yaml").read_text())
    for camera in spec["cameras"]:
        frames_source = open_frame_source(source / camera["frames"])
        numbers = list(frames_source.frame_numbers)
        packed = [_pack12(frames_source.read(n)) for n in numbers]
        folder = target / "cameras" / camera["id"]
        with open(folder / "recording.mraw", "wb") as out:
            for frame in range(frames):
                out.write(packed[triangle(frame, len(packed))])
        _header(
            folder / "recording.cih",
            frames,
            frames_source.width,
            frames_source.height,
            float(spec["fps"]),
            float(spec["exposure_s"]),
        )
        camera["frames"] = f"cameras/{camera['id']}/recording.cih"
        camera["first_frame"] = 0
    spec["frame_range"] = [0, frames - 1]
    (target / "experiment.part").write_text(yaml.safe_dump(spec, sort_keys=False))
    os.replace(target / "experiment.part", done)
    return target


def chain_archive(recording: Path, work: Path, frames: int) -> Path:
    """An archive of one experiment: the recording's first ``frames`` frames (hard links)."""
    archive = work / f"chain-{frames}"
    target = archive / recording.name
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(recording, target, copy_function=os.link)
    spec = yaml.safe_load((recording / "experiment.yaml").read_text())
    spec["frame_range"] = [0, frames - 1]
    (target / "experiment.yaml").unlink()
    (target / "experiment.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    return archive


def _segment_one(folder: str, camera_id: str, store_dir: str) -> dict[str, Any]:
    import cv2

    cv2.setNumThreads(1)
    experiment = open_experiment(folder, require_calibration=False)
    config = SegmentationConfig()
    model = background_model(experiment, camera_id, config)
    store = ArtifactStore(store_dir)
    cpu, wall = time.process_time(), time.perf_counter()
    found = skipped = 0
    # As a run does: chunk by chunk, each chunk's detections written to the store and dropped.
    chunks = frame_chunks(experiment.frame_numbers, DEFAULT_CHUNK)
    for index, numbers in enumerate(chunks):
        detections, lost = segment_chunk(experiment, camera_id, numbers, model, config)
        store.write_table(f"seg/{camera_id}-{index:05d}.parquet", detections, DETECTIONS)
        found, skipped = found + len(detections), skipped + len(lost)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    source = experiment.frames(camera_id)
    sample = list(experiment.frame_numbers)[::10]
    read_cpu = time.process_time()
    for number in sample:
        source.read(number)
    read_cpu = time.process_time() - read_cpu
    n = len(experiment.frame_numbers)
    return {
        "camera": camera_id,
        "frames": n,
        "detections": found,
        "problems": skipped,
        "wall_s": wall,
        "cpu_ms_per_frame": 1e3 * cpu / n,
        "read_cpu_ms_per_frame": 1e3 * read_cpu / len(sample),
    }


def segment_recording(folder: str) -> list[dict[str, Any]]:
    """Segment every camera of ``folder``, one process per camera (what a run does on 2 cores)."""
    experiment = open_experiment(folder, require_calibration=False)
    cameras = experiment.camera_ids[:2]
    store = Path(folder).parent.parent / "store-segment"
    shutil.rmtree(store, ignore_errors=True)
    with ProcessPoolExecutor(len(cameras)) as pool:
        n = len(cameras)
        return list(pool.map(_segment_one, [folder] * n, cameras, [str(store)] * n))


def measure_tree(command: list[str]) -> dict[str, Any]:
    """Run ``command``; its wall time, the peak summed RSS of its process tree, its output."""
    start = time.perf_counter()
    child = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    root = psutil.Process(child.pid)
    peak = 0
    peak_processes = 0
    while child.poll() is None:
        try:
            members = [root, *root.children(recursive=True)]
            total = 0
            for member in members:
                with contextlib.suppress(psutil.Error):  # it ended meanwhile
                    total += member.memory_info().rss
            if total > peak:
                peak, peak_processes = total, len(members)
        except psutil.Error:
            pass
        time.sleep(POLL_S)
    out, err = child.communicate()
    wall = time.perf_counter() - start
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {
        "returncode": child.returncode,
        "wall_s": wall,
        "peak_tree_rss_mib": peak / 2**20,
        "processes_at_peak": peak_processes,
        "max_single_rss_mib": children.ru_maxrss / 1024,
        "stdout": out,
        "stderr": err[-3000:],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=5000)
    parser.add_argument("--distinct", type=int, default=100)
    parser.add_argument("--chain-frames", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--modes", default="segment,run")
    parser.add_argument("--segment-only", help=argparse.SUPPRESS)  # the child of `segment`
    args = parser.parse_args(argv)
    if args.segment_only:
        print(json.dumps(segment_recording(args.segment_only)))
        return 0
    args.work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    recording = build_recording(args.work, args.frames, args.distinct, args.seed)
    size = sum(p.stat().st_size for p in recording.rglob("*.mraw"))
    print(f"recording {recording}: {args.frames} frames × 2 cameras from {args.distinct} distinct")
    print(f"  ({size / 2**30:.1f} GiB of MRAW; ready after {time.perf_counter() - start:.0f} s)")
    modes = args.modes.split(",")
    if "segment" in modes:
        command = [sys.executable, "-m", "benchmarks.bench_scale", "--work", str(args.work)]
        result = measure_tree([*command, "--segment-only", str(recording)])
        if result["returncode"] != 0:
            print(result["stderr"])
            return 1
        print(
            f"segment: wall {result['wall_s']:.1f} s, peak RSS of the tree "
            f"{result['peak_tree_rss_mib']:.0f} MiB ({result['processes_at_peak']} processes), "
            f"largest single process {result['max_single_rss_mib']:.0f} MiB"
        )
        for camera in json.loads(result["stdout"]):
            print(
                f"  {camera['camera']}: {camera['frames']} frames, {camera['detections']} "
                f"detections, {camera['problems']} problems, wall {camera['wall_s']:.1f} s, "
                f"CPU {camera['cpu_ms_per_frame']:.2f} ms/frame with the read "
                f"({camera['read_cpu_ms_per_frame']:.2f} ms the read alone)"
            )
    if "run" in modes:
        archive = chain_archive(recording, args.work, args.chain_frames)
        store = args.work / f"store-{args.chain_frames}"
        if store.exists():
            shutil.rmtree(store)
        result = measure_tree(
            [
                str(Path(sys.executable).parent / "fragtrack"),
                "run",
                str(archive),
                "--store",
                str(store),
                "--in-process",
                "--quiet",
            ]
        )
        print(
            f"run ({args.chain_frames} frames): exit {result['returncode']}, wall "
            f"{result['wall_s']:.1f} s, peak RSS of the tree {result['peak_tree_rss_mib']:.0f} "
            f"MiB ({result['processes_at_peak']} processes), largest single process "
            f"{result['max_single_rss_mib']:.0f} MiB"
        )
        print("  " + result["stdout"].strip().replace("\n", "\n  "))
        if result["returncode"] != 0:
            print(result["stderr"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
