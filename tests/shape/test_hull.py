"""Two-view hull: exact cones, bounds, frame screening and statuses, against known solids."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from fragtrack.config import ShapeConfig
from fragtrack.errors import InputError
from fragtrack.shape.hull import fragment_hull, two_view_hull
from fragtrack.synth.rig import make_rig, working_point
from fragtrack.synth.shapes import random_rotation, rock, sphere, voronoi_cell
from tests.shape.scenes import cone_grid_volume, contours_of, perpendicular_rig

STEINMETZ = 16.0 / 3.0 / (4.0 / 3.0 * np.pi)  # two-cylinder solid / sphere = 4/π ≈ 1.2732


@pytest.fixture(scope="module")
def rig_cameras():
    rig = make_rig(np.random.default_rng(1))  # distorted, ~90°, 300 mm: the paper-like rig
    return {camera.camera_id: camera for camera in rig.cameras}


def test_sphere_hull_is_the_intersection_of_its_tangent_cones(rig_cameras):
    radius = 10.0
    ball = sphere(radius)
    centre = working_point(300.0)
    contours = contours_of(rig_cameras, ball.mesh, {0: centre})[0]
    result = two_view_hull(contours, rig_cameras, centre)
    assert result.ok, result.reason
    assert result.mesh.is_watertight
    true_volume = 4.0 / 3.0 * np.pi * radius**3
    # Reference: the exact tangent cones of the true sphere, integrated on a 160³ grid (its
    # error is ~0.1 %). The hull's contours are the 0.5 iso-lines of the icosphere's pixel
    # coverage (< 0.03 px off the true edge on an 83 px radius: < 0.1 % of volume) simplified
    # by 0.1 px (random sign): 0.5 % covers them all.
    expected = cone_grid_volume(rig_cameras, centre, radius)
    assert result.volume_bound_mm3 == pytest.approx(expected, rel=5e-3)
    # Perspective changes the orthographic Steinmetz ratio only at order (r/d)² ≈ 0.1 %, and
    # the rig's 88–93° angle by 1/sin(angle) − 1 < 0.2 %.
    assert result.volume_bound_mm3 / true_volume == pytest.approx(STEINMETZ, rel=1e-2)
    assert result.volume_band_lo_mm3 < result.volume_bound_mm3 < result.volume_band_hi_mm3


def test_aligned_box_from_far_cameras_is_exact_to_one_percent():
    # At 3 m the perspective excess of an aligned box (its back edges hide behind the front
    # face's silhouette: about half-depth / distance per lateral axis) is < 0.3 %; f = 25 000 px
    # keeps the box ~80 px wide.
    cameras = perpendicular_rig(3000.0, 25_000.0)
    box = trimesh.creation.box((10.0, 8.0, 6.0))
    centre = np.array([0.0, 0.0, 3000.0])
    result = two_view_hull(contours_of(cameras, box, {0: centre})[0], cameras, centre)
    assert result.ok
    assert box.volume <= result.volume_band_hi_mm3
    assert result.volume_bound_mm3 == pytest.approx(box.volume, rel=1e-2)


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_bound_holds_for_random_fragments(rig_cameras, seed):
    rng = np.random.default_rng(seed)
    shape = rock(rng, 3000.0) if seed % 2 else voronoi_cell(rng, 3000.0)
    rotation = random_rotation(rng)
    positions = {
        f: working_point(300.0) + np.array([-10.0 + 5 * f, 3.0 * f, 2.0 * f]) for f in range(5)
    }
    contours = contours_of(rig_cameras, shape.mesh, positions, rotation)
    result = fragment_hull(contours, rig_cameras, positions)
    assert result.ok
    # The object lies in every cone: only the contour's pixel error can push it out, and the
    # +0.5 px band covers that (sub-pixel iso-lines are within ~0.1 px of the true edge).
    assert shape.volume_mm3 <= result.volume_band_hi_mm3
    assert shape.volume_mm3 <= 1.005 * result.volume_bound_mm3
    assert result.frames_used == (0, 1, 2, 3, 4)


@pytest.mark.parametrize("angle_deg", [10.0, 20.0])
def test_cones_stay_exact_off_axis(angle_deg):
    # A wide lens (f = 1200 px, ±23° field) puts a sphere 10° and 20° off camera 0's axis.
    # The cones stay exactly the tangent cones (0.5 %: as for the centred sphere); the
    # paper's parallel prisms differ from them (measured in benchmarks/bench_shape.py).
    cameras = perpendicular_rig(300.0, 1200.0)
    radius = 10.0
    ball = sphere(radius)
    centre = np.array([300.0 * np.tan(np.radians(angle_deg)), 0.0, 300.0])
    contours = contours_of(cameras, ball.mesh, {0: centre})[0]
    cones = two_view_hull(contours, cameras, centre, ShapeConfig(method="cones"))
    prism = two_view_hull(contours, cameras, centre, ShapeConfig(method="parallel"))
    expected = cone_grid_volume(cameras, centre, radius, steps=120)
    assert cones.volume_bound_mm3 == pytest.approx(expected, rel=5e-3)
    assert prism.ok and prism.volume_bound_mm3 != cones.volume_bound_mm3


def test_track_frames_are_screened_and_intersected(rig_cameras):
    rng = np.random.default_rng(5)
    shape = voronoi_cell(rng, 2000.0)
    positions = {
        f: working_point(300.0) + np.array([-12.0 + 4 * f, 2.0 * f, 3.0 * f]) for f in range(7)
    }
    contours = contours_of(rig_cameras, shape.mesh, positions)
    clean = fragment_hull(contours, rig_cameras, positions, ShapeConfig(max_frames=10))
    # frame 3: camera 1 sees only half of the fragment (another fragment in front)
    cut = contours[3]["cam1"]
    half = cut[cut[:, 0] <= np.median(cut[:, 0])]
    spoiled = {f: dict(views) for f, views in contours.items()}
    spoiled[3]["cam1"] = half
    # frame 5: camera 0's contour touches the image border; frame 6: camera 1 missing
    spoiled[5]["cam0"] = contours[5]["cam0"] - contours[5]["cam0"].min(axis=0)
    del spoiled[6]["cam1"]
    result = fragment_hull(spoiled, rig_cameras, positions, ShapeConfig(max_frames=10))
    assert result.ok
    assert result.frames_used == (0, 1, 2, 4)
    assert "area_outlier:cam1" in result.frame_flags[3]
    assert "truncated:cam0" in result.frame_flags[5]
    assert "missing:cam1" in result.frame_flags[6]
    assert shape.volume_mm3 <= result.volume_band_hi_mm3
    # more views cut closer: the clean 7-frame hull is inside the 4-frame one
    assert clean.volume_bound_mm3 <= result.volume_bound_mm3 * (1 + 1e-9)


def test_single_view_and_degenerate_get_a_status(rig_cameras):
    ball = sphere(5.0)
    centre = working_point(300.0)
    contours = contours_of(rig_cameras, ball.mesh, {0: centre})[0]
    one = two_view_hull({"cam0": contours["cam0"]}, rig_cameras, centre)
    assert one.status == "single_view" and not one.ok and one.mesh is None
    assert np.isnan(one.volume_bound_mm3)
    # the cameras' contours belong to points 40 mm apart: the cones miss each other
    far = {
        0: {
            "cam0": contours["cam0"],
            "cam1": contours_of(rig_cameras, ball.mesh, {0: centre + 40.0})[0]["cam1"],
        }
    }
    result = fragment_hull(far, rig_cameras, {0: centre})
    assert result.status in ("degenerate", "no_frames")
    assert result.reason
    # malformed contours (NaN, two points) are a status too, never an exception
    broken = {"cam0": np.full((6, 2), np.nan), "cam1": contours["cam1"][:2]}
    bad = two_view_hull(broken, rig_cameras, centre)
    assert bad.status == "degenerate" and "degenerate:cam0" in bad.frame_flags[0]


def test_linear_band_matches_offset_contours(rig_cameras):
    rng = np.random.default_rng(8)
    shape = rock(rng, 4000.0)
    positions = {0: working_point(300.0)}
    contours = contours_of(rig_cameras, shape.mesh, positions, random_rotation(rng))
    linear = fragment_hull(contours, rig_cameras, positions, ShapeConfig(band="linear"))
    exact = fragment_hull(contours, rig_cameras, positions, ShapeConfig(band="exact"))
    width = exact.volume_band_hi_mm3 - exact.volume_bound_mm3
    # first order in 0.5 px on a ~160 px silhouette: the second-order term is ~0.3 % of the band,
    # distortion's local scale (ignored by the linear rate) up to ~2 %
    assert linear.volume_band_hi_mm3 == pytest.approx(exact.volume_band_hi_mm3, abs=0.05 * width)
    assert linear.volume_band_lo_mm3 == pytest.approx(exact.volume_band_lo_mm3, abs=0.05 * width)


def test_bad_settings_name_the_setting(rig_cameras):
    with pytest.raises(InputError, match=r"max_frames'?: is 0 \(expected ≥ 1\)"):
        ShapeConfig(max_frames=0)  # the section itself checks its bounds
    with pytest.raises(InputError, match=r"shape\.method"):
        fragment_hull({}, rig_cameras, {}, ShapeConfig(method="voxels"))  # type: ignore[arg-type]
