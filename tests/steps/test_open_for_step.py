"""An experiment opened once per task thread: reused while no file changes, per thread."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from fragtrack.errors import ArchiveError
from fragtrack.steps.opened import open_for_step
from tests.flows.tiny_archive import FRAMES, write_experiment, write_frames


def test_reused_per_thread_and_reopened_on_change(tmp_path: Path):
    folder = write_experiment(tmp_path / "exp-a", "exp-a")
    first = open_for_step(folder)
    assert first.experiment_id == "exp-a" and len(first.frame_numbers) == FRAMES
    assert open_for_step(str(folder)) is first  # same thread, nothing changed

    # another thread opens its own (frame sources are not shared between threads)
    other: list[object] = []
    thread = threading.Thread(target=lambda: other.append(open_for_step(folder)))
    thread.start()
    thread.join()
    assert other[0] is not first and other[0].experiment_id == "exp-a"

    # a changed file (here every frame of cam1 rewritten, sizes kept) opens it again
    before = {p: p.stat().st_mtime_ns for p in folder.rglob("*.png")}
    write_frames(folder, "cam1", seed=7)
    changed = [p for p in folder.rglob("*.png") if p.stat().st_mtime_ns != before[p]]
    if not changed:  # a coarse clock: make the change visible to the stat digest
        pytest.skip("file modification times did not change")
    assert open_for_step(folder) is not first


def test_missing_folder_raises_like_open_experiment(tmp_path: Path):
    with pytest.raises(ArchiveError):
        open_for_step(tmp_path / "nowhere")
