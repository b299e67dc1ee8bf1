"""One writer per experiment: a lock object in the store.

``<store>/<experiment_id>/.writer.lock`` is created exclusively by the run that writes the
experiment and removed when it ends; it holds the run's pid, host, start time, command and a
random token. A second run meets it and is refused with that run named. A lock whose pid is no
longer alive on this host was left by a killed run and is broken (a lock of another host is
never broken: remove it by hand once that run is gone).

* Local stores create the file with ``O_EXCL``; taking the lock also removes the temporary
  files that killed writers left in the experiment's folder.
* S3 stores (``s3://``) create the object with a conditional PUT (``If-None-Match: *``), which
  AWS S3, MinIO and moto honour. A server that ignores the condition overwrites the object
  instead: there two runs at once are not kept apart.
* Other object stores (``gs://``, ``az://``, ``memory://``) have no exclusive create here:
  their runs are not locked, and a warning says so once per process.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
import socket
import sys
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from fragtrack.errors import StoreError
from fragtrack.io.atomic import remove_stale_temporaries
from fragtrack.io.store import ArtifactStore, check_experiment_id

LOCK_NAME = ".writer.lock"
CONDITIONAL_PUT_PROTOCOLS = frozenset({"s3", "s3a"})
"""Object stores whose lock is a conditional PUT (``If-None-Match: *``)."""

log = logging.getLogger(__name__)
_WARNED: set[str] = set()


class ExperimentLockedError(StoreError):
    """Another live run is writing this experiment."""

    def __init__(self, experiment_id: str, path: str | Path, holder: dict[str, Any]) -> None:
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


def _record() -> dict[str, Any]:
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "command": " ".join(sys.argv[:4])[:200],
        "token": uuid.uuid4().hex,
    }


@contextmanager
def experiment_lock(store: ArtifactStore, experiment_id: str) -> Iterator[None]:
    """Hold the writer lock of ``experiment_id`` in ``store`` (see the module docstring).

    Raises
    ------
    ExperimentLockedError
        Another run that is alive (or on another host) holds it.
    StoreError
        The lock cannot be written or read.
    """
    check_experiment_id(experiment_id)
    if store.local:
        with _local_lock(store, experiment_id):
            yield
    elif store.protocol in CONDITIONAL_PUT_PROTOCOLS:
        with _object_lock(store, experiment_id):
            yield
    else:
        if store.protocol not in _WARNED:
            _WARNED.add(store.protocol)
            log.warning(
                "%s:// stores have no exclusive create: runs writing the same experiment at "
                "once are not kept apart (one run per experiment at a time)",
                store.protocol,
            )
        yield


@contextmanager
def _local_lock(store: ArtifactStore, experiment_id: str) -> Iterator[None]:
    folder = Path(store.root) / experiment_id
    path = folder / LOCK_NAME
    started = time.time()
    record = _record()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _create(path, record, experiment_id)
    except OSError as exc:
        raise StoreError(f"cannot lock experiment {experiment_id} at {path}: {exc}") from exc
    try:
        remove_stale_temporaries(folder, before=started)
        yield
    finally:
        if (_holder(path) or {}).get("token") == record["token"]:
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


def _object_holder(store: ArtifactStore, path: str) -> dict[str, Any] | None:
    try:
        value = json.loads(store.fs.cat_file(path))
    except (FileNotFoundError, ValueError, UnicodeDecodeError):
        return None
    return value if isinstance(value, dict) else None


@contextmanager
def _object_lock(store: ArtifactStore, experiment_id: str) -> Iterator[None]:
    """The lock as an object created by a conditional PUT; a stale one is broken once."""
    path = f"{store.path(experiment_id)}/{LOCK_NAME}"
    record = _record()
    body = json.dumps(record).encode()
    try:
        for attempt in range(2):
            try:
                store.fs.pipe_file(path, body, mode="create")
                break
            except FileExistsError:
                holder = _object_holder(store, path)
                if attempt == 0 and _stale(holder):
                    store.fs.rm_file(path)
                    continue
                raise ExperimentLockedError(
                    experiment_id,
                    store.fs.unstrip_protocol(path),
                    holder or {"pid": "?", "host": "?"},
                ) from None
    except ExperimentLockedError:
        raise
    except Exception as exc:
        raise StoreError(f"cannot lock experiment {experiment_id} at {path}: {exc}") from exc
    try:
        yield
    finally:
        try:
            if (_object_holder(store, path) or {}).get("token") == record["token"]:
                store.fs.rm_file(path)
        except Exception as exc:  # the run's own result stands; the lock is left behind
            log.warning("cannot remove the writer lock %s: %s", path, exc)
