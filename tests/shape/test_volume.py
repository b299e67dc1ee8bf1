"""Volume estimate, interval, mass and descriptors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from fragtrack.shape.hull import HullResult, fragment_hull
from fragtrack.shape.prior import calibrate, shipped_prior
from fragtrack.shape.volume import (
    estimate_volume,
    fragment_properties,
    principal_dimensions,
    sphericity,
)
from fragtrack.synth.shapes import sphere
from tests.shape.scenes import contours_of, perpendicular_rig


def _prior():
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 1, 200)
    ratios = np.exp(-0.3 + 0.1 * a + rng.normal(0, 0.05, 200))
    return calibrate([{"a": x} for x in a], ratios, features=("a",))


def _hull(mesh: trimesh.Trimesh | None, status: str = "ok") -> HullResult:
    volume = float(mesh.volume) if mesh is not None else float("nan")
    return HullResult(
        status=status,
        reason="" if status == "ok" else "one camera only",
        method="cones",
        mesh=mesh,
        volume_bound_mm3=volume,
        volume_band_lo_mm3=0.97 * volume,
        volume_band_hi_mm3=1.03 * volume,
        reference_frame=0 if mesh is not None else None,
        frames_used=(0,) if mesh is not None else (),
        frame_flags={0: "ok"},
        camera_ids=("cam0", "cam1"),
        features={"a": 0.5},
    )


def test_estimate_and_interval_follow_the_prior_and_the_band():
    prior = _prior()
    box = trimesh.creation.box((10.0, 8.0, 6.0))
    hull = _hull(box)
    estimate = estimate_volume(hull, prior)
    ratios, _ = prior.predict({"a": 0.5})
    assert estimate.ok and estimate.prior_version == prior.version
    assert estimate.volume_mm3 == pytest.approx(ratios[1] * 480.0)
    assert estimate.volume_lo_mm3 == pytest.approx(ratios[0] * 0.97 * 480.0)
    assert estimate.volume_hi_mm3 == pytest.approx(min(ratios[2], 1.0) * 1.03 * 480.0)
    assert estimate.volume_lo_mm3 < estimate.volume_mm3 < estimate.volume_hi_mm3
    assert estimate.volume_hi_mm3 <= estimate.volume_bound_hi_mm3


def test_fragment_properties_of_a_box():
    box = trimesh.creation.box((12.0, 5.0, 8.0))
    box.apply_transform(trimesh.transformations.rotation_matrix(0.7, [1.0, 2.0, 0.5]))
    estimate = estimate_volume(_hull(box), _prior())
    row = fragment_properties(box, 2.5, estimate)
    assert (row["length_mm"], row["width_mm"], row["thickness_mm"]) == pytest.approx((12, 8, 5))
    assert row["surface_area_mm2"] == pytest.approx(2 * (12 * 5 + 12 * 8 + 5 * 8))
    # g = g/cm³ × mm³ / 1000
    assert row["mass_g"] == pytest.approx(2.5 * estimate.volume_mm3 / 1000.0)
    assert row["mass_lo_g"] < row["mass_g"] < row["mass_hi_g"]
    expected_d = (6 * estimate.volume_mm3 / np.pi) ** (1 / 3)
    assert row["equivalent_diameter_mm"] == pytest.approx(expected_d)
    # a cuboid 12×5×8: π^(1/3) (6·480)^(2/3) / 392
    assert row["sphericity"] == pytest.approx(np.pi ** (1 / 3) * 2880 ** (2 / 3) / 392)
    assert row["status"] == "ok" and row["error"] == ""


def test_sphere_descriptors():
    ball = sphere(7.0).mesh
    # the icosphere's faces lie ≤ 2.4e-4 r inside the sphere: sphericity 1 to ~1e-3
    assert sphericity(float(ball.volume), float(ball.area)) == pytest.approx(1.0, abs=2e-3)
    assert principal_dimensions(ball) == pytest.approx([14.0] * 3, rel=2e-3)


def test_no_hull_gives_status_and_nan_not_an_exception():
    estimate = estimate_volume(_hull(None, status="single_view"), _prior())
    assert not estimate.ok and np.isnan(estimate.volume_mm3)
    row = fragment_properties(None, 2.6, estimate)
    assert row["status"] == "single_view" and row["error"] == "one camera only"
    assert np.isnan(row["mass_g"]) and np.isnan(row["length_mm"])


def test_extrapolation_widens_the_interval_to_the_bound():
    # an aligned box's silhouettes are both rectangles: features beyond the calibration range
    box = trimesh.creation.box((10.0, 8.0, 6.0))
    hull = _hull(box)
    outside = HullResult(**{**hull.__dict__, "features": {"a": 7.0}})
    estimate = estimate_volume(outside, _prior())
    assert estimate.extrapolated
    assert estimate.volume_hi_mm3 == pytest.approx(hull.volume_band_hi_mm3)
    assert estimate.volume_lo_mm3 < estimate.volume_mm3 < estimate.volume_hi_mm3


def test_paper_box_case_with_the_shipped_prior():
    # The paper's case (issue 5): a 10×8×6 mm box, faces towards both cameras of an exactly
    # perpendicular rig, 20 mm track (5 frames). Its hull is within 0.5 % of the box; the
    # shipped prior (v2, with boxes in precise rigs in its population) must bring the estimate
    # within the 1 % and its interval must hold the truth.
    cameras = perpendicular_rig(300.0, 1024 * 300.0 / 120.0)
    box = trimesh.creation.box((10.0, 8.0, 6.0))
    direction = np.ones(3) / np.sqrt(3.0)
    positions = {
        f: np.array([0.0, 0.0, 300.0]) + (f / 4 - 0.5) * 20.0 * direction for f in range(5)
    }
    hull = fragment_hull(contours_of(cameras, box, positions), cameras, positions)
    estimate = estimate_volume(hull, shipped_prior())
    assert estimate.volume_mm3 == pytest.approx(box.volume, rel=0.01)
    assert estimate.volume_lo_mm3 <= box.volume <= estimate.volume_hi_mm3
