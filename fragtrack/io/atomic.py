"""Atomic file writes: write to a temporary name in the same folder, then rename.

The temporary file is flushed to the disk (``fsync``) before the rename and the folder after
it, so that a power loss leaves either the old file or the whole new one, never an empty file
under a name that a manifest already lists. Temporary names are hidden (``.NAME.*.tmp*``);
:func:`remove_stale_temporaries` removes those a killed writer left.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def _process_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_process_umask()
"""The mode an ordinary ``open(path, "w")`` would give: ``mkstemp`` makes files private (0600),
which a store shared between users (a worker image's own user, a colleague) could not read.
Read once, at import: changing the umask is not thread-safe."""


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` if the block succeeds.

    A crash or an exception inside the block leaves any earlier file at ``path`` untouched and
    removes the temporary file.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=".tmp" + target.suffix, dir=target.parent
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, _FILE_MODE)
        _fsync(tmp, os.O_RDONLY)
        os.replace(tmp, target)
        _fsync(target.parent, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    finally:
        if tmp.exists():
            tmp.unlink()


def _fsync(path: Path, flags: int) -> None:
    """Flush ``path`` (a file, or a folder's entries) to the disk."""
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def is_temporary(name: str) -> bool:
    """Whether ``name`` is a temporary name of :func:`atomic_path` (or a store's)."""
    return name.startswith(".") and ".tmp" in name


def remove_stale_temporaries(folder: str | os.PathLike[str], before: float) -> list[Path]:
    """Remove the temporary files below ``folder`` last changed before ``before`` (a
    ``time.time()``): what a killed writer left. Returns the files removed."""
    removed = []
    for root, _dirs, files in os.walk(folder):
        for name in files:
            path = Path(root) / name
            try:
                if is_temporary(name) and path.stat().st_mtime < before:
                    path.unlink()
                    removed.append(path)
            except FileNotFoundError:  # another writer renamed or removed it
                continue
    return removed


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))
