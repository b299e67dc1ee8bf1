"""The SfM mesh's surface grey: each vertex takes the image where it faces the camera."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from fragtrack.camera import project
from fragtrack.errors import InputError
from fragtrack.shape.rotating.reconstruct import RotatingResult
from fragtrack.shape.rotating.texture import vertex_grey
from fragtrack.synth.rig import make_rig


def _result(camera_id: str, frames: np.ndarray, rotations: np.ndarray, centres: np.ndarray):
    return RotatingResult(
        mesh=trimesh.creation.icosphere(subdivisions=3, radius=8.0),
        camera_id=camera_id,
        reference_frame=int(frames[0]),
        frames=frames,
        centres_rig_mm=centres,
        rig_from_object=rotations,
        spin=None,
        spin_rad_s=float("nan"),
        scale_mm=1.0,
        scale_residual_mm=0.0,
        band_mm3=0.0,
        silhouettes=0,
        silhouettes_dropped=0,
        reprojection_error_px=0.0,
        attempted=len(frames),
    )


def test_each_vertex_takes_the_image_where_it_faces_the_camera():
    camera = make_rig(np.random.default_rng(3)).cameras[1]  # lens distortion, not centred
    frames = np.array([10, 14, 18])
    rotations = Rotation.from_rotvec(np.outer([0.0, 0.4, 0.8], [0.0, 1.0, 0.2])).as_matrix()
    centres = np.tile(camera.center_rig_mm + 300.0 * camera.rotation_cam_from_rig[2], (3, 1))

    def read(frame: int) -> np.ndarray:  # a horizontal ramp, brighter in later frames
        u = np.arange(camera.width, dtype=np.float64)
        ramp = (u / camera.width * 200.0 + (frame - 10) * 2.0)[None, :]
        return np.repeat(ramp, camera.height, axis=0).astype(np.uint8)

    result = _result(camera.camera_id, frames, rotations, centres)
    grey = vertex_grey(result, camera, read, bit_depth=8)
    assert grey.shape == (len(result.mesh.vertices),)
    assert np.all((grey >= 0.0) & (grey <= 1.0))
    # a vertex facing the camera head-on in the first frame samples that frame at its pixel
    normals = result.mesh.vertex_normals @ rotations[0].T
    towards = -camera.rotation_cam_from_rig[2]
    front = int(np.argmax(normals @ towards))
    point = result.mesh.vertices[front] @ rotations[0].T + centres[0]
    u = project(camera, point[None])[0, 0]
    assert grey[front] * 255.0 == pytest.approx(u / camera.width * 200.0, abs=1.5)
    # the far side never faces the camera: it takes the median of the others
    back = int(np.argmin(normals @ towards))
    assert grey[back] == pytest.approx(np.median(grey), abs=1e-9)


def test_the_camera_must_be_the_sfm_camera():
    camera = make_rig(np.random.default_rng(3)).cameras[0]
    result = _result("cam1", np.array([0, 1]), np.repeat(np.eye(3)[None], 2, 0), np.zeros((2, 3)))
    with pytest.raises(InputError, match="camera"):
        vertex_grey(result, camera, lambda frame: np.zeros((4, 4)), 8)
