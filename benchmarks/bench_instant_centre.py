"""How far a turning fragment's measurable centres lie from its centre of mass, per instant.

For fragments of each family in random orientations at the working point of a perpendicular
rig (300 mm, no distortion), exact silhouettes in both cameras: the error of (a) the
triangulated silhouette centroids, what the tracks measure, and (b) the centroid of the
two-view hull of that one instant. Both wobble as the fragment turns; this says which is
closer to the centre of mass.

Run: ``.venv/bin/python -m benchmarks.bench_instant_centre [--orientations 15] [--seed 1]``.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from fragtrack.camera import projection_matrix
from fragtrack.config import ShapeConfig
from fragtrack.shape.hull import fragment_hull
from fragtrack.shape.silhouette import silhouette_contour
from fragtrack.synth.shapes import random_shape
from tests.shape.scenes import perpendicular_rig


def _area_centroid(contour: np.ndarray) -> np.ndarray:
    x, y = contour[:, 0], contour[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2.0
    return np.array(
        [((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]
    ) / (6.0 * area)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--orientations", type=int, default=15)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--kinds", default="shard,flake,voronoi_cell,rock,lumpy,concave")
    args = parser.parse_args(argv)
    cameras = perpendicular_rig(300.0, 1024 * 300.0 / 120.0)
    ids = sorted(cameras)
    matrices = [projection_matrix(cameras[cid]) for cid in ids]
    position = np.array([0.0, 0.0, 300.0])
    print("| family | d_eq (mm) | silhouette centroids: median / max (mm) | one-instant hull |")
    print("| --- | --- | --- | --- |")
    for kind in args.kinds.split(","):
        rng = np.random.default_rng(args.seed)
        shape = random_shape(rng, (3000.0, 8000.0), kind)
        triangulated, hull_centre = [], []
        for _ in range(args.orientations):
            rotation = Rotation.random(random_state=rng).as_matrix()
            contours = {
                cid: silhouette_contour(cameras[cid], shape.mesh, rotation, position) for cid in ids
            }
            a, b = (_area_centroid(contours[cid]).reshape(2, 1) for cid in ids)
            point = cv2.triangulatePoints(matrices[0], matrices[1], a, b)
            triangulated.append(np.linalg.norm((point[:3] / point[3]).ravel() - position))
            hull = fragment_hull({0: contours}, cameras, {0: position}, ShapeConfig())
            if hull.ok:  # the hull mesh's origin is the track position of its frame
                hull_centre.append(np.linalg.norm(hull.mesh.center_mass))
        print(
            f"| {kind} | {shape.equivalent_diameter_mm:.1f} | {np.median(triangulated):.2f} / "
            f"{np.max(triangulated):.2f} | {np.median(hull_centre):.2f} / "
            f"{np.max(hull_centre):.2f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
