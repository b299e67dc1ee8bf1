"""Fragment shapes: fracture-like convex cells, non-convex rocks and boxes, as closed meshes.

Every shape is returned in its *object frame*: origin at the centre of mass (uniform density),
millimetres. Its volume is that of the closed triangle mesh (divergence theorem, exact for the
polyhedron), after rescaling it to the drawn target volume.

- :func:`voronoi_cell`: the Voronoi cell of one seed among jittered seeds filling a block,
  clipped to the block: a convex polyhedron with 6–20 flat facets, like a fracture fragment.
- :func:`rock`: an icosphere whose radius is modulated by smooth random noise (a star-shaped,
  non-convex surface), stretched to an ellipsoid: a rounded, dented rock.
- :func:`box`: a cuboid, its edges along the object axes, with 0–4 corners or edges cut off
  by planes: a sawn specimen, a spalled slab, a prismatic stone with broken corners.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, HalfspaceIntersection

from fragtrack.errors import GeometryError, InputError

SHAPE_KINDS = ("voronoi_cell", "rock", "box", "lumpy", "flake", "shard", "concave")
"""Every kind :func:`random_shape` draws; the last four are in :mod:`fragtrack.synth.families`."""
RANDOM_KINDS = ("voronoi_cell", "rock")
"""What :func:`random_shape` draws from when no kind is given (experiments' fragments)."""
_MIN_CONCAVITY = 0.03
"""A rock's convex hull exceeds its volume by at least this fraction (it is clearly non-convex)."""


@dataclass(frozen=True, eq=False)
class Shape:
    """A fragment's shape: a closed mesh in its object frame (origin at the centre of mass).

    Attributes
    ----------
    kind : str
        One of :data:`SHAPE_KINDS`, or ``"sphere"``.
    mesh : trimesh.Trimesh
        Closed, consistently wound mesh in mm.
    volume_mm3, surface_area_mm2 : float
        Of the mesh.
    bounding_radius_mm : float
        Largest distance of a vertex from the centre of mass.
    smooth : bool
        Shade with interpolated vertex normals (curved surfaces) rather than facet normals.
    """

    kind: str
    mesh: trimesh.Trimesh
    volume_mm3: float
    surface_area_mm2: float
    bounding_radius_mm: float
    smooth: bool

    @property
    def equivalent_diameter_mm(self) -> float:
        """Diameter of the sphere of the same volume."""
        return float((6.0 * self.volume_mm3 / np.pi) ** (1.0 / 3.0))


def finish_shape(kind: str, mesh: trimesh.Trimesh, volume_mm3: float, smooth: bool) -> Shape:
    if not mesh.is_watertight or not mesh.is_winding_consistent:
        raise GeometryError(f"the {kind} mesh is not closed and consistently wound")
    if mesh.volume < 0:
        mesh.invert()
    scale = (volume_mm3 / mesh.volume) ** (1.0 / 3.0)
    mesh.apply_scale(scale)
    mesh.apply_translation(-mesh.center_mass)
    mesh.vertices.flags.writeable = False
    return Shape(
        kind=kind,
        mesh=mesh,
        volume_mm3=float(mesh.volume),
        surface_area_mm2=float(mesh.area),
        bounding_radius_mm=float(np.linalg.norm(mesh.vertices, axis=1).max()),
        smooth=smooth,
    )


def check_volume(volume_mm3: float) -> None:
    if not np.isfinite(volume_mm3) or volume_mm3 <= 0:
        raise InputError(f"is {volume_mm3}", field="volume_mm3", expected="a positive volume")


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed (3, 3) rotation (from a random unit quaternion)."""
    q = rng.standard_normal(4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def cell_mesh(rng: np.random.Generator, draw_extent: Callable[[], np.ndarray]) -> trimesh.Trimesh:
    """The convex Voronoi cell of the central seed among jittered seeds on a 5×5×5 grid that
    fills a block of ``draw_extent()`` (3,) sides (drawn after the jitter), clipped to the
    block; not yet turned or scaled."""
    n = 5
    grid = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    seeds = (grid + 0.5 + rng.uniform(-0.45, 0.45, size=grid.shape)) / n
    extent = np.asarray(draw_extent(), dtype=np.float64)
    seeds = seeds * extent
    centre_index = int(np.argmin(np.linalg.norm(seeds - extent / 2.0, axis=1)))
    seed = seeds[centre_index]
    others = np.delete(seeds, centre_index, axis=0)
    # the half-space closer to the seed than to another: (x - midpoint)·(other - seed) ≤ 0,
    # written as a·x + b ≤ 0 for scipy; then the six faces of the block 0 ≤ x ≤ extent
    normals = others - seed
    offsets = -np.einsum("ij,ij->i", normals, (others + seed) / 2.0)
    eye = np.eye(3)
    box = np.vstack([np.column_stack([-eye, np.zeros(3)]), np.column_stack([eye, -extent])])
    halfspaces = np.vstack([np.column_stack([normals, offsets]), box])
    vertices = HalfspaceIntersection(halfspaces, seed).intersections
    hull = ConvexHull(vertices)
    mesh = trimesh.Trimesh(vertices=hull.points, faces=hull.simplices, process=True)
    mesh.fix_normals()
    return trimesh.convex.convex_hull(mesh)


def voronoi_cell(rng: np.random.Generator, volume_mm3: float) -> Shape:
    """A convex fracture-like cell with the given volume.

    Seeds on a jittered 5×5×5 grid fill a unit block, slightly squashed along a random axis;
    the cell of the central seed is the intersection of the half-spaces closer to it than to
    each other seed, clipped to the block.

    Parameters
    ----------
    rng : numpy.random.Generator
    volume_mm3 : float
        Target volume.

    Returns
    -------
    Shape
        Kind ``"voronoi_cell"``, flat-shaded.
    """
    check_volume(volume_mm3)
    mesh = cell_mesh(rng, lambda: rng.uniform(0.6, 1.0, size=3))
    mesh.apply_transform(rotation4(random_rotation(rng)))
    return finish_shape("voronoi_cell", mesh, volume_mm3, smooth=False)


def rotation4(rotation: np.ndarray) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = rotation
    return matrix


def smooth_noise(rng: np.random.Generator, directions: np.ndarray, terms: int) -> np.ndarray:
    """Sum of random plane waves (2.5–6 rad per unit length, amplitude ∝ 1/frequency) on the
    unit sphere: a smooth field of zero mean and unit RMS, with bumps and dents a few tenths
    of the radius across."""
    frequencies = rng.standard_normal((terms, 3))
    frequencies *= rng.uniform(2.5, 6.0, size=(terms, 1)) / np.linalg.norm(
        frequencies, axis=1, keepdims=True
    )
    phases = rng.uniform(0.0, 2.0 * np.pi, size=terms)
    amplitudes = 1.0 / np.linalg.norm(frequencies, axis=1)
    field = np.sin(directions @ frequencies.T + phases) @ amplitudes
    field -= field.mean()
    return field / np.sqrt(np.mean(field**2))


def rock(rng: np.random.Generator, volume_mm3: float, *, subdivisions: int = 4) -> Shape:
    """A non-convex rock (displaced ellipsoid) with the given volume.

    The unit icosphere's radius is modulated by ``1 + a·n`` where ``n`` is a smooth random field
    (unit RMS) and ``a`` 0.12–0.22; the result is stretched by random semi-axes (1, 0.6–0.95,
    0.45–0.8) and turned. A draw whose convex hull exceeds its volume by less than 3 % is
    redrawn, so every rock is clearly non-convex.

    Parameters
    ----------
    rng : numpy.random.Generator
    volume_mm3 : float
        Target volume.
    subdivisions : int
        Icosphere subdivisions (4 gives 2562 vertices).

    Returns
    -------
    Shape
        Kind ``"rock"``, smooth-shaded.
    """
    check_volume(volume_mm3)
    base = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    directions = base.vertices / np.linalg.norm(base.vertices, axis=1, keepdims=True)
    for _ in range(20):
        amplitude = rng.uniform(0.12, 0.22)
        radius = 1.0 + amplitude * smooth_noise(rng, directions, terms=12)
        radius = np.maximum(radius, 0.35)
        axes = np.array([1.0, rng.uniform(0.6, 0.95), rng.uniform(0.45, 0.8)])
        vertices = directions * radius[:, None] * axes
        mesh = trimesh.Trimesh(vertices=vertices, faces=base.faces.copy(), process=False)
        if mesh.convex_hull.volume > (1.0 + _MIN_CONCAVITY) * mesh.volume:
            mesh.apply_transform(rotation4(random_rotation(rng)))
            return finish_shape("rock", mesh, volume_mm3, smooth=True)
    raise GeometryError("could not draw a non-convex rock in 20 tries")


def box(rng: np.random.Generator, volume_mm3: float, *, cuts: int | None = None) -> Shape:
    """A box-like fragment with the given volume, its edges along the object axes.

    Sides 1 : 0.5–1 : 0.3–0.9 (longest along x, shortest along z); ``cuts`` planes each cut
    off a corner (normal near the corner's diagonal, perturbed, like a broken corner) or an
    edge (a chamfer), removing a depth of 5–30 % of the shortest side. The object frame is not
    turned (unlike :func:`voronoi_cell`), so that callers can align the faces with cameras.

    Parameters
    ----------
    rng : numpy.random.Generator
    volume_mm3 : float
        Target volume.
    cuts : int, optional
        Number of cut corners/edges; default 0 (40 %) or 1–4.

    Returns
    -------
    Shape
        Kind ``"box"``, flat-shaded.
    """
    check_volume(volume_mm3)
    if cuts is None:
        cuts = 0 if rng.uniform() < 0.4 else int(rng.integers(1, 5))
    if cuts < 0:
        raise InputError(f"is {cuts}", field="cuts", expected="≥ 0")
    half = np.array([1.0, rng.uniform(0.5, 1.0), rng.uniform(0.3, 0.9)]) / 2.0
    half[2] = min(half[2], half[1])
    eye = np.eye(3)
    # a·x + b ≤ 0 per row (scipy's convention): the six faces |x_i| ≤ half_i, then the cuts
    rows = [np.concatenate([sign * eye[i], [-half[i]]]) for i in range(3) for sign in (1, -1)]
    for _ in range(cuts):
        signs = rng.choice([-1.0, 1.0], size=3)
        if rng.uniform() < 0.4:  # an edge: the corner's direction without one axis
            signs[int(rng.integers(3))] = 0.0
        normal = signs * (1.0 + rng.uniform(-0.3, 0.3, size=3))
        normal /= np.linalg.norm(normal)
        depth = rng.uniform(0.05, 0.3) * 2.0 * half.min()
        corner = signs * half
        rows.append(np.concatenate([normal, [depth - normal @ corner]]))
    vertices = HalfspaceIntersection(np.array(rows), np.zeros(3)).intersections
    hull = ConvexHull(vertices)
    mesh = trimesh.Trimesh(vertices=hull.points, faces=hull.simplices, process=True)
    mesh = trimesh.convex.convex_hull(mesh)
    return finish_shape("box", mesh, volume_mm3, smooth=False)


def sphere(radius_mm: float, *, subdivisions: int = 5) -> Shape:
    """A sphere (icosphere of ``subdivisions``), for tests and targets, at the origin.

    The icosphere's vertices lie on the sphere; its faces lie inside by at most
    ``~2.4e-4 · radius`` at 5 subdivisions. The volume is rescaled to that of the sphere.
    """
    if not radius_mm > 0:
        raise InputError(f"is {radius_mm}", field="radius_mm", expected="a positive radius")
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius_mm)
    shape = Shape(
        kind="sphere",
        mesh=mesh,
        volume_mm3=float(mesh.volume),
        surface_area_mm2=float(mesh.area),
        bounding_radius_mm=float(radius_mm),
        smooth=True,
    )
    return shape


def random_shape(
    rng: np.random.Generator,
    volume_range_mm3: tuple[float, float],
    kind: str | None = None,
    *,
    kinds: Sequence[str] = RANDOM_KINDS,
) -> Shape:
    """A shape of ``kind`` (one of :data:`SHAPE_KINDS`; default: one of ``kinds``, equally
    likely), volume log-uniform in range."""
    low, high = volume_range_mm3
    if not 0 < low <= high:
        raise InputError(
            f"is {volume_range_mm3}", field="volume_range_mm3", expected="0 < low ≤ high"
        )
    volume = float(np.exp(rng.uniform(np.log(low), np.log(high))))
    if kind is None:
        kind = kinds[int(rng.integers(len(kinds)))]
    if kind == "voronoi_cell":
        return voronoi_cell(rng, volume)
    if kind == "rock":
        return rock(rng, volume)
    if kind == "box":
        return box(rng, volume)
    from fragtrack.synth import families  # it builds on this module's shapes

    if kind in families.FAMILY_KINDS:
        return getattr(families, kind)(rng, volume)
    raise InputError(f"is {kind!r}", field="kind", expected=str(list(SHAPE_KINDS)))
