"""Image tracks of one camera: the Kalman tracker linking centroids in pixels."""

from __future__ import annotations

import numpy as np
import pandas as pd

from fragtrack.config import TrackingConfig
from fragtrack.tracking.view import VIEW_TRACK_COLUMNS, link_view


def detections(paths: list[np.ndarray], missing: set[tuple[int, int]]) -> pd.DataFrame:
    """Detection rows of ``paths`` ((F, 2) pixels each), in shuffled order per frame, less the
    ``(path, frame)`` pairs in ``missing``; plus one other camera's row that must be ignored."""
    rng = np.random.default_rng(2)
    rows = []
    for frame in range(len(paths[0])):
        order = rng.permutation(len(paths))
        for detection_id, path in enumerate(order):
            if (int(path), frame) in missing:
                continue
            u, v = paths[path][frame]
            rows.append(
                {
                    "experiment_id": "e",
                    "camera_id": "cam0",
                    "frame": frame,
                    "detection_id": detection_id,
                    "u_px": u,
                    "v_px": v,
                }
            )
    rows.append({"experiment_id": "e", "camera_id": "cam1", "frame": 3, "detection_id": 0,
                 "u_px": 10.0, "v_px": 10.0})  # fmt: skip
    return pd.DataFrame(rows)


def test_crossing_tracks_keep_their_identity_through_a_gap() -> None:
    frames = np.arange(60)[:, None]
    first = np.array([100.0, 200.0]) + frames * np.array([3.0, 0.5])
    second = np.array([280.0, 200.0]) + frames * np.array([-3.0, 0.6])
    table = detections([first, second], missing={(0, 30), (0, 31), (1, 45)})
    tracks = link_view(table, "cam0", TrackingConfig(), fps=12_500.0)
    assert list(tracks.columns) == list(VIEW_TRACK_COLUMNS)
    assert sorted(tracks["track_id"].unique()) == [1, 2]
    for path in (first, second):
        start = path[0]
        owner = tracks[(tracks["frame"] == 0)]
        track_id = owner.loc[np.hypot(owner.u_px - start[0], owner.v_px - start[1]).idxmin()]
        rows = tracks[tracks["track_id"] == track_id["track_id"]].sort_values("frame")
        assert len(rows) == 60
        measured = rows[rows["status"] == "measured"]
        np.testing.assert_allclose(
            measured[["u_px", "v_px"]].to_numpy(), path[measured["frame"].to_numpy()]
        )
    assert (tracks["status"] == "coasted").sum() == 3
