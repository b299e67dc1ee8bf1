"""Rotating fragments: crops, carving, scale, and SfM on rendered frames (real pycolmap)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import trimesh

from fragtrack.camera import project, rig_to_camera, undistort_points
from fragtrack.config import SegmentationConfig, SfmConfig, SynthConfig
from fragtrack.errors import GeometryError, InputError
from fragtrack.schema import TRACKS, empty
from fragtrack.segmentation import build_background, segment_frames
from fragtrack.segmentation.contours import contour_from_flat
from fragtrack.shape.metrics import volume_iou
from fragtrack.shape.rotating.carving import carve
from fragtrack.shape.rotating.reconstruct import (
    RotatingResult,
    area_spreads,
    reconstruct_rotating,
    scale_from_track,
    sfm_centre_rows,
)
from fragtrack.shape.rotating.sfm import SfmPoses, outline_distance, pinhole_crop
from fragtrack.stereo.triangulation import triangulate_pixels
from fragtrack.synth.experiment import plan_experiment, render_background, render_frame
from fragtrack.tracking.motion import SOURCE_SFM
from tests.fixtures_cameras import asymmetric_cam0, asymmetric_cam1, rotation_from_rvec


def _sphere_rim(centre_cam: np.ndarray, radius_mm: float, count: int) -> np.ndarray:
    """(count, 3) camera-frame points where lines of sight from the origin graze a sphere."""
    distance = np.linalg.norm(centre_cam)
    axis = centre_cam / distance
    helper = np.cross(axis, [1.0, 0.0, 0.0])
    helper /= np.linalg.norm(helper)
    other = np.cross(axis, helper)
    back = radius_mm**2 / distance
    ring = np.sqrt(radius_mm**2 - back**2)
    angles = np.linspace(0, 2 * np.pi, count, endpoint=False)
    circle = np.cos(angles)[:, None] * helper + np.sin(angles)[:, None] * other
    return centre_cam - back * axis + ring * circle


def _outline(camera, centre_rig: np.ndarray, radius_mm: float, count: int = 400) -> np.ndarray:
    """Distorted image outline of a sphere."""
    rim_cam = _sphere_rim(rig_to_camera(camera, centre_rig[None])[0], radius_mm, count)
    rim_rig = (rim_cam - camera.translation_cam_from_rig_mm) @ camera.rotation_cam_from_rig
    return project(camera, rim_rig)


@pytest.mark.parametrize("min_size", [0, 400])
def test_pinhole_crop_is_the_undistorted_pinhole_view(min_size: int) -> None:
    camera = asymmetric_cam0()
    points = np.array([[12.0, -8.0, 300.0], [14.0, -5.0, 303.0], [9.5, -9.0, 296.0]])
    distorted = project(camera, points)
    image = np.zeros((camera.height, camera.width), dtype=np.uint16)
    outline = _outline(camera, points.mean(axis=0), 6.0)
    crop = pinhole_crop(
        camera, image, outline, pad_px=5, bit_depth=12, frame=3, min_size_px=min_size
    )
    fx, fy, cx, cy = crop.intrinsics
    cam = rig_to_camera(camera, points)
    expected = np.column_stack([fx * cam[:, 0] / cam[:, 2] + cx, fy * cam[:, 1] / cam[:, 2] + cy])
    # the crop's pixel (j, i) is the undistorted image point low + (j, i) / zoom
    zoom = fx / camera.fx
    low = np.array([camera.cx, camera.cy]) - np.array([cx, cy]) / zoom
    recovered = (undistort_points(camera, distorted) - low) * zoom
    np.testing.assert_allclose(recovered, expected, atol=1e-6)
    assert crop.frame == 3
    assert max(crop.image.shape) >= min_size
    assert fx / fy == pytest.approx(camera.fx / camera.fy)
    # the mask is the undistorted outline at the crop's scale: no bias beyond ~0.1 px
    ideal = undistort_points(camera, outline) * zoom
    area = 0.5 * abs(
        np.dot(ideal[:, 0], np.roll(ideal[:, 1], -1))
        - np.dot(ideal[:, 1], np.roll(ideal[:, 0], -1))
    )
    perimeter = np.sum(np.linalg.norm(np.diff(ideal, axis=0, append=ideal[:1]), axis=1))
    assert abs(crop.mask.sum() - area) < 0.1 * perimeter


def test_pinhole_crop_checks_its_arguments() -> None:
    camera = asymmetric_cam0()
    image = np.zeros((camera.height, camera.width), dtype=np.uint16)
    with pytest.raises(InputError, match="contour_uv"):
        pinhole_crop(camera, image, np.zeros((2, 2)), pad_px=4, bit_depth=12, frame=0)
    with pytest.raises(InputError, match="pad_px"):
        pinhole_crop(camera, image, np.eye(3)[:, :2] * 100, pad_px=-1, bit_depth=12, frame=0)


def test_outline_distance_is_the_distance_to_the_polygon() -> None:
    square = np.array([[4.3, 5.0], [15.3, 5.0], [15.3, 16.0], [4.3, 16.0]])
    distance = outline_distance(square, (21, 21))
    assert distance[10, 10] == pytest.approx(5.0, abs=0.1)  # 5 px to the top edge
    assert distance[10, 5] == pytest.approx(0.7, abs=0.1)
    assert distance[10, 4] == pytest.approx(-0.3, abs=0.1)
    assert distance[10, 0] == pytest.approx(-4.3, abs=0.1)
    with pytest.raises(InputError, match="polygon"):
        outline_distance(square[:2], (21, 21))


def _sphere_views(radius_mm: float, axes: list[np.ndarray], per_axis: int):
    """Masks and poses of a sphere at the object origin, seen from cameras turning about
    ``axes`` at 300 mm (the asymmetric cameras' lenses, no distortion needed: pinhole)."""
    masks, intrinsics, rotations, translations = [], [], [], []
    for axis in axes:
        for angle in np.linspace(0, np.pi, per_axis, endpoint=False):
            rotation = rotation_from_rvec(tuple(axis * angle))
            translation = np.array([0.7, -0.4, 300.0])
            k = np.array([2510.0, 2490.0, 80.3, 71.7])
            rim = _sphere_rim(translation, radius_mm, 720)
            u = k[0] * rim[:, 0] / rim[:, 2] + k[2]
            v = k[1] * rim[:, 1] / rim[:, 2] + k[3]
            masks.append(outline_distance(np.column_stack([u, v]), (160, 160)))
            intrinsics.append(k)
            rotations.append(rotation)
            translations.append(translation)
    return masks, np.array(intrinsics), np.array(rotations), np.array(translations)


def test_carving_a_sphere_from_views_all_around_converges_on_it() -> None:
    radius = 2.0  # ~33 px across at 300 mm
    axes = [np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.6, 0.0, 0.8])]
    masks, k, rotations, translations = _sphere_views(radius, axes, 12)
    mesh = carve(masks, k, rotations, translations, np.full(3, -4.0), np.full(3, 4.0), 64)
    true_volume = 4.0 / 3.0 * np.pi * radius**3
    assert mesh.is_watertight
    # 36 views on three great circles cut a polyhedron a few % above the sphere; a pixel of
    # outline at 33 px is ±6 % of the volume, averaged over the views
    assert 1.0 < mesh.volume / true_volume < 1.08
    np.testing.assert_allclose(mesh.center_mass, 0.0, atol=0.03)


def test_carving_raises_when_nothing_is_left() -> None:
    masks, k, rotations, translations = _sphere_views(2.0, [np.array([0.0, 1.0, 0.0])], 4)
    with pytest.raises(GeometryError, match="nothing"):
        carve(masks, k, rotations, translations, np.full(3, 10.0), np.full(3, 14.0), 16)


def test_scale_from_track_recovers_scale_and_point() -> None:
    rng = np.random.default_rng(5)
    rotations = np.stack([rotation_from_rvec(tuple(rng.normal(size=3))) for _ in range(10)])
    translations = rng.normal(size=(10, 3)) + np.array([0.0, 0.0, 8.0])
    scale, point = 37.5, np.array([0.2, -0.1, 0.05])
    track = scale * (np.einsum("nij,j->ni", rotations, point) + translations)
    poses = SfmPoses(np.arange(10), rotations, translations, np.zeros((0, 3)), 0.3, 10)
    found, found_point, residual = scale_from_track(poses, track)
    assert found == pytest.approx(scale, rel=1e-10)
    np.testing.assert_allclose(found_point, scale * point, atol=1e-9)
    assert residual < 1e-9
    with pytest.raises(GeometryError, match="scale"):
        scale_from_track(poses, -track)
    with pytest.raises(InputError, match="track_cam_mm"):
        scale_from_track(poses, track[:5])


def test_area_spread_is_zero_for_a_silhouette_that_keeps_its_size() -> None:
    cam_a, cam_b = asymmetric_cam0(), asymmetric_cam1()
    contours, positions = {}, {}
    for frame in range(8):
        centre = np.array([2.0 * frame, 1.0, 300.0])
        contours[frame] = {cam.camera_id: _outline(cam, centre, 5.0) for cam in (cam_a, cam_b)}
        positions[frame] = centre
    spreads = area_spreads(contours, positions, {"cam0": cam_a, "cam1": cam_b})
    assert spreads["cam0"] == pytest.approx(0.0, abs=0.01)
    assert spreads["cam1"] == pytest.approx(0.0, abs=0.01)
    assert np.isnan(area_spreads({0: contours[0]}, positions, {"cam0": cam_a})["cam0"])


def test_sfm_centres_replace_the_silhouette_point_inside_the_registered_range() -> None:
    rows = empty(TRACKS).reindex(range(10))
    for name, dtype in TRACKS.dtypes.items():
        if dtype.startswith("int"):
            rows[name] = -1
        elif dtype == "bool":
            rows[name] = False
    rows["experiment_id"] = "e"
    rows["track_id"] = 1
    rows["frame"] = np.arange(10)
    rows["t_s"] = np.arange(10) / 100.0
    rows["status"] = "measured"
    rows[["x_raw_mm", "y_raw_mm", "z_raw_mm"]] = np.column_stack(
        [np.arange(10.0), np.zeros(10), np.full(10, 300.0)]
    )
    frames = np.array([2, 4, 6])
    centres = np.column_stack([frames + 0.5, np.array([0.1, 0.3, 0.5]), np.full(3, 300.0)])
    result = RotatingResult(
        trimesh.creation.icosphere(), "cam0", 2, frames, centres, np.tile(np.eye(3), (3, 1, 1)),
        None, 100.0, 1.0, 0.1, 1.0, 6, 0, 0.2, 3,
    )  # fmt: skip
    out = sfm_centre_rows(pd.DataFrame(rows), result)
    inside = out["frame"].between(2, 6)
    assert (out.loc[inside, "centre_source"] == SOURCE_SFM).all()
    assert (out.loc[~inside, "centre_source"] == "silhouette").all()
    np.testing.assert_allclose(out.loc[inside, "x_centre_mm"], np.arange(2, 7) + 0.5)
    np.testing.assert_allclose(out.loc[inside, "y_centre_mm"], [0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_allclose(out.loc[~inside, "x_centre_mm"], out.loc[~inside, "x_raw_mm"])


@pytest.fixture(scope="module")
def rotating_views():
    """A large rotating fragment rendered in both cameras every 4th frame, segmented by
    background subtraction, its track triangulated from the silhouette centroids."""
    config = SynthConfig(
        fragments=1, frames=240, scenario="rotating", volume_range_mm3=(6000.0, 12000.0)
    )
    plan = plan_experiment("rot", config, seed=11)
    cameras = {camera.camera_id: camera for camera in plan.rig.cameras}
    models = {
        cid: build_background(
            np.stack([render_background(plan, cid, i) for i in range(3)]),
            bit_depth=config.bit_depth,
        )
        for cid in cameras
    }
    images, contours, centroids = {}, {}, {}
    for frame in range(0, 240, 4):
        views = {}
        for cid in cameras:
            rendered = render_frame(plan, cid, frame)
            truth = [row for row in rendered.projections if row["fragment_id"] == 1]
            if not truth or truth[0]["truncated"]:
                break
            detections = segment_frames(
                rendered.image[None], [frame], models[cid], SegmentationConfig(),
                camera_id=cid, experiment_id="rot", fps=config.fps,
            )  # fmt: skip
            if len(detections) == 0:
                break
            best = detections.loc[detections.area_px.idxmax()]
            views[cid] = (rendered.image, contour_from_flat(best.contour_uv_px), best)
        if len(views) < 2:
            continue
        images[frame] = {cid: views[cid][0] for cid in cameras}
        contours[frame] = {cid: views[cid][1] for cid in cameras}
        a, b = (views[cid][2] for cid in cameras)
        centroids[frame] = triangulate_pixels(
            cameras["cam0"], np.array([a.u_px, a.v_px]), cameras["cam1"], np.array([b.u_px, b.v_px])
        )["points"][0]
    return plan, cameras, images, contours, centroids


def test_sfm_reconstructs_a_rendered_rotating_fragment(rotating_views) -> None:
    plan, cameras, images, contours, positions = rotating_views
    assert len(contours) >= 30  # the fragment is in both views for most of the recording
    result = reconstruct_rotating(
        contours, positions, cameras, lambda cid, frame: images[frame][cid],
        plan.config.bit_depth, plan.config.fps, SfmConfig(views=20),
    )  # fmt: skip
    fragment, trajectory = plan.fragments[0], plan.trajectories[0]
    assert len(result.frames) >= 18  # of 20
    # SIFT places a feature to ~0.3 px; neighbouring views match it over foreshortened texture
    assert result.reprojection_error_px < 1.0
    # the carved hull of views from all around a fragment lies a few % above its volume
    # (the convex hull of a rock, plus the pixel band); the two-view hull lies 30–60 % above
    ratio = result.mesh.volume / fragment.shape.volume_mm3
    assert 0.97 < ratio < 1.15
    assert result.spin_rad_s == pytest.approx(trajectory.spin_rad_s, rel=0.01)
    # centre of mass: the scale rests on the fragment's depth, the pose on ~0.25 px features
    true_centres = np.stack([plan.poses(int(f))[0][:3, 3] for f in result.frames])
    errors = np.linalg.norm(result.centres_rig_mm - true_centres, axis=1)
    assert np.median(errors) < 0.03 * fragment.shape.equivalent_diameter_mm
    # the mesh is placed in the rig's axes at the reference frame, around its centre of mass
    truth = fragment.shape.mesh.copy()
    truth.apply_transform(plan.poses(result.reference_frame)[0])
    placed = result.mesh.copy()
    placed.apply_translation(result.centres_rig_mm[0])
    assert volume_iou(placed, truth) > 0.85


def test_sfm_fails_cleanly_without_enough_views(rotating_views) -> None:
    plan, cameras, images, contours, positions = rotating_views
    few = dict(list(contours.items())[:5])
    with pytest.raises(GeometryError, match="SfM needs"):
        reconstruct_rotating(
            few, positions, cameras, lambda cid, frame: images[frame][cid],
            plan.config.bit_depth, plan.config.fps, SfmConfig(),
        )  # fmt: skip
