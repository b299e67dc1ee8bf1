"""The artifact store: every result of a run, on any fsspec URL (a local folder by default).

Keys are relative POSIX paths below the store's root. Per experiment (see
:class:`ExperimentKeys`)::

    <experiment_id>/detections.parquet   matches.parquet   points.parquet   tracks.parquet
    <experiment_id>/fragments.parquet
    <experiment_id>/tracking/tracks.parquet   the tracks as the track stage wrote them
                                          (silhouette centres); tracks.parquet is written once,
                                          by the shape stage's merge, with the hull centres
    <experiment_id>/meshes/<track_id>.glb
    <experiment_id>/manifest/...          one JSON entry per stage and fragment (manifest.py)
    <experiment_id>/manifest.json         the merged manifest, a snapshot for people
    <experiment_id>/report.md

Atomic writes
-------------
A reader never sees half an object, whatever the backend:

* local folders (``file://`` or a plain path): write to a hidden temporary name in the same
  folder, then ``os.replace`` it onto the key (:mod:`fragtrack.io.atomic`), atomic on POSIX;
* object stores (``s3://``, ``gs://``, ``az://``, ``memory://``): one PUT of the whole object.
  An object store makes an object visible only once its upload is complete (a multipart upload
  too, at ``CompleteMultipartUpload``), and S3 reads after a write are strongly consistent, so a
  temporary key plus copy would only double the traffic;
* any other fsspec filesystem: write a hidden temporary key beside the target, then move it.

Names starting with ``.`` are reserved for those temporaries: keys may not use them and
:meth:`ArtifactStore.list` never returns them.

For ``s3://`` URLs the endpoint (MinIO, Ceph, a test server) comes from
``storage_options["endpoint_url"]`` or else from the environment variable
``FRAGTRACK_S3_ENDPOINT``; credentials come from the usual AWS variables or
``storage_options``.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import uuid
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fsspec
import numpy as np
import pandas as pd
from fsspec.implementations.local import LocalFileSystem

from fragtrack.errors import StoreError
from fragtrack.io.atomic import write_bytes_atomic
from fragtrack.io.tables import table_from_bytes, table_to_bytes
from fragtrack.schema import TableSchema

ENDPOINT_ENV = "FRAGTRACK_S3_ENDPOINT"
OBJECT_STORE_PROTOCOLS = frozenset({"s3", "s3a", "gs", "gcs", "az", "abfs", "adl", "memory"})
TABLE_NAMES = ("detections", "matches", "points", "tracks", "fragments")

_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
MAX_ID_LENGTH = 100
"""Longest experiment or camera id: a store folder name (file systems allow 255 bytes, and
keys add their own names below it)."""
_LOCAL_DIGESTS: dict[tuple[str, int, int, int], str] = {}


class ArtifactNotFoundError(StoreError, FileNotFoundError):
    """A key that was read does not exist in the store (not a transient error)."""

    def __init__(self, key: str, url: str) -> None:
        self.key = key
        self.url = url
        super().__init__(f"{url}: no artifact '{key}' (was the stage that writes it run?)")


def check_key(key: str) -> str:
    """Return ``key`` if it is a valid store key, else raise :class:`StoreError`.

    A key is a relative POSIX path of non-empty parts, none of which is ``..`` or starts with
    ``.`` (hidden names are the store's temporaries).
    """
    if not isinstance(key, str) or not key:
        raise StoreError(f"key is {key!r}; expected a relative path such as 'exp-1/tracks.parquet'")
    parts = key.split("/")
    if key.startswith("/") or "\\" in key or any(not p or p.startswith(".") for p in parts):
        raise StoreError(
            f"key {key!r} is not a relative POSIX path of visible names "
            "(no leading '/', no empty, '.' or '..' parts, no backslashes)"
        )
    return key


def check_experiment_id(experiment_id: str) -> str:
    """Return ``experiment_id`` if it can name a folder of the store, else raise StoreError."""
    if not _valid_id(experiment_id):
        raise StoreError(
            f"experiment id {experiment_id!r} cannot name a store folder; expected letters, "
            f"digits, '.', '_' or '-', starting with a letter or digit, at most "
            f"{MAX_ID_LENGTH} characters"
        )
    return experiment_id


def _valid_id(value: object) -> bool:
    """An id that names one store folder: the whole of it matches, within the length limit
    (a trailing newline or a 300-character name are refused)."""
    return (
        isinstance(value, str) and len(value) <= MAX_ID_LENGTH and _ID.fullmatch(value) is not None
    )


def sha256_hex(data: bytes) -> str:
    """The SHA-256 of ``data`` as 64 hex digits."""
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class ExperimentKeys:
    """The store keys of one experiment's artifacts (the layout of DESIGN.md)."""

    experiment_id: str

    def __post_init__(self) -> None:
        check_experiment_id(self.experiment_id)

    def table(self, name: str) -> str:
        """The key of table ``name`` (one of :data:`TABLE_NAMES`)."""
        if name not in TABLE_NAMES:
            raise StoreError(f"table {name!r} is not one of {list(TABLE_NAMES)}")
        return f"{self.experiment_id}/{name}.parquet"

    @property
    def detections(self) -> str:
        return self.table("detections")

    @property
    def matches(self) -> str:
        return self.table("matches")

    @property
    def points(self) -> str:
        return self.table("points")

    @property
    def tracks(self) -> str:
        return self.table("tracks")

    @property
    def fragments(self) -> str:
        return self.table("fragments")

    @property
    def tracked(self) -> str:
        """The tracks as the track stage wrote them (silhouette centres), before the shape
        stage's merge writes :attr:`tracks`: each key has one writer, so each manifest entry's
        output digests stay true."""
        return f"{self.experiment_id}/tracking/tracks.parquet"

    def mesh(self, track_id: int) -> str:
        """The key of track ``track_id``'s closed mesh (GLB)."""
        if isinstance(track_id, bool) or not isinstance(track_id, int) or track_id < 0:
            raise StoreError(f"track id {track_id!r} is not a non-negative integer")
        return f"{self.experiment_id}/meshes/{track_id}.glb"

    def segmentation(self, camera_id: str) -> str:
        """The prefix of camera ``camera_id``'s segmentation artifacts (background, chunks)."""
        if not _valid_id(camera_id):
            raise StoreError(
                f"camera id {camera_id!r} cannot name a store folder "
                "(letters, digits, '.', '_' and '-', not starting with '.', '_' or '-')"
            )
        return f"{self.experiment_id}/segmentation/{camera_id}"

    def background(self, camera_id: str) -> str:
        """The key of camera ``camera_id``'s background model (arrays, ``.npz``)."""
        return f"{self.segmentation(camera_id)}/background.npz"

    def detection_chunk(self, camera_id: str, index: int) -> str:
        """The key of the detections of camera ``camera_id``'s frame chunk ``index``."""
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise StoreError(f"chunk index {index!r} is not a non-negative integer")
        return f"{self.segmentation(camera_id)}/chunk-{index:05d}.parquet"

    def chunk_skipped(self, camera_id: str, index: int) -> str:
        """The key of the frames chunk ``index`` of ``camera_id`` could not read (JSON)."""
        return self.detection_chunk(camera_id, index).removesuffix(".parquet") + "-skipped.json"

    @property
    def manifest(self) -> str:
        """The merged manifest snapshot (written from the entries, for people and tools)."""
        return f"{self.experiment_id}/manifest.json"

    @property
    def manifest_entries(self) -> str:
        """The prefix under which each stage and fragment writes its own manifest entry."""
        return f"{self.experiment_id}/manifest"

    @property
    def report(self) -> str:
        return f"{self.experiment_id}/report.md"

    @property
    def summary(self) -> str:
        """The experiment's description as validated (``experiment.json``)."""
        return f"{self.experiment_id}/experiment.json"


def _storage_options(url: str, options: dict[str, Any] | None) -> dict[str, Any]:
    if options is not None and not isinstance(options, dict):
        raise StoreError(f"storage_options is {type(options).__name__}; expected a dict or None")
    result = dict(options or {})
    protocol = fsspec.utils.get_protocol(url)
    endpoint = os.environ.get(ENDPOINT_ENV)
    if protocol in ("s3", "s3a") and endpoint:
        client_kwargs = result.get("client_kwargs") or {}
        if "endpoint_url" not in result and "endpoint_url" not in client_kwargs:
            result["endpoint_url"] = endpoint
    return result


class ArtifactStore:
    """Read and write artifacts under one fsspec URL.

    Parameters
    ----------
    url : str
        A local folder (plain path or ``file://``), ``s3://bucket/prefix``, ``memory://name`` or
        any other fsspec URL. A local folder is created when missing.
    storage_options : dict, optional
        Passed to the fsspec filesystem (for S3: ``endpoint_url``, ``key``, ``secret``,
        ``client_kwargs``...). See the module docstring for ``FRAGTRACK_S3_ENDPOINT``.
    create : bool
        Create a missing local folder (False: a missing folder is a :class:`StoreError`, for
        commands that read an existing store).

    Notes
    -----
    A store pickles as its URL and options, so it can be handed to worker processes. Failures
    of the backend raise :class:`~fragtrack.errors.StoreError` (a missing key raises
    :class:`ArtifactNotFoundError`); the original exception is the ``__cause__``.
    """

    def __init__(
        self,
        url: str | os.PathLike[str],
        *,
        storage_options: dict | None = None,
        create: bool = True,
    ) -> None:
        if isinstance(url, os.PathLike):
            url = os.fspath(url)
        if not isinstance(url, str) or not url.strip():
            raise StoreError(f"store url is {url!r}; expected a folder or an fsspec URL")
        self._given_options = dict(storage_options or {})
        options = _storage_options(url, storage_options)
        try:
            fs, root = fsspec.core.url_to_fs(url, **options)
        except (ValueError, ImportError, OSError, TypeError) as exc:
            raise StoreError(f"cannot open store {url!r}: {exc}") from exc
        self.url = url
        self.fs = fs
        self.protocol = fsspec.utils.get_protocol(url)
        self.local = isinstance(fs, LocalFileSystem)
        self.root = root.rstrip("/") if root not in ("/", "") else root
        if self.local and not create and not Path(self.root).is_dir():
            raise StoreError(
                f"store folder {self.root} does not exist (expected a fragtrack store)"
            )
        if self.local:
            try:
                Path(self.root).mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(f"cannot create store folder {self.root}: {exc}") from exc

    # -- identity --------------------------------------------------------------------------

    def __reduce__(self) -> tuple[Any, ...]:
        return (_reopen, (self.url, self._given_options))

    def __repr__(self) -> str:
        return f"ArtifactStore({self.url!r})"

    @property
    def spec(self) -> dict[str, Any]:
        """``{"url": ..., "storage_options": ...}``: what a worker needs to reopen the store."""
        return {"url": self.url, "storage_options": dict(self._given_options)}

    def path(self, key: str) -> str:
        """The backend path of ``key`` (a local path for local stores)."""
        check_key(key)
        return f"{self.root}/{key}" if self.root not in ("", "/") else f"{self.root}{key}"

    def url_of(self, key: str) -> str:
        """A URL naming ``key`` (``s3://bucket/prefix/key``, or a local path)."""
        path = self.path(key)
        if self.local:
            return path
        return self.fs.unstrip_protocol(path)

    def experiment(self, experiment_id: str) -> ExperimentKeys:
        """The keys of experiment ``experiment_id``'s artifacts."""
        return ExperimentKeys(experiment_id)

    def _forget_listings(self, path: str) -> None:
        # Object-store filesystems cache listings; other processes may have written since.
        if not self.local:
            self.fs.invalidate_cache(path)

    # -- bytes -----------------------------------------------------------------------------

    def write_bytes(self, key: str, data: bytes) -> str:
        """Write ``data`` at ``key`` atomically (see the module docstring).

        Returns
        -------
        str
            The SHA-256 of ``data`` (hex), for manifests.
        """
        path = self.path(key)
        if not isinstance(data, bytes | bytearray | memoryview):
            raise StoreError(f"data for {key!r} is {type(data).__name__}; expected bytes")
        data = bytes(data)
        try:
            if self.local:
                write_bytes_atomic(path, data)
            elif self.protocol in OBJECT_STORE_PROTOCOLS:
                self.fs.pipe_file(path, data)
            else:
                parent, _, name = path.rpartition("/")
                tmp = f"{parent}/.{name}.{uuid.uuid4().hex}.tmp"
                try:
                    self.fs.pipe_file(tmp, data)
                    self.fs.mv(tmp, path)
                finally:
                    if self.fs.exists(tmp):
                        self.fs.rm_file(tmp)
        except StoreError:
            raise
        except Exception as exc:
            raise StoreError(f"{self.url}: cannot write '{key}': {exc}") from exc
        return sha256_hex(data)

    def read_bytes(self, key: str) -> bytes:
        """The bytes stored at ``key``; :class:`ArtifactNotFoundError` when there are none."""
        path = self.path(key)
        try:
            return self.fs.cat_file(path)
        except FileNotFoundError as exc:
            raise ArtifactNotFoundError(key, self.url) from exc
        except IsADirectoryError as exc:
            raise ArtifactNotFoundError(key, self.url) from exc
        except Exception as exc:
            raise StoreError(f"{self.url}: cannot read '{key}': {exc}") from exc

    def exists(self, key: str) -> bool:
        """Whether an artifact (not a folder) is stored at ``key``."""
        path = self.path(key)
        try:
            self._forget_listings(path)
            return bool(self.fs.isfile(path))
        except Exception as exc:
            raise StoreError(f"{self.url}: cannot look up '{key}': {exc}") from exc

    def list(self, prefix: str = "") -> list[str]:
        """The keys at or below ``prefix`` (all keys when empty), sorted, temporaries left out."""
        base = self.root if not prefix else self.path(prefix.rstrip("/"))
        try:
            self._forget_listings(base)
            if not self.fs.exists(base):
                return []
            found = self.fs.find(base)
        except Exception as exc:
            raise StoreError(f"{self.url}: cannot list '{prefix}': {exc}") from exc
        root = self.fs._strip_protocol(self.root).rstrip("/")
        keys = []
        for name in found:
            relative = name[len(root) :].lstrip("/") if name.startswith(root) else name
            if relative and not any(part.startswith(".") for part in relative.split("/")):
                keys.append(relative)
        return sorted(keys)

    def delete(self, key: str) -> None:
        """Remove the artifact at ``key`` (no error when it is absent)."""
        path = self.path(key)
        try:
            if self.fs.isfile(path):
                self.fs.rm_file(path)
        except Exception as exc:
            raise StoreError(f"{self.url}: cannot delete '{key}': {exc}") from exc

    def digest(self, key: str) -> str:
        """The SHA-256 (hex) of the artifact at ``key`` (reads it)."""
        return sha256_hex(self.read_bytes(key))

    def stored_digest(self, key: str) -> str:
        """:meth:`digest`, remembered per process for a local file while its size and
        modification time stay (a cache check reads each output once, not once per check).

        Raises
        ------
        ArtifactNotFoundError
            Nothing is stored at ``key``.
        """
        if not self.local:
            return self.digest(key)
        path = self.path(key)
        try:
            info = os.stat(path)
        except FileNotFoundError as exc:
            raise ArtifactNotFoundError(key, self.url) from exc
        except OSError as exc:
            raise StoreError(f"{self.url}: cannot look up '{key}': {exc}") from exc
        stamp = (path, info.st_size, info.st_mtime_ns, info.st_ino)
        digest = _LOCAL_DIGESTS.get(stamp)
        if digest is None:
            digest = self.digest(key)
            if len(_LOCAL_DIGESTS) > 100_000:
                _LOCAL_DIGESTS.clear()
            _LOCAL_DIGESTS[stamp] = digest
        return digest

    # -- text, JSON, tables ----------------------------------------------------------------

    def write_text(self, key: str, text: str) -> str:
        """Write UTF-8 ``text`` at ``key`` atomically; returns its SHA-256."""
        if not isinstance(text, str):
            raise StoreError(f"text for {key!r} is {type(text).__name__}; expected str")
        return self.write_bytes(key, text.encode("utf-8"))

    def read_text(self, key: str) -> str:
        return self.read_bytes(key).decode("utf-8")

    def write_json(self, key: str, value: Any) -> str:
        """Write ``value`` as indented JSON with sorted keys; returns its SHA-256."""
        try:
            text = json.dumps(value, indent=2, sort_keys=True, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise StoreError(f"value for {key!r} is not plain JSON: {exc}") from exc
        return self.write_text(key, text + "\n")

    def read_json(self, key: str) -> Any:
        text = self.read_text(key)
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise StoreError(f"{self.url_of(key)} is not valid JSON: {exc}") from exc

    def write_table(self, key: str, frame: pd.DataFrame, schema: TableSchema) -> str:
        """Conform ``frame`` to ``schema`` and write it as Parquet (schema version in the
        metadata, as :func:`fragtrack.io.tables.write_table`); returns its SHA-256."""
        return self.write_bytes(key, table_to_bytes(frame, schema))

    def read_table(self, key: str, schema: TableSchema | None = None) -> pd.DataFrame:
        """Read a table written by :meth:`write_table` and check it against its schema."""
        return table_from_bytes(self.read_bytes(key), schema, source=self.url_of(key))

    def write_arrays(self, key: str, arrays: Mapping[str, np.ndarray]) -> str:
        """Write named arrays as an uncompressed ``.npz`` atomically; returns its SHA-256.

        The bytes depend on the arrays only (member times are fixed), so equal arrays give
        equal digests and cache keys downstream stay put when a step is recomputed.
        """
        if not isinstance(arrays, Mapping) or not arrays:
            raise StoreError(f"arrays for {key!r} must be a non-empty mapping of name to array")
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as bundle:
            for name, array in arrays.items():
                if not isinstance(name, str) or not name.isidentifier():
                    raise StoreError(f"array name {name!r} for {key!r} is not an identifier")
                payload = io.BytesIO()
                np.save(payload, np.asarray(array), allow_pickle=False)
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                bundle.writestr(info, payload.getvalue())
        return self.write_bytes(key, buffer.getvalue())

    def read_arrays(self, key: str) -> dict[str, np.ndarray]:
        """The arrays written by :meth:`write_arrays` at ``key``, by name."""
        data = self.read_bytes(key)
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as bundle:
                return {name: bundle[name] for name in bundle.files}
        except (ValueError, OSError, zipfile.BadZipFile) as exc:
            raise StoreError(f"{self.url_of(key)} is not an array bundle (.npz): {exc}") from exc


def _reopen(url: str, storage_options: dict[str, Any]) -> ArtifactStore:
    return ArtifactStore(url, storage_options=storage_options)


def open_store(url: str | os.PathLike[str], storage_options: dict | None = None) -> ArtifactStore:
    """Shorthand for :class:`ArtifactStore` (``url`` may be a path)."""
    return ArtifactStore(url, storage_options=storage_options)
