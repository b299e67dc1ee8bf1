"""Two-camera tracking of a synthetic experiment: speed per stage and accuracy against truth.

Synthesizes one experiment (5 fragments, 500 frames, 1024², default ``clean``; or takes an
existing experiment folder), then times: reading and decoding every frame of both cameras (the
floor) in one process and in two (one per camera), the whole
:func:`fragtrack.steps.track.track_experiment` (both cameras in this process), and then each
stage alone in this process: segmentation, matching, triangulation, tracking and smoothing.
Accuracy against the ground truth: detection recall of the
fragments of ≥ 20 px visible area and precision; per true fragment the number of tracks that
carry it, the position RMSE against the centre of mass, the jitter (RMS after removing a
best-fit offset and linear drift), the median centroid offset in % of the equivalent
diameter, the median smoothed-velocity error in %, and the fitted acceleration against g.

Run: ``.venv/bin/python -m benchmarks.bench_tracking [--archive EXP] [--scenario S]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pandas as pd

from fragtrack.config import PipelineConfig, SynthConfig
from fragtrack.io.archive import open_experiment
from fragtrack.io.tables import read_table
from fragtrack.steps.segment import background_model, segment_camera
from fragtrack.steps.track import track_experiment
from fragtrack.stereo.matching import match_detections
from fragtrack.stereo.triangulation import triangulate_matches
from fragtrack.synth.archive import synthesize_archive
from fragtrack.tracking.kalman import track_points
from fragtrack.tracking.motion import fit_acceleration, smooth_tracks


def _read_all(folder: str, camera_id: str) -> int:
    """Read and decode every frame of one camera (the floor, in a child process)."""
    experiment = open_experiment(folder)
    source = experiment.frames(camera_id)
    for frame in experiment.frame_numbers:
        source.read(frame)
    return len(experiment.frame_numbers)


def _detection_scores(detections: pd.DataFrame, projections: pd.DataFrame) -> dict[str, float]:
    out = {}
    for camera_id, truth in projections.groupby("camera_id"):
        truth = truth[(truth.area_px >= 20) & ~truth.truncated]
        found = 0
        used = 0
        dets = detections[detections.camera_id == camera_id].groupby("frame")
        groups = dict(list(dets))
        for frame, rows in truth.groupby("frame"):
            mine = groups.get(frame)
            if mine is None:
                continue
            uv = mine[["u_px", "v_px"]].to_numpy()
            for row in rows.itertuples():
                tolerance = max(3.0, 0.5 * np.sqrt(row.area_px))
                if np.min(np.hypot(uv[:, 0] - row.u_px, uv[:, 1] - row.v_px)) <= tolerance:
                    found += 1
        for frame, mine in groups.items():
            rows = projections[(projections.camera_id == camera_id) & (projections.frame == frame)]
            for det in mine.itertuples():
                distance = np.hypot(rows.u_px - det.u_px, rows.v_px - det.v_px)
                if len(rows) and np.nanmin(distance) <= max(3.0, 0.5 * np.sqrt(det.area_px)):
                    used += 1
        out[f"recall_{camera_id}"] = found / max(len(truth), 1)
        out[f"precision_{camera_id}"] = used / max(
            len(detections[detections.camera_id == camera_id]), 1
        )
    return out


def _track_scores(
    tracks: pd.DataFrame, poses: pd.DataFrame, fragments: pd.DataFrame, g: np.ndarray
):
    keyed = poses.set_index(["fragment_id", "frame"])
    owner = {}
    for track_id, rows in tracks[tracks.status == "measured"].groupby("track_id"):
        raw = rows[["x_raw_mm", "y_raw_mm", "z_raw_mm"]].to_numpy()
        best = None
        for fragment_id in poses.fragment_id.unique():
            index = [(fragment_id, f) for f in rows.frame]
            truth = keyed.loc[index, ["tx_mm", "ty_mm", "tz_mm"]].to_numpy()
            distance = np.median(np.linalg.norm(raw - truth, axis=1))
            if best is None or distance < best[0]:
                best = (distance, int(fragment_id))
        owner[int(track_id)] = best[1]
    lines = []
    for fragment_id in sorted(poses.fragment_id.unique()):
        mine = [t for t, f in owner.items() if f == fragment_id]
        diameter = float(fragments.loc[fragment_id, "equivalent_diameter_mm"])
        if not mine:
            lines.append({"fragment": fragment_id, "tracks": 0, "diameter_mm": diameter})
            continue
        main = max(mine, key=lambda t: (tracks.track_id == t).sum())
        rows = tracks[(tracks.track_id == main) & (tracks.status == "measured")]
        truth = keyed.loc[[(fragment_id, f) for f in rows.frame]]
        error = (
            rows[["x_raw_mm", "y_raw_mm", "z_raw_mm"]].to_numpy()
            - truth[["tx_mm", "ty_mm", "tz_mm"]].to_numpy()
        )
        t = rows.t_s.to_numpy()
        design = np.column_stack([np.ones_like(t), t - t.mean()])
        coefficients, *_ = np.linalg.lstsq(design, error, rcond=None)
        jitter = np.sqrt(np.mean(np.sum((error - design @ coefficients) ** 2, axis=1)))
        velocity = rows[["vx_smooth_mm_s", "vy_smooth_mm_s", "vz_smooth_mm_s"]].to_numpy()
        true_velocity = truth[["vx_mm_s", "vy_mm_s", "vz_mm_s"]].to_numpy()
        speed_error = np.abs(
            np.linalg.norm(velocity, axis=1) / np.linalg.norm(true_velocity, axis=1) - 1
        )
        acceleration, _ = fit_acceleration(t, rows[["x_raw_mm", "y_raw_mm", "z_raw_mm"]].to_numpy())
        frames_seen = len(poses[poses.fragment_id == fragment_id])
        lines.append(
            {
                "fragment": fragment_id,
                "tracks": len(mine),
                "diameter_mm": diameter,
                "coverage": len(rows) / frames_seen,
                "rmse_mm": float(np.sqrt(np.mean(np.sum(error**2, axis=1)))),
                "jitter_mm": float(jitter),
                "offset_pct": float(100 * np.linalg.norm(error.mean(axis=0)) / diameter),
                "speed_error_pct": float(100 * np.nanmedian(speed_error)),
                "gravity_error_pct": float(
                    100 * np.linalg.norm(acceleration - g) / np.linalg.norm(g)
                ),
            }
        )
    return pd.DataFrame(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--archive", type=Path, help="an experiment folder (else synthesized)")
    parser.add_argument("--scenario", default="clean")
    parser.add_argument("--frames", type=int, default=500)
    args = parser.parse_args(argv)
    if args.archive is None:
        workdir = Path(tempfile.mkdtemp(prefix="bench-tracking-"))
        config = SynthConfig(
            experiments=1,
            fragments=5,
            frames=args.frames,
            size_px=1024,
            scenario=args.scenario,
            board_views=1,
            sphere_views=1,
        )
        start = time.perf_counter()
        (folder,) = synthesize_archive(workdir, config)
        print(f"synthesized {folder} in {time.perf_counter() - start:.0f} s")
    else:
        folder = args.archive
        if not (folder / "experiment.yaml").exists():  # an archive: its first experiment
            folder = sorted(p.parent for p in folder.glob("*/experiment.yaml"))[0]
    experiment = open_experiment(folder)
    config = PipelineConfig()
    cam_a, cam_b = experiment.rig.cameras[:2]
    timings: dict[str, float] = {}
    start = time.perf_counter()
    for camera in (cam_a, cam_b):
        source = experiment.frames(camera.camera_id)
        for frame in experiment.frame_numbers:
            source.read(frame)
    timings["read frames (floor)"] = time.perf_counter() - start
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2, mp_context=get_context("spawn")) as pool:
        list(pool.map(_read_all, [str(folder)] * 2, [cam_a.camera_id, cam_b.camera_id]))
    timings["read frames, 2 processes (floor)"] = time.perf_counter() - start
    start = time.perf_counter()
    result = track_experiment(experiment, config)
    timings["track_experiment, one process"] = time.perf_counter() - start
    print(f"  track_experiment: {result.tracks.track_id.nunique()} tracks")
    tables = []
    total = time.perf_counter()
    for camera in (cam_a, cam_b):
        start = time.perf_counter()
        model = background_model(experiment, camera.camera_id, config.segmentation)
        detections, _problems = segment_camera(
            experiment, camera.camera_id, config.segmentation, model=model
        )
        timings[f"read + segment {camera.camera_id}"] = time.perf_counter() - start
        tables.append(detections)
    detections = pd.concat(tables, ignore_index=True)
    start = time.perf_counter()
    matches = match_detections(detections, cam_a, cam_b, config.stereo)
    timings["match"] = time.perf_counter() - start
    start = time.perf_counter()
    points = triangulate_matches(matches, detections, cam_a, cam_b)
    timings["triangulate"] = time.perf_counter() - start
    start = time.perf_counter()
    gravity = np.asarray(experiment.gravity_rig_mm_s2, dtype=np.float64)
    tracks = track_points(points, config.tracking, fps=experiment.fps, gravity_mm_s2=gravity)
    timings["track"] = time.perf_counter() - start
    start = time.perf_counter()
    tracks = smooth_tracks(tracks, config.motion)
    timings["smooth"] = time.perf_counter() - start
    timings["total (read … smooth)"] = time.perf_counter() - total
    n_frames = len(experiment.frame_numbers)
    print(f"experiment {experiment.experiment_id}: 2 cameras × {n_frames} frames")
    for name, seconds in timings.items():
        print(f"  {name:>24}: {seconds:7.2f} s")
    print(f"  detections {len(detections)}, matches {matches.status.value_counts().to_dict()}")
    print(f"  points {len(points)}, tracks {tracks.track_id.nunique()}")
    truth = folder / "ground_truth"
    scores = _detection_scores(detections, read_table(truth / "projections.parquet"))
    print("  " + ", ".join(f"{k} {v:.4f}" for k, v in scores.items()))
    fragments = read_table(truth / "fragments.parquet").set_index("fragment_id")
    per_fragment = _track_scores(tracks, read_table(truth / "poses.parquet"), fragments, gravity)
    with pd.option_context("display.width", 200, "display.precision", 4):
        print(per_fragment.to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
