"""How far the triangulated silhouette centroids sit from the true centre of mass.

Silhouette centroids of two views are not projections of one 3D point (issue 4, item 3). This
benchmark renders single-fragment synthetic experiments (:mod:`fragtrack.synth`, ``clean``
scenario, 1024², sensor noise), segments both views by background subtraction, triangulates
the two detection centroids and compares the point with the fragment's true centre of mass
(the pose translation). The same is done with the renderer's true instance masks (pixel-centre
centroids), which separates the geometric offset from segmentation error. The alternative centre,
the volume centroid of the two-view visual hull of the detections' contours
(:func:`fragtrack.shape.hull.two_view_hull`), is measured in the same views, one frame at a time
and over the frames of the fragment together (its true path, so registration plays no part).

Run: ``.venv/bin/python -m benchmarks.bench_centroid_offset [--experiments N]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

from fragtrack.config import SegmentationConfig, ShapeConfig, SynthConfig
from fragtrack.segmentation import build_background, segment_frames
from fragtrack.segmentation.contours import contour_from_flat
from fragtrack.shape.hull import fragment_hull, two_view_hull
from fragtrack.stereo.triangulation import triangulate_pixels
from fragtrack.synth.experiment import plan_experiment, render_background, render_frame

_FRAMES = (0, 100, 199)
_BACKGROUND_FRAMES = 4


def measure(seed: int) -> list[dict[str, object]]:
    """Offsets of one single-fragment experiment at a few frames."""
    config = SynthConfig(fragments=1, frames=200, size_px=1024, scenario="clean")
    plan = plan_experiment(f"offset{seed}", config, seed)
    cam_a, cam_b = plan.rig.cameras
    fragment = plan.fragments[0]
    centroids: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] = {}
    for camera in (cam_a, cam_b):
        background = np.stack(
            [render_background(plan, camera.camera_id, i) for i in range(_BACKGROUND_FRAMES)]
        )
        model = build_background(background, bit_depth=config.bit_depth)
        per_frame = {}
        for frame in _FRAMES:
            rendered = render_frame(plan, camera.camera_id, frame)
            detections = segment_frames(
                rendered.image[None],
                [frame],
                model,
                SegmentationConfig(),
                camera_id=camera.camera_id,
                experiment_id=plan.experiment_id,
                fps=config.fps,
            )
            truth = [row for row in rendered.projections if row["fragment_id"] == 1]
            if len(detections) == 0 or not truth or truth[0]["truncated"]:
                continue
            best = detections.loc[detections.area_px.idxmax()]
            per_frame[frame] = (
                np.array([best.u_px, best.v_px]),
                np.array([truth[0]["u_px"], truth[0]["v_px"]]),
                contour_from_flat(best.contour_uv_px),
            )
        centroids[camera.camera_id] = per_frame
    cameras = {cam_a.camera_id: cam_a, cam_b.camera_id: cam_b}
    both = [
        f for f in _FRAMES if f in centroids[cam_a.camera_id] and f in centroids[cam_b.camera_id]
    ]
    contours = {f: {cid: centroids[cid][f][2] for cid in cameras} for f in both}
    path = {f: plan.poses(f)[0][:3, 3] for f in both}
    joint = fragment_hull(contours, cameras, path, ShapeConfig(max_frames=len(_FRAMES)))
    diameter = fragment.shape.equivalent_diameter_mm
    joint_offset = joint.mesh.center_mass if joint.ok else np.full(3, np.nan)
    joint_pct = float(100 * np.linalg.norm(joint_offset) / diameter)
    rows = []
    for frame in both:
        (det_a, mask_a, _), (det_b, mask_b, _) = (
            centroids[cam_a.camera_id][frame],
            centroids[cam_b.camera_id][frame],
        )
        com = path[frame]
        measured = triangulate_pixels(cam_a, det_a, cam_b, det_b)["points"][0]
        from_masks = triangulate_pixels(cam_a, mask_a, cam_b, mask_b)["points"][0]
        hull = two_view_hull(contours[frame], cameras, com)
        # The hull's origin is the point it was placed at (here the true centre).
        hull_pct = (
            float(100 * np.linalg.norm(hull.mesh.center_mass) / diameter) if hull.ok else np.nan
        )
        rows.append(
            {
                "seed": seed,
                "frame": frame,
                "kind": fragment.shape.kind,
                "diameter_mm": diameter,
                "offset_mm": float(np.linalg.norm(measured - com)),
                "offset_pct": float(100 * np.linalg.norm(measured - com) / diameter),
                "mask_offset_mm": float(np.linalg.norm(from_masks - com)),
                "segmentation_mm": float(np.linalg.norm(measured - from_masks)),
                "offset_x_mm": float(measured[0] - com[0]),
                "offset_y_mm": float(measured[1] - com[1]),
                "offset_z_mm": float(measured[2] - com[2]),
                "hull_offset_pct": hull_pct,
                "joint_hull_offset_pct": joint_pct,
                "joint_hull_x_mm": float(joint_offset[0]),
                "joint_hull_y_mm": float(joint_offset[1]),
                "joint_hull_z_mm": float(joint_offset[2]),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=24)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    rows = [row for seed in range(args.experiments) for row in measure(seed)]
    table = pd.DataFrame(rows)
    elapsed = time.perf_counter() - start
    print(f"{len(table)} views of {table.seed.nunique()} fragments ({elapsed:.0f} s)")
    print(
        f"equivalent diameter: median {table.diameter_mm.median():.1f} mm "
        f"({table.diameter_mm.min():.1f}–{table.diameter_mm.max():.1f})"
    )
    for name, group in [("all", table), *table.groupby("kind")]:
        print(
            f"{name:>13}: n={len(group):3d}  offset median {group.offset_mm.median():.3f} mm "
            f"(p90 {group.offset_mm.quantile(0.9):.3f})  "
            f"{group.offset_pct.median():.2f} % of diameter "
            f"(p90 {group.offset_pct.quantile(0.9):.2f})"
            f"  true-mask offset median {group.mask_offset_mm.median():.3f} mm  "
            f"segmentation part median {group.segmentation_mm.median():.3f} mm  "
            f"hull centroid {group.hull_offset_pct.median():.2f} % "
            f"(p90 {group.hull_offset_pct.quantile(0.9):.2f}), over {len(_FRAMES)} frames "
            f"{group.joint_hull_offset_pct.median():.2f} %"
        )
    spread = table.groupby("seed")[["offset_x_mm", "offset_y_mm", "offset_z_mm"]].std()
    print(
        f"offset change between frames of one fragment (std per axis, median): "
        f"{float(np.nanmedian(spread.to_numpy())):.3f} mm"
    )
    # Per fragment, paired: the track's mean silhouette offset against the joint hull's.
    per_fragment = table.groupby("seed").agg(
        diameter_mm=("diameter_mm", "first"),
        x=("offset_x_mm", "mean"),
        y=("offset_y_mm", "mean"),
        z=("offset_z_mm", "mean"),
        hull=("joint_hull_offset_pct", "first"),
        hx=("joint_hull_x_mm", "first"),
        hy=("joint_hull_y_mm", "first"),
        hz=("joint_hull_z_mm", "first"),
    )
    silhouette = 100 * np.linalg.norm(per_fragment[["x", "y", "z"]], axis=1)
    silhouette /= per_fragment.diameter_mm.to_numpy()
    hull = per_fragment.hull.to_numpy()
    both = np.isfinite(hull)
    print(
        f"per fragment ({int(both.sum())}): mean silhouette offset median "
        f"{np.median(silhouette[both]):.2f} %, joint hull {np.median(hull[both]):.2f} %; the hull "
        f"is closer for {int(np.sum(hull[both] < silhouette[both]))}, paired difference "
        f"(hull − silhouette) median {np.median(hull[both] - silhouette[both]):+.2f} points"
    )
    # A blend (1 − k)·silhouette + k·hull: k chosen on the even seeds, scored on the odd ones.
    s_vec = per_fragment[["x", "y", "z"]].to_numpy()[both]
    h_vec = per_fragment[["hx", "hy", "hz"]].to_numpy()[both]
    d = per_fragment.diameter_mm.to_numpy()[both]
    even = per_fragment.index.to_numpy()[both] % 2 == 0
    weights = np.linspace(0.0, 1.0, 11)

    def blend_median(k: float, mask: np.ndarray) -> float:
        error = np.linalg.norm((1 - k) * s_vec[mask] + k * h_vec[mask], axis=1) / d[mask]
        return float(100 * np.median(error))

    best = min(weights, key=lambda k: blend_median(k, even))
    cosine = np.sum(s_vec * h_vec, axis=1) / (
        np.linalg.norm(s_vec, axis=1) * np.linalg.norm(h_vec, axis=1)
    )
    print(
        f"blend: median cosine between the two offsets {np.median(cosine):.2f}; k = {best:.1f} "
        f"chosen on {int(even.sum())} fragments; held out ({int((~even).sum())}): silhouette "
        f"{blend_median(0.0, ~even):.2f} %, hull {blend_median(1.0, ~even):.2f} %, blend "
        f"{blend_median(best, ~even):.2f} %"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
