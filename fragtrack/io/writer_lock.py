"""One writer per experiment: a lock file in a local store.

``<store>/<experiment_id>/.writer.lock`` is created with ``O_EXCL`` by the run that writes the
experiment and removed when it ends; it holds the run's pid, host, start time and command. A
second run meets it and is refused with that run named. A lock whose pid is no longer alive on
this host was left by a killed run and is broken. Taking the lock also removes the temporary
files that killed writers left in the experiment's folder.

Object stores (``s3://`` ...) have no exclusive create: their runs are not locked.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import socket
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from fragtrack.errors import StoreError
from fragtrack.io.atomic import remove_stale_temporaries
from fragtrack.io.store import ArtifactStore, check_experiment_id

LOCK_NAME = ".writer.lock"


class ExperimentLockedError(StoreError):
    """Another live run is writing this experiment."""

    def __init__(self, experiment_id: str, path: Path, holder: dict[str, Any]) -> None:
        self.experiment_id = experiment_id
        self.holder = holder
        who = (
            f"pid {holder.get('pid')} on {holder.get('host')} since {holder.get('started_at')}"
            f" ({holder.get('command')})"
        )
        super().__init__(
            f"experiment {experiment_id} is being written by another run: {who}; wait for it "
            f"to end (or remove {path} if that run is gone)"
        )


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def _holder(path: Path) -> dict[str, Any] | None:
    """The lock's content; None when it is gone or unreadable (being written)."""
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, ValueError, UnicodeDecodeError):
        return None
    return value if isinstance(value, dict) else None


def _stale(holder: dict[str, Any] | None) -> bool:
    if holder is None:
        return False
    pid = holder.get("pid")
    return holder.get("host") == socket.gethostname() and isinstance(pid, int) and not _alive(pid)


@contextmanager
def experiment_lock(store: ArtifactStore, experiment_id: str) -> Iterator[None]:
    """Hold the writer lock of ``experiment_id`` in ``store`` (a no-op for object stores).

    Raises
    ------
    ExperimentLockedError
        Another run that is alive (or on another host) holds it.
    """
    check_experiment_id(experiment_id)
    if not store.local:
        yield
        return
    folder = Path(store.root) / experiment_id
    path = folder / LOCK_NAME
    started = time.time()
    record = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "command": " ".join(sys.argv[:4])[:200],
    }
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _create(path, record, experiment_id)
    except OSError as exc:
        raise StoreError(f"cannot lock experiment {experiment_id} at {path}: {exc}") from exc
    try:
        remove_stale_temporaries(folder, before=started)
        yield
    finally:
        if (_holder(path) or {}).get("pid") == os.getpid():
            path.unlink(missing_ok=True)


def _create(path: Path, record: dict[str, Any], experiment_id: str) -> None:
    """Create the lock file exclusively, breaking one stale lock; raise when it is held."""
    for _ in range(2):
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            holder = _holder(path)
            if _stale(holder):
                path.unlink(missing_ok=True)
                continue
            raise ExperimentLockedError(
                experiment_id, path, holder or {"pid": "?", "host": "?"}
            ) from None
        with os.fdopen(fd, "w", encoding="utf-8") as file:
            json.dump(record, file)
        return
    raise ExperimentLockedError(experiment_id, path, _holder(path) or {})
