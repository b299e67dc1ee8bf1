"""What one experiment's exports are made of, read from the store, and the files of a format.

:func:`experiment_files` reads the tables, the experiment's description and (for COLMAP) its
rig file, hands them to the format's writer and returns the files by relative path. A file
that cannot be made (a missing table, an unreadable rig, a broken mesh) is reported with its
name and reason, and the experiment's other files are still made.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from fragtrack.errors import FragtrackError
from fragtrack.exports.coco import coco_document, default_file_name
from fragtrack.exports.colmap import colmap_model, sfm_model
from fragtrack.exports.dltdv import dltdv_files
from fragtrack.exports.mesh_files import MESH_FORMATS, mesh_file
from fragtrack.exports.tables_csv import table_csv
from fragtrack.io.meshes import mesh_from_glb
from fragtrack.io.rigfile import read_rig
from fragtrack.io.store import TABLE_NAMES, ArtifactStore, ExperimentKeys
from fragtrack.schema import SFM_POSES

FORMATS = ("csv", "dltdv", "coco", "colmap", *MESH_FORMATS)
_NUMBERED = re.compile(r"^(.*?)(\d+)(\.[A-Za-z0-9]+)$")
_ERRORS = (FragtrackError, KeyError, ValueError, TypeError, IndexError, OSError)


@dataclass
class ExperimentFiles:
    """The files made for one experiment (relative path → bytes) and those that failed
    (relative path → why)."""

    experiment_id: str
    files: dict[str, bytes] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)


class _Source:
    """The experiment's artifacts, each read once and only when a writer needs it."""

    def __init__(self, store: ArtifactStore, experiment_id: str) -> None:
        self.store = store
        self.keys = ExperimentKeys(experiment_id)
        self.experiment_id = experiment_id
        self._tables: dict[str, pd.DataFrame] = {}
        self._summary: dict[str, Any] | None = None

    def table(self, name: str) -> pd.DataFrame:
        if name not in self._tables:
            self._tables[name] = self.store.read_table(self.keys.table(name))
        return self._tables[name]

    def summary(self) -> dict[str, Any]:
        if self._summary is None:
            self._summary = self.store.read_json(self.keys.summary)
        return self._summary

    def cameras(self) -> dict[str, dict[str, Any]]:
        return {str(camera["id"]): camera for camera in self.summary()["cameras"]}

    def pair(self) -> tuple[str, str]:
        """The cameras of ``detection_id_a`` and ``_b``, from the points (else the order of
        the experiment's cameras)."""
        points = self.table("points")
        if len(points):
            return str(points["camera_id_a"].iloc[0]), str(points["camera_id_b"].iloc[0])
        ids = list(self.cameras())
        return ids[0], ids[1] if len(ids) > 1 else ids[0]

    def file_name(self) -> Callable[[str, int], str]:
        """``(camera_id, frame) -> name`` of the recorded image where the frames are numbered
        image files, else :func:`default_file_name`."""
        patterns = {}
        for camera_id, camera in self.cameras().items():
            match = _NUMBERED.match(str(camera.get("first_file") or ""))
            first = int(camera.get("first_frame", -1))
            if camera.get("kind") == "images" and match and int(match.group(2)) == first:
                patterns[camera_id] = (match.group(1), len(match.group(2)), match.group(3))

        def name(camera_id: str, frame: int) -> str:
            if camera_id not in patterns:
                return default_file_name(camera_id, frame)
            stem, width, suffix = patterns[camera_id]
            return f"{camera_id}/{stem}{int(frame):0{width}d}{suffix}"

        return name


def _stored_tables(source: _Source) -> dict[str, str]:
    """CSV name → store key of every table the experiment holds (the tracker's own tracks
    too), its stage intermediates left out."""
    stored = set(source.store.list(source.experiment_id))
    found = {
        f"{name}.csv": source.keys.table(name)
        for name in TABLE_NAMES
        if source.keys.table(name) in stored
    }
    if source.keys.tracked in stored:
        found["tracking-tracks.csv"] = source.keys.tracked
    return found


def _csv_files(source: _Source) -> dict[str, Callable[[], bytes]]:
    return {
        name: (lambda key=key: table_csv(source.store.read_table(key)))
        for name, key in _stored_tables(source).items()
    }


def _dltdv(source: _Source) -> dict[str, bytes]:
    cameras = source.cameras()
    return dltdv_files(
        source.table("tracks"),
        source.table("detections"),
        source.pair(),
        {camera_id: int(camera["height"]) for camera_id, camera in cameras.items()},
        frames=tuple(source.summary()["frame_range"]),
        prefix=f"{source.experiment_id}-",
    )


def _coco(source: _Source) -> bytes:
    document = coco_document(
        source.table("detections"),
        source.table("tracks"),
        {cid: (int(c["width"]), int(c["height"])) for cid, c in source.cameras().items()},
        camera_ids=source.pair(),
        experiment_id=source.experiment_id,
        file_name=source.file_name(),
    )
    return (json.dumps(document, allow_nan=False) + "\n").encode("utf-8")


def _colmap(source: _Source) -> dict[str, bytes]:
    rig = read_rig(source.summary()["calibration"])
    model = colmap_model(
        rig,
        source.table("detections"),
        source.table("tracks"),
        source.table("points"),
        camera_ids=source.pair(),
        file_name=source.file_name(),
    )
    files = {f"rig/{name}": text.encode("utf-8") for name, text in model.items()}
    cameras = {camera.camera_id: camera for camera in rig.cameras}
    prefix = f"{source.experiment_id}/sfm/"
    for key in source.store.list(prefix.rstrip("/")):
        stem = key.removeprefix(prefix).removesuffix(".parquet")
        if not (key.endswith(".parquet") and stem.isdigit()):
            continue
        poses = source.store.read_table(key, SFM_POSES)
        mesh, _ = mesh_from_glb(source.store.read_bytes(source.keys.mesh(int(stem))))
        fragment = sfm_model(
            cameras[str(poses["camera_id"].iloc[0])],
            poses,
            np.asarray(mesh.vertices),
            file_name=source.file_name(),
        )
        files.update(
            {f"fragment-{stem}/{name}": text.encode("utf-8") for name, text in fragment.items()}
        )
    return files


def _mesh_files(source: _Source, file_format: str) -> dict[str, Callable[[], bytes]]:
    prefix = f"{source.experiment_id}/meshes/"
    makers = {}
    for key in source.store.list(prefix.rstrip("/")):
        stem = key.removeprefix(prefix).removesuffix(".glb")
        if key.endswith(".glb") and stem.isdigit():
            makers[f"fragment-{stem}.{file_format}"] = lambda key=key: mesh_file(
                mesh_from_glb(source.store.read_bytes(key))[0], file_format
            )
    return makers


def experiment_files(store: ArtifactStore, experiment_id: str, file_format: str) -> ExperimentFiles:
    """Every file of ``file_format`` (one of :data:`FORMATS`) for one experiment."""
    source = _Source(store, experiment_id)
    result = ExperimentFiles(experiment_id)
    groups: dict[str, tuple[str, Callable[[], dict[str, bytes]]]] = {
        "dltdv": (f"{experiment_id}-xypts.csv, -xyzpts.csv, -offsets.csv", lambda: _dltdv(source)),
        "colmap": ("rig/cameras.txt, images.txt, points3D.txt", lambda: _colmap(source)),
    }
    try:
        if file_format == "csv":
            singles = _csv_files(source)
        elif file_format in MESH_FORMATS:
            singles = _mesh_files(source, file_format)
        elif file_format == "coco":
            singles = {"instances.json": lambda: _coco(source)}
        else:
            singles = {}
    except _ERRORS as exc:
        result.failures["."] = f"cannot list the experiment's artifacts: {exc}"
        return result
    for name, make in singles.items():
        try:
            result.files[name] = make()
        except _ERRORS as exc:
            result.failures[name] = str(exc)
    if file_format in groups:
        names, make_all = groups[file_format]
        try:
            result.files.update(make_all())
        except _ERRORS as exc:
            result.failures[names] = str(exc)
    return result
