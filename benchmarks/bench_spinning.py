"""Spinning fragments through the whole chain, on rigs the methods were not fitted on.

Synthesizes ``rotating`` experiments (100–300 rad/s) and ``clean`` ones (no spin) at several
working distances, bit depths and seeds, runs them in this process with the default
settings, and evaluates them against the truth: per fragment the velocity vector error of
the smoothed velocity (short local fits) and of the free-flight fit over the whole track
(``vx_flight_mm_s``), the launch velocity's error and whether the truth lies within its
2σ in every component, the volume bound's validity, the volume estimate's error, which
fragments were found turning, and the time of the shape stage per fragment.

Run: ``.venv/bin/python -m benchmarks.bench_spinning [--frames 300] [--fragments 2]
[--seeds 11,12] [--distances 300,600,900] [--bit-depth 8] [--shapes voronoi_cell,rock]
[--volumes 905,20000] [--scenarios rotating,tumbling,clean] [--sfm auto|never]
[--tangency first|auto|never] [--no-tumble] [--min-frames N] [--output FILE.csv]``. The true
spin is the mean ``|ω|`` over the frames of the fragment's track (a tumbling body's varies).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from fragtrack.commands.evaluate import evaluate_archive
from fragtrack.config import PipelineConfig, SynthConfig
from fragtrack.io.archive import open_experiment
from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.ground_truth import read_ground_truth
from fragtrack.io.manifest import read_manifest
from fragtrack.io.store import ArtifactStore
from fragtrack.schema import FRAGMENTS
from fragtrack.shape.hull import fragment_hull
from fragtrack.shape.reconstruct import fragment_inputs
from fragtrack.shape.rotating.turning import rigid_margin
from fragtrack.steps.archive import run_archive_in_process
from fragtrack.steps.track import tracking_cameras
from fragtrack.synth.archive import synthesize_archive

COLUMNS = (
    "velocity_vector_error_pct",
    "flight_velocity_error_pct",
    "flight_speed_error_pct",
    "launch_velocity_error_pct",
    "launch_z_max",
)


def _margins(archive: Path, store: ArtifactStore, experiment_id: str) -> dict[int, float]:
    """Per track, the turning test's margin (:func:`rigid_margin`) on its 5-instant hull."""
    experiment = open_experiment(archive / experiment_id)
    outputs = ExperimentStore(store, experiment_id)
    tables = outputs.read_tracking()
    cam_a, cam_b = tracking_cameras(experiment)
    cameras = {cam_a.camera_id: cam_a, cam_b.camera_id: cam_b}
    config = PipelineConfig().shape
    margins = {}
    for track_id in outputs.track_ids():
        inputs = fragment_inputs(
            track_id, tables.tracks, tables.detections, tables.points, tuple(cameras)
        )
        hull = fragment_hull(inputs.contours_by_frame, cameras, inputs.positions_mm, config)
        margins[track_id] = rigid_margin(
            hull, inputs.contours_by_frame, inputs.positions_mm, cameras, config.pixel_band_px
        )
    return margins


def _track_spins(truth_poses: pd.DataFrame, frames_by_fragment: dict[int, np.ndarray]) -> dict:
    """Per true fragment, its mean ``|ω|`` over the frames its track spans, from the true
    orientations of consecutive frames (a tumbling body's rate varies)."""
    spins = {}
    for fragment_id, frames in frames_by_fragment.items():
        poses = truth_poses[truth_poses["fragment_id"] == fragment_id].sort_values("frame")
        poses = poses[poses["frame"].between(frames.min(), frames.max())]
        if len(poses) < 2:
            continue
        quaternions = poses[["qx", "qy", "qz", "qw"]].to_numpy()
        step = Rotation.from_quat(quaternions[1:]) * Rotation.from_quat(quaternions[:-1]).inv()
        spins[fragment_id] = float(np.mean(step.magnitude() / np.diff(poses["t_s"].to_numpy())))
    return spins


def _one(root: Path, synth: SynthConfig, config: PipelineConfig) -> tuple[pd.DataFrame, float]:
    archive, store_dir = root / "archive", root / "store"
    synthesize_archive(archive, synth)
    store = ArtifactStore(store_dir)
    start = time.perf_counter()
    results = run_archive_in_process(archive, store, config)
    run_s = time.perf_counter() - start
    evaluation = evaluate_archive(store, str(archive))
    lines = []
    for result in results:
        experiment = evaluation["experiments"].get(result.experiment_id, {})
        shapes = {int(row["track_id"]): row for row in experiment.get("shape_fragments", [])}
        ground_truth = read_ground_truth(archive / result.experiment_id)
        truth = ground_truth.fragments
        kinds = dict(zip(truth["fragment_id"], truth["shape_kind"], strict=True))
        tracks = ExperimentStore(store, result.experiment_id).read_tracking().tracks
        spans = {
            int(row["fragment_id"]): tracks.loc[
                tracks["track_id"] == int(row["track_id"]), "frame"
            ].to_numpy()
            for row in experiment.get("shape_fragments", [])
            if int(row["track_id"]) >= 0
        }
        spins = _track_spins(ground_truth.poses, spans)
        sizes = dict(zip(truth["fragment_id"], truth["equivalent_diameter_mm"], strict=True))
        fragments = store.read_table(f"{result.experiment_id}/fragments.parquet", FRAGMENTS)
        margins = _margins(archive, store, result.experiment_id)
        shape_s = {
            e.fragment_id: e.duration_s
            for e in read_manifest(store, result.experiment_id).fragments("shape")
        }
        for row in experiment.get("tracking_fragments", []):
            track_id = int(row["track_id"])
            if track_id < 0:
                continue
            mine = fragments[fragments["track_id"] == track_id]
            true = float(shapes.get(track_id, {}).get("true_volume_mm3", np.nan))
            ok = len(mine) and mine["status"].iloc[0] == "ok"
            first = mine.iloc[0] if ok else None
            lines.append(
                {
                    "scenario": synth.scenario,
                    "distance_mm": synth.working_distance_mm,
                    "seed": synth.seed,
                    "track_id": track_id,
                    "shape_kind": kinds.get(shapes.get(track_id, {}).get("fragment_id"), ""),
                    "d_eq_mm": sizes.get(shapes.get(track_id, {}).get("fragment_id"), np.nan),
                    **{name: row.get(name, np.nan) for name in COLUMNS},
                    "rigid_margin": margins.get(track_id, np.nan),
                    "method": mine["method"].iloc[0] if len(mine) else "",
                    "frames_used": int(mine["frames_used"].iloc[0]) if len(mine) else -1,
                    "volume_error_pct": 100.0 * (first["volume_mm3"] / true - 1.0)
                    if first is not None
                    else np.nan,
                    "bound_holds": float(true <= first["volume_bound_hi_mm3"])
                    if first is not None
                    else np.nan,
                    "interval_holds": float(
                        first["volume_lo_mm3"] <= true <= first["volume_hi_mm3"]
                    )
                    if first is not None
                    else np.nan,
                    "shape_s": shape_s.get(track_id, np.nan),
                    "spin_source": first["spin_source"] if first is not None else "",
                    "rotation_note": first["rotation_note"] if first is not None else "",
                    "spin_error_pct": 100.0
                    * (
                        first["spin_rad_s"]
                        / spins.get(shapes.get(track_id, {}).get("fragment_id"), np.nan)
                        - 1.0
                    )
                    if first is not None
                    else np.nan,
                }
            )
    return pd.DataFrame(lines), run_s


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--fragments", type=int, default=2)
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--seeds", default="11,12")
    parser.add_argument("--distances", default="300,600,900")
    parser.add_argument("--bit-depth", type=int, default=8, choices=(8, 12, 16))
    parser.add_argument("--scenarios", default="rotating,clean")
    parser.add_argument(
        "--shapes", default="voronoi_cell,rock", help="comma-separated shape families"
    )
    parser.add_argument(
        "--spin", default="", help="spin range LOW,HIGH in rad/s (default: the scenario's)"
    )
    parser.add_argument(
        "--volumes", default="", help="volume range LOW,HIGH in mm³ (default: the generator's)"
    )
    parser.add_argument("--output", default="", help="write the per-fragment table to this CSV")
    parser.add_argument(
        "--summarize", default="", help="print the summaries of a table written by --output"
    )
    parser.add_argument("--sfm", default="auto", choices=("auto", "never"))
    parser.add_argument("--tangency", default="first", choices=("first", "auto", "never"))
    parser.add_argument(
        "--no-tumble", action="store_true", help="fit steady spins only (shape.tangency.tumble off)"
    )
    parser.add_argument(
        "--min-frames",
        type=int,
        default=None,
        help="frames with both silhouettes that make a tangency fit (default: the config's)",
    )
    args = parser.parse_args(argv)
    if args.summarize:
        _summarize(pd.read_csv(args.summarize, keep_default_na=False, na_values=[""]))
        return 0
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    shape = PipelineConfig().shape
    shape = dataclasses.replace(
        shape,
        sfm=dataclasses.replace(shape.sfm, mode=args.sfm),
        tangency=dataclasses.replace(
            shape.tangency,
            mode=args.tangency,
            tumble=not args.no_tumble,
            min_frames=args.min_frames or shape.tangency.min_frames,
        ),
    )
    config = dataclasses.replace(PipelineConfig(), shape=shape)
    spin_range = tuple(float(v) for v in args.spin.split(",")) if args.spin else None
    volumes = (
        tuple(float(v) for v in args.volumes.split(","))
        if args.volumes
        else SynthConfig().volume_range_mm3
    )
    tables = []
    load = os.getloadavg()[0]
    started = time.perf_counter()
    for scenario in args.scenarios.split(","):
        for distance in (float(d) for d in args.distances.split(",")):
            for seed in (int(s) for s in args.seeds.split(",")):
                synth = dataclasses.replace(
                    SynthConfig(),
                    experiments=1,
                    fragments=args.fragments,
                    frames=args.frames,
                    size_px=args.size,
                    scenario=scenario,
                    seed=seed,
                    bit_depth=args.bit_depth,
                    shape_kinds=tuple(args.shapes.split(",")),
                    spin_range_rad_s=spin_range,
                    volume_range_mm3=volumes,
                    working_distance_mm=distance,
                    field_of_view_mm=120.0 * distance / 300.0,
                    board_views=6,
                    sphere_views=1,
                )
                with tempfile.TemporaryDirectory(prefix="fragtrack-bench-spin-") as tmp:
                    table, run_s = _one(Path(tmp), synth, config)
                print(
                    f"{scenario} {distance:.0f} mm seed {seed}: {len(table)} tracked, {run_s:.0f} s"
                )
                tables.append(table)
    table = pd.concat(tables, ignore_index=True)
    pd.set_option("display.width", 200)
    print(table.round(3).to_string(index=False))
    if args.output:
        table.to_csv(args.output, index=False)
    _summarize(table)
    print(f"\nload before {load:.2f}; {time.perf_counter() - started:.0f} s in all")
    return 0


def _summarize(table: pd.DataFrame) -> None:
    """Per scenario, for issue 14's population (and its fragments with poses), and per
    shape family."""
    table = table.assign(spin_source=table.spin_source.fillna(""))
    if "rotation_note" in table:
        table = table.assign(rotation_note=table.rotation_note.fillna(""))
    for scenario, group in table.groupby("scenario"):
        print(
            f"\n{scenario}: {len(group)} fragments; median velocity vector error smoothed "
            f"{group.velocity_vector_error_pct.median():.3f} %, free flight "
            f"{group.flight_velocity_error_pct.median():.3f} %, launch "
            f"{group.launch_velocity_error_pct.median():.3f} %; flight speed "
            f"{group.flight_speed_error_pct.median():.3f} %; launch within 2σ "
            f"{np.mean(group.launch_z_max <= 2.0):.2f}; bound holds "
            f"{group.bound_holds.mean():.2f}; 90 % interval holds "
            f"{group.interval_holds.mean():.2f}; volume |error| median "
            f"{group.volume_error_pct.abs().median():.1f} %; shape stage median "
            f"{group.shape_s.median():.1f} s per fragment; turning test margin "
            f"{group.rigid_margin.min():+.3f} to {group.rigid_margin.max():+.3f} "
            f"({int((group.rigid_margin < 0).sum())} turning)"
        )
    for fast in ("rotating", "tumbling"):
        target = table[(table.scenario == fast) & (table.d_eq_mm >= 12.0)]
        if not len(target):
            continue
        spin_ok = target.spin_error_pct.abs() <= 1.0
        print(
            f"\n{fast}, d_eq ≥ 12 mm (issue 14's targets): {len(target)} fragments; free-flight "
            f"velocity {target.flight_velocity_error_pct.median():.3f} %, speed "
            f"{target.flight_speed_error_pct.median():.3f} %; spin within 1 % "
            f"{int(spin_ok.sum())}/{len(target)}; volume |error| median "
            f"{target.volume_error_pct.abs().median():.1f} %; rotation measured "
            f"{int(target.method.isin(['sfm', 'tangency']).sum())}/{len(target)}; launch "
            f"within 2σ {np.mean(target.launch_z_max <= 2.0):.2f}; bound holds "
            f"{target.bound_holds.mean():.2f}; 90 % interval holds "
            f"{target.interval_holds.mean():.2f}; shape stage max {target.shape_s.max():.1f} s"
        )
        if "rotation_note" in target:
            for row in target[target.rotation_note != ""].itertuples():
                print(
                    f"  no poses: {row.distance_mm:.0f} mm seed {row.seed} track {row.track_id} "
                    f"({row.shape_kind}, {row.frames_used} frames used): {row.rotation_note}"
                )
        posed = target[target.method.isin(["sfm", "tangency"])]
        if len(posed):
            print(
                f"{fast}, d_eq ≥ 12 mm, with poses: {len(posed)} fragments; free-flight "
                f"velocity {posed.flight_velocity_error_pct.median():.3f} %, speed "
                f"{posed.flight_speed_error_pct.median():.3f} %; spin within 1 % "
                f"{int((posed.spin_error_pct.abs() <= 1.0).sum())}/{len(posed)}; volume "
                f"|error| median {posed.volume_error_pct.abs().median():.1f} %; launch within "
                f"2σ {np.mean(posed.launch_z_max <= 2.0):.2f}; shape stage median "
                f"{posed.shape_s.median():.1f} s, max {posed.shape_s.max():.1f} s"
            )
    for (scenario, kind), group in table.groupby(["scenario", "shape_kind"]):
        print(
            f"{scenario} {kind}: {len(group)} fragments; bound holds "
            f"{group.bound_holds.mean():.2f}; 90 % interval holds "
            f"{group.interval_holds.mean():.2f}; volume |error| median "
            f"{group.volume_error_pct.abs().median():.1f} %; free-flight velocity "
            f"{group.flight_velocity_error_pct.median():.3f} %; spin within 1 % "
            f"{int((group.spin_error_pct.abs() <= 1.0).sum())}/{len(group)} "
            f"({dict(group.spin_source.value_counts())}); methods "
            f"{dict(group.method.value_counts())}"
        )


if __name__ == "__main__":
    raise SystemExit(main())
