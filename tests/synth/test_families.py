"""The held-out shape families: closed meshes of the drawn volume with the form they name."""

from __future__ import annotations

import dataclasses
import typing

import numpy as np
import pytest

from fragtrack.config import ShapeKind, SynthConfig
from fragtrack.errors import InputError
from fragtrack.synth.experiment import plan_experiment
from fragtrack.synth.families import FAMILY_KINDS
from fragtrack.synth.shapes import SHAPE_KINDS, random_shape

VOLUME_RANGE = (100.0, 20_000.0)


def _principal_extents(vertices: np.ndarray) -> np.ndarray:
    """(3,) extents along the principal axes, longest first."""
    centred = vertices - vertices.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    return np.sort(np.ptp(centred @ axes.T, axis=0))[::-1]


@pytest.fixture(scope="module")
def family_shapes() -> dict[str, list]:
    rng = np.random.default_rng(7)
    return {
        kind: [random_shape(rng, VOLUME_RANGE, kind) for _ in range(6)] for kind in FAMILY_KINDS
    }


def test_every_family_is_a_kind_random_shape_draws() -> None:
    assert set(FAMILY_KINDS) <= set(SHAPE_KINDS)


@pytest.mark.parametrize("kind", FAMILY_KINDS)
def test_closed_meshes_of_the_drawn_volume_about_their_centre_of_mass(
    family_shapes: dict[str, list], kind: str
) -> None:
    for shape in family_shapes[kind]:
        mesh = shape.mesh
        assert shape.kind == kind
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert VOLUME_RANGE[0] <= shape.volume_mm3 <= VOLUME_RANGE[1]
        assert mesh.volume == pytest.approx(shape.volume_mm3, rel=1e-9)
        assert np.abs(mesh.center_mass).max() < 1e-6 * shape.equivalent_diameter_mm


def test_each_family_has_its_form(family_shapes: dict[str, list]) -> None:
    def excess(shape) -> float:  # how much the convex hull exceeds the volume
        return shape.mesh.convex_hull.volume / shape.mesh.volume - 1.0

    for shape in family_shapes["lumpy"]:
        assert excess(shape) < 0.03  # nearly convex
    for shape in family_shapes["concave"]:
        assert excess(shape) > 0.04  # clearly hollowed
    for shape in family_shapes["flake"]:
        long, _, thin = _principal_extents(shape.mesh.vertices)
        assert thin / long < 0.36
    for shape in family_shapes["shard"]:
        long, middle, _ = _principal_extents(shape.mesh.vertices)
        assert middle / long < 0.45


def test_families_are_reproducible_by_seed() -> None:
    for kind in FAMILY_KINDS:
        a = random_shape(np.random.default_rng(3), VOLUME_RANGE, kind)
        b = random_shape(np.random.default_rng(3), VOLUME_RANGE, kind)
        assert np.array_equal(a.mesh.vertices, b.mesh.vertices)


def test_the_config_names_exactly_the_generators_families() -> None:
    assert typing.get_args(ShapeKind) == SHAPE_KINDS


def test_experiments_draw_from_the_configured_families() -> None:
    config = dataclasses.replace(
        SynthConfig(),
        fragments=4,
        frames=20,
        volume_range_mm3=(200.0, 2000.0),
        shape_kinds=("flake", "shard"),
    )
    plan = plan_experiment("exp-001", config, seed=4)
    assert {fragment.shape.kind for fragment in plan.fragments} <= {"flake", "shard"}
    with pytest.raises(InputError, match="shape_kinds"):
        plan_experiment("exp-001", dataclasses.replace(config, shape_kinds=()), seed=4)


def test_the_spin_range_can_be_set() -> None:
    config = dataclasses.replace(
        SynthConfig(),
        scenario="rotating",
        fragments=2,
        frames=20,
        volume_range_mm3=(200.0, 2000.0),
        spin_range_rad_s=(500.0, 600.0),
    )
    plan = plan_experiment("exp-001", config, seed=5)
    assert all(500.0 <= trajectory.spin_rad_s <= 600.0 for trajectory in plan.trajectories)
