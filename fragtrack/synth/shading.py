"""Lights, the lit backdrop and surface shading of the synthetic scenes.

Lights are directional (an LED panel a few metres away is close to that over a 120 mm field):
each has a unit direction *towards* the light in the rig frame and an intensity. Surfaces are
Lambertian: radiance = albedo · (ambient + Σ intensity · max(0, n·l)). Each camera sees a flat
backdrop perpendicular to its optical axis behind the working volume.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fragtrack.errors import InputError
from fragtrack.records import Camera

AMBIENT = 0.25


@dataclass(frozen=True, eq=False)
class Light:
    """A directional light: unit ``direction_rig`` towards the light, and its intensity."""

    direction_rig: np.ndarray
    intensity: float

    def __post_init__(self) -> None:
        direction = np.asarray(self.direction_rig, dtype=np.float64)
        norm = np.linalg.norm(direction)
        if direction.shape != (3,) or not norm > 0:
            raise InputError(f"is {direction}", field="direction_rig", expected="a (3,) vector")
        object.__setattr__(self, "direction_rig", direction / norm)


@dataclass(frozen=True, eq=False)
class Backdrop:
    """A camera's backdrop: the plane ``(x - point)·normal = 0`` (rig frame) and its albedo.

    Attributes
    ----------
    point_mm, normal : (3,) ndarray
        A point of the plane and its unit normal (facing the camera).
    albedo : (H, W) ndarray of float32
        Albedo of the backdrop point seen in each pixel (smooth, bright).
    """

    point_mm: np.ndarray
    normal: np.ndarray
    albedo: np.ndarray


def default_lights(cameras: tuple[Camera, ...]) -> tuple[Light, ...]:
    """One light per camera, beside and above it, ~15° off its optical axis.

    The light of camera ``c`` shines along that camera's axis onto camera ``c``'s backdrop,
    so that in the ``shadow`` scenario the fragments' shadows fall beside them in that view.
    """
    lights = []
    for index, camera in enumerate(cameras):
        axis = camera.viewing_direction_rig
        right = camera.rotation_cam_from_rig[0]
        up = -camera.rotation_cam_from_rig[1]
        side = 1.0 if index % 2 == 0 else -1.0
        toward = -axis + np.tan(np.deg2rad(12.0)) * side * right + np.tan(np.deg2rad(10.0)) * up
        lights.append(Light(direction_rig=toward, intensity=0.9 / len(cameras)))
    return tuple(lights)


def make_backdrop(
    camera: Camera,
    directions_rig: np.ndarray,
    distance_mm: float,
    rng: np.random.Generator,
    *,
    mean_albedo: float = 0.9,
) -> Backdrop:
    """The backdrop of ``camera``: a plane ``distance_mm`` in front of it along its axis.

    Parameters
    ----------
    camera : Camera
    directions_rig : (H, W, 3) ndarray
        Unit viewing rays of every pixel in the rig frame.
    distance_mm : float
        Distance of the plane from the projection centre, along the optical axis.
    rng : numpy.random.Generator
        Draws a gentle, smooth variation of the albedo (±3 %) and the vignetting centre.
    mean_albedo : float
        Albedo at the image centre.
    """
    if not distance_mm > 0:
        raise InputError(f"is {distance_mm}", field="distance_mm", expected="a positive distance")
    axis = camera.viewing_direction_rig
    point = camera.center_rig_mm + distance_mm * axis
    height, width = directions_rig.shape[:2]
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    u = (u - rng.uniform(0.4, 0.6) * width) / width
    v = (v - rng.uniform(0.4, 0.6) * height) / height
    phase = rng.uniform(0.0, 2.0 * np.pi, size=2)
    wave = (
        0.03
        * np.sin(2.0 * np.pi * (0.7 * u + 0.4 * v) + phase[0])
        * np.cos(2.0 * np.pi * (0.3 * u - 0.9 * v) + phase[1])
    )
    albedo = mean_albedo * (1.0 - 0.18 * (u * u + v * v) + wave)
    return Backdrop(point_mm=point, normal=-axis, albedo=albedo.astype(np.float32))


def lambert(normals_rig: np.ndarray, lights: tuple[Light, ...]) -> np.ndarray:
    """(N,) irradiance ``ambient + Σ intensity · max(0, n·l)`` of (N, 3) unit normals."""
    total = np.full(len(normals_rig), AMBIENT, dtype=np.float32)
    for light in lights:
        lx, ly, lz = light.direction_rig.astype(np.float32)
        cosine = normals_rig[:, 0] * lx + normals_rig[:, 1] * ly + normals_rig[:, 2] * lz
        total += light.intensity * np.maximum(cosine, 0.0)
    return total


def backdrop_irradiance(backdrop: Backdrop, lights: tuple[Light, ...]) -> tuple[float, list[float]]:
    """Ambient part and each light's part of the irradiance of the (flat) backdrop."""
    parts = [
        light.intensity * max(float(backdrop.normal @ light.direction_rig), 0.0) for light in lights
    ]
    return AMBIENT, parts
