"""More fragment families, for judging methods on shapes they were not fitted on.

Each is returned like the shapes of :mod:`fragtrack.synth.shapes`: in its object frame (origin
at the centre of mass), millimetres, rescaled to the drawn volume, turned at random.

- :func:`lumpy`: an ellipsoid whose radius varies by 3–8 % in smooth bumps: a rounded, nearly
  convex pebble or worn aggregate grain (the case a two-view hull overestimates most).
- :func:`flake`: a Voronoi cell flattened to 12–30 % of its length: a spall or a plate.
- :func:`shard`: a Voronoi cell stretched to 2.5–5 times its width: a splinter.
- :func:`concave`: a Voronoi cell with one or two spherical scoops cut into it (manifold3d),
  like conchoidal fracture surfaces: flat facets and hollows.
"""

from __future__ import annotations

import manifold3d
import numpy as np
import trimesh

from fragtrack.errors import GeometryError
from fragtrack.synth.shapes import (
    Shape,
    cell_mesh,
    check_volume,
    finish_shape,
    random_rotation,
    rotation4,
    smooth_noise,
)

FAMILY_KINDS = ("lumpy", "flake", "shard", "concave")
_MIN_SCOOP_CONCAVITY = 0.04
"""A concave piece's convex hull exceeds its volume by at least this fraction."""


def _turned(mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    mesh.apply_transform(rotation4(random_rotation(rng)))
    return mesh


def lumpy(rng: np.random.Generator, volume_mm3: float, *, subdivisions: int = 4) -> Shape:
    """A smooth, nearly convex body: semi-axes 1 : 0.75–1 : 0.6–0.95, radius modulated by
    ``1 + a·n`` with ``a`` 0.03–0.08 and ``n`` a smooth unit-RMS field. Kind ``"lumpy"``."""
    check_volume(volume_mm3)
    base = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    directions = base.vertices / np.linalg.norm(base.vertices, axis=1, keepdims=True)
    radius = 1.0 + rng.uniform(0.03, 0.08) * smooth_noise(rng, directions, terms=8)
    axes = np.array([1.0, rng.uniform(0.75, 1.0), rng.uniform(0.6, 0.95)])
    mesh = trimesh.Trimesh(
        vertices=directions * radius[:, None] * axes, faces=base.faces.copy(), process=False
    )
    return finish_shape("lumpy", _turned(mesh, rng), volume_mm3, smooth=True)


def _stretched_cell(rng: np.random.Generator, factors: np.ndarray) -> trimesh.Trimesh:
    """A Voronoi cell (as :func:`~fragtrack.synth.shapes.voronoi_cell`) scaled by ``factors``
    along its principal axes, longest first: still a convex polyhedron with flat facets."""
    mesh = cell_mesh(rng, lambda: rng.uniform(0.6, 1.0, size=3))
    mesh.apply_translation(-mesh.center_mass)
    _, _, axes = np.linalg.svd(mesh.vertices, full_matrices=False)
    principal = mesh.vertices @ axes.T
    scale = np.ptp(principal, axis=0)
    mesh.vertices = principal * (factors * scale[0] / scale)
    return mesh


def flake(rng: np.random.Generator, volume_mm3: float) -> Shape:
    """A flat convex piece: a cell stretched to principal extents 1 : 0.6–1 : 0.12–0.3.
    Kind ``"flake"``."""
    check_volume(volume_mm3)
    factors = np.array([1.0, rng.uniform(0.6, 1.0), rng.uniform(0.12, 0.3)])
    mesh = _stretched_cell(rng, factors)
    return finish_shape("flake", _turned(mesh, rng), volume_mm3, smooth=False)


def shard(rng: np.random.Generator, volume_mm3: float) -> Shape:
    """An elongated convex piece: a cell stretched to principal extents 1 : 0.25–0.4 :
    0.2–0.35 (the third at most the second). Kind ``"shard"``."""
    check_volume(volume_mm3)
    width = rng.uniform(0.25, 0.4)
    factors = np.array([1.0, width, min(width, rng.uniform(0.2, 0.35))])
    mesh = _stretched_cell(rng, factors)
    return finish_shape("shard", _turned(mesh, rng), volume_mm3, smooth=False)


def _solid(mesh: trimesh.Trimesh) -> manifold3d.Manifold:
    return manifold3d.Manifold(
        manifold3d.Mesh64(
            np.array(mesh.vertices, dtype=np.float64, order="C"),
            np.array(mesh.faces, dtype=np.uint64, order="C"),
        )
    )


def concave(rng: np.random.Generator, volume_mm3: float) -> Shape:
    """A cell of a block 1 : 0.6–1 : 0.6–1 with one or two spherical scoops: each of radius
    0.45–0.75 of the cell's bounding radius, centred outside the cell along a random direction
    so that it bites 30–60 % of its radius past the cell's extreme point there. A draw that
    falls apart, keeps less than half the cell, or stays within 4 % of convex is redrawn.
    Kind ``"concave"``."""
    check_volume(volume_mm3)
    for _ in range(20):
        cell = cell_mesh(rng, lambda: rng.uniform(0.6, 1.0, size=3))
        cell.apply_translation(-cell.center_mass)
        reach = float(np.linalg.norm(cell.vertices, axis=1).max())
        solid = _solid(cell)
        for _ in range(int(rng.integers(1, 3))):
            direction = rng.standard_normal(3)
            direction /= np.linalg.norm(direction)
            radius = rng.uniform(0.45, 0.75) * reach
            support = float((cell.vertices @ direction).max())
            centre = (support + radius * (1.0 - rng.uniform(0.3, 0.6))) * direction
            scoop = manifold3d.Manifold.sphere(radius, 64).translate(centre.tolist())
            solid = solid - scoop
        if len(solid.decompose()) != 1 or solid.volume() < 0.5 * cell.volume:
            continue
        out = solid.to_mesh64()
        mesh = trimesh.Trimesh(
            vertices=np.asarray(out.vert_properties, dtype=np.float64)[:, :3],
            faces=np.asarray(out.tri_verts, dtype=np.int64),
            process=True,
        )
        if mesh.convex_hull.volume > (1.0 + _MIN_SCOOP_CONCAVITY) * mesh.volume:
            return finish_shape("concave", _turned(mesh, rng), volume_mm3, smooth=False)
    raise GeometryError("could not draw a concave piece in 20 tries")
