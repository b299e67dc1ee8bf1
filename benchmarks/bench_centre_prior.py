"""Does the two-view hull's shape tell where the centre of mass sits inside it?

The triangulated silhouette centroids and the two-view hull's volume centroid both miss a
non-rotating fragment's centre of mass by a few % of its diameter (``bench_centroid_offset``).
What is left is where the fragment's volume sits inside the hull, which two silhouettes do not
show. A shape prior could still predict part of it from the hull's own shape, as the volume
prior (``fragtrack/shape/prior.py``) predicts the volume. This benchmark asks how much: on the
shape samples (:mod:`benchmarks.shape_samples`: Voronoi cells and rocks, random orientation,
paper-like rigs, exact contours, one frame) it fits, per axis of a frame tied to the cameras
(camera a's viewing direction, the direction orthogonal to it in the plane of both viewing
directions, and their normal), a linear model of the centre of mass minus the hull centroid
on the hull's moments (per-axis standard deviation and third moment, from points sampled
uniformly inside the hull), on even samples, and scores it on the odd ones (held out).

Run: ``.venv/bin/python -m benchmarks.bench_centre_prior [--samples N]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.shape_samples import make_sample
from fragtrack.errors import GeometryError

_FIRST_SEED = 3000  # apart from the prior's (≥ 1000 … < 3000 used) and the benchmark's (< 1000)
_INSIDE_POINTS = 60_000


def camera_frame(cameras: dict) -> np.ndarray:
    """(3, 3) rows: camera a's viewing direction, its orthogonal in the viewing plane, normal."""
    cam_a, cam_b = list(cameras.values())[:2]
    view_a = cam_a.rotation_cam_from_rig[2]
    view_b = cam_b.rotation_cam_from_rig[2]
    normal = np.cross(view_a, view_b)
    normal /= np.linalg.norm(normal)
    return np.stack([view_a, np.cross(normal, view_a), normal])


def hull_moments(mesh, rng: np.random.Generator, frame: np.ndarray) -> np.ndarray:
    """(6,) per-axis standard deviation (mm) and cube root of the third central moment (mm)."""
    lo, hi = mesh.bounds
    points = rng.uniform(lo, hi, size=(_INSIDE_POINTS, 3))
    points = points[mesh.contains(points)]
    q = (points - mesh.center_mass) @ frame.T
    return np.concatenate([q.std(axis=0), np.cbrt(np.mean(q**3, axis=0))])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=400)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    residual, features, diameters, kinds = [], [], [], []
    for seed in range(_FIRST_SEED, _FIRST_SEED + args.samples):
        try:
            sample = make_sample(seed, frames=1)
        except GeometryError:
            continue
        if not sample.hull.ok:
            continue
        frame = camera_frame(sample.cameras)
        # The shape is centred on its centre of mass and placed at the (noisy) track point,
        # which is the hull's origin: the centre of mass is at the origin.
        residual.append(frame @ -sample.hull.mesh.center_mass)
        features.append(hull_moments(sample.hull.mesh, np.random.default_rng(seed), frame))
        diameters.append(sample.shape.equivalent_diameter_mm)
        kinds.append(sample.shape.kind)
    y = np.array(residual)
    x = np.column_stack([np.array(features), np.ones(len(y))])
    d = np.array(diameters)
    kind = np.array(kinds)
    train = np.arange(len(y)) % 2 == 0
    test = ~train
    predicted = np.zeros((int(test.sum()), 3))
    print(f"{len(y)} samples ({time.perf_counter() - start:.0f} s); held out: {int(test.sum())}")
    for axis, name in enumerate(("view a", "viewing plane", "normal")):
        coefficients, *_ = np.linalg.lstsq(x[train], y[train, axis], rcond=None)
        predicted[:, axis] = x[test] @ coefficients
        r2 = 1.0 - np.var(y[test, axis] - predicted[:, axis]) / np.var(y[test, axis])
        print(f"{name:>13}: residual std {y[test, axis].std():.3f} mm, held-out R² {r2:.3f}")
    before = 100 * np.linalg.norm(y[test], axis=1) / d[test]
    after = 100 * np.linalg.norm(y[test] - predicted, axis=1) / d[test]
    for label, mask in [("all", np.ones(len(before), bool))] + [
        (k, kind[test] == k) for k in sorted(set(kinds))
    ]:
        print(
            f"{label:>13}: hull-centroid offset median {np.median(before[mask]):.2f} % of d_eq "
            f"(p90 {np.quantile(before[mask], 0.9):.2f}); with the fitted correction "
            f"{np.median(after[mask]):.2f} % (p90 {np.quantile(after[mask], 0.9):.2f})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
