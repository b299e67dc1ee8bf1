"""Fragment meshes as binary glTF (GLB), with trimesh.

glTF's unit is the **metre**; fragtrack works in millimetres. :func:`mesh_to_glb` therefore
scales the vertices by 1/1000 on writing and :func:`mesh_from_glb` by 1000 on reading, and the
file says so in its extras (``units: "m"``, ``scale_from_mm: 0.001``). The extras (glTF's place
for application data, in the scene and in the mesh) also carry the fragment id (= track id),
the experiment id and the method that made the mesh, plus any caller-given keys (frame of
reference, volumes, ...). A write is atomic: a crash never leaves a half file.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping
from typing import Any

import numpy as np
import trimesh

from fragtrack.errors import InputError
from fragtrack.io.atomic import write_bytes_atomic

GLB_UNITS = "m"
SCALE_FROM_MM = 1e-3
MESH_NAME = "fragment"


def _check_mesh(mesh: trimesh.Trimesh) -> None:
    if not isinstance(mesh, trimesh.Trimesh):
        raise InputError(f"is {type(mesh).__name__}", field="mesh", expected="a trimesh.Trimesh")
    if len(mesh.faces) == 0:
        raise InputError("has no faces", field="mesh", expected="a closed mesh")


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def mesh_to_glb(
    mesh_mm: trimesh.Trimesh,
    *,
    fragment_id: int,
    experiment_id: str,
    method: str,
    extras: Mapping[str, Any] | None = None,
) -> bytes:
    """GLB bytes of a mesh given in millimetres (written in metres).

    Parameters
    ----------
    mesh_mm : trimesh.Trimesh
        The mesh, vertices in mm.
    fragment_id : int
        Track id of the fragment.
    experiment_id : str
    method : str
        How the mesh was made (e.g. ``"visual_hull_cones"``).
    extras : mapping, optional
        More JSON-serializable keys for the file's extras.

    Returns
    -------
    bytes
    """
    _check_mesh(mesh_mm)
    if not experiment_id or not isinstance(experiment_id, str):
        raise InputError(f"is {experiment_id!r}", field="experiment_id", expected="a string")
    info: dict[str, Any] = {**_plain(dict(extras or {}))}
    info.update(
        fragment_id=int(fragment_id),
        experiment_id=experiment_id,
        method=str(method),
        units=GLB_UNITS,
        source_units="mm",
        scale_from_mm=SCALE_FROM_MM,
    )
    mesh_m = trimesh.Trimesh(
        vertices=np.asarray(mesh_mm.vertices, dtype=np.float64) * SCALE_FROM_MM,
        faces=np.asarray(mesh_mm.faces),
        process=False,
    )
    mesh_m.metadata.update(info)
    scene = trimesh.Scene()
    scene.add_geometry(mesh_m, geom_name=MESH_NAME, node_name=MESH_NAME)
    scene.metadata.update(info)
    return trimesh.exchange.gltf.export_glb(scene, include_normals=False)


def mesh_from_glb(data: bytes) -> tuple[trimesh.Trimesh, dict[str, Any]]:
    """Read a fragtrack GLB: the mesh in millimetres and the file's extras.

    Raises
    ------
    InputError
        If the bytes are not a GLB with one mesh, or lack fragtrack's unit extras.
    """
    try:
        scene = trimesh.load(io.BytesIO(bytes(data)), file_type="glb", force="scene", process=False)
    except Exception as exc:  # trimesh raises many kinds on a broken file
        raise InputError(f"is not a readable GLB: {exc}", field="data") from exc
    geometries = list(scene.geometry.values())
    if len(geometries) != 1:
        raise InputError(f"holds {len(geometries)} meshes", field="data", expected="one mesh")
    extras = dict(scene.metadata)
    extras.pop("name", None)
    scale = extras.get("scale_from_mm")
    if extras.get("units") != GLB_UNITS or not scale:
        raise InputError(
            "lacks the fragtrack unit extras", field="data", expected="units 'm', scale_from_mm"
        )
    mesh = geometries[0]
    mesh_mm = trimesh.Trimesh(
        vertices=np.asarray(mesh.vertices, dtype=np.float64) / float(scale),
        faces=np.asarray(mesh.faces),
        process=False,
    )
    return mesh_mm, extras


def write_mesh_glb(
    path: str | os.PathLike[str],
    mesh_mm: trimesh.Trimesh,
    *,
    fragment_id: int,
    experiment_id: str,
    method: str,
    extras: Mapping[str, Any] | None = None,
) -> None:
    """Write :func:`mesh_to_glb`'s bytes to ``path`` atomically."""
    data = mesh_to_glb(
        mesh_mm, fragment_id=fragment_id, experiment_id=experiment_id, method=method, extras=extras
    )
    write_bytes_atomic(path, data)


def read_mesh_glb(path: str | os.PathLike[str]) -> tuple[trimesh.Trimesh, dict[str, Any]]:
    """Read a GLB written by :func:`write_mesh_glb`: the mesh in mm and the extras."""
    try:
        data = open(path, "rb").read()  # noqa: SIM115
    except OSError as exc:
        raise InputError(f"cannot be read: {exc}", path=path) from exc
    try:
        return mesh_from_glb(data)
    except InputError as exc:
        raise InputError(exc.message, path=path, expected=exc.expected) from exc
