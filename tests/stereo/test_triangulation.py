"""Triangulation on the asymmetric rig: exactness, and error against noise propagation."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack import camera as cam
from fragtrack.config import StereoConfig
from fragtrack.errors import InputError
from fragtrack.stereo.matching import match_detections
from fragtrack.stereo.triangulation import intersect_rays, triangulate_matches, triangulate_pixels
from tests.stereo_scene import CENTER_MM, detections_of, rig


def _points(n, seed):
    return CENTER_MM + np.random.default_rng(seed).uniform(-30.0, 30.0, (n, 3))


def test_noise_free_projections_triangulate_exactly():
    cam_a, cam_b = rig().cameras
    truth = _points(500, 0)
    result = triangulate_pixels(cam_a, cam.project(cam_a, truth), cam_b, cam.project(cam_b, truth))
    # Distortion is inverted by Newton iteration to 1e-14: residuals ≪ 1e-6.
    assert np.max(np.abs(result["points"] - truth)) < 1e-6
    assert np.max(result["distance"]) < 1e-6
    assert np.max(result["reprojection_a"]) < 1e-6
    assert np.max(result["reprojection_b"]) < 1e-6
    assert np.all((result["angle_deg"] > 70) & (result["angle_deg"] < 110))
    assert not result["parallel"].any()


def test_error_matches_first_order_noise_propagation():
    """0.1 px pixel noise → 3D error whose covariance is J Σ Jᵀ of the triangulation itself."""
    cam_a, cam_b = rig().cameras
    n, sigma_px = 4000, 0.1
    rng = np.random.default_rng(1)
    truth = _points(n, 2)
    uv = np.hstack([cam.project(cam_a, truth), cam.project(cam_b, truth)])  # (n, 4)

    def solve(pixels):
        return triangulate_pixels(cam_a, pixels[:, :2], cam_b, pixels[:, 2:])

    # Central differences: the triangulation is smooth; step 1e-3 px gives ~1e-9 accuracy.
    jacobian = np.empty((n, 3, 4))
    for k in range(4):
        step = np.zeros(4)
        step[k] = 1e-3
        jacobian[:, :, k] = (solve(uv + step)["points"] - solve(uv - step)["points"]) / 2e-3
    covariance = sigma_px**2 * jacobian @ jacobian.transpose(0, 2, 1)
    result = solve(uv + rng.normal(0.0, sigma_px, uv.shape))
    error = result["points"] - truth
    # Normalized squared error ~ χ²(3): mean 3, std of the mean sqrt(6 / n) = 0.039. The
    # linearization error at 0.1 px is ~1e-4 relative. 4.5 σ band:
    nees = np.einsum("ni,nij,nj->n", error, np.linalg.inv(covariance), error)
    assert nees.mean() == pytest.approx(3.0, abs=0.175)
    # Per axis RMS against the predicted RMS: relative std of an RMS over n = 1/sqrt(2n).
    predicted_rms = np.sqrt(np.mean(np.diagonal(covariance, axis1=1, axis2=2), axis=0))
    measured_rms = np.sqrt(np.mean(error**2, axis=0))
    assert measured_rms == pytest.approx(predicted_rms, rel=5 / np.sqrt(2 * n))
    # The scale: ~0.1 px × 300 mm / 2500 px ≈ 0.012 mm per axis.
    assert np.all((predicted_rms > 0.005) & (predicted_rms < 0.03))
    # Reprojection residuals are of the order of the pixel noise (a 1 dof-per-point fit).
    assert np.sqrt(np.mean(result["reprojection_a"] ** 2)) < 2 * sigma_px


def test_parallel_rays_give_no_point_and_a_flag():
    origin = np.zeros(3)
    direction = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    other = np.array([[0.0, 0.01, 1.0], [-1.0, 0.0, 1.0]])  # 0.57° and 45°
    result = intersect_rays(origin, direction, np.array([5.0, 0.0, 0.0]), other)
    assert result["parallel"].tolist() == [True, False]
    assert np.isnan(result["points"][0]).all()
    assert np.allclose(result["points"][1], [0.0, 0.0, 5.0])
    assert result["distance"][1] == pytest.approx(0.0, abs=1e-12)
    assert result["depth_a"][1] == pytest.approx(5.0)
    assert result["depth_b"][1] == pytest.approx(5.0 * np.sqrt(2.0))
    # Rays that meet behind an origin: a point with negative depth (flagged downstream).
    behind = intersect_rays(origin, direction[1:], np.array([5.0, 0.0, 0.0]), -other[1:])
    assert behind["depth_b"][0] < 0
    with pytest.raises(InputError, match="directions"):
        intersect_rays(origin, direction, origin, other[:1])


def test_triangulate_matches_end_to_end():
    cam_a, cam_b = rig().cameras
    rng = np.random.default_rng(3)
    centers = CENTER_MM + rng.uniform(-25, 25, (5, 3, 3))
    visible = np.ones((5, 3, 2), bool)
    visible[2, 0, 1] = False
    detections, truth = detections_of(
        rig(),
        np.arange(5),
        centers,
        np.array([2.0, 3.0, 4.0]),
        noise_px=0.0,
        rng=rng,
        visible=visible,
    )
    matches = match_detections(detections, cam_a, cam_b, StereoConfig())
    points = triangulate_matches(matches, detections, cam_a, cam_b)
    assert len(points) == 14  # 15 pairs less the one seen by camera a only
    assert (points.status == "ok").all()
    for row in points.itertuples():
        k = truth[("cam0", row.frame, row.detection_id_a)]
        assert np.allclose([row.x_mm, row.y_mm, row.z_mm], centers[row.frame, k], atol=1e-6)
    assert points.reprojection_b_px.max() < 1e-6
    broken = matches.copy()
    broken.loc[broken.detection_id_b >= 0, "detection_id_b"] += 10
    with pytest.raises(InputError, match="detection_id_b"):
        triangulate_matches(broken, detections, cam_a, cam_b)
