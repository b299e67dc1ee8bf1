"""Re-linking, outward growth and outlier demotion of tracks on ballistic fragments."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.config import TrackingConfig
from fragtrack.errors import InputError
from fragtrack.tracking.kalman import track_points
from fragtrack.tracking.linking import demote_outliers, fit_ballistic, link_distance
from tests.stereo_scene import CENTER_MM, FPS, GRAVITY_MM_S2, ballistic, points_of, rig

NOISE_PX = 0.1
N_FRAMES = 240


def _scene(seed, present_fn=None):
    frames = np.arange(N_FRAMES)
    rng = np.random.default_rng(seed)
    p0 = CENTER_MM + rng.uniform(-20.0, 20.0, (2, 3))
    v0 = rng.normal(size=(2, 3))
    v0 *= rng.uniform(500.0, 3000.0, (2, 1)) / np.linalg.norm(v0, axis=1, keepdims=True)
    centers = np.stack([ballistic(p0[k], v0[k], frames) for k in range(2)], axis=1)
    points, _ = points_of(rig(), frames, centers, noise_px=NOISE_PX, rng=rng)
    return centers, points


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ballistic_fit_extrapolates_within_its_covariance(seed):
    centers, points = _scene(seed)
    mine = points[points.detection_id_a == 0].sort_values("frame")
    first = mine[mine.frame < 60]
    t_ref = 100 / FPS  # 40 frames past the last point
    state = fit_ballistic(
        first.t_s.to_numpy(), first[["x_mm", "y_mm", "z_mm"]].to_numpy(), GRAVITY_MM_S2, t_ref
    )
    error = state.state[:3] - centers[100, 0]
    sigma = np.sqrt(np.diag(state.covariance)[:3])
    # A consistent fit: the extrapolation error within 5 σ per axis (σ ~ 0.01 mm here).
    assert np.all(np.abs(error) < 5 * sigma + 1e-4)
    late = mine[mine.frame >= 140]
    after = fit_ballistic(
        late.t_s.to_numpy(), late[["x_mm", "y_mm", "z_mm"]].to_numpy(), GRAVITY_MM_S2, t_ref
    )
    # One fragment before and after: within the gate; the other fragment: far outside.
    assert link_distance(state, after, 0.0, 0.0) < 40.0
    other = points[points.detection_id_a == 1].sort_values("frame")
    other = other[other.frame >= 140]
    theirs = fit_ballistic(
        other.t_s.to_numpy(), other[["x_mm", "y_mm", "z_mm"]].to_numpy(), GRAVITY_MM_S2, t_ref
    )
    assert link_distance(state, theirs, 1.0, 150.0) > 10 * TrackingConfig().link_chi2
    with pytest.raises(InputError, match="at least 4"):
        fit_ballistic(np.zeros(3), np.zeros((3, 3)), GRAVITY_MM_S2, 0.0)


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_a_fragment_merged_from_the_start_is_grown_back_to_frame_0(seed):
    centers, points = _scene(seed)
    # Fragment 1's first 80 frames: a blob point 2 mm off (a "split" pair, weak).
    early = (points.detection_id_a == 1) & (points.frame < 80)
    points.loc[early, "x_mm"] += 2.0
    points.loc[early, "match_status"] = "split"
    tracks = track_points(points, TrackingConfig(), fps=FPS, gravity_mm_s2=GRAVITY_MM_S2)
    assert tracks.track_id.nunique() == 2
    mine = tracks[tracks.detection_id_a == 1].track_id.unique()
    assert len(mine) == 1
    rows = tracks[tracks.track_id == mine[0]].set_index("frame")
    assert rows.index.min() == 0 and rows.index.max() == N_FRAMES - 1
    assert set(rows.loc[:79, "status"]) <= {"weak", "coasted"}
    # Its state in the merged frames is the parabola of the clean frames, not the blob's
    # point: within 0.05 mm (~5 σ of an extrapolation 80 frames back from 160 points).
    error = rows.loc[:79, ["x_mm", "y_mm", "z_mm"]].to_numpy() - centers[:80, 1]
    assert np.max(np.linalg.norm(error, axis=1)) < 0.05


@pytest.mark.parametrize("seed", [6, 7, 8])
def test_points_off_the_parabola_become_weak(seed):
    _, points = _scene(seed)
    tracks = track_points(points, TrackingConfig(), fps=FPS, gravity_mm_s2=GRAVITY_MM_S2)
    assert (tracks.status == "measured").all()
    # 10 rows 1.5 mm off (a blob paired as one whole silhouette), as a link may bring in.
    bad = (tracks.detection_id_a == 0) & tracks.frame.between(150, 159)
    tracks.loc[bad, "y_raw_mm"] += 1.5
    out = demote_outliers(tracks, TrackingConfig(), gravity_mm_s2=GRAVITY_MM_S2)
    assert (out.loc[bad, "status"] == "weak").all()
    # The true points stay: 0.25 mm is > 10 σ of the 0.012 mm per-axis noise.
    assert (out.loc[~bad, "status"] == "measured").all()
