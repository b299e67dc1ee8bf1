"""Centre of mass from the hull against the silhouette centroid, on a run's store and its truth.

For every true fragment of an experiment the track that matched it (``fragtrack.evaluate``)
gets its hull (``fragment_inputs`` + ``fragment_hull``, default ``ShapeConfig``) and then these
centres, each re-smoothed with the default ``MotionConfig`` and scored like ``fragtrack
evaluate`` (centroid offset in % of d_eq, velocity error %, fitted acceleration against g):

- ``silhouette``: the triangulated silhouette centroids (what tracking writes);
- ``constant``: those shifted by the hull centroid's mean offset from them;
- ``hull``: :func:`fragtrack.tracking.centre.centre_track` with ``level="hull"`` (the
  pipeline's ``hull_centre: full``): the hull's centroid;
- ``hull_drift``: the same with ``level="silhouette"`` (``hull_centre: drift``): the bias's
  change removed, the silhouette's mean offset kept;
- ``two_view``: the centroid of each frame's own two-view hull (every ``--two-view-step``-th
  measured frame with contours; no velocity figure);
- ``registered_full`` / ``registered_drift``: the hull re-cut along its own corrected path
  (:func:`fragtrack.tracking.centre.registered_centres`, ``ShapeConfig.centre_rounds``), then
  ``level="hull"`` / ``"silhouette"``; ``registered_drift`` is ``hull_centre: drift``;
- ``frontier``: :func:`fragtrack.tracking.frontier.frontier_centres` (``hull_centre:
  frontier``, the pipeline's default): displacements from the epipolar tangencies of the
  silhouettes, no hull; the silhouette's mean offset kept (``--fast``: only this, the
  silhouette and ``true_shape``);
- diagnostics, not available in a real run: ``true_shape`` (the true mesh in place of the hull)
  and ``hull_true_path`` (the hull cut along the true centre-of-mass path).

Usage: ``python -m benchmarks.bench_hull_centre --store STORE --truth ARCHIVE_EXPERIMENT``
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd
import trimesh

from fragtrack.config import MotionConfig, ShapeConfig
from fragtrack.evaluate import evaluate_tracking, quaternion_to_rotation
from fragtrack.io.archive import open_experiment
from fragtrack.io.ground_truth import read_ground_truth
from fragtrack.io.store import ArtifactStore
from fragtrack.schema import DETECTIONS, POINTS, TRACKS, conform
from fragtrack.shape.hull import fragment_hull, two_view_hull
from fragtrack.shape.reconstruct import fragment_inputs
from fragtrack.tracking.centre import centre_track, registered_centres
from fragtrack.tracking.frontier import frontier_centres
from fragtrack.tracking.motion import fit_acceleration, smooth_tracks

RAW = ["x_raw_mm", "y_raw_mm", "z_raw_mm"]
CENTRE = ["x_centre_mm", "y_centre_mm", "z_centre_mm"]
TRUE = ["tx_mm", "ty_mm", "tz_mm"]


def _tracks(store: ArtifactStore, experiment_id: str) -> pd.DataFrame:
    path = store.path(store.experiment(experiment_id).tracks)
    frame = pd.read_parquet(path)  # as written: a store may predate the centre columns
    for column in TRACKS.names:
        if column not in frame:  # a store written before the centre columns
            frame[column] = np.nan
    frame["centre_source"] = ""  # the baseline: smoothed from the silhouette centroids
    return conform(frame, TRACKS)


def _scores(tracks, truth, gravity) -> dict[int, dict[str, float]]:
    result = evaluate_tracking(tracks, truth.poses, truth.projections, truth.fragments, gravity)
    out = {}
    for line in result.fragments.to_dict("records"):
        if line.get("track_id", -1) >= 0 and "centroid_offset_pct" in line:
            out[int(line["fragment_id"])] = line
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", required=True)
    parser.add_argument("--truth", required=True, help="the experiment folder")
    parser.add_argument("--two-view-step", type=int, default=10)
    parser.add_argument(
        "--references",
        type=int,
        default=ShapeConfig().frontier_references,
        help="frontier: frames registered jointly",
    )
    parser.add_argument(
        "--fast",
        action="store_true",
        help="only the silhouette, frontier and true-shape variants (no hull re-cuts)",
    )
    args = parser.parse_args()
    experiment = open_experiment(args.truth)
    truth = read_ground_truth(args.truth)
    store = ArtifactStore(args.store)
    eid = experiment.experiment_id
    keys = store.experiment(eid)
    tracks = smooth_tracks(_tracks(store, eid), MotionConfig())
    detections = store.read_table(keys.detections, DETECTIONS)
    points = store.read_table(keys.points, POINTS)
    cam_a, cam_b = experiment.rig.cameras[:2]
    cameras = {cam_a.camera_id: cam_a, cam_b.camera_id: cam_b}
    gravity = np.asarray(experiment.gravity_rig_mm_s2, dtype=np.float64)
    base = _scores(tracks, truth, gravity)
    owner = evaluate_tracking(
        tracks, truth.poses, truth.projections, truth.fragments, gravity
    ).owner
    diameters = dict(
        zip(truth.fragments["fragment_id"], truth.fragments["equivalent_diameter_mm"], strict=True)
    )
    variants: dict[str, pd.DataFrame] = {}
    extra: dict[int, dict[str, float]] = {}
    timings = []
    registration_s = []
    frontier_s = []
    shape = ShapeConfig(hull_centre="drift")  # the hull variants; frontier is its own
    for fragment_id, track_id in sorted(owner.items()):
        rows = tracks[tracks["track_id"] == track_id]
        inputs = fragment_inputs(track_id, tracks, detections, points, tuple(cameras))
        hull = fragment_hull(inputs.contours_by_frame, cameras, inputs.positions_mm, shape)
        if not hull.ok:
            print(f"fragment {fragment_id} (track {track_id}): no hull ({hull.status})")
            continue
        start = time.perf_counter()
        centred = centre_track(rows, hull.mesh, cam_a, cam_b, level="hull")
        timings.append((time.perf_counter() - start, int((rows["status"] == "measured").sum())))
        constant = rows.copy()
        measured = constant["status"] == "measured"
        smooth = rows[["x_smooth_mm", "y_smooth_mm", "z_smooth_mm"]].to_numpy(np.float64)
        shift = np.nanmean(smooth[measured.to_numpy()] - rows.loc[measured, RAW].to_numpy(), 0)
        constant[CENTRE] = rows[RAW].to_numpy(np.float64) + shift + hull.mesh.center_mass
        constant["centre_source"] = np.where(measured, "hull", "silhouette")
        pose = truth.poses[truth.poses["fragment_id"] == fragment_id].set_index("frame")
        rotation = quaternion_to_rotation(*pose[["qw", "qx", "qy", "qz"]].iloc[0].to_numpy())
        true_mesh = trimesh.load(truth.mesh_path(fragment_id), force="mesh")
        true_mesh.vertices = true_mesh.vertices @ rotation.T
        true_shape = centre_track(rows, true_mesh, cam_a, cam_b, level="hull")
        start = time.perf_counter()
        frontier = frontier_centres(
            rows,
            inputs.contours_by_frame,
            inputs.positions_mm,
            cameras,
            references=args.references,
        )
        frontier_s.append((time.perf_counter() - start, len(inputs.contours_by_frame)))
        variants.setdefault("true_shape", []).append(true_shape)
        if frontier is not None:
            variants.setdefault("frontier", []).append(frontier)
        if args.fast:
            continue
        drift = centre_track(rows, hull.mesh, cam_a, cam_b, level="silhouette")
        start = time.perf_counter()
        registered = {
            level: registered_centres(
                rows,
                inputs.contours_by_frame,
                inputs.positions_mm,
                cameras,
                shape=shape,
                motion=MotionConfig(),
                rounds=shape.centre_rounds,
                relaxation=shape.centre_relaxation,
                level=level,
                mesh=hull.mesh,
            )
            for level in ("hull", "silhouette")
        }
        registration_s.append((time.perf_counter() - start) / 2)
        on_path = {
            f: pose.loc[f, TRUE].to_numpy(np.float64)
            for f in inputs.contours_by_frame
            if f in pose.index
        }
        path_hull = fragment_hull(inputs.contours_by_frame, cameras, on_path, ShapeConfig())
        path = (
            centre_track(rows, path_hull.mesh, cam_a, cam_b, level="hull") if path_hull.ok else None
        )
        for name, table in (
            ("constant", constant),
            ("hull", centred),
            ("hull_drift", drift),
            ("registered_full", registered["hull"][0] if registered["hull"] else None),
            ("registered_drift", registered["silhouette"][0] if registered["silhouette"] else None),
            ("hull_true_path", path),
        ):
            if table is not None:
                variants.setdefault(name, []).append(table)
        # two-view hull per frame
        frames = sorted(f for f in inputs.contours_by_frame if f in pose.index)
        frames = frames[:: args.two_view_step]
        centres, times, true = [], [], []
        for frame in frames:
            views = inputs.contours_by_frame[frame]
            if len(views) < 2:
                continue
            single = two_view_hull(views, cameras, inputs.positions_mm[frame])
            if single.ok:
                centres.append(inputs.positions_mm[frame] + single.mesh.center_mass)
                times.append(float(rows.loc[rows["frame"] == frame, "t_s"].iloc[0]))
                true.append(pose.loc[frame, TRUE].to_numpy(np.float64))
        if len(centres) >= 5:
            error = np.array(centres) - np.array(true)
            acceleration, _ = fit_acceleration(np.array(times), np.array(centres))
            extra[fragment_id] = {
                "offset_pct": 100 * np.linalg.norm(error.mean(0)) / diameters[fragment_id],
                "g_pct": 100 * np.linalg.norm(acceleration - gravity) / np.linalg.norm(gravity),
                "frames": len(centres),
            }
    scores = {"silhouette": base}
    for name, tables in variants.items():
        ids = {int(t) for table in tables for t in table["track_id"].unique()}
        merged = pd.concat([tracks[~tracks["track_id"].isin(ids)], *tables], ignore_index=True)
        scores[name] = _scores(smooth_tracks(merged, MotionConfig()), truth, gravity)
    print(f"store {args.store}, experiment {eid}")
    print("| fragment (d mm) | frames | centre | offset % d_eq | v err % | g err % |")
    print("| --- | --- | --- | --- | --- | --- |")
    for fragment_id in sorted(owner):
        for name, by_fragment in scores.items():
            line = by_fragment.get(fragment_id)
            if line is None or (name != "silhouette" and fragment_id not in scores["true_shape"]):
                continue
            print(
                f"| {fragment_id} ({diameters[fragment_id]:.1f}) | {int(line['frames'])} | "
                f"{name} | {line['centroid_offset_pct']:.2f} | "
                f"{line['velocity_error_pct']:.3f} | {line['gravity_error_pct']:.2f} |"
            )
        if fragment_id in extra:
            e = extra[fragment_id]
            print(
                f"| {fragment_id} ({diameters[fragment_id]:.1f}) | {e['frames']} | two_view | "
                f"{e['offset_pct']:.2f} | – | {e['g_pct']:.2f} |"
            )
    for seconds, frames in timings:
        print(f"centre_track: {seconds:.2f} s for {frames} measured frames")
    for seconds, frames in frontier_s:
        print(f"frontier_centres: {seconds:.2f} s for {frames} whole frames")
    for seconds in registration_s:
        print(f"registered_centres ({shape.centre_rounds} rounds): {seconds:.1f} s")


if __name__ == "__main__":
    main()
