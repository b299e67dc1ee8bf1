"""Frame screening of the shape stage: only whole silhouettes of a fragment make its hull."""

from __future__ import annotations

import manifold3d
import numpy as np
import pandas as pd
import pytest
import trimesh

from fragtrack.errors import InputError
from fragtrack.shape.hull import fragment_hull
from fragtrack.shape.reconstruct import fragment_inputs, in_contact
from tests.shape.scenes import contours_of, perpendicular_rig

CAMERAS = perpendicular_rig(300.0, 1024 * 300.0 / 120.0)
BOX = trimesh.creation.box((10.0, 8.0, 6.0))
CENTRE = np.array([0.0, 0.0, 300.0])
DIRECTION = np.ones(3) / np.sqrt(3.0)
POSITIONS = {f: CENTRE + (f / 5 - 0.5) * 20.0 * DIRECTION for f in range(6)}


def _square(u: float, v: float, half: float) -> np.ndarray:
    return np.array([[u - half, v - half], [u + half, v - half], [u + half, v + half],
                     [u - half, v + half]])  # fmt: skip


def _split(contour: np.ndarray, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """A silhouette cut by a vertical line into its left part and the rest (a blob that the
    segmentation split, the cut-off part given to a neighbour)."""
    section = manifold3d.CrossSection([contour])
    low, high = contour.min(axis=0), contour.max(axis=0)
    cut = low[0] + (1.0 - fraction) * (high[0] - low[0])
    left = manifold3d.CrossSection.square((cut - low[0] + 1, high[1] - low[1] + 2)).translate(
        (low[0] - 1, low[1] - 1)
    )
    parts = [
        np.asarray((section ^ left).to_polygons()[0]),
        np.asarray((section - left).to_polygons()[0]),
    ]
    return parts[0], parts[1]


def _tables(views: dict[int, dict[str, list[np.ndarray]]], border: set = frozenset()):
    """TRACKS / DETECTIONS / POINTS of one track (id 7) on detection 0 of every image; the
    other contours of an image are detections 1, 2, …"""
    detections, tracks, points = [], [], []
    for frame, by_camera in views.items():
        for cid, contours in by_camera.items():
            for det, contour in enumerate(contours):
                detections.append({
                    "camera_id": cid, "frame": frame, "detection_id": det,
                    "contour_uv_px": contour.ravel().tolist(),
                    "touches_border": (cid, frame) in border and det == 0,
                })  # fmt: skip
        x, y, z = POSITIONS[frame]
        tracks.append({
            "track_id": 7, "frame": frame, "status": "measured", "detection_id_a": 0,
            "detection_id_b": 0, "x_smooth_mm": x, "y_smooth_mm": y, "z_smooth_mm": z,
            "x_mm": x, "y_mm": y, "z_mm": z, "vx_smooth_mm_s": 1000.0, "vy_smooth_mm_s": 0.0,
            "vz_smooth_mm_s": 0.0,
        })  # fmt: skip
        points.append(
            {"frame": frame, "detection_id_a": 0, "detection_id_b": 0, "match_status": "matched"}
        )
    return pd.DataFrame(tracks), pd.DataFrame(detections), pd.DataFrame(points)


def test_in_contact_distinguishes_touching_nested_and_apart():
    big = _square(100.0, 100.0, 20.0)
    spot = _square(100.0, 100.0, 2.0)
    assert in_contact(spot, big, 1.0)  # a spot detected apart inside another silhouette
    assert not in_contact(big, spot, 1.0)  # the silhouette around it keeps its outline
    assert in_contact(big, _square(119.0, 100.0, 2.0), 1.0)  # a spot on the outline cuts it
    assert in_contact(big, _square(100.0, 100.0, 30.0), 1.0)  # inside a larger one
    assert in_contact(big, _square(122.5, 100.0, 2.0), 1.0)  # 0.5 px gap
    assert not in_contact(big, _square(126.0, 100.0, 2.0), 1.0)  # 4 px gap
    assert not in_contact(big, _square(300.0, 300.0, 5.0), 1.0)
    with pytest.raises(InputError, match="contact_px"):
        tracks, detections, points = _tables({0: {"cam0": [big], "cam1": [big]}})
        fragment_inputs(7, tracks, detections, points, ("cam0", "cam1"), contact_px=-1.0)


def test_cut_silhouettes_are_left_out_and_the_bound_holds():
    # The paper's aligned box along a 20 mm track: its bound is within 1 % of the truth, so a
    # silhouette that lost 8 % of its width to a neighbour (a split merged blob, within the
    # hull's 10 % area tolerance) breaks it unless the frame is screened out.
    whole = contours_of(CAMERAS, BOX, POSITIONS)
    views: dict[int, dict[str, list[np.ndarray]]] = {
        f: {cid: [c] for cid, c in by_camera.items()} for f, by_camera in whole.items()
    }
    cut_frames = (1, 4)
    for frame in cut_frames:
        kept, neighbour = _split(whole[frame]["cam0"], 0.08)
        views[frame]["cam0"] = [kept, neighbour]
    # a bright spot detected apart inside the silhouette: the silhouette stays whole, but a
    # track on the spot itself would use nothing (see test_in_contact_…)
    spot = whole[2]["cam1"].mean(axis=0)
    views[2]["cam1"] = [whole[2]["cam1"], _square(spot[0], spot[1], 3.0)]
    far = _square(900.0, 900.0, 10.0)  # another fragment far away does not matter
    views[3]["cam0"] = [whole[3]["cam0"], far]
    tracks, detections, points = _tables(views, border={("cam1", 5)})

    inputs = fragment_inputs(7, tracks, detections, points, ("cam0", "cam1"))
    assert sorted(inputs.contours_by_frame) == [0, 2, 3]
    assert inputs.exclusions == {"match": 0, "shared": 0, "border": 1, "contact": 2}
    assert inputs.excluded_frames == 3
    screened = fragment_hull(inputs.contours_by_frame, CAMERAS, POSITIONS)
    assert screened.ok
    assert BOX.volume <= screened.volume_band_hi_mm3

    unscreened = {f: {cid: c[0] for cid, c in v.items()} for f, v in views.items()}
    cut = fragment_hull(unscreened, CAMERAS, POSITIONS)
    assert cut.ok and set(cut_frames) <= set(cut.frames_used)
    assert cut.volume_band_hi_mm3 < BOX.volume  # what the screening prevents
