"""Files of the calibration: target images in, the calibration report out (YAML or JSON)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from fragtrack.errors import InputError
from fragtrack.io.atomic import write_text_atomic
from fragtrack.io.frames import read_image_file
from fragtrack.io.yamlfile import write_yaml

REPORT_FILE = "calibration_report.yaml"


def read_target_image(path: str | os.PathLike[str]) -> np.ndarray:
    """A calibration-target image (PNG, TIFF, JPEG, BMP) as (H, W) grey uint8 or uint16.

    Raises
    ------
    InputError
        Naming the file when it is missing; :class:`~fragtrack.errors.FrameReadError` when it
        cannot be decoded.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("image file not found", path=path)
    return read_image_file(path)


def write_calibration_report(path: str | os.PathLike[str], report: dict[str, Any]) -> Path:
    """Write ``report`` atomically: JSON when ``path`` ends in ``.json``, YAML otherwise."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        write_text_atomic(path, json.dumps(report, indent=2) + "\n")
    else:
        write_yaml(path, report)
    return path
