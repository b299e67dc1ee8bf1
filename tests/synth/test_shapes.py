"""Fragment shapes: closed meshes of the drawn volume, convex cells and non-convex rocks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from fragtrack.errors import InputError
from fragtrack.synth.shapes import random_shape, rock, voronoi_cell

VOLUME_RANGE = (100.0, 20_000.0)


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume by the divergence theorem (sum of signed tetrahedra to the origin)."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


@pytest.fixture(scope="module")
def shapes() -> list:
    rng = np.random.default_rng(2025)
    return [random_shape(rng, VOLUME_RANGE, kind) for kind in ["voronoi_cell", "rock"] * 8]


def test_volumes_in_range_and_exact(shapes: list) -> None:
    volumes = []
    for shape in shapes:
        mesh = shape.mesh
        assert VOLUME_RANGE[0] <= shape.volume_mm3 <= VOLUME_RANGE[1]
        # the recorded volume is the closed mesh's own (independent tetrahedron sum)
        assert shape.volume_mm3 == pytest.approx(
            _signed_volume(mesh.vertices, mesh.faces), rel=1e-9
        )
        volumes.append(shape.volume_mm3)
    # log-uniform over two decades: 16 draws are spread, not clustered
    assert max(volumes) / min(volumes) > 10.0


def test_meshes_closed_and_centred(shapes: list) -> None:
    for shape in shapes:
        mesh = shape.mesh
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.volume > 0  # outward normals
        # object frame origin at the centre of mass: 1e-9 of the size
        assert np.abs(mesh.center_mass).max() < 1e-9 * shape.bounding_radius_mm
        assert shape.bounding_radius_mm == pytest.approx(
            np.linalg.norm(mesh.vertices, axis=1).max()
        )


def test_cells_are_convex_and_rocks_are_not(shapes: list) -> None:
    for shape in shapes:
        hull_volume = ConvexHull(shape.mesh.vertices).volume
        if shape.kind == "voronoi_cell":
            assert shape.mesh.is_convex
            assert hull_volume == pytest.approx(shape.volume_mm3, rel=1e-9)
            planes = np.unique(np.round(shape.mesh.face_normals, 6), axis=0)
            assert len(planes) >= 6  # a polyhedron with flat facets (≥ 6 planes)
        else:
            assert shape.kind == "rock"
            assert not shape.mesh.is_convex
            assert hull_volume > 1.03 * shape.volume_mm3  # dents: ≥ 3 % below the hull


def test_shapes_are_irregular(shapes: list) -> None:
    # not spheres: the bounding radius exceeds the equivalent-sphere radius clearly
    for shape in shapes:
        assert shape.bounding_radius_mm > 1.1 * shape.equivalent_diameter_mm / 2.0


def test_same_seed_same_shape() -> None:
    a = voronoi_cell(np.random.default_rng(5), 1000.0)
    b = voronoi_cell(np.random.default_rng(5), 1000.0)
    c = rock(np.random.default_rng(6), 1000.0)
    d = rock(np.random.default_rng(6), 1000.0)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert np.array_equal(c.mesh.vertices, d.mesh.vertices)


def test_bad_arguments() -> None:
    with pytest.raises(InputError, match="volume_mm3"):
        rock(np.random.default_rng(0), -1.0)
    with pytest.raises(InputError, match="kind"):
        random_shape(np.random.default_rng(0), VOLUME_RANGE, "cube")
