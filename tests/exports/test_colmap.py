"""The COLMAP text model of the rig: pycolmap reads it with the calibrated cameras, the images'
poses, and 3D points that project onto their 2D observations through COLMAP's own camera."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fragtrack.exports.colmap import camera_line, colmap_model
from fragtrack.io.rigfile import read_rig
from fragtrack.io.store import ArtifactStore
from fragtrack.records import Camera
from tests.exports.small_store import EXPERIMENT

pycolmap = pytest.importorskip("pycolmap")


def test_pycolmap_reads_the_rig_with_its_cameras_images_and_points(small_store, tmp_path):
    store = ArtifactStore(small_store, create=False)
    keys = store.experiment(EXPERIMENT)
    rig = read_rig(store.read_json(keys.summary)["calibration"])
    tracks = store.read_table(keys.tracks)
    detections = store.read_table(keys.detections)
    model = colmap_model(
        rig, detections, tracks, store.read_table(keys.points), camera_ids=("cam0", "cam1")
    )
    for name, text in model.items():
        (tmp_path / name).write_text(text)
    reconstruction = pycolmap.Reconstruction(str(tmp_path))
    assert len(reconstruction.cameras) == 2
    for index, camera in enumerate(rig.cameras, 1):
        read = reconstruction.cameras[index]
        assert (read.width, read.height) == (camera.width, camera.height)
        params = np.asarray(read.params)
        assert params[:4] == pytest.approx([camera.fx, camera.fy, camera.cx + 0.5, camera.cy + 0.5])
        assert params[4:8] == pytest.approx(camera.dist[:4])
    images = reconstruction.images
    assert len(images) == len(detections[["camera_id", "frame"]].drop_duplicates())
    cameras = {camera.camera_id: camera for camera in rig.cameras}
    for image in images.values():
        camera = cameras[image.name.split("/")[0]]
        pose = image.cam_from_world()
        assert np.asarray(pose.rotation.matrix()) == pytest.approx(
            camera.rotation_cam_from_rig, abs=1e-9
        )
        assert np.asarray(pose.translation) == pytest.approx(camera.translation_cam_from_rig_mm)
    measured = tracks[(tracks["detection_id_a"] >= 0) & (tracks["detection_id_b"] >= 0)]
    assert len(reconstruction.points3D) == len(measured)
    residuals = []
    for point in reconstruction.points3D.values():
        assert len(point.track.elements) == 2
        for element in point.track.elements:
            image = images[element.image_id]
            observed = np.asarray(image.points2D[element.point2D_idx].xy)
            projected = np.asarray(image.project_point(point.xyz))
            residuals.append(np.linalg.norm(projected - observed))
    # COLMAP's projection of the rig's points lands on the detections' centroids: the same
    # camera model, distortion and pixel origin (the triangulation's residual is sub-pixel)
    assert np.mean(residuals) < 0.5 and np.max(residuals) < 2.0
    assert reconstruction.compute_mean_reprojection_error() == pytest.approx(
        np.mean(residuals), rel=0.2
    )


def test_a_camera_with_k3_is_full_opencv_and_keeps_it(tmp_path):
    camera = Camera("c", 640, 480, 900.0, 905.0, 320.0, 240.0, dist=[0.1, -0.2, 1e-3, 2e-3, 0.05])
    line = camera_line(1, camera)
    assert line.split()[:4] == ["1", "FULL_OPENCV", "640", "480"]
    (tmp_path / "cameras.txt").write_text(line + "\n")
    (tmp_path / "images.txt").write_text("")
    (tmp_path / "points3D.txt").write_text("")
    read = pycolmap.Reconstruction(str(tmp_path)).cameras[1]
    assert read.model == pycolmap.CameraModelId.FULL_OPENCV
    point = np.array([0.2, -0.1])  # normalised image coordinates: COLMAP distorts as OpenCV
    expected, _ = cv2.projectPoints(
        np.array([[*point, 1.0]]), np.zeros(3), np.zeros(3), camera.K, camera.dist
    )
    assert np.asarray(read.img_from_cam(np.array([[*point, 1.0]])))[0] == pytest.approx(
        expected.reshape(2) + 0.5, abs=1e-6
    )
    no_k3 = Camera("d", 640, 480, 900.0, 900.0, 320.0, 240.0, dist=[0.1, 0, 0, 0, 0])
    assert camera_line(2, no_k3).split()[1] == "OPENCV"
