"""Centre of mass from the hull: silhouette moments, bias of the centroid triangulation, tracks.

The reference silhouette is independent of the scan-line code: the mesh is warped into the
camera's normalized coordinates (a projective map, so its faces stay planar), its outline
comes from manifold3d's exact union of the projected faces, and the outline's vertices are
distorted into pixels (straight chords over a < 2 px outline edge: < 1e-4 px off the curved
image at these distortions).
"""

from __future__ import annotations

import manifold3d
import numpy as np
import pandas as pd
import pytest
import trimesh

from fragtrack.camera import distort_normalized, rig_to_camera
from fragtrack.config import MotionConfig, ShapeConfig
from fragtrack.errors import InputError
from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.store import ArtifactStore
from fragtrack.schema import DETECTIONS, MATCHES, POINTS, TRACKS, empty, from_records
from fragtrack.shape.hull import fragment_hull
from fragtrack.steps.export import merge_centred_tracks
from fragtrack.stereo.triangulation import triangulate_pixels
from fragtrack.synth.shapes import rock
from fragtrack.tracking.centre import (
    HullModel,
    centre_track,
    hull_centres,
    registered_centres,
    silhouette_moments,
)
from fragtrack.tracking.motion import fit_acceleration, smooth_tracks
from tests.fixtures_cameras import asymmetric_cam0, asymmetric_cam1

G = np.array([0.0, 9810.0, 0.0])
FPS = 12_500.0


def _outlines(camera, mesh, position):
    points = rig_to_camera(camera, mesh.vertices + position)
    z = points[:, 2]
    warped = np.column_stack(
        [points[:, 0] / z * camera.fx, points[:, 1] / z * camera.fx, -camera.fx * 300.0 / z]
    )
    solid = manifold3d.Manifold(
        manifold3d.Mesh(vert_properties=warped, tri_verts=mesh.faces.astype(np.uint32))
    )
    outlines = []
    for polygon in solid.project().to_polygons():
        xy = distort_normalized(np.asarray(polygon) / camera.fx, camera.dist)
        outlines.append(
            np.column_stack([camera.fx * xy[:, 0] + camera.cx, camera.fy * xy[:, 1] + camera.cy])
        )
    return outlines


def _exact_moments(camera, mesh, position):
    area = mu = mv = 0.0
    for outline in _outlines(camera, mesh, position):
        u, v = outline[:, 0], outline[:, 1]
        u1, v1 = np.roll(u, -1), np.roll(v, -1)
        cross = u * v1 - u1 * v
        area += cross.sum() / 2
        mu += ((u + u1) * cross).sum() / 6
        mv += ((v + v1) * cross).sum() / 6
    return np.array([mu / area, mv / area]), abs(area)


@pytest.fixture(scope="module")
def scene():
    cameras = (asymmetric_cam0(), asymmetric_cam1())
    shape = rock(np.random.default_rng(3), 4000.0)  # d_eq 19.7 mm, non-convex
    t = np.arange(30) * 10 / FPS  # 24 ms
    start = np.array([-12.0, -8.0, 300.0])
    velocity = np.array([900.0, -300.0, -400.0])
    true = start + velocity * t[:, None] + 0.5 * G * t[:, None] ** 2
    uv = [np.array([_exact_moments(c, shape.mesh, p)[0] for p in true]) for c in cameras]
    raw = triangulate_pixels(cameras[0], uv[0], cameras[1], uv[1])["points"]
    return cameras, shape, t, true, raw


def test_silhouette_moments_match_the_exact_outline(scene):
    cameras, shape, _, true, _ = scene
    model = HullModel.of(shape.mesh)
    places = true[[0, 15, 29]]
    for camera in cameras:
        moments = silhouette_moments(model, camera, places)
        for i, place in enumerate(places):
            centroid, area = _exact_moments(camera, shape.mesh, place)
            # 4 scan lines per pixel, exact along each: the midpoint rule across lines leaves
            # ~1e-4 of the area at the outline's tops and bottoms, < 0.02 px on the centroid
            # of a ~20 000 px silhouette (measured ≤ 0.008 px on 45 000–65 000 px hulls).
            assert moments["area_px"][i] == pytest.approx(area, rel=1e-3)
            assert np.linalg.norm(moments["centroid_px"][i] - centroid) < 0.02


def test_the_true_shape_removes_the_bias_of_the_centroid_triangulation(scene):
    cameras, shape, t, true, raw = scene
    offset = np.linalg.norm(raw - true, axis=1)
    assert offset.min() > 0.1  # the bias is real: silhouette centroids miss the centre
    centres = hull_centres(HullModel.of(shape.mesh), cameras[0], cameras[1], raw, t)
    # Two rounds of X ← r − b(X) with |∂b/∂X| ≈ 0.02 leave 0.02² of the ~0.5 mm bias;
    # the silhouettes' own error is < 0.02 px ≈ 0.002 mm.
    assert np.abs(centres - true).max() < 0.005
    acceleration, _ = fit_acceleration(t, centres)
    assert np.linalg.norm(acceleration - G) / np.linalg.norm(G) < 0.01


def test_a_few_samples_and_the_spline_give_the_same_centres(scene):
    cameras, shape, t, _, raw = scene
    model = HullModel.of(shape.mesh)
    every = hull_centres(model, cameras[0], cameras[1], raw, t, max_samples=64)
    few = hull_centres(model, cameras[0], cameras[1], raw, t, max_samples=6)
    # the bias changes by < 1 mm over a track, smoothly: a cubic through 6 samples is within
    # a micrometre of it
    assert np.abs(few - every).max() < 1e-3


def test_a_hull_registered_on_the_true_path_removes_the_drift(scene):
    cameras, shape, t, true, raw = scene
    frames = [0, 7, 14, 21, 29]
    contours = {
        f: {c.camera_id: max(_outlines(c, shape.mesh, true[f]), key=len) for c in cameras}
        for f in frames
    }
    hull = fragment_hull(
        contours, {c.camera_id: c for c in cameras}, {f: true[f] for f in frames}, ShapeConfig()
    )
    assert hull.ok, hull.reason
    centres = hull_centres(HullModel.of(hull.mesh), cameras[0], cameras[1], raw, t)
    drift = lambda p: np.ptp(p - true, axis=0).max()  # noqa: E731
    # The hull is ~1.5× the rock, but its silhouettes in the frames it was cut from are the
    # rock's, so what is left of the error is nearly constant: the hull's centroid offset.
    assert drift(centres) < 0.2 * drift(raw)


def test_centre_track_corrects_measured_rows_only(scene):
    cameras, shape, t, _, raw = scene
    tracks = _rows(t, raw, coasted={10})
    centred = centre_track(tracks, shape.mesh, cameras[0], cameras[1])
    assert list(centred["centre_source"]) == [
        "silhouette" if i == 10 else "hull" for i in range(30)
    ]
    smoothed = smooth_tracks(centred, MotionConfig(window_frames=11))
    assert list(smoothed["centre_source"]) == list(centred["centre_source"])
    plain = smooth_tracks(tracks, MotionConfig(window_frames=11))
    assert set(plain["centre_source"]) == {"silhouette"}
    np.testing.assert_allclose(plain[["x_centre_mm"]].dropna(), tracks[["x_raw_mm"]].dropna())
    # the smoothed motion follows the centres, not the raw points
    moved = np.abs(smoothed["x_smooth_mm"] - plain["x_smooth_mm"]).max()
    assert moved > 0.05


def test_a_mesh_that_is_not_closed_is_refused():
    open_box = trimesh.creation.box((1.0, 1.0, 1.0))
    open_box.faces = open_box.faces[:-2]
    with pytest.raises(InputError, match="mesh"):
        HullModel.of(open_box)


def _rows(t, raw, *, track_id=3, coasted=()):
    rows = []
    for i, (time, point) in enumerate(zip(t, raw, strict=True)):
        status = "coasted" if i in coasted else "measured"
        x, y, z = (np.nan, np.nan, np.nan) if status == "coasted" else point
        rows.append({
            "experiment_id": "e", "track_id": track_id, "frame": i, "t_s": time,
            "status": status, "detection_id_a": 0, "detection_id_b": 0, "x_raw_mm": x,
            "y_raw_mm": y, "z_raw_mm": z, "centre_source": "",
        })  # fmt: skip
    frame = pd.DataFrame(rows)
    for column in TRACKS.names:
        if column not in frame:
            frame[column] = np.nan
    return from_records(frame.to_dict("records"), TRACKS)


def test_recutting_the_hull_along_its_corrected_path_reduces_the_drift(scene):
    cameras, shape, t, true, raw = scene
    rows = _rows(t, raw)
    motion = MotionConfig(window_frames=31)
    smooth = smooth_tracks(rows, motion)[["x_smooth_mm", "y_smooth_mm", "z_smooth_mm"]]
    positions = dict(enumerate(smooth.to_numpy()))  # the drifting silhouette path
    contours = {
        f: {c.camera_id: max(_outlines(c, shape.mesh, true[f]), key=len) for c in cameras}
        for f in positions
    }
    cams = {c.camera_id: c for c in cameras}

    def drift(rounds):
        out, _ = registered_centres(
            rows, contours, positions, cams, shape=ShapeConfig(hull_centre="drift"), motion=motion,
            rounds=rounds, relaxation=2.0, level="hull",
        )  # fmt: skip
        return np.ptp(out[["x_centre_mm", "y_centre_mm", "z_centre_mm"]].to_numpy() - true, 0)

    first, recut = drift(0), drift(4)
    # A hull cut along the drifting path is nearly consistent with it: alone it removes < 5 %
    # of the 0.15 mm drift of these exact silhouettes; four re-cuts remove a further ~9 %
    # here (on rendered tracks 50–75 % of the velocity error, benchmarks/RESULTS.md).
    assert first.max() < np.ptp(raw - true, 0).max()
    assert recut.max() < 0.95 * first.max()


def test_merge_puts_the_centred_rows_of_fragments_with_a_hull_into_tracks(tmp_path, scene):
    cameras, shape, t, _, raw = scene
    outputs = ExperimentStore(ArtifactStore(str(tmp_path)), "e")
    tracks = smooth_tracks(
        pd.concat([_rows(t, raw, track_id=3), _rows(t, raw + 5.0, track_id=4)]),
        MotionConfig(window_frames=11),
    )
    outputs.write_tracking(empty(DETECTIONS), empty(MATCHES), empty(POINTS), tracks)
    centred = centre_track(tracks[tracks["track_id"] == 3], shape.mesh, cameras[0], cameras[1])
    for track_id in (3, 4):  # 4 failed after an earlier run wrote its table
        table = centred.assign(track_id=track_id)
        outputs.write_centred_track(track_id, table)
    fragments = pd.DataFrame(
        {"track_id": [3, 4], "status": ["ok", "failed"], "mesh_file": ["meshes/3.glb", ""]}
    )
    merged = merge_centred_tracks(outputs, fragments)
    outputs.write_tracks(merged)
    back = outputs.read_tracks()
    pd.testing.assert_frame_equal(back, merged)
    three, four = back[back["track_id"] == 3], back[back["track_id"] == 4]
    assert set(three["centre_source"]) == {"hull"}
    assert set(four["centre_source"]) == {"silhouette"}  # failed: left as tracked
    np.testing.assert_array_equal(three["x_raw_mm"], tracks[tracks["track_id"] == 3]["x_raw_mm"])
    assert not np.allclose(three["x_centre_mm"], three["x_raw_mm"])
    # the track stage's table is never changed: merging again writes the same tracks
    pd.testing.assert_frame_equal(outputs.read_tracking().tracks, tracks)
    pd.testing.assert_frame_equal(merge_centred_tracks(outputs, fragments), merged)
