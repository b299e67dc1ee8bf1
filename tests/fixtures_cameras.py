"""Deliberately asymmetric cameras: different K and distortion, a pose off every axis.

If a function swaps fx/fy, cx/cy, the two cameras or the direction of a transform, the tests
that use these fail.
"""

from __future__ import annotations

import cv2
import numpy as np

from fragtrack.records import Camera, Rig


def rotation_from_rvec(rvec: tuple[float, float, float]) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]


def asymmetric_cam0() -> Camera:
    return Camera(
        camera_id="cam0",
        width=1024,
        height=768,
        fx=2510.0,
        fy=2490.0,
        cx=530.5,
        cy=371.25,
        dist=(-0.12, 0.35, 0.0012, -0.0008, -0.4),
        rotation_cam_from_rig=np.eye(3),
        translation_cam_from_rig_mm=(0.0, 0.0, 0.0),
        pixel_size_mm=0.02,
    )


def asymmetric_cam1() -> Camera:
    # About 88° about an axis off every coordinate axis, centre off to the side.
    rotation = rotation_from_rvec((0.09, 1.52, 0.06))
    centre_rig = np.array([310.0, -14.0, 295.0])
    return Camera(
        camera_id="cam1",
        width=1280,
        height=1024,
        fx=3105.0,
        fy=3120.0,
        cx=655.0,
        cy=498.0,
        dist=(0.08, -0.21, -0.0005, 0.0011, 0.15),
        rotation_cam_from_rig=rotation,
        translation_cam_from_rig_mm=-rotation @ centre_rig,
        pixel_size_mm=0.0135,
    )


def asymmetric_rig() -> Rig:
    return Rig(cameras=(asymmetric_cam0(), asymmetric_cam1()))


def points_seen_by_both(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) rig points in a 60 mm cube around (0, 0, 300): inside both cameras' views."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-30.0, 30.0, size=(n, 3)) + np.array([0.0, 0.0, 300.0])
