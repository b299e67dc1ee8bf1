"""The records of an opened experiment (docs/archive.md): what :func:`open_experiment` returns.

:mod:`fragtrack.io.archive` builds them; they hold frame sources (lazy) and the rig, and no
open file handles that would stop them from being pickled.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fragtrack.board import BoardSpec
from fragtrack.errors import ArchiveError
from fragtrack.io.frames import FrameSource
from fragtrack.records import Rig


@dataclass(frozen=True, eq=False)
class SphereTargetSpec:
    """The sphere target (``targets.spheres``).

    ``centres_mm`` is the (N, 3) array of sphere centres in the target's frame from the layout
    file, or None when no layout is given.
    """

    diameter_mm: float
    layout_path: Path | None = None
    centres_mm: np.ndarray | None = None


@dataclass(frozen=True)
class TargetsSpec:
    """What the target images show; either part may be None."""

    board: BoardSpec | None = None
    spheres: SphereTargetSpec | None = None


@dataclass(frozen=True, eq=False)
class ExperimentCamera:
    """One camera of an experiment: its frames and optional extra images.

    ``calibration_path`` is the rig file its calibration is read from (its own ``calibration``
    or the experiment's), or None when neither is given.
    """

    camera_id: str
    source: FrameSource
    background: FrameSource | None
    board_images: tuple[Path, ...]
    sphere_images: tuple[Path, ...]
    calibration_path: Path | None


@dataclass(frozen=True, eq=False)
class Experiment:
    """An opened experiment: everything ``experiment.yaml`` says, checked, with lazy frames.

    ``frame_range`` is ``(first, last)``, inclusive frame numbers to process (the whole
    recording unless ``experiment.yaml`` narrows it). ``rig`` holds the cameras in the order of
    ``camera_ids``, or is None when opened with ``require_calibration=False`` and some camera
    has no calibration file yet.
    """

    experiment_id: str
    folder: Path
    yaml_path: Path
    fps: float
    exposure_s: float | None
    density_g_cm3: float
    gravity_rig_mm_s2: tuple[float, float, float]
    frame_range: tuple[int, int]
    notes: str
    cameras: tuple[ExperimentCamera, ...]
    rig: Rig | None
    calibration_path: Path | None
    targets: TargetsSpec
    ground_truth: Path | None

    @property
    def id(self) -> str:
        """The experiment id (``experiment_id`` of every table)."""
        return self.experiment_id

    @property
    def camera_ids(self) -> tuple[str, ...]:
        """The camera ids in the order of ``experiment.yaml``."""
        return tuple(camera.camera_id for camera in self.cameras)

    @property
    def frame_numbers(self) -> range:
        """The frame numbers of ``frame_range``."""
        return range(self.frame_range[0], self.frame_range[1] + 1)

    def camera(self, camera_id: str) -> ExperimentCamera:
        """The camera ``camera_id``; an :class:`ArchiveError` naming the ids there are."""
        for camera in self.cameras:
            if camera.camera_id == camera_id:
                return camera
        raise ArchiveError(
            f"experiment {self.experiment_id!r} has no camera {camera_id!r}",
            path=self.yaml_path,
            field="cameras",
            expected=f"one of {list(self.camera_ids)}",
        )

    def frames(self, camera_id: str) -> FrameSource:
        """The frame source of camera ``camera_id``."""
        return self.camera(camera_id).source

    def read_frame(self, camera_id: str, frame: int) -> np.ndarray:
        """Frame number ``frame`` of camera ``camera_id`` as a (H, W) uint8/uint16 array."""
        return self.frames(camera_id).read(frame)

    def background_frames(self, camera_id: str) -> FrameSource | None:
        """The background frames of camera ``camera_id``, or None when it has none."""
        return self.camera(camera_id).background

    def __repr__(self) -> str:
        return (
            f"Experiment({self.experiment_id!r}, {str(self.folder)!r}, "
            f"cameras={list(self.camera_ids)}, frames={self.frame_range[0]}…{self.frame_range[1]})"
        )

    def describe(self) -> dict[str, Any]:
        """A JSON-ready summary of the experiment and its cameras."""
        cameras = []
        for camera in self.cameras:
            source = camera.source.describe()
            cameras.append(
                {
                    "id": camera.camera_id,
                    **{key: value for key, value in source.items() if key != "fps"},
                    "source_fps": source["fps"],
                    "background_frames": None
                    if camera.background is None
                    else camera.background.n_frames,
                    "board_images": len(camera.board_images),
                    "sphere_images": len(camera.sphere_images),
                    "calibration": None
                    if camera.calibration_path is None
                    else str(camera.calibration_path),
                }
            )
        targets: dict[str, Any] = {}
        if self.targets.board is not None:
            targets["board"] = {
                key: value for key, value in vars(self.targets.board).items() if value is not None
            }
        if self.targets.spheres is not None:
            spheres = self.targets.spheres
            targets["spheres"] = {
                "diameter_mm": spheres.diameter_mm,
                "layout": None if spheres.layout_path is None else str(spheres.layout_path),
                "count": None if spheres.centres_mm is None else len(spheres.centres_mm),
            }
        return {
            "kind": "experiment",
            "id": self.experiment_id,
            "path": str(self.folder),
            "fps": self.fps,
            "exposure_s": self.exposure_s,
            "density_g_cm3": self.density_g_cm3,
            "gravity_rig_mm_s2": list(self.gravity_rig_mm_s2),
            "frame_range": list(self.frame_range),
            "frames": len(self.frame_numbers),
            "notes": self.notes,
            "calibrated": self.rig is not None,
            "calibration": None if self.calibration_path is None else str(self.calibration_path),
            "cameras": cameras,
            "targets": targets,
            "ground_truth": None if self.ground_truth is None else str(self.ground_truth),
        }
