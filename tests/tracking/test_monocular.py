"""The one-camera free-flight fit: depth and velocity from gravity, and when it cannot tell."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fragtrack.camera import project, rig_to_camera
from fragtrack.records import Camera
from fragtrack.tracking.monocular import MonocularConfig, fit_monocular

FPS = 12_500.0
GRAVITY = np.array([0.0, 9810.0, 0.0])


def asymmetric_camera() -> Camera:
    """Off-centre principal point, unequal focal lengths, distortion, tilted to gravity."""
    return Camera(
        "cam0",
        1024,
        768,
        2200.0,
        2185.0,
        571.0,
        341.0,
        dist=np.array([-0.12, 0.09, 0.0012, -0.0008, 0.0]),
        rotation_cam_from_rig=Rotation.from_euler(
            "xyz", [21.0, -8.0, 13.0], degrees=True
        ).as_matrix(),
        translation_cam_from_rig_mm=np.array([6.0, -4.0, 15.0]),
    )


def flight(
    camera: Camera, rng: np.random.Generator, depth_mm: float, frames: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, rig positions and velocities of a parabola starting ``depth_mm`` in front."""
    direction = np.array([rng.uniform(-0.12, 0.12), rng.uniform(-0.1, 0.1), 1.0])
    start_cam = direction * depth_mm
    rotation, shift = camera.rotation_cam_from_rig, camera.translation_cam_from_rig_mm
    p0 = rotation.T @ (start_cam - shift)
    v0 = rng.normal(size=3)
    v0 *= rng.uniform(2000.0, 8000.0) / np.linalg.norm(v0)
    t = 0.004 + np.arange(frames) / FPS
    tau = (t - t[0])[:, None]
    return t, p0 + v0 * tau + 0.5 * GRAVITY * tau**2, v0 + GRAVITY * tau


def camera_depth(camera: Camera, point: np.ndarray) -> float:
    return float(rig_to_camera(camera, point[None, :])[0, 2])


def test_recovers_depth_and_velocity_within_its_uncertainty() -> None:
    """~50 noisy tracks, 250–1000 mm away: ~95 % of the errors within 2 σ, none absurd."""
    camera, rng = asymmetric_camera(), np.random.default_rng(11)
    scores, relative = [], []
    for depth in np.linspace(250.0, 1000.0, 50):
        t, positions, velocities = flight(camera, rng, depth, 300)
        uv = project(camera, positions) + rng.normal(scale=0.05, size=(len(t), 2))
        fit = fit_monocular(t, uv, camera, GRAVITY)
        assert fit.status == "ok", (depth, fit.relative_depth_sigma)
        error = fit.flight.velocity_mm_s - velocities[0]
        scores.extend(error / fit.flight.velocity_sigma_mm_s)
        truth = camera_depth(camera, positions[0])
        scores.append((fit.depth_mm - truth) / fit.depth_sigma_mm)
        relative.append(abs(fit.depth_mm - truth) / truth)
        np.testing.assert_allclose(fit.flight.position(t[:1])[0], positions[0], atol=0.2 * depth)
    inside = float(np.mean(np.abs(scores) < 2.0))
    assert 0.90 <= inside <= 0.99, inside
    assert np.median(relative) < 0.02


def test_a_short_track_is_unobservable_not_a_made_up_depth() -> None:
    """30 frames at 1 m: the curvature is far below the noise; no 3D value comes back."""
    camera, rng = asymmetric_camera(), np.random.default_rng(3)
    t, positions, _ = flight(camera, rng, 1000.0, 30)
    uv = project(camera, positions) + rng.normal(scale=0.05, size=(len(t), 2))
    fit = fit_monocular(t, uv, camera, GRAVITY)
    assert fit.status == "depth_unobservable"
    assert fit.flight is None
    assert not fit.relative_depth_sigma <= MonocularConfig().max_relative_depth_sigma


def test_gravity_along_the_line_of_sight_gives_no_depth() -> None:
    """A camera looking straight down at a fragment moving along its line of sight sees it
    stand still on its optical axis, however long the track: no depth."""
    down = Camera(
        "down",
        1024,
        1024,
        2000.0,
        2000.0,
        512.0,
        512.0,
        rotation_cam_from_rig=Rotation.from_euler("x", 90.0, degrees=True).as_matrix(),
        translation_cam_from_rig_mm=np.zeros(3),
    )
    assert np.allclose(down.rotation_cam_from_rig @ GRAVITY, [0.0, 0.0, 9810.0])
    rng = np.random.default_rng(5)
    t = np.arange(600) / FPS
    start_cam = np.array([0.0, 0.0, 400.0])
    start = down.rotation_cam_from_rig.T @ start_cam
    velocity = down.rotation_cam_from_rig.T @ (-1500.0 * start_cam / np.linalg.norm(start_cam))
    positions = start + velocity * t[:, None] + 0.5 * GRAVITY * t[:, None] ** 2
    uv = project(down, positions) + rng.normal(scale=0.05, size=(len(t), 2))
    assert fit_monocular(t, uv, down, GRAVITY).status == "depth_unobservable"


def test_outliers_are_left_out() -> None:
    camera, rng = asymmetric_camera(), np.random.default_rng(8)
    t, positions, velocities = flight(camera, rng, 400.0, 300)
    uv = project(camera, positions) + rng.normal(scale=0.05, size=(len(t), 2))
    bad = rng.choice(len(t), size=10, replace=False)
    uv[bad] += rng.choice([-6.0, 6.0], size=(10, 2))
    fit = fit_monocular(t, uv, camera, GRAVITY)
    assert fit.status == "ok"
    assert not fit.inliers[bad].any() and fit.inliers.sum() >= len(t) - 12
    error = (fit.flight.velocity_mm_s - velocities[0]) / fit.flight.velocity_sigma_mm_s
    assert np.all(np.abs(error) < 3.0)


def test_the_size_allowance_covers_a_drifting_centroid() -> None:
    """A centroid that drifts off the centre of mass by ``drift_fraction`` of its size bends
    the track like gravity: the noise-only uncertainty misses it, the size allowance not."""
    camera, rng = asymmetric_camera(), np.random.default_rng(21)
    t, positions, _ = flight(camera, rng, 300.0, 400)
    size = 60.0
    tau = (t - t[0]) / (t[-1] - t[0])
    drift = MonocularConfig().drift_fraction * size * np.column_stack([tau**2, tau**2])
    uv = project(camera, positions) + drift + rng.normal(scale=0.02, size=(len(t), 2))
    truth = camera_depth(camera, positions[0])
    noise_only = fit_monocular(t, uv, camera, GRAVITY)
    allowed = fit_monocular(t, uv, camera, GRAVITY, size_px=size)
    assert abs(noise_only.depth_mm - truth) > 3.0 * noise_only.depth_sigma_mm
    assert abs(allowed.depth_mm - truth) < 2.0 * allowed.depth_sigma_mm
    assert allowed.depth_mm == pytest.approx(noise_only.depth_mm)


def test_too_few_frames() -> None:
    camera, rng = asymmetric_camera(), np.random.default_rng(1)
    t, positions, _ = flight(camera, rng, 300.0, 8)
    fit = fit_monocular(t, project(camera, positions), camera, GRAVITY)
    assert fit.status == "too_few_frames" and fit.flight is None
