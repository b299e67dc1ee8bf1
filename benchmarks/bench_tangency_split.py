"""Where the shape stage of a turning fragment spends its time: the steady tangency fit,
then the tumble, the carvings and the explained-silhouette check; and how the steady and the
tumbling fits compare.

Synthesizes ``rotating`` or ``tumbling`` experiments (as ``bench_spinning`` does), runs them in
this process with SfM off, then for every track that the turning test finds turning times
:func:`fit_tangency_motion` alone and :func:`reconstruct_by_tangency` (fits + carvings +
checks); their difference, less the check timed again on its result, is the rest. It prints
the steady fit's residuals, the chosen model's, and the launch velocity's error of each; and
the tumble fitted whether or not it is kept, with the uncertainties of its inertia
combinations in units of the prior's (a tumble is kept only with three at most
``tumble_measured_share``).

Run: ``.venv/bin/python -m benchmarks.bench_tangency_split [--seeds 15,16] [--distance 450]
[--scenario rotating|tumbling] [--fragments 2] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from fragtrack.config import PipelineConfig, SynthConfig
from fragtrack.errors import GeometryError
from fragtrack.io.archive import open_experiment
from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.ground_truth import read_ground_truth
from fragtrack.io.store import ArtifactStore
from fragtrack.shape.hull import fragment_hull
from fragtrack.shape.reconstruct import fragment_inputs
from fragtrack.shape.rotating.tangency import fit_tangency_motion
from fragtrack.shape.rotating.tangency_shape import (
    _carve,
    _tumble_start,
    reconstruct_by_tangency,
)
from fragtrack.shape.rotating.turning import instant_frames, pose_margin, rigid_margin
from fragtrack.steps.archive import run_archive_in_process
from fragtrack.steps.track import tracking_cameras
from fragtrack.synth.archive import synthesize_archive


def _launch_error_pct(truth: pd.DataFrame, fragment_id: int, frame: int, velocity) -> float:
    """The velocity's error against the true one at ``frame``, % of its speed."""
    row = truth[(truth["fragment_id"] == fragment_id) & (truth["frame"] == frame)]
    if row.empty:
        return float("nan")
    true = row[["vx_mm_s", "vy_mm_s", "vz_mm_s"]].to_numpy()[0]
    return float(100.0 * np.linalg.norm(velocity - true) / np.linalg.norm(true))


def fragment_of(truth: pd.DataFrame, positions: dict[int, np.ndarray]) -> int:
    """The true fragment nearest a track's positions."""
    frame = sorted(positions)[len(positions) // 2]
    rows = truth[truth["frame"] == frame]
    distance = np.linalg.norm(
        rows[["tx_mm", "ty_mm", "tz_mm"]].to_numpy() - positions[frame], axis=1
    )
    return int(rows["fragment_id"].iloc[int(np.argmin(distance))])


def _tumble_report(
    steady_motion, args: tuple, carving: tuple, truth, fragment_id: int, tangency
) -> str:
    """The tumble fitted from the steady fit ``steady_motion`` as
    :func:`reconstruct_by_tangency` does, kept or not: its residuals, velocity error and the
    standard uncertainties of its five inertia combinations in units of the prior's (what
    ``tumble_measured`` counts)."""
    steady = _carve(steady_motion, *carving)
    try:
        start = _tumble_start(steady, carving[0], carving, tangency)
        inertia = np.asarray(start.mesh.moment_inertia, dtype=np.float64)
        tumble = fit_tangency_motion(*args, tangency, start=start.motion, inertia=inertia)
    except GeometryError as exc:
        return f"tumble: {exc}"
    prior = np.r_[[tangency.inertia_axes_sigma_rad] * 3, [tangency.inertia_ratio_sigma] * 2]
    covariance = tumble.covariance[9:14, 9:14] / np.outer(prior, prior)
    shares = np.sqrt(np.clip(np.linalg.eigvalsh(0.5 * (covariance + covariance.T)), 0, None))
    error = _launch_error_pct(truth, fragment_id, tumble.reference_frame, tumble.velocity_mm_s)
    return (
        f"tumble {tumble.rms_mm / tumble.pixel_mm:.2f} px, velocity {error:.3f} %, inertia "
        f"uncertainties / prior {', '.join(f'{v:.3f}' for v in shares)}"
    )


def _split(root: Path, config: PipelineConfig) -> list[tuple[int, float, float, float, str]]:
    experiment = open_experiment(root / "archive" / "exp-000")
    truth = read_ground_truth(root / "archive" / "exp-000").poses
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
        fragment_id = fragment_of(truth, inputs.positions_mm)
        try:
            start = time.perf_counter()
            steady = fit_tangency_motion(*args, shape.tangency)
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
            motion = result.motion
            steady_error = _launch_error_pct(
                truth, fragment_id, steady.reference_frame, steady.velocity_mm_s
            )
            kept_error = _launch_error_pct(
                truth, fragment_id, motion.reference_frame, motion.velocity_mm_s
            )
            kept = "tumble" if motion.inertia is not None else "steady"
            status = (
                f"steady {steady.rms_mm / steady.pixel_mm:.2f} px, velocity {steady_error:.3f} %;"
                f" kept {kept} {motion.rms_mm / motion.pixel_mm:.2f} px, velocity "
                f"{kept_error:.3f} %"
            )
            carving = (
                inputs.contours_by_frame,
                inputs.positions_mm,
                cameras,
                shape.tangency,
                shape.sfm.voxels,
                shape.sfm.pad_px,
                shape.pixel_band_px,
            )
            status += "; " + _tumble_report(
                steady, args, carving, truth, fragment_id, shape.tangency
            )
            out.append((track_id, fit_s, total_s - fit_s - check_s, check_s, status))
        except GeometryError as exc:
            out.append((track_id, np.nan, np.nan, np.nan, str(exc)))
    return out


def synth_config(seed: int, distance_mm: float, scenario: str, fragments: int) -> SynthConfig:
    """One experiment as ``bench_spinning`` draws them: six families, 100–600 rad/s, d_eq ≥
    12 mm, 8-bit, 512², the field of view growing with the working distance."""
    return dataclasses.replace(
        SynthConfig(),
        experiments=1,
        fragments=fragments,
        frames=300,
        size_px=512,
        scenario=scenario,
        seed=seed,
        bit_depth=8,
        shape_kinds=("voronoi_cell", "rock", "lumpy", "flake", "shard", "concave"),
        spin_range_rad_s=(100.0, 600.0),
        volume_range_mm3=(905.0, 20_000.0),
        working_distance_mm=distance_mm,
        field_of_view_mm=120.0 * distance_mm / 300.0,
        board_views=6,
        sphere_views=1,
    )


def sfm_off() -> PipelineConfig:
    """The default settings with SfM off: the tangency fit alone for turning fragments."""
    config = PipelineConfig()
    shape = dataclasses.replace(
        config.shape, sfm=dataclasses.replace(config.shape.sfm, mode="never")
    )
    return dataclasses.replace(config, shape=shape)


def prepared(
    seeds: str,
    distance_mm: float,
    scenario: str,
    fragments: int,
    keep: str,
    config: PipelineConfig,
) -> Iterator[tuple[int, Path]]:
    """Per seed of ``seeds`` (comma-separated), a folder with the experiment's ``archive``
    and the ``store`` of its run, synthesized and run unless ``keep``'s already holds them
    (``keep`` empty: a temporary folder, removed after)."""
    for seed in (int(s) for s in seeds.split(",")):
        with tempfile.TemporaryDirectory(prefix="fragtrack-bench-tangency-") as tmp:
            root = Path(keep) / f"seed-{seed}" if keep else Path(tmp)
            if not (root / "store").exists():
                synth = synth_config(seed, distance_mm, scenario, fragments)
                synthesize_archive(root / "archive", synth)
                run_archive_in_process(root / "archive", ArtifactStore(root / "store"), config)
            yield seed, root


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="15,16")
    parser.add_argument("--distance", type=float, default=450.0)
    parser.add_argument("--scenario", default="rotating", choices=("rotating", "tumbling"))
    parser.add_argument("--fragments", type=int, default=2)
    parser.add_argument("--keep", default="", help="keep the archives and stores under DIR")
    args = parser.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    load = os.getloadavg()[0]
    config = sfm_off()
    experiments = prepared(
        args.seeds, args.distance, args.scenario, args.fragments, args.keep, config
    )
    for seed, root in experiments:
        for track_id, fit_s, rest_s, check_s, status in _split(root, config):
            print(
                f"seed {seed} track {track_id}: steady fit {fit_s:.1f} s, tumble and "
                f"carvings {rest_s:.1f} s, explained-silhouette check {check_s:.1f} s "
                f"({status})"
            )
    print(f"load before {load:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
