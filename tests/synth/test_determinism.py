"""Deterministic for a seed: same seed, same files (whatever the number of workers)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from fragtrack.config import SynthConfig
from fragtrack.errors import InputError
from fragtrack.synth.archive import experiment_seed
from fragtrack.synth.experiment import plan_experiment, poses_table, render_frame
from fragtrack.synth.writer import write_experiment

TINY = SynthConfig(
    fragments=2, frames=4, size_px=160, board_views=1, background_frames=1, scenario="overlap"
)


def _files(folder: Path) -> dict[str, bytes]:
    return {
        str(path.relative_to(folder)): path.read_bytes()
        for path in sorted(folder.rglob("*"))
        if path.is_file()
    }


def test_same_seed_same_archive_any_workers(tmp_path: Path) -> None:
    one = write_experiment(tmp_path / "a", "exp-000", TINY, 42)
    two = write_experiment(tmp_path / "b", "exp-000", dataclasses.replace(TINY, workers=2), 42)
    first, second = _files(one), _files(two)
    assert first.keys() == second.keys()
    assert len(first) > 20
    different = [name for name in first if first[name] != second[name]]
    assert different == []


def test_different_seed_different_experiment() -> None:
    a = plan_experiment("e", TINY, 1)
    b = plan_experiment("e", TINY, 2)
    assert not poses_table(a).equals(poses_table(b))
    image_a = render_frame(a, "cam0", 2).image
    image_b = render_frame(b, "cam0", 2).image
    assert not np.array_equal(image_a, image_b)
    again = render_frame(plan_experiment("e", TINY, 1), "cam0", 2)
    assert np.array_equal(again.image, image_a)
    assert experiment_seed(0, 0) != experiment_seed(0, 1) != experiment_seed(1, 0)


def test_refuses_a_folder_that_is_not_empty(tmp_path: Path) -> None:
    (tmp_path / "old.txt").write_text("frames of another run")
    with pytest.raises(InputError, match="not empty"):
        write_experiment(tmp_path, "exp-000", TINY, 1)
