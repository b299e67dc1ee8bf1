"""One-camera experiments: depth and velocity from gravity (issue 14, item 5).

Two parts. **Simulated tracks**: parabolas under gravity seen by an asymmetric camera
(off-centre principal point, unequal focal lengths, Brown distortion, tilted 21°/−8°/13°
against gravity), centroids with Gaussian noise, over working distances and track lengths;
per cell the share of tracks whose depth is observable, the median relative depth and
velocity errors of those, the share of errors (3 velocity components and the depth) within
2 reported σ, and the fit's time. **Synthetic archives**: one-camera experiments rendered by
``fragtrack.synth`` (seeds not used to set the defaults), run in this process with the
default settings and compared with their truth (``evaluate_tracking``, gated at a tenth of
the working distance): per fragment its status, launch velocity error and largest
component z-score, and the position RMSE relative to the distance.

Run: ``.venv/bin/python -m benchmarks.bench_monocular [--tracks 40] [--seeds 31,32]
[--skip-archives]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from fragtrack.camera import project, rig_to_camera
from fragtrack.config import PipelineConfig, SynthConfig
from fragtrack.evaluate import evaluate_tracking
from fragtrack.io.ground_truth import read_ground_truth
from fragtrack.io.store import ArtifactStore
from fragtrack.records import Camera
from fragtrack.steps.archive import run_archive_in_process
from fragtrack.synth.archive import synthesize_archive
from fragtrack.tracking.monocular import fit_monocular

FPS = 12_500.0
GRAVITY = np.array([0.0, 9810.0, 0.0])
CAMERA = Camera(
    "cam0",
    1024,
    768,
    2200.0,
    2185.0,
    571.0,
    341.0,
    dist=np.array([-0.12, 0.09, 0.0012, -0.0008, 0.0]),
    rotation_cam_from_rig=Rotation.from_euler("xyz", [21.0, -8.0, 13.0], degrees=True).as_matrix(),
    translation_cam_from_rig_mm=np.array([6.0, -4.0, 15.0]),
)
ARCHIVES = (
    # (label, synth changes): 12 500 fps as the generator's default, and 2500 fps (40 ms)
    ("512 px, 200 frames, 12 500 fps, 300 mm", {"size_px": 512, "frames": 200}),
    (
        "256 px, 100 frames, 2500 fps, 300 mm",
        {"size_px": 256, "frames": 100, "fps": 2500.0, "speed_range_m_s": (0.5, 2.0)},
    ),
    (
        # the field doubles with the distance (one camera cannot place the sphere targets
        # apart in a 100 mm field through the longer lens), the pixel scale is kept
        "512 px, 100 frames, 2500 fps, 600 mm, 200 mm field",
        {
            "size_px": 512,
            "field_of_view_mm": 200.0,
            "frames": 100,
            "fps": 2500.0,
            "speed_range_m_s": (0.5, 2.0),
            "working_distance_mm": 600.0,
        },
    ),
)


def simulated(depth_mm: float, frames: int, tracks: int, noise_px: float, seed: int) -> dict:
    """Figures of ``tracks`` simulated tracks at one depth and length."""
    rng = np.random.default_rng(seed)
    scores, depth_errors, speed_errors, seconds, observable = [], [], [], [], 0
    for _ in range(tracks):
        direction = np.array([rng.uniform(-0.12, 0.12), rng.uniform(-0.1, 0.1), 1.0])
        start = CAMERA.rotation_cam_from_rig.T @ (
            direction * depth_mm - CAMERA.translation_cam_from_rig_mm
        )
        velocity = rng.normal(size=3)
        velocity *= rng.uniform(2000.0, 8000.0) / np.linalg.norm(velocity)
        t = np.arange(frames) / FPS
        positions = start + velocity * t[:, None] + 0.5 * GRAVITY * t[:, None] ** 2
        uv = project(CAMERA, positions) + rng.normal(scale=noise_px, size=(frames, 2))
        began = time.perf_counter()
        fit = fit_monocular(t, uv, CAMERA, GRAVITY)
        seconds.append(time.perf_counter() - began)
        if fit.flight is None:
            continue
        observable += 1
        truth = float(rig_to_camera(CAMERA, positions[:1])[0, 2])
        error = fit.flight.velocity_mm_s - velocity
        scores.extend(error / fit.flight.velocity_sigma_mm_s)
        scores.append((fit.depth_mm - truth) / fit.depth_sigma_mm)
        depth_errors.append(abs(fit.depth_mm - truth) / truth)
        speed_errors.append(np.linalg.norm(error) / np.linalg.norm(velocity))
    return {
        "depth_mm": depth_mm,
        "frames": frames,
        "observable": observable / tracks,
        "depth_error_pct": 100.0 * float(np.median(depth_errors)) if depth_errors else np.nan,
        "velocity_error_pct": 100.0 * float(np.median(speed_errors)) if speed_errors else np.nan,
        "within_2_sigma": float(np.mean(np.abs(scores) < 2.0)) if scores else np.nan,
        "fit_ms": 1000.0 * float(np.median(seconds)),
    }


def archive_rows(label: str, changes: dict, seed: int, root: Path) -> list[dict]:
    """Per fragment figures of one synthesized one-camera experiment."""
    synth = dataclasses.replace(
        SynthConfig(),
        experiments=1,
        cameras=1,
        fragments=4,
        board_views=1,
        sphere_views=1,
        background_frames=3,
        seed=seed,
        **changes,
    )
    archive, store = root / f"archive-{seed}", ArtifactStore(root / f"store-{seed}")
    synthesize_archive(archive, synth)
    began = time.perf_counter()
    (result,) = run_archive_in_process(archive, store, PipelineConfig())
    seconds = time.perf_counter() - began
    folder = archive / result.experiment_id
    truth = read_ground_truth(folder)
    fragments = pd.read_parquet(root / f"store-{seed}" / result.experiment_id / "fragments.parquet")
    tracks = pd.read_parquet(root / f"store-{seed}" / result.experiment_id / "tracks.parquet")
    evaluation = evaluate_tracking(
        tracks,
        truth.poses,
        truth.projections,
        truth.fragments,
        GRAVITY,
        gate_mm=0.1 * synth.working_distance_mm,
        results=fragments,
    )
    figures = evaluation.fragments.set_index("track_id")
    rows = []
    for row in fragments.itertuples():
        line = {"archive": label, "seed": seed, "track_id": row.track_id, "status": row.status}
        line["run_s"] = seconds
        if row.track_id in figures.index:
            found = figures.loc[row.track_id]
            line["launch_velocity_error_pct"] = float(found.get("launch_velocity_error_pct"))
            line["launch_z_max"] = float(found.get("launch_z_max"))
            line["position_rmse_pct"] = (
                100.0 * float(found.get("position_rmse_mm")) / synth.working_distance_mm
            )
        rows.append(line)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", type=int, default=40)
    parser.add_argument("--noise-px", type=float, default=0.05)
    parser.add_argument("--seeds", default="31,32")
    parser.add_argument("--skip-archives", action="store_true")
    args = parser.parse_args()
    cells = [
        simulated(depth, frames, args.tracks, args.noise_px, seed=int(depth) + frames)
        for depth in (250.0, 500.0, 750.0, 1000.0)
        for frames in (50, 100, 200, 400)
    ]
    table = pd.DataFrame(cells)
    print(f"simulated tracks ({args.tracks} per cell, noise {args.noise_px} px, {FPS:g} fps)")
    print(table.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    if args.skip_archives:
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for index, (label, changes) in enumerate(ARCHIVES):
            for seed in (int(s) for s in args.seeds.split(",")):
                rows.extend(archive_rows(label, changes, seed, Path(tmp) / f"{index}"))
    frame = pd.DataFrame(rows)
    print("\nsynthetic one-camera archives (per fragment)")
    print(frame.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    ok = frame[frame["status"] == "one_camera"]
    print("\nper archive kind")
    summary = frame.groupby("archive").agg(
        fragments=("status", "size"),
        observable=("status", lambda s: float(np.mean(s == "one_camera"))),
    )
    if len(ok):
        summary = summary.join(
            ok.groupby("archive").agg(
                velocity_error_median_pct=("launch_velocity_error_pct", "median"),
                within_2_sigma=("launch_z_max", lambda z: float(np.mean(z < 2.0))),
                within_3_sigma=("launch_z_max", lambda z: float(np.mean(z < 3.0))),
            )
        )
    print(summary.to_string(float_format=lambda x: f"{x:.3g}"))


if __name__ == "__main__":
    main()
