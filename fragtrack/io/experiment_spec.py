"""The keys and types of ``experiment.yaml`` (docs/archive.md), checked without touching files.

Both the archive reader (:mod:`fragtrack.io.archive`) and the writer used by the synthetic
generator check a mapping with :func:`check_experiment_mapping`, so that whatever the writer
accepts the reader accepts too. File existence is checked by the reader only.
"""

from __future__ import annotations

import math
import os
from pathlib import Path, PurePath
from typing import Any

import numpy as np

from fragtrack.errors import ArchiveError

EXPERIMENT_SCHEMA_VERSION = 1
EXPERIMENT_FILE = "experiment.yaml"

TOP_KEYS = (
    "schema_version",
    "id",
    "fps",
    "exposure_s",
    "density_g_cm3",
    "gravity_rig_mm_s2",
    "frame_range",
    "calibration",
    "notes",
    "targets",
    "cameras",
)
REQUIRED_TOP_KEYS = ("id", "fps", "density_g_cm3", "cameras")
CAMERA_KEYS = (
    "id",
    "frames",
    "first_frame",
    "bit_depth",
    "calibration",
    "background",
    "board_images",
    "sphere_images",
)
REQUIRED_CAMERA_KEYS = ("id", "frames")
TARGET_KEYS = ("board", "spheres")
BOARD_KEYS = ("pattern", "cols", "rows", "square_mm", "marker_mm", "dictionary")
REQUIRED_BOARD_KEYS = ("pattern", "cols", "rows", "square_mm")
BOARD_PATTERNS = ("chessboard", "circles", "acircles", "charuco")
SPHERE_KEYS = ("diameter_mm", "layout")
REQUIRED_SPHERE_KEYS = ("diameter_mm",)
PATH_CAMERA_KEYS = ("frames", "calibration", "background", "board_images", "sphere_images")


STANDARD_GRAVITY_MM_S2 = 9806.65
DEFAULT_GRAVITY_RIG_MM_S2 = (0.0, STANDARD_GRAVITY_MM_S2, 0.0)
"""Without ``gravity_rig_mm_s2``: standard gravity along +Y of camera 0 (its image's down)."""


def check_gravity(value: Any, path: Path) -> tuple[float, float, float]:
    """Gravity in the rig frame, mm/s²: three finite numbers of magnitude 9–10.5 m/s²."""
    if not isinstance(value, list) or len(value) != 3:
        raise _fail(path, "gravity_rig_mm_s2", f"is {value!r}", "[gx, gy, gz] in mm/s²")
    try:
        vector = np.array([float(v) for v in value])
    except (TypeError, ValueError):
        raise _fail(path, "gravity_rig_mm_s2", f"is {value!r}", "three numbers") from None
    magnitude = float(np.linalg.norm(vector))
    if not np.all(np.isfinite(vector)) or not 9000.0 <= magnitude <= 10500.0:
        raise _fail(
            path,
            "gravity_rig_mm_s2",
            f"has magnitude {magnitude:.1f} mm/s²",
            "about 9806.65 mm/s² (gravity in mm/s², not a unit vector or m/s²)",
        )
    return (float(vector[0]), float(vector[1]), float(vector[2]))


def normalise(value: Any) -> Any:
    """Turn paths, tuples and numpy scalars/arrays into plain YAML types (recursively)."""
    if isinstance(value, dict):
        return {str(key): normalise(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [normalise(item) for item in value]
    if isinstance(value, np.ndarray):
        return normalise(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, PurePath):
        return value.as_posix()
    return value


def _fail(path: Path, key: str, message: str, expected: str | None = None) -> ArchiveError:
    return ArchiveError(message, path=path, field=key, expected=expected)


def _check_keys(
    mapping: Any, allowed: tuple[str, ...], required: tuple[str, ...], path: Path, where: str
) -> dict[str, Any]:
    if not isinstance(mapping, dict):
        raise _fail(path, where or "(top level)", f"is {type(mapping).__name__}", "a mapping")
    prefix = f"{where}." if where else ""
    unknown = sorted(str(key) for key in mapping if key not in allowed)
    if unknown:
        raise _fail(
            path,
            prefix + unknown[0],
            f"unknown key{'s' if len(unknown) > 1 else ''} {unknown}",
            f"one of {list(allowed)}",
        )
    for key in required:
        if key not in mapping:
            raise _fail(path, prefix + key, "is missing (required)")
    return mapping


FPS_RANGE = (1.0, 5.0e7)
"""Frame rates a camera records at (the fastest high-speed cameras reach ~10–25 Mfps)."""
DENSITY_RANGE_G_CM3 = (0.05, 25.0)
"""Densities of solid materials (foams ~0.05 g/cm³, osmium 22.6 g/cm³)."""


def check_in_range(
    value: Any, path: Path, key: str, bounds: tuple[float, float], unit: str
) -> float:
    """A positive number within ``bounds`` (physically possible), else an ArchiveError."""
    number = check_positive_number(value, path, key)
    low, high = bounds
    if not low <= number <= high:
        raise _fail(path, key, f"is {number:g} {unit}", f"{low:g} to {high:g} {unit}")
    return number


def check_positive_number(value: Any, path: Path, key: str) -> float:
    """``value`` as a float; an :class:`ArchiveError` naming ``key`` unless finite and > 0."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(path, key, f"is {value!r}", "a positive number")
    if not math.isfinite(value) or value <= 0:
        raise _fail(path, key, f"is {value!r}", "a positive number")
    return float(value)


def check_int(value: Any, path: Path, key: str, minimum: int, maximum: int | None = None) -> int:
    """``value`` as an int in ``[minimum, maximum]``; an :class:`ArchiveError` otherwise."""
    bounds = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(path, key, f"is {value!r}", f"an integer {bounds}")
    if value < minimum or (maximum is not None and value > maximum):
        raise _fail(path, key, f"is {value}", f"an integer {bounds}")
    return int(value)


def check_string(value: Any, path: Path, key: str, what: str = "a non-empty string") -> str:
    """``value`` if it is a non-empty string; an :class:`ArchiveError` otherwise."""
    if not isinstance(value, str) or not value.strip():
        raise _fail(path, key, f"is {value!r}", what)
    return value


def _check_relative_path(value: Any, path: Path, key: str) -> str:
    return check_string(value, path, key, "a path relative to the experiment folder")


def _check_targets(targets: Any, path: Path) -> None:
    _check_keys(targets, TARGET_KEYS, (), path, "targets")
    if "board" in targets:
        board = _check_keys(
            targets["board"], BOARD_KEYS, REQUIRED_BOARD_KEYS, path, "targets.board"
        )
        if board["pattern"] not in BOARD_PATTERNS:
            raise _fail(
                path,
                "targets.board.pattern",
                f"is {board['pattern']!r}",
                f"one of {BOARD_PATTERNS}",
            )
        check_int(board["cols"], path, "targets.board.cols", 2)
        check_int(board["rows"], path, "targets.board.rows", 2)
        check_positive_number(board["square_mm"], path, "targets.board.square_mm")
        if "marker_mm" in board:
            marker = check_positive_number(board["marker_mm"], path, "targets.board.marker_mm")
            if marker >= float(board["square_mm"]):
                raise _fail(
                    path, "targets.board.marker_mm", f"is {marker}", "smaller than square_mm"
                )
        if "dictionary" in board:
            check_string(board["dictionary"], path, "targets.board.dictionary")
    if "spheres" in targets:
        spheres = _check_keys(
            targets["spheres"], SPHERE_KEYS, REQUIRED_SPHERE_KEYS, path, "targets.spheres"
        )
        check_positive_number(spheres["diameter_mm"], path, "targets.spheres.diameter_mm")
        if "layout" in spheres:
            _check_relative_path(spheres["layout"], path, "targets.spheres.layout")


def _check_camera(entry: Any, index: int, path: Path) -> str:
    where = f"cameras[{index}]"
    _check_keys(entry, CAMERA_KEYS, REQUIRED_CAMERA_KEYS, path, where)
    camera_id = check_string(entry["id"], path, f"{where}.id")
    for key in PATH_CAMERA_KEYS:
        if key in entry:
            _check_relative_path(entry[key], path, f"{where}.{key}")
    if "first_frame" in entry:
        check_int(entry["first_frame"], path, f"{where}.first_frame", 0)
    if "bit_depth" in entry:
        check_int(entry["bit_depth"], path, f"{where}.bit_depth", 1, 16)
    return camera_id


def check_experiment_mapping(data: Any, path: str | os.PathLike[str]) -> dict[str, Any]:
    """Check the keys and types of an ``experiment.yaml`` mapping (no file is opened).

    Parameters
    ----------
    data : dict
        The parsed YAML document.
    path : path
        The file the mapping came from (or will go to); named in every error.

    Returns
    -------
    dict
        ``data`` itself.

    Raises
    ------
    ArchiveError
        Naming ``path`` and the offending key: an unknown key at any level, a missing required
        key, a wrong type or value, duplicate camera ids.
    """
    path = Path(path)
    _check_keys(data, TOP_KEYS, REQUIRED_TOP_KEYS, path, "")
    version = data.get("schema_version", EXPERIMENT_SCHEMA_VERSION)
    if version != EXPERIMENT_SCHEMA_VERSION or isinstance(version, bool):
        raise _fail(path, "schema_version", f"is {version!r}", str(EXPERIMENT_SCHEMA_VERSION))
    check_string(data["id"], path, "id")
    fps = check_in_range(data["fps"], path, "fps", FPS_RANGE, "frames/s")
    check_in_range(data["density_g_cm3"], path, "density_g_cm3", DENSITY_RANGE_G_CM3, "g/cm³")
    if "exposure_s" in data:
        exposure = check_positive_number(data["exposure_s"], path, "exposure_s")
        if exposure > 1.0 / fps * (1.0 + 1e-9):
            raise _fail(
                path,
                "exposure_s",
                f"is {exposure:g} s, longer than a frame at {fps:g} frames/s",
                f"≤ {1.0 / fps:g} s",
            )
    if "gravity_rig_mm_s2" in data:
        check_gravity(data["gravity_rig_mm_s2"], path)
    if "notes" in data and not isinstance(data["notes"], str):
        raise _fail(path, "notes", f"is {type(data['notes']).__name__}", "a string")
    if "calibration" in data:
        _check_relative_path(data["calibration"], path, "calibration")
    if "frame_range" in data:
        frame_range = data["frame_range"]
        if not isinstance(frame_range, list) or len(frame_range) != 2:
            raise _fail(path, "frame_range", f"is {frame_range!r}", "[first, last]")
        first = check_int(frame_range[0], path, "frame_range[0]", 0)
        last = check_int(frame_range[1], path, "frame_range[1]", 0)
        if last < first:
            raise _fail(path, "frame_range", f"is {frame_range}", "first <= last")
    if "targets" in data:
        _check_targets(data["targets"], path)
    cameras = data["cameras"]
    if not isinstance(cameras, list) or not cameras:
        raise _fail(path, "cameras", f"is {cameras!r}", "a non-empty list of cameras")
    ids = [_check_camera(entry, index, path) for index, entry in enumerate(cameras)]
    for index, camera_id in enumerate(ids):
        if camera_id in ids[:index]:
            raise _fail(path, f"cameras[{index}].id", f"repeats camera id {camera_id!r}", "unique")
    return data
