"""Frontier-point registration on exact silhouettes of an irregular rock on a parabolic path.

The contours are the 0.5 iso-line of a 16× supersampled coverage map of the true mesh
(:func:`fragtrack.shape.silhouette.silhouette_contour`) in two deliberately asymmetric,
distorted cameras. One pixel is ~0.12 mm at the rock (300 mm from cam0, f ≈ 2500 px); the
iso-line rounds the rock's corners differently in each view, so one tangency residual carries
~0.008 mm (0.07 px, the fit's residual RMS, bounded below) and a frame, fixed by 20–80 pairs,
≤ 0.015 mm per coordinate (the fit's own std, bounded below). The drift tolerance, 0.06 mm
(0.5 px), is 4× that; the silhouette-centroid triangulation drifts by 0.084 mm over the same
track, and the registration must beat it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fragtrack.config import MotionConfig, ShapeConfig
from fragtrack.errors import InputError
from fragtrack.schema import TRACKS, from_records
from fragtrack.shape.silhouette import coverage_map
from fragtrack.stereo.triangulation import triangulate_pixels
from fragtrack.synth.shapes import rock
from fragtrack.tracking.centre import registered_centres
from fragtrack.tracking.frontier import frontier_centres, register_frontier
from fragtrack.tracking.motion import CENTRE, fit_acceleration
from tests.fixtures_cameras import asymmetric_cam0, asymmetric_cam1
from tests.shape.scenes import contours_of

G = np.array([0.0, 9810.0, 0.0])
FPS = 12_500.0


def _centroid(camera, mesh, position):
    coverage, (u0, v0) = coverage_map(camera, mesh, np.eye(3), position)
    v, u = np.mgrid[: coverage.shape[0], : coverage.shape[1]]
    total = coverage.sum()
    return np.array([(coverage * u).sum() / total + u0, (coverage * v).sum() / total + v0])


@pytest.fixture(scope="module")
def scene():
    cameras = {"cam0": asymmetric_cam0(), "cam1": asymmetric_cam1()}
    shape = rock(np.random.default_rng(3), 4000.0)  # d_eq 19.7 mm, non-convex
    t = np.arange(24) * 14 / FPS  # 27 ms
    start = np.array([-12.0, -8.0, 300.0])
    velocity = np.array([900.0, -300.0, -400.0])
    true = start + velocity * t[:, None] + 0.5 * G * t[:, None] ** 2
    contours = contours_of(cameras, shape.mesh, dict(enumerate(true)))
    return cameras, shape, t, true, contours


def _drift(points, true):
    error = points - true
    return float(np.max(np.linalg.norm(error - error.mean(axis=0), axis=1)))


def test_the_tangencies_recover_the_displacements(scene):
    cameras, _, t, true, contours = scene
    rng = np.random.default_rng(0)
    # start 0.3 mm off per frame plus a common offset: the gauge keeps the mean
    start = true + rng.normal(0.0, 0.3, true.shape) + np.array([0.5, -0.3, 0.2])
    result = register_frontier(contours, cameras, dict(enumerate(start)), references=10)
    assert np.array_equal(result.frames, np.arange(len(t)))
    assert result.reference.sum() == 10
    np.testing.assert_allclose(
        result.positions_mm[result.reference].mean(axis=0),
        start[result.reference].mean(axis=0),
        atol=1e-6,
    )
    assert _drift(result.positions_mm, true) < 0.06  # 0.5 px at the rock
    assert np.all(result.rms_mm < 0.02) and np.all(result.pairs >= 20)
    assert np.all(np.isfinite(result.std_mm)) and np.all(result.std_mm < 0.02)
    acceleration, _ = fit_acceleration(t, result.positions_mm)
    assert np.linalg.norm(acceleration - G) / np.linalg.norm(G) < 0.02


def test_the_registration_drifts_less_than_the_silhouette_centroids(scene):
    cameras, shape, _, true, contours = scene
    cam0, cam1 = cameras.values()
    uv0 = np.array([_centroid(cam0, shape.mesh, p) for p in true[::2]])
    uv1 = np.array([_centroid(cam1, shape.mesh, p) for p in true[::2]])
    raw = triangulate_pixels(cam0, uv0, cam1, uv1)["points"]
    result = register_frontier(contours, cameras, dict(enumerate(true)), references=10)
    assert _drift(result.positions_mm[::2], true[::2]) < 0.6 * _drift(raw, true[::2])


def _rows(t, raw):
    frame = pd.DataFrame(
        {
            "experiment_id": "e",
            "track_id": 1,
            "frame": np.arange(len(t)),
            "t_s": t,
            "status": "measured",
            "detection_id_a": 0,
            "detection_id_b": 0,
            "x_raw_mm": raw[:, 0],
            "y_raw_mm": raw[:, 1],
            "z_raw_mm": raw[:, 2],
            "centre_source": "",
        }
    )
    for column in TRACKS.names:
        if column not in frame:
            frame[column] = np.nan
    return from_records(frame.to_dict("records"), TRACKS)


def test_frontier_centres_keep_the_mean_and_fill_frames_without_contours(scene):
    cameras, _, t, true, contours = scene
    raw = true + np.array([0.4, -0.2, 0.3]) + 0.05 * np.sin(np.arange(len(t)))[:, None]
    some = {f: v for f, v in contours.items() if f % 5 != 2}  # frames 2, 7, ... not whole
    rows = _rows(t, raw)
    out = frontier_centres(rows, some, dict(enumerate(raw)), cameras, references=8)
    assert out is not None and set(out["centre_source"]) == {"frontier"}
    centres = out.sort_values("frame")[CENTRE].to_numpy(np.float64)
    np.testing.assert_allclose(centres.mean(axis=0), raw.mean(axis=0), atol=1e-9)
    assert _drift(centres, true) < 0.12  # interpolated frames carry the raw noise (0.05 mm)
    whole = np.array(sorted(some))
    assert _drift(centres[whole], true[whole]) < 0.06


def test_a_registration_that_is_too_short_or_moves_too_far_is_rejected(scene):
    cameras, _, t, true, contours = scene
    raw = true + 0.05 * np.sin(np.arange(len(t)))[:, None]
    rows = _rows(t, raw)
    positions = dict(enumerate(raw))
    few = {f: contours[f] for f in sorted(contours)[:4]}
    assert frontier_centres(rows, few, positions, cameras, references=4, min_frames=5) is None
    # the true correction here changes by ~0.05-0.1 mm (raw noise + drift): a 0.01 mm bound
    # rejects it, a 1 mm bound (a tenth of a 10 mm fragment) keeps it
    tight = frontier_centres(rows, contours, positions, cameras, max_correction_mm=0.01)
    assert tight is None
    loose = frontier_centres(rows, contours, positions, cameras, max_correction_mm=1.0)
    assert loose is not None and set(loose["centre_source"]) == {"frontier"}


def test_the_pipeline_wrapper_uses_the_frontier_when_configured(scene):
    cameras, shape, t, true, contours = scene
    raw = true + np.array([0.4, -0.2, 0.3])
    rows = _rows(t, raw)
    config = ShapeConfig(hull_centre="frontier", frontier_references=8)
    result = registered_centres(
        rows,
        contours,
        dict(enumerate(raw)),
        cameras,
        shape=config,
        motion=MotionConfig(window_frames=9),
        rounds=0,
        relaxation=1.0,
        mesh=shape.mesh,
    )
    assert result is not None and result[1] is shape.mesh
    expected = frontier_centres(rows, contours, dict(enumerate(raw)), cameras, references=8)
    np.testing.assert_allclose(
        result[0].sort_values("frame")[CENTRE].to_numpy(np.float64),
        expected.sort_values("frame")[CENTRE].to_numpy(np.float64),
    )
    with pytest.raises(InputError, match="frontier_references"):
        registered_centres(
            rows,
            contours,
            dict(enumerate(raw)),
            cameras,
            shape=ShapeConfig(hull_centre="frontier", frontier_references=2),
            motion=MotionConfig(),
            rounds=0,
            relaxation=1.0,
            mesh=shape.mesh,
        )


def test_bad_arguments_are_refused(scene):
    cameras, _, _, true, contours = scene
    with pytest.raises(InputError, match="references"):
        register_frontier(contours, cameras, dict(enumerate(true)), references=2)
    with pytest.raises(InputError, match="positions_mm"):
        register_frontier(contours, cameras, {0: true[0]})
    with pytest.raises(InputError, match="cameras"):
        register_frontier(contours, {"cam0": cameras["cam0"]}, dict(enumerate(true)))
    few = {0: contours[0], 1: contours[1]}
    assert len(register_frontier(few, cameras, dict(enumerate(true))).frames) == 0
    assert (
        frontier_centres(_rows(np.arange(2.0), true[:2]), few, dict(enumerate(true)), cameras)
        is None
    )
