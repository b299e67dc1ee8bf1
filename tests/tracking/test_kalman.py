"""3D Kalman tracking on triangulated points of ballistic fragments (0.1 px pixel noise)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fragtrack.config import TrackingConfig
from fragtrack.errors import InputError
from fragtrack.tracking.kalman import estimate_measurement_sigma, track_points
from tests.stereo_scene import CENTER_MM, FPS, GRAVITY_MM_S2, ballistic, points_of, rig

NOISE_PX = 0.1
N_FRAMES = 240


def _fragments(n, seed):
    frames = np.arange(N_FRAMES)
    rng = np.random.default_rng(seed)
    p0 = CENTER_MM + rng.uniform(-20.0, 20.0, (n, 3))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    v0 = direction * rng.uniform(500.0, 3000.0, (n, 1))
    centers = np.stack([ballistic(p0[k], v0[k], frames) for k in range(n)], axis=1)
    velocities = v0[None] + GRAVITY_MM_S2 * (frames / FPS)[:, None, None]
    return centers, velocities


def _track(points, **overrides):
    config = TrackingConfig(**overrides)
    return track_points(points, config, fps=FPS, gravity_mm_s2=GRAVITY_MM_S2)


def _purity(tracks):
    """Per track: the set of true fragments its measured rows came from."""
    measured = tracks[tracks.status == "measured"]
    return {tid: set(g.detection_id_a) for tid, g in measured.groupby("track_id")}


def test_every_fragment_one_track_with_consistent_state():
    centers, velocities = _fragments(5, seed=0)
    points, _ = points_of(
        rig(), np.arange(N_FRAMES), centers, noise_px=NOISE_PX, rng=np.random.default_rng(1)
    )
    tracks = _track(points)
    purity = _purity(tracks)
    assert sorted(purity) == [1, 2, 3, 4, 5]
    assert all(len(s) == 1 for s in purity.values())  # no id switch
    assert sorted(next(iter(s)) for s in purity.values()) == [0, 1, 2, 3, 4]
    for _, group in tracks.groupby("track_id"):
        assert group.frame.min() == 0 and group.frame.max() == N_FRAMES - 1
        assert (group.status == "measured").all()
    # Filter consistency after it settled: velocity error against its own sigma. For a
    # consistent filter the squared normalized error averages 1 per axis; allow 3 (the
    # isotropic R misstates the triangulation's anisotropic error by up to ~1.5× per axis).
    settled = tracks[tracks.frame >= 30]
    k = settled.detection_id_a.to_numpy()
    f = settled.frame.to_numpy()
    v_err = settled[["vx_mm_s", "vy_mm_s", "vz_mm_s"]].to_numpy() - velocities[f, k]
    normalized = v_err / settled.velocity_sigma_mm_s.to_numpy()[:, None]
    assert np.mean(normalized**2) < 3.0
    p_err = settled[["x_mm", "y_mm", "z_mm"]].to_numpy() - centers[f, k]
    # Filtered position beats the raw 0.012 mm per axis measurement noise.
    raw_err = settled[["x_raw_mm", "y_raw_mm", "z_raw_mm"]].to_numpy() - centers[f, k]
    assert np.sqrt(np.mean(p_err**2)) < 0.8 * np.sqrt(np.mean(raw_err**2))


def test_a_fragment_hidden_for_three_frames_keeps_its_id():
    centers, _ = _fragments(3, seed=2)
    present = np.ones(centers.shape[:2], bool)
    present[100:103, 1] = False
    points, _ = points_of(
        rig(),
        np.arange(N_FRAMES),
        centers,
        noise_px=NOISE_PX,
        rng=np.random.default_rng(3),
        present=present,
    )
    tracks = _track(points)
    purity = _purity(tracks)
    assert len(purity) == 3 and all(len(s) == 1 for s in purity.values())
    tid = next(t for t, s in purity.items() if s == {1})
    rows = tracks[tracks.track_id == tid].set_index("frame")
    assert rows.index.min() == 0 and rows.index.max() == N_FRAMES - 1
    assert list(rows.loc[100:102, "status"]) == ["coasted"] * 3
    assert rows.loc[100:102, "x_raw_mm"].isna().all()
    coasted = rows.loc[100:102, ["x_mm", "y_mm", "z_mm"]].to_numpy()
    error = np.linalg.norm(coasted - centers[100:103, 1], axis=1)
    # The prediction's uncertainty grows but stays a few hundredths of a mm: within 5 σ·√3.
    assert np.all(error < 5 * np.sqrt(3) * rows.loc[100:102, "position_sigma_mm"].to_numpy())


def test_crossing_fragments_keep_their_ids_even_when_merged():
    frames = np.arange(N_FRAMES)
    crossing = 120
    meet = CENTER_MM + np.array([2.0, -3.0, 1.0])
    v_a = np.array([1500.0, 200.0, -300.0])
    v_b = np.array([-900.0, 700.0, 1200.0])
    t_c = crossing / FPS
    centers = np.stack(
        [ballistic(meet - v * t_c - 0.5 * GRAVITY_MM_S2 * t_c**2, v, frames) for v in (v_a, v_b)],
        axis=1,
    )
    assert np.linalg.norm(centers[crossing, 0] - centers[crossing, 1]) < 1e-9
    for merged in (False, True):
        present = np.ones((N_FRAMES, 2), bool)
        if merged:  # one blob in the images for 5 frames: a single point, of fragment 0
            present[crossing - 2 : crossing + 3, 1] = False
        points, _ = points_of(
            rig(),
            frames,
            centers,
            noise_px=NOISE_PX,
            rng=np.random.default_rng(4),
            present=present,
        )
        tracks = _track(points)
        # At the crossing frame the two fragments are at one place (< 0.02 mm apart, less than
        # the noise) and the one merged point fits either track; elsewhere no mix-up.
        outside = tracks[(tracks.frame < crossing - 1) | (tracks.frame > crossing + 1)]
        purity = _purity(outside)
        assert len(purity) == 2, merged
        assert all(len(s) == 1 for s in purity.values()), merged
        for _, group in tracks.groupby("track_id"):
            assert group.frame.min() == 0 and group.frame.max() == N_FRAMES - 1


def test_clutter_is_not_born_and_a_long_gap_kills_the_track():
    centers, _ = _fragments(2, seed=5)
    present = np.ones(centers.shape[:2], bool)
    present[150:160, 0] = False  # 10 missing frames > max_coast_frames = 5 (set below)
    rng = np.random.default_rng(6)
    points, _ = points_of(
        rig(), np.arange(N_FRAMES), centers, noise_px=NOISE_PX, rng=rng, present=present
    )
    clutter_xyz = CENTER_MM + rng.uniform(-30.0, 30.0, (N_FRAMES * 2, 3))
    clutter = points.iloc[np.repeat(0, len(clutter_xyz))].copy()
    clutter[["x_mm", "y_mm", "z_mm"]] = clutter_xyz
    clutter["frame"] = np.repeat(np.arange(N_FRAMES), 2)
    clutter["t_s"] = clutter["frame"] / FPS
    # Distinct detection ids: each clutter point is a whole-silhouette match (not "merged").
    clutter["detection_id_a"] = 99 + np.arange(len(clutter))
    clutter["detection_id_b"] = 99 + np.arange(len(clutter))

    everything = pd.concat([points, clutter], ignore_index=True).sort_values("frame")
    tracks = _track(everything, max_coast_frames=5, link_max_gap_frames=0)
    purity = _purity(tracks)
    assert all(max(s) < 99 for s in purity.values())
    # Fragment 1 one track; fragment 0 two: the one before the gap and a new id after it.
    owners = sorted(
        (min(tracks[tracks.track_id == t].frame), next(iter(s)), t) for t, s in purity.items()
    )
    assert len(owners) == 3
    first, second = [o for o in owners if o[1] == 0]
    assert tracks[tracks.track_id == first[2]].frame.max() == 149
    assert second[0] == 160 and second[2] > first[2]
    # Ids are 1-based in order of birth: the two born at frame 0 are 1 and 2.
    assert sorted(o[2] for o in owners if o[0] == 0) == [1, 2] and second[2] == 3
    # With re-linking (the default) the two segments of fragment 0 lie on one parabola: one
    # track again, its 10 hidden frames coasted on the parabola fitted to both sides.
    linked = _track(everything, max_coast_frames=5)
    purity = _purity(linked)
    assert sorted(purity) == [1, 2] and all(len(s) == 1 for s in purity.values())
    tid = next(t for t, s in purity.items() if s == {0})
    rows = linked[linked.track_id == tid].set_index("frame")
    assert list(rows.index) == list(range(N_FRAMES))
    assert (rows.loc[150:159, "status"] == "coasted").all()
    gap = rows.loc[150:159, ["x_mm", "y_mm", "z_mm"]].to_numpy()
    # 60 points of ~0.012 mm noise per axis fix the parabola to ~0.005 mm in the gap: 0.05 mm
    # is a 10 σ bound.
    assert np.max(np.linalg.norm(gap - centers[150:160, 0], axis=1)) < 0.05


def test_measurement_sigma_from_ray_residuals_and_argument_checks():
    centers, _ = _fragments(3, seed=7)
    points, k = points_of(
        rig(), np.arange(N_FRAMES), centers, noise_px=NOISE_PX, rng=np.random.default_rng(8)
    )
    error = points[["x_mm", "y_mm", "z_mm"]].to_numpy() - centers[points.frame, k]
    sigma = estimate_measurement_sigma(points)
    # The estimate bounds the per-axis error from above, within a factor ~1.5 (see docstring).
    per_axis = np.sqrt(np.mean(error**2, axis=0))
    assert per_axis.max() * 0.7 < sigma < per_axis.max() * 1.6
    with pytest.raises(InputError, match="gravity"):
        track_points(points, TrackingConfig(), fps=FPS)
    with pytest.raises(InputError, match="fps"):
        track_points(points, TrackingConfig(), fps=0.0, gravity_mm_s2=GRAVITY_MM_S2)


def test_a_long_merge_keeps_both_ids_with_weak_points():
    """60 frames in which two fragments give one biased point (a blob in one view)."""
    centers, _ = _fragments(2, seed=9)
    present = np.ones(centers.shape[:2], bool)
    merged = np.arange(100, 160)
    present[merged, 1] = False  # fragment 1 is inside fragment 0's blob
    points, _ = points_of(
        rig(), np.arange(N_FRAMES), centers, noise_px=NOISE_PX, rng=np.random.default_rng(10)
    )
    points = points[present[points.frame, points.detection_id_a]].copy()
    # The blob's point: between the two centres (a split pair, biased by millimetres).
    blob = points.frame.isin(merged) & (points.detection_id_a == 0)
    mix = 0.5 * (centers[merged, 0] + centers[merged, 1])
    points.loc[blob, ["x_mm", "y_mm", "z_mm"]] = mix[points.loc[blob, "frame"] - merged[0]]
    points.loc[blob, "match_status"] = "split"
    assert np.all(np.linalg.norm(centers[merged, 0] - centers[merged, 1], axis=1) > 1.0)
    tracks = _track(points)
    purity = _purity(tracks)
    assert sorted(purity) == [1, 2] and all(len(s) == 1 for s in purity.values())
    for _, group in tracks.groupby("track_id"):
        assert group.frame.min() == 0 and group.frame.max() == N_FRAMES - 1
        hidden = group[group.frame.isin(merged)]
        assert set(hidden.status) <= {"weak", "coasted"}
    # The biased points never enter the motion: every measured raw point is a true one
    # (0.012 mm noise per axis; 0.1 mm is > 5 σ of the 3D error).
    measured = tracks[tracks.status == "measured"]
    truth = centers[measured.frame, measured.detection_id_a]
    raw = measured[["x_raw_mm", "y_raw_mm", "z_raw_mm"]].to_numpy()
    assert np.max(np.linalg.norm(raw - truth, axis=1)) < 0.1
