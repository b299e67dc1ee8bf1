"""Sphere centres and the rig orientation from spheres, against synthetic truth.

Issue 3's synthetic rig targets: rotation within 0.05°, baseline direction within 0.1°, scale
within 0.1 %. Here the intrinsics are the true ones, so that the figures are those of the rig
method itself (the end-to-end figures, with estimated intrinsics, are in the benchmark).
"""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.calibration import SphereObservation, calibrate_rig_from_spheres, detect_spheres
from fragtrack.calibration.compare import direction_angle_deg, rotation_angle_deg
from fragtrack.calibration.spheres import fit_cone
from fragtrack.camera import pixels_to_normalized, project, relative_pose, rig_to_camera
from fragtrack.errors import CalibrationError
from fragtrack.synth import targets
from fragtrack.synth.rig import make_rig

DIAMETER = 13.09


@pytest.fixture(scope="module")
def scene():
    rig = make_rig(np.random.default_rng(11))
    rng = np.random.default_rng(12)
    layout = targets.sphere_target_layout(rng, rig=rig)
    positions = targets.sphere_target_positions(rig, layout, 3, rng)
    images = [
        targets.render_sphere_target(rig, centres, DIAMETER, rng=rng) for centres in positions
    ]
    return rig, layout, positions, images


def _unposed(camera):
    return camera.with_pose(np.eye(3), np.zeros(3))


def _truth(rig):
    rotation, translation = relative_pose(*rig.cameras)
    return rotation, translation


def _errors(result, rig) -> tuple[float, float, float]:
    rotation, translation = _truth(rig)
    estimated = result.rig.cameras[1]
    r_est, t_est = estimated.rotation_cam_from_rig, estimated.translation_cam_from_rig_mm
    return (
        rotation_angle_deg(r_est, rotation),
        direction_angle_deg(t_est, translation),
        float(np.linalg.norm(t_est) / np.linalg.norm(translation) - 1.0),
    )


def test_cone_fit_recovers_axis_and_angle() -> None:
    axis = np.array([0.1, -0.05, 1.0])
    axis /= np.linalg.norm(axis)
    e1 = np.cross(axis, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phi = np.linspace(0, 2 * np.pi, 200, endpoint=False)[:, None]
    alpha = 0.021
    rays = np.cos(alpha) * axis + np.sin(alpha) * (np.cos(phi) * e1 + np.sin(phi) * e2)
    fitted, half_angle, residual = fit_cone(rays)
    assert np.linalg.norm(np.cross(fitted, axis)) < 1e-10 and half_angle == pytest.approx(alpha)
    assert np.max(np.abs(residual)) < 1e-12


def test_sphere_centres_free_of_perspective_offset(scene) -> None:
    rig, _, positions, images = scene
    for camera in rig.cameras:
        found = detect_spheres(images[0][camera.camera_id], _unposed(camera))
        assert len(found) == 12
        truth = project(camera, positions[0])
        depth = np.linalg.norm(rig_to_camera(camera, positions[0]), axis=1)
        estimate = np.array([obs.centre_px for obs in found])
        nearest = np.argmin(np.linalg.norm(estimate[:, None] - truth[None], axis=2), axis=1)
        assert len(set(nearest)) == 12
        error = estimate - truth[nearest]
        # noise 0.004 of full scale on ~350 edge points of a 0.58 px edge: ~0.003 px
        assert np.sqrt(np.mean(np.sum(error**2, axis=1))) < 0.02
        distances = np.array([obs.distance_mm(DIAMETER) for obs in found])
        assert np.allclose(distances, depth[nearest], rtol=5e-4)
        assert all(obs.edge_rms_px < 0.05 for obs in found)
        # The silhouette ellipse's own centre is off by the perspective offset: for the sphere
        # farthest off the axis, the mean of its projected rim is > 0.05 px from the true
        # centre's image, more than the error above — the correction matters.
        far = int(np.argmax(np.linalg.norm(truth - [camera.cx, camera.cy], axis=1)))
        axis = found[int(np.flatnonzero(nearest == far)[0])].direction_cam
        e1 = np.cross(axis, [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        phi = np.linspace(0, 2 * np.pi, 720, endpoint=False)[:, None]
        alpha = np.arcsin(0.5 * DIAMETER / depth[far])
        rim = np.cos(alpha) * axis + np.sin(alpha) * (np.cos(phi) * e1 + np.sin(phi) * e2)
        rim_uv = project(_unposed(camera), rim * 100.0)
        ellipse_centre = 0.5 * (rim_uv.min(axis=0) + rim_uv.max(axis=0))
        assert np.linalg.norm(ellipse_centre - truth[far]) > 0.05


def test_rig_from_rendered_spheres_meets_targets(scene) -> None:
    rig, layout, _, images = scene
    cam0, cam1 = (_unposed(c) for c in rig.cameras)
    observations = [
        (detect_spheres(im["cam0"], cam0), detect_spheres(im["cam1"], cam1)) for im in images
    ]
    for layout_mm in (layout - layout.mean(axis=0), None):
        result = calibrate_rig_from_spheres(cam0, cam1, observations, DIAMETER, layout_mm=layout_mm)
        rotation, direction, scale = _errors(result, rig)
        assert rotation < 0.05 and direction < 0.1 and abs(scale) < 1e-3
        assert result.n_points == 36 and result.epipolar_rms_px < 0.05
        assert result.scale["diameter_mean_mm"] == pytest.approx(DIAMETER, rel=1e-3)
    assert result.details["positions"] == 3


def _noisy_observations(rig, centres, rng, sigma_px: float, order=None):
    """Sphere observations from the truth with Gaussian noise of ``sigma_px`` (2D RMS)."""
    out = []
    for camera in rig.cameras:
        uv = project(camera, centres) + rng.normal(0.0, sigma_px / np.sqrt(2), (len(centres), 2))
        local = _unposed(camera)
        xy = pixels_to_normalized(local, uv)
        rays = np.column_stack([xy, np.ones(len(xy))])
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        depth = np.linalg.norm(rig_to_camera(camera, centres), axis=1)
        obs = [
            SphereObservation(
                uv[i], rays[i], float(np.arcsin(0.5 * DIAMETER / depth[i])), 0.0, 0, 0
            )
            for i in range(len(centres))
        ]
        if order is not None and camera is rig.cameras[1]:
            obs = [obs[i] for i in order]
        out.append(obs)
    return tuple(out)


def test_rig_with_tenth_pixel_centre_noise_pooled_over_positions(scene) -> None:
    # 0.1 px of noise on every centre; the rigid target in 4 positions (12 spheres each), and
    # camera 1's list shuffled: the spheres must be matched by the layout, not by order.
    rig, layout, _, _ = scene
    rng = np.random.default_rng(21)
    positions = targets.sphere_target_positions(rig, layout, 4, rng)
    observations = [
        _noisy_observations(rig, centres, rng, 0.1, order=rng.permutation(12))
        for centres in positions
    ]
    cam0, cam1 = (_unposed(c) for c in rig.cameras)
    result = calibrate_rig_from_spheres(
        cam0, cam1, observations, DIAMETER, layout_mm=layout - layout.mean(axis=0)
    )
    rotation, direction, scale = _errors(result, rig)
    assert rotation < 0.05 and direction < 0.1 and abs(scale) < 1e-3
    assert result.n_points == 48
    # the reported epipolar residual is the noise: 0.1 px 2D per image → ≈ 0.07 px per line
    assert 0.03 < result.epipolar_rms_px < 0.15


def test_degenerate_configurations_are_errors(scene) -> None:
    rig, _, _, _ = scene
    cam0, cam1 = (_unposed(c) for c in rig.cameras)
    rng = np.random.default_rng(31)
    centre = targets.common_view_point(rig)
    # coplanar: twelve spheres on a plane (a grid tilted against both cameras)
    u, v = np.meshgrid(np.linspace(-30, 30, 4), np.linspace(-25, 25, 3))
    plane = np.column_stack([u.ravel(), v.ravel(), 0.5 * u.ravel()]) + centre
    with pytest.raises(CalibrationError, match="coplanar"):
        calibrate_rig_from_spheres(
            cam0, cam1, [_noisy_observations(rig, plane, rng, 0.05)], DIAMETER
        )
    # collinear
    line = np.outer(np.linspace(-40, 40, 10), [1.0, 0.6, 0.3]) + centre
    with pytest.raises(CalibrationError, match="collinear"):
        calibrate_rig_from_spheres(
            cam0, cam1, [_noisy_observations(rig, line, rng, 0.05)], DIAMETER
        )
    # too few: seven spheres in a single position
    layout = targets.sphere_target_layout(rng, rig=rig)[:7]
    with pytest.raises(CalibrationError, match="at least 8"):
        calibrate_rig_from_spheres(
            cam0, cam1, [_noisy_observations(rig, layout, rng, 0.05)], DIAMETER
        )
    with pytest.raises(CalibrationError, match="no sphere-target images"):
        calibrate_rig_from_spheres(cam0, cam1, [], DIAMETER)
