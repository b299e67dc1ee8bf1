"""Turning detection from the geometry of the hull: a fragment that only moves (its viewpoint
changing along the track, deliberately asymmetric cameras) is never taken for turning; one
that turns is; the smallest one-instant hull of a turning fragment bounds its volume."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.config import ShapeConfig
from fragtrack.shape.hull import fragment_hull
from fragtrack.shape.rotating.turning import (
    area_screened,
    instant_frames,
    rigid_margin,
    smallest_instant_hull,
)
from fragtrack.synth.rig import rotation_about
from fragtrack.synth.shapes import random_shape
from tests.fixtures_cameras import asymmetric_cam0, asymmetric_cam1
from tests.shape.scenes import contours_of

CAMERAS = {"a": asymmetric_cam0(), "b": asymmetric_cam1()}
CONFIG = ShapeConfig()


def _positions(rng: np.random.Generator) -> dict[int, np.ndarray]:
    """Five instants along a 40 mm path through the working volume (a changing viewpoint)."""
    start = np.array([0.0, 0.0, 300.0]) + rng.uniform(-5.0, 5.0, 3)
    step = rng.normal(size=3)
    step *= 10.0 / np.linalg.norm(step)
    return {10 * k: start + k * step for k in range(5)}


def _silhouettes(mesh, positions, turn_deg: float, axis: np.ndarray):
    contours = {}
    for k, (frame, position) in enumerate(positions.items()):
        rotation = rotation_about(axis, np.radians(turn_deg * k))
        contours.update(contours_of(CAMERAS, mesh, {frame: position}, rotation))
    return contours


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_a_fragment_that_only_moves_is_rigid(seed):
    rng = np.random.default_rng(seed)
    shape = random_shape(rng, (2000.0, 12000.0))
    positions = _positions(rng)
    contours = _silhouettes(shape.mesh, positions, 0.0, np.array([0.0, 0.0, 1.0]))
    hull = fragment_hull(contours, CAMERAS, positions, CONFIG)
    assert hull.ok and len(hull.frames_used) >= 3
    assert not area_screened(hull)
    assert rigid_margin(hull, contours, positions, CAMERAS, CONFIG.pixel_band_px) > 0.0


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_a_turning_fragment_is_found_and_its_bound_holds(seed):
    rng = np.random.default_rng(seed)
    shape = random_shape(rng, (2000.0, 12000.0))
    positions = _positions(rng)
    axis = rng.normal(size=3)
    contours = _silhouettes(shape.mesh, positions, 6.0, axis / np.linalg.norm(axis))
    hull = fragment_hull(contours, CAMERAS, positions, CONFIG)
    margin = rigid_margin(hull, contours, positions, CAMERAS, CONFIG.pixel_band_px)
    # 6° between instants: found from the geometry, or the screening kept one frame only
    assert margin < 0.0 or area_screened(hull)
    # the intersection of the turned instants is no bound; the smallest single instant is
    frames = instant_frames(contours, 10)
    assert frames == tuple(sorted(positions))
    single = smallest_instant_hull(contours, CAMERAS, positions, frames, CONFIG)
    assert single.ok and len(single.frames_used) == 1
    assert single.volume_band_hi_mm3 >= shape.mesh.volume
    assert single.volume_bound_mm3 <= min(
        fragment_hull({f: contours[f]}, CAMERAS, {f: positions[f]}, CONFIG).volume_bound_mm3
        for f in positions
    )


def test_one_instant_has_nothing_to_compare():
    rng = np.random.default_rng(0)
    shape = random_shape(rng, (2000.0, 12000.0))
    positions = {0: np.array([0.0, 0.0, 300.0])}
    contours = contours_of(CAMERAS, shape.mesh, positions)
    hull = fragment_hull(contours, CAMERAS, positions, CONFIG)
    assert rigid_margin(hull, contours, positions, CAMERAS, CONFIG.pixel_band_px) == np.inf
