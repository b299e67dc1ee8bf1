"""DLTdv8/Argus point files: read back, they give the tracks' 3D points and the detections'
centroids; the image convention is DLTdv's (1-based, Y up from the bottom)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fragtrack.exports.dltdv import dltdv_files, opencv_from_dltdv
from fragtrack.io.store import ArtifactStore
from fragtrack.schema import DETECTIONS, TRACKS, from_records
from tests.exports.small_store import EXPERIMENT


def _read(data: bytes) -> pd.DataFrame:
    return pd.read_csv(io.BytesIO(data))


def test_files_read_back_equal_the_tracks(small_store: Path) -> None:
    store = ArtifactStore(small_store, create=False)
    keys = store.experiment(EXPERIMENT)
    tracks = store.read_table(keys.tracks)
    detections = store.read_table(keys.detections)
    summary = store.read_json(keys.summary)
    heights = {c["id"]: c["height"] for c in summary["cameras"]}
    first, last = summary["frame_range"]
    files = dltdv_files(
        tracks, detections, ("cam0", "cam1"), heights, frames=(first, last), prefix="t-"
    )
    assert sorted(files) == ["t-offsets.csv", "t-xypts.csv", "t-xyzpts.csv"]
    xy, xyz = _read(files["t-xypts.csv"]), _read(files["t-xyzpts.csv"])
    ids = sorted(tracks["track_id"].unique())
    assert len(xy) == len(xyz) == last - first + 1
    assert list(xyz.columns) == [f"pt{p}_{a}" for p in range(1, len(ids) + 1) for a in "XYZ"]
    assert list(xy.columns)[:4] == ["pt1_cam1_X", "pt1_cam1_Y", "pt1_cam2_X", "pt1_cam2_Y"]
    centroid = detections.set_index(["camera_id", "frame", "detection_id"])
    checked = 0
    for point, track_id in enumerate(ids, 1):
        rows = tracks[tracks["track_id"] == track_id].set_index("frame")
        back = xyz.iloc[rows.index - first]
        for axis in "xyz":
            expected = rows[f"{axis}_raw_mm"].to_numpy()
            got = back[f"pt{point}_{axis.upper()}"].to_numpy()
            assert np.allclose(got, expected, atol=1e-6, equal_nan=True)
        for cam, (camera_id, column) in enumerate(
            (("cam0", "detection_id_a"), ("cam1", "detection_id_b")), 1
        ):
            for frame, det in rows[column].items():
                x = xy[f"pt{point}_cam{cam}_X"].iloc[frame - first]
                y = xy[f"pt{point}_cam{cam}_Y"].iloc[frame - first]
                if det < 0:
                    assert np.isnan(x) and np.isnan(y)
                    continue
                u, v = opencv_from_dltdv(x, y, heights[camera_id])
                truth = centroid.loc[(camera_id, frame, det)]
                assert (u, v) == pytest.approx((truth["u_px"], truth["v_px"]), abs=1e-6)
                checked += 1
    assert checked >= 2 * 2 * 8 - 4  # nearly every frame of both tracks in both cameras
    offsets = _read(files["t-offsets.csv"])
    assert list(offsets.columns) == ["cam1_offset", "cam2_offset"]
    assert (offsets.to_numpy() == 0).all()


def test_image_convention_is_one_based_with_y_up_and_missing_frames_are_nan() -> None:
    detections = from_records(
        [
            {
                "experiment_id": "e",
                "camera_id": camera,
                "frame": 11,
                "t_s": 0.011,
                "detection_id": 0,
                "u_px": 0.0,
                "v_px": 0.0,
                "area_px": 1.0,
                "pixel_count": 1,
                "bbox_u0": 0,
                "bbox_v0": 0,
                "bbox_u1": 0,
                "bbox_v1": 0,
                "mean_intensity": 1.0,
                "contrast": 1.0,
                "touches_border": True,
                "method": "background",
                "score": 1.0,
                "contour_uv_px": [0.0, 0.0, 1.0, 0.0, 1.0, 1.0],
            }
            for camera in ("a", "b")
        ],
        DETECTIONS,
    )
    row = {name: np.nan for name in TRACKS.names}
    row.update(
        experiment_id="e",
        track_id=4,
        frame=11,
        t_s=0.011,
        status="measured",
        centre_source="silhouette",
        detection_id_a=0,
        detection_id_b=0,
        x_raw_mm=1.5,
        y_raw_mm=-2.0,
        z_raw_mm=300.0,
    )
    tracks = from_records([row], TRACKS)
    files = dltdv_files(tracks, detections, ("a", "b"), {"a": 48, "b": 64}, frames=(10, 12))
    xy = _read(files["xypts.csv"])
    # the centre of the top-left pixel: column 1, and row 1 from the top = height from the bottom
    assert xy.loc[1].tolist() == [1.0, 48.0, 1.0, 64.0]
    assert xy.loc[[0, 2]].isna().all().all()  # frames 10 and 12: no point, NaN
    assert b"NaN" in files["xypts.csv"]
    xyz = _read(files["xyzpts.csv"])
    assert xyz.loc[1].tolist() == [1.5, -2.0, 300.0]
