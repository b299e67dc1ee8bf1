"""Epipolar correspondence on the asymmetric rig, with exact sphere silhouettes."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from shapely.geometry import Polygon
from shapely.ops import unary_union

from fragtrack import camera as cam
from fragtrack.config import StereoConfig
from fragtrack.errors import InputError
from fragtrack.segmentation.contours import contour_from_flat
from fragtrack.stereo.matching import EpipolarPencil, epipolar_distances, match_detections
from fragtrack.stereo.triangulation import triangulate_matches
from tests.stereo_scene import CENTER_MM, detections_of, rig

NOISE_PX = 0.1


def _truth_pairs(matches, truth, cam_a, cam_b):
    ok = []
    for row in matches.itertuples():
        ka = truth.get((cam_a, row.frame, row.detection_id_a))
        kb = truth.get((cam_b, row.frame, row.detection_id_b))
        ok.append(ka is not None and ka == kb)
    return np.array(ok)


def test_epipolar_plane_angle_is_the_same_in_both_views():
    """The invariant behind the extent term: one plane angle per 3D point, whichever camera."""
    cam_a, cam_b = rig().cameras
    pencil = EpipolarPencil.of(cam_a, cam_b)
    points = CENTER_MM + np.random.default_rng(0).uniform(-30, 30, (200, 3))
    angle_a = pencil.angles(cam_a, cam.project(cam_a, points))
    angle_b = pencil.angles(cam_b, cam.project(cam_b, points))
    # Exact up to the undistortion's convergence (1e-14 in normalized coordinates).
    assert np.max(np.abs(angle_a - angle_b)) < 1e-10
    # And the undistorted true projections lie on each other's epipolar lines.
    ua = cam.undistort_points(cam_a, cam.project(cam_a, points))
    ub = cam.undistort_points(cam_b, cam.project(cam_b, points))
    dist_a, dist_b = epipolar_distances(cam.fundamental_matrix(cam_a, cam_b), ua, ub)
    assert np.max(np.abs(np.diag(dist_a))) < 1e-6
    assert np.max(np.abs(np.diag(dist_b))) < 1e-6
    # Off the diagonal (other points) the distances are large: the test is not vacuous.
    assert np.median(dist_b[~np.eye(len(points), dtype=bool)]) > 20


def test_random_swarms_are_matched_correctly_and_unsure_pairs_flagged():
    rng = np.random.default_rng(1)
    cam_a, cam_b = rig().cameras
    n_frames, n_spheres = 60, 6
    centers = CENTER_MM + rng.uniform(-25, 25, (n_frames, n_spheres, 3))
    radii = rng.uniform(1.0, 4.0, n_spheres)
    detections, truth = detections_of(
        rig(), np.arange(n_frames), centers, radii, noise_px=NOISE_PX, rng=rng
    )
    matches = match_detections(detections, cam_a, cam_b, StereoConfig())
    correct = _truth_pairs(matches, truth, "cam0", "cam1")
    status = matches.status.to_numpy()
    # Every detection appears exactly once per camera.
    for side, camera in (("a", "cam0"), ("b", "cam1")):
        ids = matches[matches[f"detection_id_{side}"] >= 0]
        assert len(ids) == (detections.camera_id == camera).sum()
    # With exact silhouettes and 0.1 px noise, a pair called unambiguous is always right.
    assert correct[status == "matched"].all()
    # Most pairs are unambiguous; the rest had a rival within the margin, so ≥ 2 candidates.
    assert (status == "matched").mean() > 0.8
    assert (matches.n_candidates[status == "ambiguous"] >= 2).all()
    assert not (status == "single_view").any()
    assert not matches.unequal_counts.any()
    # Symmetric distance of true pairs: noise 0.1 px per coordinate, a few times that at most.
    assert matches.epipolar_distance_px[correct].max() < 1.0
    assert matches.extent_iou[correct].min() > 0.9


def test_unequal_counts_and_single_view_are_flagged_not_forced():
    rng = np.random.default_rng(2)
    cam_a, cam_b = rig().cameras
    centers = CENTER_MM + rng.uniform(-25, 25, (10, 4, 3))
    radii = np.array([2.0, 2.5, 3.0, 3.5])
    visible = np.ones((10, 4, 2), bool)
    visible[3, 1, 1] = False  # sphere 1 not detected in camera b at frame 3
    visible[7, 2, 0] = False  # sphere 2 not detected in camera a at frame 7
    detections, truth = detections_of(
        rig(), np.arange(10), centers, radii, noise_px=NOISE_PX, rng=rng, visible=visible
    )
    matches = match_detections(detections, cam_a, cam_b, StereoConfig())
    assert set(matches.frame[matches.unequal_counts]) == {3, 7}
    singles = matches[matches.status == "single_view"]
    assert len(singles) == 2
    row3 = singles[singles.frame == 3].iloc[0]
    assert row3.detection_id_b == -1 and truth[("cam0", 3, row3.detection_id_a)] == 1
    row7 = singles[singles.frame == 7].iloc[0]
    assert row7.detection_id_a == -1 and truth[("cam1", 7, row7.detection_id_b)] == 2
    pairs = matches[matches.status != "single_view"]
    assert _truth_pairs(pairs, truth, "cam0", "cam1").all()
    assert np.isnan(singles.cost).all()


def test_same_epipolar_plane_same_extent_is_ambiguous_different_extent_is_not():
    """Two spheres displaced along the baseline lie in one epipolar plane."""
    cam_a, cam_b = rig().cameras
    pencil = EpipolarPencil.of(cam_a, cam_b)
    first = CENTER_MM + np.array([3.0, -4.0, 2.0])
    second = first + 35.0 * pencil.baseline
    rng = np.random.default_rng(3)
    centers = np.array([[first, second]])
    # Equal radii: equal distance to the baseline axis → identical plane intervals.
    detections, _ = detections_of(
        rig(), np.array([0]), centers, np.array([3.0, 3.0]), noise_px=0.0, rng=rng
    )
    matches = match_detections(detections, cam_a, cam_b, StereoConfig())
    assert (matches.status == "ambiguous").sum() == 2
    assert (matches.n_candidates == 3).all()  # 2 in its row + 2 in its column − itself
    # Radii 2 and 4 mm: the extent term tells them apart.
    detections, truth = detections_of(
        rig(), np.array([0]), centers, np.array([2.0, 4.0]), noise_px=0.0, rng=rng
    )
    matches = match_detections(detections, cam_a, cam_b, StereoConfig())
    assert (matches.status == "matched").all()
    assert _truth_pairs(matches, truth, "cam0", "cam1").all()
    # A greedy nearest-epipolar-line match could not: both distances are ~0.
    assert matches.epipolar_distance_px.max() < 1e-6


def test_far_off_pairs_stay_unmatched_and_bad_input_is_named():
    cam_a, cam_b = rig().cameras
    rng = np.random.default_rng(4)
    centers = np.array([[CENTER_MM, CENTER_MM + np.array([10.0, 10.0, 0.0])]])
    visible = np.array([[[True, False], [False, True]]])  # each sphere in one camera only
    detections, _ = detections_of(
        rig(),
        np.array([5]),
        centers,
        np.array([2.0, 2.0]),
        noise_px=0.0,
        rng=rng,
        visible=visible,
    )
    matches = match_detections(detections, cam_a, cam_b, StereoConfig())
    assert list(matches.status) == ["single_view", "single_view"]
    assert matches.unequal_counts.sum() == 0
    with pytest.raises(InputError, match="detections"):
        match_detections(detections.drop(columns=["u_px"]), cam_a, cam_b, StereoConfig())
    with pytest.raises(InputError, match="cam_b"):
        match_detections(detections, cam_a, cam_a, StereoConfig())


def _merge(detections, camera_id, frame, ids):
    """Replace detections ``ids`` of one camera and frame by one blob: their union."""
    keep = ~(
        (detections.camera_id == camera_id)
        & (detections.frame == frame)
        & detections.detection_id.isin(ids)
    )
    parts = detections[~keep]
    union = unary_union([Polygon(contour_from_flat(c)) for c in parts.contour_uv_px])
    outline = np.asarray(union.exterior.coords)[:-1]
    blob = parts.iloc[[0]].copy()
    blob["u_px"], blob["v_px"] = union.centroid.x, union.centroid.y
    blob["contour_uv_px"] = [outline.ravel().tolist()]
    blob["detection_id"] = 50
    return pd.concat([detections[keep], blob], ignore_index=True)


@pytest.mark.parametrize("merged_in", ["cam1", "cam0"])
def test_fragments_merged_in_one_view_are_split_by_epipolar_bands(merged_in):
    cam_a, cam_b = rig().cameras
    pencil = EpipolarPencil.of(cam_a, cam_b)
    viewer = cam_b if merged_in == "cam1" else cam_a
    first = CENTER_MM + np.array([2.0, 3.0, -1.0])
    along = viewer.viewing_direction_rig  # far apart in depth for this camera, apart in the other
    across = np.cross(pencil.baseline, along)  # changes the epipolar plane
    across /= np.linalg.norm(across)
    second = first + 9.0 * along + 4.0 * across
    centers = np.array([[first, second]])
    radii = np.array([2.5, 3.0])
    rng = np.random.default_rng(5)
    detections, truth = detections_of(
        rig(), np.array([0]), centers, radii, noise_px=0.0, rng=rng, shuffle=False
    )
    merged = _merge(detections, merged_in, 0, [0, 1])
    assert (merged.camera_id == merged_in).sum() == 1
    matches = match_detections(merged, cam_a, cam_b, StereoConfig())
    # Without the split, the blob's centroid is on neither epipolar line: 0 pairs, 3 lone rows.
    assert list(matches.status) == ["split", "split"]
    side = "b" if merged_in == "cam1" else "a"
    assert (matches[f"detection_id_{side}"] == 50).all()
    points = triangulate_matches(matches, merged, cam_a, cam_b)
    other = "a" if side == "b" else "b"
    for row in points.itertuples():
        k = truth[("cam0" if other == "a" else "cam1", 0, getattr(row, f"detection_id_{other}"))]
        error = np.linalg.norm(
            [row.x_mm - centers[0, k, 0], row.y_mm - centers[0, k, 1], row.z_mm - centers[0, k, 2]]
        )
        # The overlap of the two bands is counted in both parts: a bias of a fraction of the
        # radius, far below the 4 mm separation of the two.
        assert error < 0.3 * radii[k]


def test_detections_cut_by_the_border_are_not_paired_unless_asked():
    cam_a, cam_b = rig().cameras
    rng = np.random.default_rng(6)
    centers = CENTER_MM + rng.uniform(-20, 20, (1, 3, 3))
    detections, truth = detections_of(
        rig(), np.array([0]), centers, np.array([2.0, 3.0, 4.0]), noise_px=0.0, rng=rng
    )
    cut = (detections.camera_id == "cam1") & (detections.detection_id == 0)
    detections.loc[cut, "touches_border"] = True
    matches = match_detections(detections, cam_a, cam_b, StereoConfig())
    border = matches[matches.status == "border"]
    assert list(border.detection_id_b) == [0] and (border.detection_id_a == -1).all()
    assert (matches.status == "matched").sum() == 2
    assert (matches.status == "single_view").sum() == 1  # its partner in camera a
    paired = match_detections(detections, cam_a, cam_b, StereoConfig(pair_border_detections=True))
    assert (paired.status == "matched").sum() == 3
    assert _truth_pairs(paired, truth, "cam0", "cam1").all()
