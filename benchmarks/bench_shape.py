"""Shape benchmark: the hull bound, the prior's estimate and interval, the paper's box case,
cones against parallel extrusion off-axis, and the hull's time over a 50-frame track.

    .venv/bin/python -m benchmarks.bench_shape [--fragments 60] [--boxes 30] [--precise 12]

The validation fragments are :mod:`benchmarks.shape_samples` seeds 0 … N−1 (cells and rocks,
alternating), seeds 100 … 100+B−1 (boxes, aligned / near-aligned / random in turn) and
seeds 200 … 200+P−1 (boxes in turn in precise, paper-like rigs); the
shipped prior was calibrated on seeds ≥ 1000 (``benchmarks/calibrate_shape_prior.py``), so none
of them was used for calibrating. Prints every figure it measured, overall and per kind.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import trimesh

from benchmarks.shape_samples import ORIENTATIONS, make_sample
from fragtrack.config import ShapeConfig
from fragtrack.records import Camera
from fragtrack.shape.hull import fragment_hull
from fragtrack.shape.metrics import chamfer_distance, volume_iou
from fragtrack.shape.prior import shipped_prior
from fragtrack.shape.silhouette import silhouette_contour
from fragtrack.shape.volume import estimate_volume
from fragtrack.synth.rig import make_rig, working_point
from fragtrack.synth.shapes import random_rotation, random_shape


def perpendicular_rig(distance_mm: float, focal_px: float) -> dict[str, Camera]:
    """cam0 at the origin along +Z, cam1 at (D, 0, D) along −X: exactly 90°, no distortion."""
    rotation = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    centre = np.array([distance_mm, 0.0, distance_mm])
    common = {"width": 1024, "height": 1024, "fx": focal_px, "fy": focal_px, "cx": 511.5}
    return {
        "cam0": Camera("cam0", cy=511.5, **common),
        "cam1": Camera(
            "cam1",
            cy=511.5,
            rotation_cam_from_rig=rotation,
            translation_cam_from_rig_mm=-rotation @ centre,
            **common,
        ),
    }


def _contours(cameras, mesh, positions, rotation):
    return {
        f: {cid: silhouette_contour(c, mesh, rotation, p) for cid, c in cameras.items()}
        for f, p in positions.items()
    }


BOX_SEED = 100
PRECISE_SEED = 200


def validation(count: int, boxes: int, precise: int) -> None:
    prior = shipped_prior()
    rows = []
    jobs = [(seed, ("voronoi_cell", "rock")[seed % 2], None, "make_rig") for seed in range(count)]
    jobs += [
        (seed, "box", ORIENTATIONS[seed % len(ORIENTATIONS)], rig)
        for first, number, rig in (
            (BOX_SEED, boxes, "make_rig"),
            (PRECISE_SEED, precise, "precise"),
        )
        for seed in range(first, first + number)
    ]
    for seed, kind, orientation, rig in jobs:
        sample = make_sample(seed, kind=kind, orientation=orientation, rig=rig)
        hull = sample.hull
        truth = sample.shape.volume_mm3
        if not hull.ok:
            rows.append({"ok": False})
            continue
        estimate = estimate_volume(hull, prior)
        true_mesh = sample.shape.mesh.copy()
        true_mesh.vertices = true_mesh.vertices @ sample.rotation_rig_from_object.T
        rows.append(
            {
                "ok": True,
                "kind": sample.shape.kind,
                "group": sample.shape.kind
                + (f"/{sample.orientation}" if sample.shape.kind == "box" else ""),
                "rig": sample.rig,
                "extrapolated": estimate.extrapolated,
                "bound_holds": truth <= hull.volume_band_hi_mm3,
                "bound_error_pct": (hull.volume_bound_mm3 / truth - 1) * 100,
                "estimate_error_pct": (estimate.volume_mm3 / truth - 1) * 100,
                "covered": estimate.volume_lo_mm3 <= truth <= estimate.volume_hi_mm3,
                "width_pct": (estimate.volume_hi_mm3 - estimate.volume_lo_mm3) / truth * 100,
                "iou": volume_iou(hull.mesh, true_mesh),
                "chamfer_mm": chamfer_distance(hull.mesh, true_mesh, samples=3000),
                "size_mm": sample.shape.equivalent_diameter_mm,
                "frames": len(hull.frames_used),
            }
        )
    ok = [r for r in rows if r["ok"]]
    print(
        f"validation: {len(rows)} fragments (seeds 0-{count - 1}, boxes {BOX_SEED}-"
        f"{BOX_SEED + boxes - 1}, precise rigs {PRECISE_SEED}-{PRECISE_SEED + precise - 1}), "
        f"{len(ok)} with a hull"
    )
    groups = ["all", "voronoi_cell", "rock"]
    if boxes or precise:
        groups += ["box"] + [f"box/{o}" for o in ORIENTATIONS] + ["precise"]
    for kind in groups:
        part = [r for r in ok if kind in ("all", r["kind"], r["group"], r["rig"])]
        if not part:
            continue
        bound = np.array([r["bound_error_pct"] for r in part])
        err = np.array([r["estimate_error_pct"] for r in part])
        print(
            f"  {kind:13s} n={len(part):3d}"
            f" bound_coverage={np.mean([r['bound_holds'] for r in part]):.3f}"
            f" bound_median_error_pct={np.median(bound):+.1f}"
            f" (5-95 %: {np.percentile(bound, 5):+.1f}"
            f"…{np.percentile(bound, 95):+.1f})"
            f" estimate_median_abs_error_pct={np.median(np.abs(err)):.1f}"
            f" p90={np.percentile(np.abs(err), 90):.1f} bias={np.median(err):+.1f}"
            f" interval_coverage={np.mean([r['covered'] for r in part]):.3f}"
            f" interval_width_pct={np.median([r['width_pct'] for r in part]):.0f}"
            f" iou={np.median([r['iou'] for r in part]):.3f}"
            f" chamfer_mm={np.median([r['chamfer_mm'] for r in part]):.3f}"
            f" extrapolated={np.sum([r['extrapolated'] for r in part])}"
        )


def box_case() -> None:
    # The paper's case: a box-like fragment with its faces aligned with both cameras, 300 mm
    # away, lens as in make_rig (1024 px over 120 mm), moving 20 mm diagonally (5 frames).
    cameras = perpendicular_rig(300.0, 1024 * 300.0 / 120.0)
    box = trimesh.creation.box((10.0, 8.0, 6.0))
    centre = np.array([0.0, 0.0, 300.0])
    prior = shipped_prior()
    direction = np.ones(3) / np.sqrt(3.0)
    for label, positions in (
        ("one frame", {0: centre}),
        ("track 20 mm, 5 frames", {f: centre + (f / 4 - 0.5) * 20.0 * direction for f in range(5)}),
    ):
        contours = _contours(cameras, box, positions, np.eye(3))
        for method in ("cones", "parallel"):
            hull = fragment_hull(contours, cameras, positions, ShapeConfig(method=method))
            estimate = estimate_volume(hull, prior)
            print(
                f"box 10×8×6 mm aligned, {label}, {method}: bound error "
                f"{(hull.volume_bound_mm3 / box.volume - 1) * 100:+.2f} %, band "
                f"{(hull.volume_band_lo_mm3 / box.volume - 1) * 100:+.1f}…"
                f"{(hull.volume_band_hi_mm3 / box.volume - 1) * 100:+.1f} %, estimate "
                f"{(estimate.volume_mm3 / box.volume - 1) * 100:+.1f} % "
                f"[{(estimate.volume_lo_mm3 / box.volume - 1) * 100:+.0f}, "
                f"{(estimate.volume_hi_mm3 / box.volume - 1) * 100:+.0f}] %"
                f"{' (prior extrapolated)' if estimate.extrapolated else ''}"
            )


def off_axis(count: int = 12) -> None:
    # Wide lens (f = 1200 px, ±23° field) so that fragments sit 10° and 20° off cam0's axis.
    cameras = perpendicular_rig(300.0, 1200.0)
    rng = np.random.default_rng(77)
    shapes = [(random_shape(rng, (500.0, 3000.0)), random_rotation(rng)) for _ in range(count)]
    for angle in (0.0, 10.0, 20.0):
        centre = np.array([300.0 * np.tan(np.radians(angle)), 0.0, 300.0])
        diffs, cone_err, prism_err, overlap = [], [], [], []
        for shape, rotation in shapes:
            contours = _contours(cameras, shape.mesh, {0: centre}, rotation)
            cones = fragment_hull(contours, cameras, {0: centre}, ShapeConfig(method="cones"))
            prism = fragment_hull(contours, cameras, {0: centre}, ShapeConfig(method="parallel"))
            diffs.append((prism.volume_bound_mm3 / cones.volume_bound_mm3 - 1) * 100)
            cone_err.append((cones.volume_bound_mm3 / shape.volume_mm3 - 1) * 100)
            prism_err.append((prism.volume_bound_mm3 / shape.volume_mm3 - 1) * 100)
            overlap.append(volume_iou(cones.mesh, prism.mesh))
            assert shape.volume_mm3 <= cones.volume_band_hi_mm3
        print(
            f"off-axis {angle:4.1f}°: parallel − cones volume {np.mean(diffs):+.2f} % mean "
            f"({np.min(diffs):+.2f}…{np.max(diffs):+.2f}); bound error cones "
            f"{np.median(cone_err):+.1f} %, parallel {np.median(prism_err):+.1f} %"
            f" (median of {count}); IoU(cones, parallel) {np.median(overlap):.3f}"
        )


def timing(count: int = 6) -> None:
    rows = []
    for seed in range(count):
        rng = np.random.default_rng(500 + seed)
        rig = make_rig(rng)
        cameras = {c.camera_id: c for c in rig.cameras}
        shape = random_shape(rng, (1000.0, 8000.0))
        rotation = random_rotation(rng)
        direction = rng.standard_normal(3)
        direction /= np.linalg.norm(direction)
        positions = {f: working_point(300.0) + (f / 49 - 0.5) * 40.0 * direction for f in range(50)}
        contours = _contours(cameras, shape.mesh, positions, rotation)
        for max_frames in (5, 10):
            start = time.perf_counter()
            hull = fragment_hull(contours, cameras, positions, ShapeConfig(max_frames=max_frames))
            rows.append((max_frames, time.perf_counter() - start, hull.volume_bound_mm3))
    for max_frames in (5, 10):
        times = [t for m, t, _ in rows if m == max_frames]
        print(
            f"hull over a 50-frame track, max_frames={max_frames}: "
            f"median {np.median(times):.2f} s, "
            f"max {np.max(times):.2f} s per fragment ({count} fragments)"
        )
    v5 = np.array([v for m, _, v in rows if m == 5])
    v10 = np.array([v for m, _, v in rows if m == 10])
    print(f"  10 frames instead of 5 change the bound by {np.median((v10 / v5 - 1) * 100):+.2f} %")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fragments", type=int, default=60)
    parser.add_argument("--boxes", type=int, default=30)
    parser.add_argument("--precise", type=int, default=12)
    parser.add_argument(
        "--only", default="box,off_axis,timing,validation", help="comma-separated parts"
    )
    args = parser.parse_args(argv)
    parts = set(args.only.split(","))
    start = time.perf_counter()
    if "box" in parts:
        box_case()
    if "off_axis" in parts:
        off_axis()
    if "timing" in parts:
        timing()
    if "validation" in parts:
        validation(args.fragments, args.boxes, args.precise)
    print(f"total {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
