"""Smoothed velocity and acceleration, interval averages and kinetic energy."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fragtrack.config import MotionConfig, TrackingConfig
from fragtrack.errors import InputError
from fragtrack.tracking.kalman import track_points
from fragtrack.tracking.motion import (
    fit_acceleration,
    interval_velocity,
    kinetic_energy_j,
    local_polynomial,
    smooth_tracks,
)
from tests.stereo_scene import CENTER_MM, FPS, GRAVITY_MM_S2, ballistic, points_of, rig

N_FRAMES = 300
DT = 1.0 / FPS


def _scene(seed, n=3, present=None):
    rng = np.random.default_rng(seed)
    frames = np.arange(N_FRAMES)
    p0 = CENTER_MM + rng.uniform(-15.0, 15.0, (n, 3))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    v0 = direction * rng.uniform(1000.0, 3000.0, (n, 1))
    centers = np.stack([ballistic(p0[k], v0[k], frames) for k in range(n)], axis=1)
    velocities = v0[None] + GRAVITY_MM_S2 * (frames * DT)[:, None, None]
    points, _ = points_of(rig(), frames, centers, noise_px=0.1, rng=rng, present=present)
    tracks = track_points(points, TrackingConfig(), fps=FPS, gravity_mm_s2=GRAVITY_MM_S2)
    return tracks, centers, velocities


def test_local_polynomial_is_exact_for_a_parabola():
    t = np.arange(50) * DT
    x = (3.0 + 1200.0 * t + 0.5 * 9806.65 * t * t)[:, None]
    value, first, second = local_polynomial(t, x, t, window=11, order=2)
    assert np.allclose(value[:, 0], x[:, 0], atol=1e-9)
    assert np.allclose(first[:, 0], 1200.0 + 9806.65 * t, rtol=1e-9)
    assert np.allclose(second[:, 0], 9806.65, rtol=1e-6)


def test_smoothed_velocity_and_acceleration_against_truth():
    tracks, centers, velocities = _scene(0)
    config = MotionConfig(window_frames=31, polyorder=2)
    smoothed = smooth_tracks(tracks, config)
    assert smoothed[["vx_smooth_mm_s", "ax_smooth_mm_s2"]].notna().all().all()
    k = smoothed.detection_id_a.to_numpy()
    f = smoothed.frame.to_numpy()
    raw_error = smoothed[["x_raw_mm", "y_raw_mm", "z_raw_mm"]].to_numpy() - centers[f, k]
    sigma = np.sqrt(np.mean(raw_error**2, axis=0))  # per-axis noise of the points, ~0.012 mm
    w = config.window_frames
    interior = (f >= w // 2) & (f < N_FRAMES - w // 2)
    # Slope of a least-squares quadratic at the centre of W equally spaced samples: the same
    # variance as a straight line's, 12 σ² / (W (W² − 1) dt²) → ≈ 2.6 mm/s per axis here.
    sigma_v = sigma * np.sqrt(12.0 / (w * (w * w - 1))) / DT
    v_error = smoothed[["vx_smooth_mm_s", "vy_smooth_mm_s", "vz_smooth_mm_s"]].to_numpy()
    v_error = v_error - velocities[f, k]
    rms = np.sqrt(np.mean(v_error[interior] ** 2, axis=0))
    # 900 samples but overlapping windows (≈ 30 independent per track): RMS within ±30 %.
    assert np.all(rms < 1.3 * sigma_v) and np.all(rms > 0.7 * sigma_v)
    # The paper's interval average over the track's interior, from smoothed positions: the
    # chord of a parabola is the velocity at mid-time; error ≈ √2 · 0.005 mm / 21 ms ≈ 0.3 mm/s,
    # far inside the 0.2 % target at 1–3 m/s.
    f1, f2 = w // 2, N_FRAMES - 1 - w // 2
    average = interval_velocity(smoothed, f1, f2)
    assert len(average) == 3
    for row in average.itertuples():
        kk = int(smoothed[smoothed.track_id == row.track_id].detection_id_a.iloc[0])
        truth = (centers[f2, kk] - centers[f1, kk]) / ((f2 - f1) * DT)
        relative = abs(row.speed_mm_s - np.linalg.norm(truth)) / np.linalg.norm(truth)
        assert relative < 0.002
        assert np.linalg.norm([row.vx_mm_s, row.vy_mm_s, row.vz_mm_s] - truth) < 2.0
    # Second derivative of the same fit: var 720 σ² / (W (W²−1)(W²−4) dt⁴) at the centre.
    sigma_a = sigma * np.sqrt(720.0 / (w * (w * w - 1) * (w * w - 4))) / DT**2
    a_mean = smoothed.loc[interior, ["ax_smooth_mm_s2", "ay_smooth_mm_s2", "az_smooth_mm_s2"]]
    # Local accelerations are very noisy (sigma_a ≈ 2e4 mm/s²) but unbiased: the mean over
    # ~30 independent windows × 3 tracks is within 5 σ / sqrt(90) of g.
    assert np.all(np.abs(a_mean.mean().to_numpy() - GRAVITY_MM_S2) < 5 * sigma_a / np.sqrt(90))


def test_fitted_acceleration_is_gravity_within_the_noise():
    tracks, _, _ = _scene(1)
    for _, group in tracks.groupby("track_id"):
        t = group.t_s.to_numpy()
        xyz = group[["x_raw_mm", "y_raw_mm", "z_raw_mm"]].to_numpy()
        acceleration, sigma = fit_acceleration(t, xyz)
        # σ of 2× the quadratic coefficient of N = 300 samples over T = 24 ms:
        # ≈ 2 σ_x sqrt(180 / N) / T² ≈ 30 mm/s² (0.3 % of g) at σ_x = 0.012 mm.
        assert np.all(sigma < 60.0)
        assert np.all(np.abs(acceleration - GRAVITY_MM_S2) < 5 * sigma)
        assert np.linalg.norm(acceleration - GRAVITY_MM_S2) / 9806.65 < 0.01


def test_interval_velocity_is_the_paper_formula():
    t = np.arange(120) * DT
    p0, v0 = np.array([1.0, 2.0, 300.0]), np.array([29.5, 1496.6, 21.8])
    xyz = p0 + v0 * t[:, None] + 0.5 * GRAVITY_MM_S2 * t[:, None] ** 2
    tracks = pd.DataFrame(
        {
            "track_id": 7,
            "frame": np.arange(120),
            "t_s": t,
            "x_raw_mm": xyz[:, 0],
            "y_raw_mm": xyz[:, 1],
            "z_raw_mm": xyz[:, 2],
        }
    )
    result = interval_velocity(tracks, 1, 100, position="raw")
    assert len(result) == 1
    expected = (xyz[100] - xyz[1]) / (t[100] - t[1])
    # For a parabola the chord slope is the velocity at the middle time.
    assert np.allclose(expected, v0 + GRAVITY_MM_S2 * (t[1] + t[100]) / 2)
    row = result.iloc[0]
    assert [row.vx_mm_s, row.vy_mm_s, row.vz_mm_s] == pytest.approx(expected, rel=1e-12)
    assert row.speed_mm_s == pytest.approx(np.linalg.norm(expected), rel=1e-12)
    assert row.dt_s == pytest.approx(99 * DT)
    assert interval_velocity(tracks, 1, 500, position="raw").empty
    with pytest.raises(InputError, match="frame_2"):
        interval_velocity(tracks, 10, 5)
    with pytest.raises(InputError, match="position"):
        interval_velocity(tracks, 1, 5, position="nonsense")


def test_kinetic_energy_in_joules():
    # 10 g at the paper's 1497.1 mm/s: ½ · 0.010 kg · (1.4971 m/s)² = 0.011207 J.
    assert kinetic_energy_j(10.0, 1497.1) == pytest.approx(0.5 * 0.010 * 1.4971**2, rel=1e-12)
    assert np.allclose(kinetic_energy_j([1.0, 2.0], [1000.0, 2000.0]), [0.0005, 0.004])
    with pytest.raises(InputError, match="mass_g"):
        kinetic_energy_j(-1.0, 10.0)


def test_coasted_rows_get_smoothed_values_from_their_neighbours():
    present = np.ones((N_FRAMES, 2), bool)
    present[150:153, 0] = False
    tracks, centers, _ = _scene(2, n=2, present=present)
    smoothed = smooth_tracks(tracks, MotionConfig())
    coasted = smoothed[smoothed.status == "coasted"]
    assert len(coasted) == 3
    k = coasted.detection_id_a  # -1 on coasted rows: find the track's fragment instead
    track = coasted.track_id.iloc[0]
    owner = smoothed[(smoothed.track_id == track) & (smoothed.status == "measured")]
    k = int(owner.detection_id_a.mode().iloc[0])
    f = coasted.frame.to_numpy()
    error = coasted[["x_smooth_mm", "y_smooth_mm", "z_smooth_mm"]].to_numpy() - centers[f, k]
    # Interpolated by a 31-point quadratic: a few thousandths of a mm (noise 0.012 / sqrt(10)).
    assert np.abs(error).max() < 0.02
    with pytest.raises(InputError, match="window_frames"):
        smooth_tracks(tracks, MotionConfig(window_frames=3))
