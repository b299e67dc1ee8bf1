"""How far the tumble's fit lands from the truth: per turning track of synthesized tumbling
experiments, the tangency residual of the true motion and of the fitted tumble in each of the
fit's growing windows, their moments of inertia and the silhouettes the fit left out.

The true motion (centre of mass, velocity and ω at the fit's reference frame, the mesh's
inertia turned into the fit's object frame) is scored with the fit's own residuals
(:mod:`fragtrack.shape.rotating.tangency`): where the true motion matches the tangencies
better than the fit, the fit ended in another minimum; where it does not, the silhouettes
themselves disagree with a rigid body.

Run: ``.venv/bin/python -m benchmarks.bench_tumble_search [--seeds 21] [--distance 450]
[--fragments 3] [--keep DIR]`` (``--keep``: the archives and stores of
``bench_tangency_split --scenario tumbling --keep DIR`` are reused where they are there).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from benchmarks.bench_tangency_split import fragment_of, prepared, sfm_off
from fragtrack.config import PipelineConfig
from fragtrack.errors import GeometryError
from fragtrack.io.archive import open_experiment
from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.ground_truth import read_ground_truth
from fragtrack.io.store import ArtifactStore
from fragtrack.shape.reconstruct import fragment_inputs
from fragtrack.shape.rotating import tangency
from fragtrack.shape.rotating.tangency_shape import reconstruct_by_tangency
from fragtrack.steps.track import tracking_cameras
from fragtrack.tracking.frontier import hull_rays


def _ratios(inertia: np.ndarray) -> str:
    moments = np.linalg.eigvalsh(inertia)
    return " : ".join(f"{m / moments[0]:.2f}" for m in moments)


def _left_out(excluded: tuple[tuple[int, str], ...]) -> str:
    """The silhouettes the fit left out, per camera: how many and their frames' range."""
    if not excluded:
        return "no silhouette"
    parts = []
    for camera in sorted({c for _, c in excluded}):
        frames = sorted(f for f, c in excluded if c == camera)
        parts.append(f"{camera} {len(frames)} ({frames[0]}–{frames[-1]})")
    return ", ".join(parts)


def _true_rms_px(root: Path, track_id: int, config: PipelineConfig) -> str:
    """One line: the true motion's and the fit's residuals per window, and the moments."""
    experiment = open_experiment(root / "archive" / "exp-000")
    truth = read_ground_truth(root / "archive" / "exp-000")
    tables = ExperimentStore(ArtifactStore(root / "store"), "exp-000").read_tracking()
    cam_a, cam_b = tracking_cameras(experiment)
    cameras = {cam_a.camera_id: cam_a, cam_b.camera_id: cam_b}
    ids = list(cameras)
    gravity = np.asarray(experiment.gravity_rig_mm_s2, np.float64)
    tangency_config = config.shape.tangency
    inputs = fragment_inputs(
        track_id, tables.tracks, tables.detections, tables.points, tuple(cameras)
    )
    args = (inputs.contours_by_frame, inputs.positions_mm, cameras, experiment.fps, gravity)
    try:
        result = reconstruct_by_tangency(*args, tangency_config)
        motion, verdict = result.motion, "kept"
    except GeometryError as error:
        motion, verdict = None, f"rejected ({error})"
    steady = tangency.fit_tangency_motion(*args, tangency_config)
    fragment_id = fragment_of(truth.poses, inputs.positions_mm)
    poses = truth.poses[truth.poses["fragment_id"] == fragment_id].set_index("frame")
    reference = steady.reference_frame
    if not {reference - 1, reference, reference + 1} <= set(poses.index):
        return f"track {track_id}: no true pose about its reference frame"
    quaternion = ["qx", "qy", "qz", "qw"]
    rotation0 = Rotation.from_quat(poses.loc[reference, quaternion].to_numpy(np.float64))
    around = Rotation.from_quat(poses.loc[[reference - 1, reference + 1], quaternion].to_numpy())
    omega = (around[1] * around[0].inv()).as_rotvec() * experiment.fps / 2.0
    row = truth.fragments[truth.fragments["fragment_id"] == fragment_id].iloc[0]
    mesh = trimesh.load(
        root / "archive" / "exp-000" / "ground_truth" / row["mesh_file"], force="mesh"
    )
    matrix = rotation0.as_matrix()
    inertia = matrix @ np.asarray(mesh.moment_inertia) @ matrix.T
    moments, axes = np.linalg.eigh(inertia)
    start = (axes, tangency._second_moments(moments))
    theta = np.concatenate(
        [
            poses.loc[reference, ["tx_mm", "ty_mm", "tz_mm"]].to_numpy(np.float64),
            poses.loc[reference, ["vx_mm_s", "vy_mm_s", "vz_mm_s"]].to_numpy(np.float64),
            omega,
            np.zeros(5),
        ]
    )
    frames = np.array(
        sorted(
            f
            for f, views in inputs.contours_by_frame.items()
            if all(c in views and len(views[c]) >= 3 for c in ids) and f in inputs.positions_mm
        )
    )
    times = (frames - reference) / experiment.fps
    per_camera = [
        hull_rays(
            cameras[c],
            [np.asarray(inputs.contours_by_frame[int(f)][c], np.float64) for f in frames],
            tangency_config.smoothing,
        )
        for c in ids
    ]
    rays = [[per_camera[k][s] for k in range(2)] for s in range(len(frames))]
    centres = np.array([cameras[c].center_rig_mm for c in ids])
    conditions = {
        "max_half_angle": np.radians(tangency_config.max_half_angle_deg),
        "max_span": np.radians(tangency_config.max_span_deg),
        "min_baseline_mm": tangency_config.min_baseline_mm,
    }
    true_rms = []
    for span, _ in steady.stages:
        views = tangency._views(
            rays, tangency._slots_within(times, span, tangency_config.frames), times
        )
        problem = tangency._Problem(views, centres, gravity, start)
        usable = problem.usable(theta, conditions)
        residuals, _, _ = problem.residuals(theta, problem.v1[usable], problem.v2[usable])
        true_rms.append(1.4826 * float(np.median(np.abs(residuals))) / steady.pixel_mm)
    windows = ", ".join(f"{span * 1e3:.1f}" for span, _ in steady.stages)
    fitted = (
        f"fit ({'tumble' if motion.inertia is not None else 'steady'}) "
        + ", ".join(f"{rms / motion.pixel_mm:.2f}" for _, rms in motion.stages)
        + (f"; moments {_ratios(motion.inertia)}" if motion.inertia is not None else "")
        + f"; left out {_left_out(motion.excluded)}"
        if motion is not None
        else "fit: none"
    )
    return (
        f"track {track_id} ({row['shape_kind']}, {len(frames)} frames of "
        f"{frames.min()}–{frames.max()}), windows ±{windows} ms: true motion "
        + ", ".join(f"{r:.2f}" for r in true_rms)
        + " px; steady "
        + ", ".join(f"{rms / steady.pixel_mm:.2f}" for _, rms in steady.stages)
        + f" px; {fitted}; true moments {_ratios(inertia)}; {verdict}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="21")
    parser.add_argument("--distance", type=float, default=450.0)
    parser.add_argument("--fragments", type=int, default=3)
    parser.add_argument("--keep", default="", help="reuse or keep the archives under DIR")
    args = parser.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    load = os.getloadavg()[0]
    config = sfm_off()
    experiments = prepared(args.seeds, args.distance, "tumbling", args.fragments, args.keep, config)
    for seed, root in experiments:
        outputs = ExperimentStore(ArtifactStore(root / "store"), "exp-000")
        for track_id in outputs.track_ids():
            try:
                print(f"seed {seed} " + _true_rms_px(root, track_id, config))
            except GeometryError as error:
                print(f"seed {seed} track {track_id}: no fit ({error})")
    print(f"load before {load:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
