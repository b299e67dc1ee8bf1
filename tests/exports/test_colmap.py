"""The COLMAP text models of the rig and of a rotating fragment's SfM: pycolmap reads them with
the calibrated cameras, the images' poses, and 3D points that project where they were seen
through COLMAP's own camera."""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from fragtrack.camera import project
from fragtrack.exports.coco import default_file_name
from fragtrack.exports.colmap import camera_line, colmap_model, sfm_model
from fragtrack.io.rigfile import read_rig
from fragtrack.io.store import ArtifactStore
from fragtrack.records import Camera
from fragtrack.schema import SFM_POSES, conform
from fragtrack.synth.rig import make_rig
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


def test_an_sfm_model_puts_the_camera_around_the_still_fragment(tmp_path):
    # a fragment turning at 400 rad/s and flying through the working point of a drawn rig:
    # COLMAP's image poses must map the mesh's points to where the camera saw them
    rng = np.random.default_rng(4)
    camera = make_rig(rng).cameras[1]
    frames = np.arange(0, 60, 6)
    t = frames / 12_500.0
    orientations = Rotation.from_rotvec(np.outer(t, [120.0, -300.0, 240.0])).as_matrix()
    centres = np.array([2.0, -1.0, 300.0]) + np.outer(t, [800.0, 1500.0, -300.0])
    quaternions = Rotation.from_matrix(orientations).as_quat()
    poses = pd.DataFrame(
        {
            "experiment_id": "exp-001",
            "track_id": 3,
            "camera_id": camera.camera_id,
            "frame": frames,
            "tx_mm": centres[:, 0],
            "ty_mm": centres[:, 1],
            "tz_mm": centres[:, 2],
            "qw": quaternions[:, 3],
            "qx": quaternions[:, 0],
            "qy": quaternions[:, 1],
            "qz": quaternions[:, 2],
        }
    )
    vertices = trimesh.creation.icosphere(subdivisions=2, radius=6.0).vertices * [1.0, 0.7, 0.5]
    for name, text in sfm_model(camera, conform(poses, SFM_POSES), vertices).items():
        (tmp_path / name).write_text(text)
    reconstruction = pycolmap.Reconstruction(str(tmp_path))
    assert len(reconstruction.images) == len(frames)
    assert len(reconstruction.points3D) == len(vertices)
    by_name = {image.name: image for image in reconstruction.images.values()}
    for k, frame in enumerate(frames):
        image = by_name[default_file_name(camera.camera_id, int(frame))]
        for point in vertices[::17]:
            rig_point = orientations[k] @ point + centres[k]
            expected = project(camera, rig_point[None])[0] + 0.5  # COLMAP: corner origin
            assert np.asarray(image.project_point(point)) == pytest.approx(expected, abs=1e-6)
