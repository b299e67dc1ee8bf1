"""The rig file: every camera's intrinsics, distortion and pose in the rig frame (YAML).

Format (schema version 1, lengths in mm, pixels in OpenCV's convention)::

    schema_version: 1
    frame: rig                 # the rig frame; camera 0's frame unless stated otherwise
    cameras:
      - id: cam0
        width: 1024
        height: 1024
        pixel_size_mm: 0.02    # optional
        fx: 5120.0
        fy: 5118.5
        cx: 511.2
        cy: 514.8
        dist: {k1: -0.05, k2: 0.1, p1: 0.0003, p2: -0.0002, k3: 0.0}
        cam_from_rig:
          R: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
          t_mm: [0, 0, 0]
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from fragtrack.errors import CalibrationFileError, InputError
from fragtrack.io.yamlfile import read_yaml_mapping, write_yaml
from fragtrack.records import RIG_SCHEMA_VERSION, Camera, Rig

DIST_KEYS = ("k1", "k2", "p1", "p2", "k3")
_CAMERA_KEYS = {"id", "width", "height", "pixel_size_mm", "fx", "fy", "cx", "cy", "dist"} | {
    "cam_from_rig"
}


def camera_to_dict(camera: Camera) -> dict[str, Any]:
    """The rig-file mapping of one camera."""
    entry: dict[str, Any] = {"id": camera.camera_id, "width": camera.width, "height": camera.height}
    if camera.pixel_size_mm is not None:
        entry["pixel_size_mm"] = float(camera.pixel_size_mm)
    entry.update(fx=float(camera.fx), fy=float(camera.fy), cx=float(camera.cx), cy=float(camera.cy))
    entry["dist"] = {key: float(value) for key, value in zip(DIST_KEYS, camera.dist, strict=True)}
    entry["cam_from_rig"] = {
        "R": [[float(v) for v in row] for row in camera.rotation_cam_from_rig],
        "t_mm": [float(v) for v in camera.translation_cam_from_rig_mm],
    }
    return entry


def rig_to_dict(rig: Rig) -> dict[str, Any]:
    """The rig-file mapping of a rig."""
    return {
        "schema_version": RIG_SCHEMA_VERSION,
        "frame": rig.frame_name,
        "cameras": [camera_to_dict(camera) for camera in rig.cameras],
    }


def camera_from_dict(entry: Any, path: str | os.PathLike[str], where: str) -> Camera:
    """Build a :class:`Camera` from a rig-file mapping; errors name ``path`` and ``where``."""
    if not isinstance(entry, dict):
        raise CalibrationFileError("is not a mapping", path=path, field=where)
    unknown = sorted(set(entry) - _CAMERA_KEYS)
    if unknown:
        raise CalibrationFileError(
            f"unknown keys {unknown}", path=path, field=where, expected=str(sorted(_CAMERA_KEYS))
        )
    for key in ("id", "width", "height", "fx", "fy", "cx", "cy"):
        if key not in entry:
            raise CalibrationFileError("is missing", path=path, field=f"{where}.{key}")
    dist = entry.get("dist", {})
    if isinstance(dist, dict):
        unknown = sorted(set(dist) - set(DIST_KEYS))
        if unknown:
            raise CalibrationFileError(
                f"unknown coefficients {unknown}",
                path=path,
                field=f"{where}.dist",
                expected=str(list(DIST_KEYS)),
            )
        dist_values = [dist.get(key, 0.0) for key in DIST_KEYS]
    elif isinstance(dist, list) and len(dist) in (4, 5):
        dist_values = [*dist, 0.0][:5]
    else:
        raise CalibrationFileError(
            f"is {dist!r}",
            path=path,
            field=f"{where}.dist",
            expected="a mapping k1, k2, p1, p2, k3 or a list in OpenCV order",
        )
    pose = entry.get("cam_from_rig", {"R": np.eye(3).tolist(), "t_mm": [0.0, 0.0, 0.0]})
    if not isinstance(pose, dict) or set(pose) != {"R", "t_mm"}:
        raise CalibrationFileError(
            "is malformed", path=path, field=f"{where}.cam_from_rig", expected="keys R and t_mm"
        )
    try:
        return Camera(
            camera_id=str(entry["id"]),
            width=entry["width"],
            height=entry["height"],
            fx=entry["fx"],
            fy=entry["fy"],
            cx=entry["cx"],
            cy=entry["cy"],
            dist=dist_values,
            rotation_cam_from_rig=pose["R"],
            translation_cam_from_rig_mm=pose["t_mm"],
            pixel_size_mm=entry.get("pixel_size_mm"),
        )
    except (InputError, TypeError, ValueError) as exc:
        field = getattr(exc, "field", None)
        message = getattr(exc, "message", str(exc))
        expected = getattr(exc, "expected", None)
        raise CalibrationFileError(
            message,
            path=path,
            field=f"{where}.{field}" if field else where,
            expected=expected,
        ) from exc


def rig_from_dict(data: dict[str, Any], path: str | os.PathLike[str]) -> Rig:
    """Build a :class:`Rig` from a rig-file mapping."""
    version = data.get("schema_version")
    if version != RIG_SCHEMA_VERSION:
        raise CalibrationFileError(
            f"is {version!r}", path=path, field="schema_version", expected=str(RIG_SCHEMA_VERSION)
        )
    unknown = sorted(set(data) - {"schema_version", "frame", "cameras"})
    if unknown:
        raise CalibrationFileError(
            f"unknown keys {unknown}", path=path, expected="schema_version, frame, cameras"
        )
    cameras = data.get("cameras")
    if not isinstance(cameras, list) or not cameras:
        raise CalibrationFileError(
            "is missing or empty", path=path, field="cameras", expected="a list of cameras"
        )
    parsed = tuple(
        camera_from_dict(entry, path, f"cameras[{index}]") for index, entry in enumerate(cameras)
    )
    try:
        return Rig(cameras=parsed, frame_name=str(data.get("frame", "rig")))
    except InputError as exc:
        raise CalibrationFileError(exc.message, path=path, field="cameras") from exc


def read_rig(path: str | os.PathLike[str]) -> Rig:
    """Read a rig file (see the module docstring for the format)."""
    return rig_from_dict(read_yaml_mapping(path, CalibrationFileError), path)


def write_rig(path: str | os.PathLike[str], rig: Rig) -> Path:
    """Write ``rig`` to ``path`` atomically and return the path."""
    write_yaml(path, rig_to_dict(rig))
    return Path(path)
