"""A rig like the paper's: two high-speed cameras about 90° apart, not identical.

Frames (DESIGN.md): the rig frame is camera 0's frame, Z along its viewing direction, X right,
Y down in its image. **Gravity points along +Y of the rig frame** (image "down" in camera 0):
:data:`GRAVITY_RIG_MM_S2`. Both cameras look at the *working point* ``(0, 0, D)`` (D is the
working distance); camera 1 is turned 88–93° about an axis a few degrees off the rig's Y axis,
so that its image "down" is close to gravity too, and its axis passes a few millimetres beside
the working point (real rigs never meet exactly).

The lens is chosen so that the field of view at the working distance is ``field_of_view_mm``
(default 120 mm across the image): ``fx = size_px · D / FOV`` (a ~51 mm lens on the 20 µm
pixels of a Photron SA-X2 at 1024² and 300 mm). Each camera gets its own focal length, aspect,
principal point and Brown distortion.
"""

from __future__ import annotations

import numpy as np

from fragtrack.errors import InputError
from fragtrack.records import Camera, Rig

GRAVITY_MM_S2 = 9810.0
GRAVITY_RIG_MM_S2 = np.array([0.0, GRAVITY_MM_S2, 0.0])
"""(3,) gravitational acceleration in the rig frame (mm/s²): along +Y of camera 0."""
GRAVITY_DIRECTION_RIG = (0.0, 1.0, 0.0)


def rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """(3, 3) rotation by ``angle_rad`` about the (3,) ``axis`` (Rodrigues)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle_rad) * k + (1.0 - np.cos(angle_rad)) * (k @ k)


def working_point(working_distance_mm: float) -> np.ndarray:
    """(3,) the point both cameras look at, in the rig frame (mm)."""
    return np.array([0.0, 0.0, float(working_distance_mm)])


def _intrinsics(
    rng: np.random.Generator, size_px: int, working_distance_mm: float, field_of_view_mm: float
) -> dict[str, object]:
    focal_px = size_px * working_distance_mm / field_of_view_mm
    fx = focal_px * rng.uniform(0.985, 1.015)
    fy = fx * rng.uniform(0.9985, 1.0015)
    centre = (size_px - 1) / 2.0
    cx = centre + rng.uniform(-0.012, 0.012) * size_px
    cy = centre + rng.uniform(-0.012, 0.012) * size_px
    # Brown coefficients of a ~50 mm lens: a few pixels of barrel distortion in the corners
    # at 1024² (normalized radius ~0.3 there), small decentring terms.
    dist = [
        rng.uniform(-0.16, -0.06),
        rng.uniform(0.02, 0.2),
        rng.uniform(-4e-4, 4e-4),
        rng.uniform(-4e-4, 4e-4),
        0.0,
    ]
    return {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "dist": dist}


def make_rig(
    rng: np.random.Generator,
    *,
    cameras: int = 2,
    size_px: int = 1024,
    pixel_size_mm: float = 0.020,
    working_distance_mm: float = 300.0,
    field_of_view_mm: float = 120.0,
) -> Rig:
    """Draw a paper-like rig.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the per-camera differences.
    cameras : {1, 2}
        Number of cameras; camera 0 (``cam0``) defines the rig frame.
    size_px : int
        Width and height of the square images.
    pixel_size_mm : float
        Pixel pitch recorded in the rig (20 µm for the SA-X2).
    working_distance_mm, field_of_view_mm : float
        Distance from camera 0 to the working point, and the field of view there.

    Returns
    -------
    Rig
        ``cam0`` at the rig origin; ``cam1`` about 90° around.
    """
    if cameras not in (1, 2):
        raise InputError(f"is {cameras}", field="cameras", expected="1 or 2")
    if int(size_px) != size_px or size_px < 16:
        raise InputError(f"is {size_px}", field="size_px", expected="an integer ≥ 16")
    if not working_distance_mm > 0 or not field_of_view_mm > 0:
        raise InputError(
            f"are {working_distance_mm}, {field_of_view_mm}",
            field="working_distance_mm, field_of_view_mm",
            expected="positive lengths",
        )
    common = {"width": int(size_px), "height": int(size_px), "pixel_size_mm": pixel_size_mm}
    cam0 = Camera(
        camera_id="cam0",
        **common,
        **_intrinsics(rng, size_px, working_distance_mm, field_of_view_mm),
    )
    if cameras == 1:
        return Rig(cameras=(cam0,))
    # rig_from_cam1: turn ~90° about an axis tilted a few degrees off the rig's Y axis,
    # with a small roll about the new optical axis.
    angle = np.deg2rad(rng.uniform(88.0, 93.0)) * rng.choice([-1.0, 1.0])
    tilt = np.deg2rad(rng.uniform(2.0, 5.0))
    tilt_azimuth = rng.uniform(0.0, 2.0 * np.pi)
    axis = np.array(
        [np.sin(tilt) * np.cos(tilt_azimuth), np.cos(tilt), np.sin(tilt) * np.sin(tilt_azimuth)]
    )
    rig_from_cam1 = rotation_about(axis, angle)
    roll = rotation_about(np.array([0.0, 0.0, 1.0]), np.deg2rad(rng.uniform(-2.0, 2.0)))
    rig_from_cam1 = rig_from_cam1 @ roll
    distance1 = working_distance_mm * rng.uniform(0.93, 1.07)
    miss = rng.uniform(-3.0, 3.0, size=3)  # the axis passes a few mm beside the working point
    centre1 = working_point(working_distance_mm) + miss - distance1 * rig_from_cam1[:, 2]
    rotation = rig_from_cam1.T
    cam1 = Camera(
        camera_id="cam1",
        **common,
        **_intrinsics(rng, size_px, distance1, field_of_view_mm),
        rotation_cam_from_rig=rotation,
        translation_cam_from_rig_mm=-rotation @ centre1,
    )
    return Rig(cameras=(cam0, cam1))
