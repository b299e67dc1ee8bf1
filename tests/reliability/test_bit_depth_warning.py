"""Frames with pixel values above the declared bit depth: one problem line per camera.

A camera declared 12-bit whose frames 2, 3 and 4 hold 16-bit values: the frames are skipped
(never segmented) and the camera gets a single line with the count of frames and of pixels,
whatever the number of such frames; other unreadable frames keep their own lines.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from fragtrack.config import SegmentationConfig
from fragtrack.io.archive import (
    experiment_layout,
    open_experiment,
    write_experiment_yaml,
    write_frame,
)
from fragtrack.io.rigfile import write_rig
from fragtrack.steps.segment import segment_camera, skipped_problems
from tests.flows.tiny_archive import HEIGHT, WIDTH, tiny_rig

BRIGHT = {2: 4, 3: 5, 4: 6}  # frame → pixels above 4095


def _experiment(folder: Path, frames: int) -> Path:
    write_rig(folder / "rig.yaml", tiny_rig())
    rng = np.random.default_rng(0)
    cameras = []
    for camera_id in ("cam0", "cam1"):
        layout = experiment_layout(folder, camera_id)
        for frame in range(frames):
            image = rng.integers(1000, 1100, size=(HEIGHT, WIDTH)).astype(np.uint16)
            if camera_id == "cam0" and frame in BRIGHT:
                image.ravel()[: BRIGHT[frame]] = 40000 + frame
            write_frame(layout.at(layout.frames) / f"frame_{frame:04d}.png", image)
        cameras.append({"id": camera_id, "frames": layout.frames, "bit_depth": 12})
    write_experiment_yaml(
        folder,
        {
            "id": "bright",
            "fps": 12500.0,
            "density_g_cm3": 2.65,
            "calibration": "rig.yaml",
            "cameras": cameras,
        },
    )
    return folder


def test_frames_above_the_bit_depth_make_one_line_per_camera(tmp_path):
    experiment = open_experiment(_experiment(tmp_path / "bright", 8))
    config = dataclasses.replace(SegmentationConfig(), background_frames=2)
    detections, problems = segment_camera(experiment, "cam0", config)
    assert problems == [
        "camera cam0: 3 frames were skipped (2, 3, 4): 15 pixels in all hold more than 12 "
        "bits (values above 4095, the largest 40004); such frames are left out of "
        "segmentation and tracking (check the camera's bit_depth)"
    ]
    assert not set(detections["frame"]) & set(BRIGHT)
    assert segment_camera(experiment, "cam1", config)[1] == []


def test_other_unreadable_frames_keep_their_own_lines():
    bright = (
        "/a/frame_{n}.png: field 'bit_depth': frame {n} holds the value 65535, more than 12 "
        "bits (16 pixels above 4095) (expected values below 4096, or a larger bit_depth)"
    )
    skipped = {n: bright.format(n=n) for n in range(10, 40)}
    skipped[50] = "/a/frame_50.png: frame 50 is cut short"
    problems = skipped_problems("cam1", skipped)
    assert len(problems) == 2
    assert problems[0].startswith(
        "camera cam1: 30 frames were skipped (10, 11, 12, 13, 14, 15, 16, 17, 18, 19, …): "
        "480 pixels in all"
    )
    assert problems[1] == "camera cam1: frame 50 skipped: /a/frame_50.png: frame 50 is cut short"
