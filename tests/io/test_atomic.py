"""Atomic writes: the file appears whole or not at all, with the mode an ordinary write gives."""

from __future__ import annotations

import os
import stat

import pytest

from fragtrack.io.atomic import atomic_path, write_text_atomic
from fragtrack.io.store import ArtifactStore


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_written_files_are_as_readable_as_an_ordinary_write(tmp_path):
    """mkstemp's temporary files are private (0600); a store shared between users (a worker
    image's own user) must not inherit that."""
    ordinary = tmp_path / "ordinary.txt"
    ordinary.write_text("x")
    write_text_atomic(tmp_path / "atomic.txt", "x")
    ArtifactStore(tmp_path / "store").write_text("exp/report.md", "x")
    expected = stat.S_IMODE(ordinary.stat().st_mode)
    assert expected == 0o666 & ~_umask()
    for path in (tmp_path / "atomic.txt", tmp_path / "store" / "exp" / "report.md"):
        assert stat.S_IMODE(path.stat().st_mode) == expected


def test_a_failed_block_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "t.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("new")
        raise RuntimeError("crash")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.txt"]
