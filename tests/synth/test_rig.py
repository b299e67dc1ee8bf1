"""The paper-like rig: two different cameras about 90° apart looking at one working point."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.errors import InputError
from fragtrack.synth.rig import make_rig, working_point


@pytest.mark.parametrize("seed", range(6))
def test_two_cameras_about_90_degrees_apart(seed: int) -> None:
    rig = make_rig(np.random.default_rng(seed))
    cam0, cam1 = rig.cameras
    assert (cam0.width, cam0.height, cam0.pixel_size_mm) == (1024, 1024, 0.020)
    assert np.allclose(cam0.cam_from_rig, np.eye(4))  # cam0 is the rig frame
    angle = np.degrees(np.arccos(cam0.viewing_direction_rig @ cam1.viewing_direction_rig))
    assert 87.0 < angle < 94.0 and abs(angle - 90.0) > 0.0
    # not identical: focal length, principal point and distortion differ
    assert abs(cam0.fx - cam1.fx) > 1e-3 and not np.allclose(cam0.dist, cam1.dist)
    # Brown distortion of a few pixels in the corners
    assert cam0.dist[0] < 0 and cam1.dist[0] < 0
    target = working_point(300.0)
    for camera in rig.cameras:
        # each optical axis passes within a few mm of the working point
        offset = target - camera.center_rig_mm
        miss = np.linalg.norm(np.cross(offset, camera.viewing_direction_rig))
        assert miss < 6.0
        # field of view at the working point: 100–150 mm across the image
        distance = np.linalg.norm(offset)
        fov = camera.width * distance / camera.fx
        assert 100.0 <= fov <= 150.0
    # image "down" of both cameras is close to gravity (+Y of the rig): tilt and roll ≤ ~7°
    down1 = cam1.rotation_cam_from_rig[1]
    assert np.degrees(np.arccos(down1 @ np.array([0.0, 1.0, 0.0]))) < 8.0


def test_one_camera_and_small_images() -> None:
    rig = make_rig(np.random.default_rng(0), cameras=1, size_px=128)
    (camera,) = rig.cameras
    assert camera.width == 128
    # the lens keeps the field of view: ~120 mm at 300 mm
    assert camera.width * 300.0 / camera.fx == pytest.approx(120.0, rel=0.02)
    with pytest.raises(InputError, match="cameras"):
        make_rig(np.random.default_rng(0), cameras=3)
