"""Where the shape stage of a turning fragment spends its time: the tangency fit, then the
carving and the explained-silhouette check.

Synthesizes ``rotating`` experiments (as ``bench_spinning`` does), runs them in this process
with SfM off, then for every track that the turning test finds turning times
:func:`fit_tangency_motion` alone and :func:`reconstruct_by_tangency` (fit + carving + check);
their difference, less the check timed again on its result, is the carving.

Run: ``.venv/bin/python -m benchmarks.bench_tangency_split [--seeds 15,16] [--distance 450]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from fragtrack.config import PipelineConfig, SynthConfig
from fragtrack.errors import GeometryError
from fragtrack.io.archive import open_experiment
from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.store import ArtifactStore
from fragtrack.shape.hull import fragment_hull
from fragtrack.shape.reconstruct import fragment_inputs
from fragtrack.shape.rotating.tangency import fit_tangency_motion
from fragtrack.shape.rotating.tangency_shape import reconstruct_by_tangency
from fragtrack.shape.rotating.turning import instant_frames, pose_margin, rigid_margin
from fragtrack.steps.archive import run_archive_in_process
from fragtrack.steps.track import tracking_cameras
from fragtrack.synth.archive import synthesize_archive


def _split(root: Path, config: PipelineConfig) -> list[tuple[int, float, float, float, str]]:
    experiment = open_experiment(root / "archive" / "exp-000")
    outputs = ExperimentStore(ArtifactStore(root / "store"), "exp-000")
    tables = outputs.read_tracking()
    cam_a, cam_b = tracking_cameras(experiment)
    cameras = {cam_a.camera_id: cam_a, cam_b.camera_id: cam_b}
    gravity = np.asarray(experiment.gravity_rig_mm_s2, np.float64)
    shape = config.shape
    out = []
    for track_id in outputs.track_ids():
        inputs = fragment_inputs(
            track_id, tables.tracks, tables.detections, tables.points, tuple(cameras)
        )
        hull = fragment_hull(inputs.contours_by_frame, cameras, inputs.positions_mm, shape)
        margin = rigid_margin(
            hull, inputs.contours_by_frame, inputs.positions_mm, cameras, shape.pixel_band_px
        )
        if not margin < 0.0:
            continue
        args = (inputs.contours_by_frame, inputs.positions_mm, cameras, experiment.fps, gravity)
        try:
            start = time.perf_counter()
            fit_tangency_motion(*args, shape.tangency)
            fit_s = time.perf_counter() - start
            start = time.perf_counter()
            result = reconstruct_by_tangency(
                *args, shape.tangency, voxels=shape.sfm.voxels, pad_px=shape.sfm.pad_px
            )
            total_s = time.perf_counter() - start
            both = {
                f: v
                for f, v in inputs.contours_by_frame.items()
                if all(c in v for c in cameras) and f in inputs.positions_mm
            }
            carved = list(instant_frames(both, shape.tangency.carve_frames))
            index = [int(np.flatnonzero(result.frames == f)[0]) for f in carved]
            start = time.perf_counter()
            pose_margin(
                result.mesh,
                carved,
                result.rig_from_object[index],
                result.centres_rig_mm[index],
                inputs.contours_by_frame,
                cameras,
                shape.pixel_band_px,
            )
            check_s = time.perf_counter() - start
            out.append((track_id, fit_s, total_s - fit_s - check_s, check_s, "ok"))
        except GeometryError as exc:
            out.append((track_id, np.nan, np.nan, np.nan, str(exc)))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="15,16")
    parser.add_argument("--distance", type=float, default=450.0)
    args = parser.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    load = os.getloadavg()[0]
    config = PipelineConfig()
    shape = dataclasses.replace(
        config.shape, sfm=dataclasses.replace(config.shape.sfm, mode="never")
    )
    config = dataclasses.replace(config, shape=shape)
    for seed in (int(s) for s in args.seeds.split(",")):
        synth = dataclasses.replace(
            SynthConfig(),
            experiments=1,
            fragments=2,
            frames=300,
            size_px=512,
            scenario="rotating",
            seed=seed,
            bit_depth=8,
            shape_kinds=("voronoi_cell", "rock", "lumpy", "flake", "shard", "concave"),
            spin_range_rad_s=(100.0, 600.0),
            volume_range_mm3=(905.0, 20_000.0),
            working_distance_mm=args.distance,
            field_of_view_mm=120.0 * args.distance / 300.0,
            board_views=6,
            sphere_views=1,
        )
        with tempfile.TemporaryDirectory(prefix="fragtrack-bench-split-") as tmp:
            root = Path(tmp)
            synthesize_archive(root / "archive", synth)
            run_archive_in_process(root / "archive", ArtifactStore(root / "store"), config)
            for track_id, fit_s, carve_s, check_s, status in _split(root, config):
                print(
                    f"seed {seed} track {track_id}: fit {fit_s:.1f} s, carving {carve_s:.1f} s, "
                    f"explained-silhouette check {check_s:.1f} s ({status})"
                )
    print(f"load before {load:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
