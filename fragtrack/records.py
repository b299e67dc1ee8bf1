"""Typed records shared by the stages.

Records are frozen dataclasses. Arrays inside them are made read-only so that a record handed
from one stage to the next cannot be changed behind its back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fragtrack.errors import InputError

RIG_SCHEMA_VERSION = 1


def _frozen_array(value: object, shape: tuple[int, ...], name: str) -> np.ndarray:
    array = np.array(value, dtype=np.float64)
    if array.shape != shape:
        raise InputError(f"has shape {array.shape}", field=name, expected=f"shape {shape}")
    if not np.all(np.isfinite(array)):
        raise InputError("contains NaN or infinity", field=name, expected="finite numbers")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera: pinhole with Brown distortion (OpenCV convention) and its pose.

    Parameters
    ----------
    camera_id : str
        Identifier used in the archive and in every table (``camera_id`` column).
    width, height : int
        Image size in pixels.
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels; (0, 0) is the centre of the top-left pixel.
    dist : (5,) array_like
        Brown distortion in OpenCV's order ``(k1, k2, p1, p2, k3)``.
    rotation_cam_from_rig : (3, 3) array_like
        Rotation that maps rig coordinates to camera coordinates.
    translation_cam_from_rig_mm : (3,) array_like
        Translation of the same transform, in millimetres: ``x_cam = R @ x_rig + t``.
    pixel_size_mm : float, optional
        Physical pixel pitch of the sensor, for reporting in µm.
    """

    camera_id: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    rotation_cam_from_rig: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation_cam_from_rig_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pixel_size_mm: float | None = None

    def __post_init__(self) -> None:
        if not self.camera_id or not isinstance(self.camera_id, str):
            raise InputError("must be a non-empty string", field="camera_id")
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or value <= 0:
                raise InputError(f"is {value}", field=name, expected="a positive integer")
            object.__setattr__(self, name, int(value))
        for name in ("fx", "fy"):
            value = float(getattr(self, name))
            if not np.isfinite(value) or value <= 0:
                raise InputError(f"is {value}", field=name, expected="a positive focal length")
            object.__setattr__(self, name, value)
        for name in ("cx", "cy"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "dist", _frozen_array(self.dist, (5,), "dist"))
        rotation = _frozen_array(self.rotation_cam_from_rig, (3, 3), "rotation_cam_from_rig")
        if (
            not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6)
            or np.linalg.det(rotation) < 0
        ):
            raise InputError(
                "is not a rotation", field="rotation_cam_from_rig", expected="R @ R.T = I, det 1"
            )
        object.__setattr__(self, "rotation_cam_from_rig", rotation)
        object.__setattr__(
            self,
            "translation_cam_from_rig_mm",
            _frozen_array(self.translation_cam_from_rig_mm, (3,), "translation_cam_from_rig_mm"),
        )
        if self.pixel_size_mm is not None and not self.pixel_size_mm > 0:
            raise InputError(
                f"is {self.pixel_size_mm}", field="pixel_size_mm", expected="a positive size"
            )

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def cam_from_rig(self) -> np.ndarray:
        """(4, 4) homogeneous transform from rig to camera coordinates."""
        matrix = np.eye(4)
        matrix[:3, :3] = self.rotation_cam_from_rig
        matrix[:3, 3] = self.translation_cam_from_rig_mm
        return matrix

    @property
    def rig_from_cam(self) -> np.ndarray:
        """(4, 4) homogeneous transform from camera to rig coordinates."""
        matrix = np.eye(4)
        matrix[:3, :3] = self.rotation_cam_from_rig.T
        matrix[:3, 3] = -self.rotation_cam_from_rig.T @ self.translation_cam_from_rig_mm
        return matrix

    @property
    def center_rig_mm(self) -> np.ndarray:
        """(3,) projection centre in rig coordinates (mm)."""
        return -self.rotation_cam_from_rig.T @ self.translation_cam_from_rig_mm

    @property
    def viewing_direction_rig(self) -> np.ndarray:
        """(3,) unit optical axis (camera +Z) in rig coordinates."""
        return self.rotation_cam_from_rig[2].copy()

    def with_pose(self, rotation_cam_from_rig: np.ndarray, translation_mm: np.ndarray) -> Camera:
        """Return a copy of this camera with another pose."""
        return Camera(
            camera_id=self.camera_id,
            width=self.width,
            height=self.height,
            fx=self.fx,
            fy=self.fy,
            cx=self.cx,
            cy=self.cy,
            dist=self.dist,
            rotation_cam_from_rig=rotation_cam_from_rig,
            translation_cam_from_rig_mm=translation_mm,
            pixel_size_mm=self.pixel_size_mm,
        )

    def is_close(self, other: Camera, *, atol: float = 1e-9) -> bool:
        """True when every parameter of ``other`` equals this camera's within ``atol``."""
        return (
            self.camera_id == other.camera_id
            and (self.width, self.height) == (other.width, other.height)
            and np.allclose(
                [self.fx, self.fy, self.cx, self.cy],
                [other.fx, other.fy, other.cx, other.cy],
                atol=atol,
            )
            and np.allclose(self.dist, other.dist, atol=atol)
            and np.allclose(self.cam_from_rig, other.cam_from_rig, atol=atol)
        )


@dataclass(frozen=True, eq=False)
class Rig:
    """The cameras of one experiment, with their poses in the rig frame.

    The rig frame is camera 0's frame unless the calibration names another (DESIGN.md).
    """

    cameras: tuple[Camera, ...]
    schema_version: int = RIG_SCHEMA_VERSION
    frame_name: str = "rig"

    def __post_init__(self) -> None:
        cameras = tuple(self.cameras)
        if not cameras:
            raise InputError("holds no camera", field="cameras", expected="at least one camera")
        ids = [camera.camera_id for camera in cameras]
        if len(set(ids)) != len(ids):
            raise InputError(f"has duplicate ids {ids}", field="cameras")
        object.__setattr__(self, "cameras", cameras)

    @property
    def camera_ids(self) -> tuple[str, ...]:
        return tuple(camera.camera_id for camera in self.cameras)

    def camera(self, camera_id: str) -> Camera:
        """The camera with id ``camera_id``."""
        for camera in self.cameras:
            if camera.camera_id == camera_id:
                return camera
        raise InputError(
            f"no camera '{camera_id}' in the rig", field="camera_id", expected=str(self.camera_ids)
        )

    def is_close(self, other: Rig, *, atol: float = 1e-9) -> bool:
        return len(self.cameras) == len(other.cameras) and all(
            a.is_close(b, atol=atol) for a, b in zip(self.cameras, other.cameras, strict=True)
        )
