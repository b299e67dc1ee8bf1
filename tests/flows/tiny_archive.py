"""A real, tiny experiment archive written with the archive writer: 2 cameras, 3 frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fragtrack.io.archive import experiment_layout, write_experiment_yaml, write_frame
from fragtrack.io.rigfile import write_rig
from fragtrack.records import Camera, Rig

WIDTH, HEIGHT, FRAMES = 64, 48, 3


def tiny_rig() -> Rig:
    cam0 = Camera("cam0", WIDTH, HEIGHT, fx=200.0, fy=200.0, cx=31.5, cy=23.5)
    cam1 = Camera(
        "cam1",
        WIDTH,
        HEIGHT,
        fx=200.0,
        fy=200.0,
        cx=31.5,
        cy=23.5,
        rotation_cam_from_rig=np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
        translation_cam_from_rig_mm=np.array([0.0, 0.0, 300.0]),
    )
    return Rig(cameras=(cam0, cam1))


def write_frames(folder: Path, camera_id: str, seed: int) -> None:
    layout = experiment_layout(folder, camera_id)
    rng = np.random.default_rng(seed)
    for frame in range(FRAMES):
        image = rng.integers(0, 255, size=(HEIGHT, WIDTH), dtype=np.uint8)
        write_frame(layout.at(layout.frames) / f"frame_{frame:04d}.png", image)


def write_experiment(folder: Path, experiment_id: str, *, frames: bool = True) -> Path:
    """An experiment that opens cleanly; with ``frames=False`` camera cam1 has no frames, so
    opening it fails with an ArchiveError naming ``cameras[1].frames``."""
    write_rig(folder / "rig.yaml", tiny_rig())
    cameras = []
    for index, camera_id in enumerate(("cam0", "cam1")):
        layout = experiment_layout(folder, camera_id)
        if frames or index == 0:
            write_frames(folder, camera_id, seed=index)
        cameras.append({"id": camera_id, "frames": layout.frames})
    write_experiment_yaml(
        folder,
        {
            "id": experiment_id,
            "fps": 12500.0,
            "density_g_cm3": 2.65,
            "calibration": "rig.yaml",
            "cameras": cameras,
        },
    )
    return folder
