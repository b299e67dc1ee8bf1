"""A quick synthetic archive's settings, shared by the tests that run the whole chain."""

from __future__ import annotations

import dataclasses
from typing import Any

from fragtrack.config import SynthConfig

QUICK = {"experiments": 1, "board_views": 1, "sphere_views": 1, "background_frames": 3}
"""One experiment, one board and one sphere view, three background frames."""


def small_synth(**changes: Any) -> SynthConfig:
    """:class:`SynthConfig` of a quick experiment, with ``changes`` on top."""
    return dataclasses.replace(SynthConfig(), **{**QUICK, **changes})
