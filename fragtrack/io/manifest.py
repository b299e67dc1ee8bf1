"""The run manifest of an experiment: per stage and per fragment, what ran, how, on what.

Storage and concurrency
-----------------------
Every (stage, fragment) entry is its own small JSON object in the store::

    <experiment_id>/manifest/<stage>.json                         a stage of the experiment
    <experiment_id>/manifest/<stage>/fragment-<id>.json           a stage of one fragment

An entry is only ever written whole (atomically, :meth:`ArtifactStore.write_bytes`) by the one
task that runs that stage for that fragment; nobody reads, changes and writes back a shared
file. So any number of writers on any number of processes or machines (Dask workers, Prefect
workers) can record different fragments at once without a lock and without losing an update,
on a local folder as on S3. :func:`read_manifest` lists the entries and merges them;
:func:`write_manifest_snapshot` writes the merged view to ``<experiment_id>/manifest.json``
for people and tools (one writer: the experiment's run, at its end). The entries stay the
source of truth. Two runs of the *same* stage and fragment at once (two archive runs started
together) both write that entry; the last write wins, and since both computed the same thing
from the same inputs, the entry stays true.

Digests and cache keys
----------------------
A stage's cache key is the SHA-256 of its name, its code version, its configuration and the
digests of its inputs (:func:`cache_key`). Tables are digested by content
(:func:`digest_table`, or the bytes in the store), so an unchanged upstream result keeps the
key. Frame sources are large, so :func:`digest_path` offers three modes:

``"stat"`` (default)
    names, sizes and modification times: one ``stat`` per file, no reads. Misses an edit that
    keeps size and mtime (rare; ``touch -r`` or a copy that preserves mtime) and changes when a
    copy does not preserve mtimes (then the stage reruns: safe, only slower).
``"head"``
    names, sizes and the SHA-256 of each file's first 64 KiB: reads headers only (a Photron
    ``.cihx`` is read whole); robust to copies, blind to edits past the first 64 KiB.
``"content"``
    the SHA-256 of every byte: exact, but reads the whole recording (gigabytes).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import inspect
import json
import os
import socket
import subprocess
import sys
import time
import traceback
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path, PurePath
from typing import Any, Literal, get_args

import numpy as np
import pandas as pd

from fragtrack.errors import StoreError
from fragtrack.io.store import ArtifactNotFoundError, ArtifactStore, check_experiment_id

Status = Literal["pending", "running", "completed", "failed", "skipped"]
STATUSES: tuple[str, ...] = get_args(Status)
ExperimentStatus = Literal["pending", "running", "completed", "partial", "failed"]
"""An experiment's status: ``partial`` when only fragments failed (the others are good)."""
DigestMode = Literal["stat", "head", "content"]
HEAD_BYTES = 64 * 1024
SIDECAR_SUFFIXES = (".cihx", ".cih")
MANIFEST_VERSION = 1
_CHUNK = 1 << 20
_LOOKUPS_BEFORE_LISTING = 8


# -- canonical JSON, digests, cache keys ----------------------------------------------------


def _plain(value: Any) -> Any:
    """``value`` as plain JSON types, deterministically (for digests and manifests)."""
    if isinstance(value, Mapping):
        return {str(key): _plain(item) for key, item in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain(dataclasses.asdict(value))
    if isinstance(value, list | tuple):
        return [_plain(item) for item in value]
    if isinstance(value, set | frozenset):
        return sorted(_plain(item) for item in value)
    if isinstance(value, PurePath):
        return value.as_posix()
    if isinstance(value, enum.Enum):
        return _plain(value.value)
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise StoreError(f"cannot put a {type(value).__name__} into a manifest or cache key")


def canonical_json(value: Any) -> str:
    """Compact JSON with sorted keys: equal values give equal text."""
    return json.dumps(_plain(value), sort_keys=True, separators=(",", ":"), allow_nan=True)


def digest_value(value: Any) -> str:
    """The SHA-256 (hex) of ``value``'s canonical JSON (a configuration, a list of ids...)."""
    return hashlib.sha256(canonical_json(value).encode()).hexdigest()


def cache_key(
    stage: str,
    code_version: str,
    config: Any,
    input_digests: Mapping[str, str],
    unit: Mapping[str, Any] | None = None,
) -> str:
    """The cache key of one run of a stage on one unit of work.

    Parameters
    ----------
    stage : str
        The stage name (with the fragment id for per-fragment runs, when their inputs differ).
    code_version : str
        The version of the stage's code (:func:`stage_code_version`).
    config : mapping or dataclass
        The stage's configuration.
    input_digests : mapping of str to str
        A digest per named input (:func:`digest_table`, :func:`digest_path`, or an upstream
        entry's output digests).
    unit : mapping, optional
        What the run works on (a fragment id, a camera and its frames): two units of the
        same stage never share a key, even with equal inputs.

    Returns
    -------
    str
        64 hex digits: equal exactly when all five are equal.
    """
    if not isinstance(stage, str) or not stage:
        raise StoreError(f"stage is {stage!r}; expected a non-empty string")
    if not isinstance(code_version, str):
        raise StoreError(f"code_version is {code_version!r}; expected a string")
    return digest_value(
        {
            "stage": stage,
            "code_version": code_version,
            "config": config,
            "inputs": input_digests,
            "unit": unit or {},
        }
    )


def digest_table(frame: pd.DataFrame) -> str:
    """The SHA-256 of a table's column names, dtypes and values (index ignored).

    Row hashes come from :func:`pandas.util.hash_pandas_object` (stable across processes and
    runs); the column names and dtypes are hashed too, so a cast changes the digest.
    """
    if not isinstance(frame, pd.DataFrame):
        raise StoreError(f"frame is {type(frame).__name__}; expected a pandas DataFrame")
    h = hashlib.sha256()
    h.update(canonical_json([[str(c), str(t)] for c, t in frame.dtypes.items()]).encode())
    h.update(str(len(frame)).encode())
    for column in frame.columns:
        values = pd.util.hash_pandas_object(frame[column], index=False).to_numpy()
        h.update(values.tobytes())
    return h.hexdigest()


def _file_digest(path: Path, mode: DigestMode, h: Any) -> None:
    info = path.stat()
    h.update(f"{info.st_size}\0".encode())
    if mode == "stat" and path.suffix.lower() not in SIDECAR_SUFFIXES:
        h.update(f"{info.st_mtime_ns}\0".encode())
        return
    whole = mode == "content" or path.suffix.lower() in SIDECAR_SUFFIXES
    with path.open("rb") as handle:
        if whole:
            while chunk := handle.read(_CHUNK):
                h.update(chunk)
        else:
            h.update(handle.read(HEAD_BYTES))


def digest_path(path: str | os.PathLike[str], *, mode: DigestMode = "stat") -> str:
    """A digest of a file or of a folder tree, cheap by default (see the module docstring).

    Parameters
    ----------
    path : path
        A file or a folder (every file below it, by relative name; hidden names included).
    mode : {"stat", "head", "content"}
        What is read of each file. Photron headers (``.cihx``/``.cih``) are always read whole.

    Returns
    -------
    str
        ``"<mode>:"`` followed by 64 hex digits.
    """
    if mode not in get_args(DigestMode):
        raise StoreError(f"mode is {mode!r}; expected one of {list(get_args(DigestMode))}")
    root = Path(path)
    if not root.exists():
        raise StoreError(f"{root}: cannot digest a path that does not exist")
    h = hashlib.sha256()
    if root.is_file():
        files = [root]
        names = [root.name]
    else:
        files = sorted(p for p in root.rglob("*") if p.is_file())
        names = [p.relative_to(root).as_posix() for p in files]
    try:
        for name, file in zip(names, files, strict=True):
            h.update(os.fsencode(name) + b"\0")  # a name that is not UTF-8 too
            _file_digest(file, mode, h)
    except OSError as exc:
        raise StoreError(f"{root}: cannot digest: {exc}") from exc
    return f"{mode}:{h.hexdigest()}"


def digest_frame_source(path: str | os.PathLike[str], *, mode: DigestMode = "stat") -> str:
    """A digest of a frame source: a folder of frames, a video, or a ``.mraw`` with its header.

    For a ``.mraw`` the ``.cihx``/``.cih`` beside it (same stem) is hashed whole, in every
    mode: it holds the frame rate, bit depth and size that decide how the frames decode.
    """
    source = Path(path)
    parts = [digest_path(source, mode=mode)]
    if source.is_file() and source.suffix.lower() == ".mraw":
        for suffix in SIDECAR_SUFFIXES:
            sidecar = source.with_suffix(suffix)
            if sidecar.is_file():
                parts.append(digest_path(sidecar, mode="content"))
    return parts[0] if len(parts) == 1 else f"{mode}:{digest_value(parts)}"


# -- code version ---------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``fragtrack.__version__``, plus ``+git.<describe>`` when the code runs from a git tree.

    The git part (``git describe --always --dirty --tags``) is left out where git or the
    repository is missing (installed wheels, containers).
    """
    from fragtrack import __version__

    here = Path(__file__).resolve().parent
    try:
        described = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return __version__
    text = described.stdout.strip()
    if described.returncode != 0 or not text:
        return __version__
    return f"{__version__}+git.{text}"


def stage_code_version(func: Any) -> str:
    """The code version of a stage: the package version and a hash of its module's source.

    Editing the module that defines ``func`` changes the version (and so the cache keys of
    that stage only); editing another module does not. Changes in what the module calls
    elsewhere are not seen: bump ``fragtrack.__version__`` for those.
    """
    from fragtrack import __version__

    module = inspect.getmodule(func)
    if module is not None:
        return f"{__version__}+src.{_module_source_digest(module.__name__)}"
    try:
        source = inspect.getsource(func)
    except (OSError, TypeError):
        source = getattr(func, "__qualname__", repr(func))
    return f"{__version__}+src.{hashlib.sha256(source.encode()).hexdigest()[:16]}"


@functools.lru_cache(maxsize=256)
def _module_source_digest(module_name: str) -> str:
    # Read once per process: the code that runs is the code imported, even if the file is
    # edited later (and a per-fragment task then costs no file read).
    module = sys.modules[module_name]
    try:
        source = inspect.getsource(module)
    except (OSError, TypeError):
        source = module_name
    return hashlib.sha256(source.encode()).hexdigest()[:16]


# -- entries --------------------------------------------------------------------------------


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _check_stage(stage: str) -> str:
    if not isinstance(stage, str) or not stage or not all(c.isalnum() or c in "_-" for c in stage):
        raise StoreError(f"stage name {stage!r} must be letters, digits, '_' or '-'")
    return stage


def _check_fragment(fragment_id: int | None) -> int | None:
    if fragment_id is None:
        return None
    if isinstance(fragment_id, bool) or not isinstance(fragment_id, int | np.integer):
        raise StoreError(f"fragment id {fragment_id!r} is not an integer")
    if fragment_id < 0:
        raise StoreError(f"fragment id {fragment_id} is negative")
    return int(fragment_id)


def entry_key(experiment_id: str, stage: str, fragment_id: int | None = None) -> str:
    """The store key of the manifest entry of ``stage`` (for one fragment, when given)."""
    check_experiment_id(experiment_id)
    _check_stage(stage)
    fragment_id = _check_fragment(fragment_id)
    if fragment_id is None:
        return f"{experiment_id}/manifest/{stage}.json"
    return f"{experiment_id}/manifest/{stage}/fragment-{fragment_id}.json"


@dataclass(frozen=True)
class ManifestEntry:
    """One stage's (or one fragment's stage's) record.

    Times are ISO-8601 UTC strings; ``duration_s`` is wall-clock seconds. ``outputs`` maps each
    written store key to the SHA-256 of its bytes; ``input_digests`` maps input names to
    digests. ``source`` is where the stage read its input (the experiment folder).
    """

    experiment_id: str
    stage: str
    fragment_id: int | None = None
    status: Status = "pending"
    started_at: str | None = None
    ended_at: str | None = None
    duration_s: float | None = None
    error: str | None = None
    traceback: str | None = None
    code_version: str = ""
    config: dict[str, Any] = field(default_factory=dict)
    input_digests: dict[str, str] = field(default_factory=dict)
    outputs: dict[str, str] = field(default_factory=dict)
    cache_key: str | None = None
    source: str | None = None
    worker: str | None = None
    problems: tuple[str, ...] = ()
    """What the stage found wrong but worked around (skipped frames, one-view detections, a
    turning fragment without SfM...): the library's warnings while it ran."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "problems", tuple(str(p) for p in self.problems))
        check_experiment_id(self.experiment_id)
        _check_stage(self.stage)
        _check_fragment(self.fragment_id)
        if self.status not in STATUSES:
            raise StoreError(f"status {self.status!r} is not one of {list(STATUSES)}")

    @property
    def key(self) -> str:
        """Where this entry lives in the store."""
        return entry_key(self.experiment_id, self.stage, self.fragment_id)

    def to_dict(self) -> dict[str, Any]:
        return {"manifest_version": MANIFEST_VERSION, **_plain(dataclasses.asdict(self))}

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "<manifest entry>") -> ManifestEntry:
        """Build an entry from :meth:`to_dict`'s mapping; :class:`StoreError` names ``source``."""
        if not isinstance(data, dict):
            raise StoreError(f"{source}: is {type(data).__name__}; expected a JSON object")
        data = dict(data)
        version = data.pop("manifest_version", MANIFEST_VERSION)
        if version != MANIFEST_VERSION:
            raise StoreError(f"{source}: manifest_version {version}; expected {MANIFEST_VERSION}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise StoreError(f"{source}: unknown keys {unknown}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise StoreError(f"{source}: {exc}") from exc


def write_entry(store: ArtifactStore, entry: ManifestEntry) -> str:
    """Write ``entry`` to its own key, atomically; returns the key."""
    store.write_json(entry.key, entry.to_dict())
    return entry.key


def read_entry(
    store: ArtifactStore, experiment_id: str, stage: str, fragment_id: int | None = None
) -> ManifestEntry | None:
    """The entry of ``stage`` (and fragment), or None when that stage never recorded."""
    key = entry_key(experiment_id, stage, fragment_id)
    try:
        data = store.read_json(key)
    except ArtifactNotFoundError:
        return None
    return ManifestEntry.from_dict(data, source=store.url_of(key))


def fresh_entry(
    store: ArtifactStore,
    experiment_id: str,
    stage: str,
    fragment_id: int | None,
    key: str,
) -> ManifestEntry | None:
    """The entry if it completed with cache key ``key`` and every output it recorded is
    still stored with the digest it recorded.

    This is the cache check: a stage whose entry is fresh need not run again; a deleted or
    changed output makes it stale (:meth:`ArtifactStore.stored_digest`).
    """
    entry = read_entry(store, experiment_id, stage, fragment_id)
    if entry is None or entry.status != "completed" or entry.cache_key != key:
        return None
    return entry if outputs_intact(store, entry.outputs, experiment_id) else None


def outputs_intact(store: ArtifactStore, outputs: Mapping[str, str], experiment_id: str) -> bool:
    """Whether every key of ``outputs`` is stored with its recorded SHA-256."""
    if len(outputs) > _LOOKUPS_BEFORE_LISTING:  # one listing, not a request per output
        stored = set(store.list(experiment_id))
        if any(key not in stored for key in outputs):
            return False
    try:
        return all(store.stored_digest(key) == digest for key, digest in outputs.items())
    except ArtifactNotFoundError:
        return False


@dataclass(frozen=True)
class Manifest:
    """The merged entries of one experiment."""

    experiment_id: str
    entries: tuple[ManifestEntry, ...]

    def entry(self, stage: str, fragment_id: int | None = None) -> ManifestEntry | None:
        for entry in self.entries:
            if entry.stage == stage and entry.fragment_id == fragment_id:
                return entry
        return None

    @property
    def stages(self) -> tuple[ManifestEntry, ...]:
        """The experiment-level entries (no fragment), in start order."""
        return tuple(e for e in self.entries if e.fragment_id is None)

    def fragments(self, stage: str | None = None) -> tuple[ManifestEntry, ...]:
        """The per-fragment entries (of ``stage`` when given)."""
        return tuple(
            e
            for e in self.entries
            if e.fragment_id is not None and (stage is None or e.stage == stage)
        )

    def failed(self) -> tuple[ManifestEntry, ...]:
        """Every entry whose status is ``failed``."""
        return tuple(e for e in self.entries if e.status == "failed")

    @property
    def status(self) -> ExperimentStatus:
        """``failed`` if an experiment-level entry failed, ``running`` if any runs,
        ``pending`` if any waits or there are none, ``partial`` if only fragments failed,
        else ``completed``."""
        if any(e.status == "failed" for e in self.stages):
            return "failed"
        statuses = {e.status for e in self.entries}
        for status in ("running", "pending"):
            if status in statuses:
                return status  # type: ignore[return-value]
        if "failed" in statuses:
            return "partial"
        return "completed" if statuses else "pending"

    @property
    def problems(self) -> tuple[str, ...]:
        """Every entry's problems, stage by stage (a fragment's prefixed with its id)."""
        lines = []
        for entry in self.entries:
            where = "" if entry.fragment_id is None else f"fragment {entry.fragment_id}: "
            lines.extend(f"{where}{problem}" for problem in entry.problems)
        return tuple(lines)

    @property
    def source(self) -> str | None:
        """The experiment folder that the stages read (from the first entry that says)."""
        for entry in self.entries:
            if entry.source:
                return entry.source
        return None

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``manifest.json``: status, code versions, stages, fragments per stage."""
        fragments: dict[str, dict[str, Any]] = {}
        for entry in self.fragments():
            fragments.setdefault(entry.stage, {})[str(entry.fragment_id)] = entry.to_dict()
        return {
            "manifest_version": MANIFEST_VERSION,
            "experiment_id": self.experiment_id,
            "status": self.status,
            "source": self.source,
            "code_versions": sorted({e.code_version for e in self.entries if e.code_version}),
            "stages": {entry.stage: entry.to_dict() for entry in self.stages},
            "fragments": fragments,
            "problems": list(self.problems),
        }


def _sort_key(entry: ManifestEntry) -> tuple[str, str, int]:
    return (
        entry.started_at or "~",
        entry.stage,
        -1 if entry.fragment_id is None else entry.fragment_id,
    )


def read_manifest(store: ArtifactStore, experiment_id: str) -> Manifest:
    """Merge every entry of ``experiment_id`` (an experiment with none gives an empty one)."""
    prefix = store.experiment(experiment_id).manifest_entries
    entries = []
    for key in store.list(prefix):
        if not key.endswith(".json"):
            continue
        try:
            data = store.read_json(key)
        except ArtifactNotFoundError:  # removed between list and read
            continue
        entries.append(ManifestEntry.from_dict(data, source=store.url_of(key)))
    return Manifest(experiment_id, tuple(sorted(entries, key=_sort_key)))


def write_manifest_snapshot(store: ArtifactStore, experiment_id: str) -> Manifest:
    """Merge the entries and write them to ``<experiment_id>/manifest.json``; returns them."""
    manifest = read_manifest(store, experiment_id)
    store.write_json(store.experiment(experiment_id).manifest, manifest.to_dict())
    return manifest


def prune_entries(
    store: ArtifactStore, experiment_id: str, keep: set[tuple[str, int | None]]
) -> list[ManifestEntry]:
    """Remove the entries of ``experiment_id`` whose (stage, fragment) is not in ``keep``:
    units an earlier run had and this one does not (a fragment no longer tracked, a chunk of
    another chunk size), so that their old status no longer counts. Returns them."""
    removed = []
    for entry in read_manifest(store, experiment_id).entries:
        if (entry.stage, entry.fragment_id) not in keep:
            store.delete(entry.key)
            removed.append(entry)
    return removed


def experiments_in_store(store: ArtifactStore) -> list[str]:
    """The ids of every experiment that has manifest entries in ``store``, sorted."""
    ids = set()
    for key in store.list():
        parts = key.split("/")
        if len(parts) >= 3 and parts[1] == "manifest":
            ids.add(parts[0])
    return sorted(ids)


# -- recording a run ------------------------------------------------------------------------


class StageRecorder:
    """Collects what a running stage wrote; handed out by :func:`record_stage`."""

    def __init__(self, store: ArtifactStore) -> None:
        self._store = store
        self.outputs: dict[str, str] = {}
        self.problems: list[str] = []

    def output(self, key: str, digest: str | None = None) -> None:
        """Record that the stage wrote ``key`` (its digest is read back when not given)."""
        self.outputs[key] = digest if digest is not None else self._store.digest(key)

    def outputs_from(self, keys: Sequence[str] | Mapping[str, str]) -> None:
        """Record several outputs: keys, or keys with their digests."""
        if isinstance(keys, Mapping):
            for key, digest in keys.items():
                self.output(key, digest)
        else:
            for key in keys:
                self.output(key)


@contextmanager
def record_stage(
    store: ArtifactStore,
    experiment_id: str,
    stage: str,
    *,
    fragment_id: int | None = None,
    config: Any = None,
    input_digests: Mapping[str, str] | None = None,
    cache_key: str | None = None,
    code_version_text: str | None = None,
    source: str | None = None,
) -> Iterator[StageRecorder]:
    """Record a stage run in the manifest: ``running`` now, then ``completed`` or ``failed``.

    On an exception the entry gets status ``failed``, the error (``Type: message``) and the
    traceback, and the exception propagates. The finished entry is readable with
    :func:`read_entry`.
    """
    started = _now()
    clock = time.perf_counter()
    base = ManifestEntry(
        experiment_id=experiment_id,
        stage=stage,
        fragment_id=_check_fragment(fragment_id),
        status="running",
        started_at=started,
        code_version=code_version_text or code_version(),
        config=_plain(config) if config is not None else {},
        input_digests=dict(input_digests or {}),
        cache_key=cache_key,
        source=source,
        worker=f"{socket.gethostname()}:{os.getpid()}",
    )
    write_entry(store, base)
    recorder = StageRecorder(store)
    try:
        yield recorder
    except BaseException as exc:
        failed = dataclasses.replace(
            base,
            status="failed",
            ended_at=_now(),
            duration_s=time.perf_counter() - clock,
            error=f"{type(exc).__name__}: {exc}",
            traceback=traceback.format_exc(),
            outputs=dict(recorder.outputs),
            problems=tuple(recorder.problems),
        )
        write_entry(store, failed)
        raise
    write_entry(
        store,
        dataclasses.replace(
            base,
            status="completed",
            ended_at=_now(),
            duration_s=time.perf_counter() - clock,
            outputs=dict(recorder.outputs),
            problems=tuple(recorder.problems),
        ),
    )


def mark_entry(
    store: ArtifactStore,
    experiment_id: str,
    stage: str,
    status: Status,
    *,
    fragment_id: int | None = None,
    error: str | None = None,
    source: str | None = None,
) -> ManifestEntry:
    """Write an entry with ``status`` and no run (e.g. ``skipped``, or ``failed`` before a
    stage could start because its experiment did not open)."""
    now = _now()
    entry = ManifestEntry(
        experiment_id=experiment_id,
        stage=stage,
        fragment_id=_check_fragment(fragment_id),
        status=status,
        started_at=now,
        ended_at=now,
        duration_s=0.0,
        error=error,
        code_version=code_version(),
        source=source,
        worker=f"{socket.gethostname()}:{os.getpid()}",
    )
    write_entry(store, entry)
    return entry
