"""Box-like fragments for the shape prior: closed, convex, of the drawn volume, axis-aligned."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.errors import InputError
from fragtrack.synth.shapes import box, random_shape


@pytest.mark.parametrize("seed", range(6))
def test_box_is_a_closed_convex_solid_of_the_volume(seed):
    shape = box(np.random.default_rng(seed), 1500.0)
    mesh = shape.mesh
    assert shape.kind == "box" and not shape.smooth
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert shape.volume_mm3 == pytest.approx(1500.0, rel=1e-9)
    # convex: the mesh is its own convex hull (the cuts are planes)
    assert mesh.convex_hull.volume == pytest.approx(mesh.volume, rel=1e-9)
    assert np.allclose(mesh.center_mass, 0.0, atol=1e-9)


def test_uncut_box_has_its_edges_along_the_object_axes():
    shape = box(np.random.default_rng(3), 480.0, cuts=0)
    mesh = shape.mesh
    extents = mesh.bounds[1] - mesh.bounds[0]
    # the axis-aligned bounding box is the box itself, longest side along x, shortest along z
    assert np.prod(extents) == pytest.approx(480.0, rel=1e-9)
    assert extents[0] >= extents[1] >= extents[2]
    assert len(mesh.faces) == 12


def test_cut_corners_remove_a_little_volume_from_the_cuboid():
    shape = box(np.random.default_rng(4), 1000.0, cuts=4)
    extents = shape.mesh.bounds[1] - shape.mesh.bounds[0]
    # each cut takes at most 30 % of the shortest side off one corner or edge
    assert 0.6 < 1000.0 / np.prod(extents) < 1.0
    with pytest.raises(InputError, match="cuts"):
        box(np.random.default_rng(0), 1000.0, cuts=-1)


def test_random_shape_draws_boxes_only_when_asked():
    rng = np.random.default_rng(8)
    kinds = {random_shape(rng, (100.0, 1000.0)).kind for _ in range(20)}
    assert kinds == {"voronoi_cell", "rock"}  # experiments' fragments are unchanged
    assert random_shape(rng, (100.0, 1000.0), "box").kind == "box"
