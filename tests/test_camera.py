from __future__ import annotations

import cv2
import numpy as np
import pytest

from fragtrack import camera as cam
from fragtrack.errors import InputError
from fragtrack.records import Camera
from tests.fixtures_cameras import (
    asymmetric_cam0,
    asymmetric_cam1,
    points_seen_by_both,
    rotation_from_rvec,
)


@pytest.mark.parametrize("make_camera", [asymmetric_cam0, asymmetric_cam1])
def test_project_agrees_with_opencv(make_camera):
    camera = make_camera()
    points = points_seen_by_both(500, seed=1)
    rvec, _ = cv2.Rodrigues(camera.rotation_cam_from_rig)
    expected, _ = cv2.projectPoints(
        points, rvec, camera.translation_cam_from_rig_mm, camera.K, camera.dist
    )
    ours = cam.project(camera, points)
    assert np.max(np.abs(ours - expected[:, 0, :])) < 1e-6


@pytest.mark.parametrize("make_camera", [asymmetric_cam0, asymmetric_cam1])
def test_undistort_inverts_distortion(make_camera):
    camera = make_camera()
    points = points_seen_by_both(500, seed=2)
    uv = cam.project(camera, points)
    points_cam = cam.rig_to_camera(camera, points)
    ideal = points_cam[:, :2] / points_cam[:, 2:] * [camera.fx, camera.fy] + [camera.cx, camera.cy]
    # Newton iteration to machine precision: far below any pixel noise we care about.
    assert np.max(np.abs(cam.undistort_points(camera, uv) - ideal)) < 1e-8
    assert np.max(np.abs(cam.distort_points(camera, ideal) - uv)) < 1e-8


def test_undistort_matches_opencv_with_tight_criteria():
    camera = asymmetric_cam0()
    rng = np.random.default_rng(3)
    uv = rng.uniform([0, 0], [camera.width, camera.height], size=(200, 2))
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    expected = cv2.undistortPointsIter(
        uv[:, None, :], camera.K, camera.dist, None, camera.K, criteria
    )[:, 0, :]
    assert np.max(np.abs(cam.undistort_points(camera, uv) - expected)) < 1e-6


@pytest.mark.parametrize("make_camera", [asymmetric_cam0, asymmetric_cam1])
def test_unproject_rays_pass_through_the_points(make_camera):
    camera = make_camera()
    points = points_seen_by_both(100, seed=4)
    origin, directions = cam.unproject(camera, cam.project(camera, points))
    assert np.allclose(origin, camera.center_rig_mm)
    to_points = points - origin
    along = np.sum(to_points * directions, axis=1)
    assert np.all(along > 0), "rays must point into the scene"
    distance = np.linalg.norm(to_points - along[:, None] * directions, axis=1)
    assert np.max(distance) < 1e-7
    assert np.allclose(np.linalg.norm(directions, axis=1), 1.0)


def test_camera_pose_conventions():
    camera = asymmetric_cam1()
    # The centre maps to the camera origin; cam_from_rig and rig_from_cam are inverses.
    assert np.allclose(cam.rig_to_camera(camera, camera.center_rig_mm), 0.0, atol=1e-9)
    assert np.allclose(camera.cam_from_rig @ camera.rig_from_cam, np.eye(4), atol=1e-12)
    # The optical axis points from the centre towards the scene at the rig origin's depth.
    towards_scene = np.array([0.0, 0.0, 300.0]) - camera.center_rig_mm
    assert np.dot(camera.viewing_direction_rig, towards_scene) > 0.9 * np.linalg.norm(towards_scene)


def test_relative_pose_and_epipolar_constraint_are_directional():
    cam0, cam1 = asymmetric_cam0(), asymmetric_cam1()
    points = points_seen_by_both(50, seed=5)
    rotation, translation = cam.relative_pose(cam0, cam1)
    x0 = cam.rig_to_camera(cam0, points)
    x1 = cam.rig_to_camera(cam1, points)
    assert np.allclose(x0 @ rotation.T + translation, x1, atol=1e-9)

    u0 = cam.undistort_points(cam0, cam.project(cam0, points))
    u1 = cam.undistort_points(cam1, cam.project(cam1, points))
    h0 = np.column_stack([u0, np.ones(len(u0))])
    h1 = np.column_stack([u1, np.ones(len(u1))])
    fundamental = cam.fundamental_matrix(cam0, cam1)
    residual = np.abs(np.einsum("ni,ij,nj->n", h1, fundamental, h0))
    swapped = np.abs(np.einsum("ni,ij,nj->n", h1, cam.fundamental_matrix(cam1, cam0), h0))
    # Algebraic residuals of a unit-norm F on ~1000 px coordinates: exact ones are ~1e-12.
    assert np.max(residual) < 1e-9
    assert np.median(swapped) > 1e-4


def test_projection_matrix_matches_undistorted_projection():
    camera = asymmetric_cam1()
    points = points_seen_by_both(20, seed=6)
    homogeneous = np.column_stack([points, np.ones(len(points))]) @ cam.projection_matrix(camera).T
    ideal = homogeneous[:, :2] / homogeneous[:, 2:]
    assert np.allclose(ideal, cam.undistort_points(camera, cam.project(camera, points)), atol=1e-8)


def test_points_behind_camera_have_negative_depth():
    camera = asymmetric_cam0()
    _, depth = cam.project(camera, np.array([[0.0, 0.0, -100.0]]), return_depth=True)
    assert depth[0] < 0


def test_camera_rejects_bad_parameters():
    with pytest.raises(InputError, match="fx"):
        Camera("c", 10, 10, fx=-1.0, fy=1.0, cx=5, cy=5)
    with pytest.raises(InputError, match="rotation_cam_from_rig"):
        Camera("c", 10, 10, 1.0, 1.0, 5, 5, rotation_cam_from_rig=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InputError, match="dist"):
        Camera("c", 10, 10, 1.0, 1.0, 5, 5, dist=(0.1, 0.2))
    with pytest.raises(InputError, match="xy"):
        cam.distort_normalized(np.zeros((3, 3)), np.zeros(5))


def test_rotation_fixture_is_off_every_axis():
    rotation = rotation_from_rvec((0.09, 1.52, 0.06))
    assert np.all(np.abs(rotation - np.eye(3)) > 1e-3)
