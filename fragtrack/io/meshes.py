"""Fragment meshes as binary glTF (GLB) in glTF's frame, and one experiment's animated scene.

fragtrack works in millimetres in the rig frame (camera 0's frame: X right, **Y down**, Z along
the viewing direction). glTF is metres, **+Y up**, right-handed, and a viewer looks along -Z.
:func:`mesh_to_glb` therefore writes ``x_gltf = gltf_from_rig @ x_rig``: a half turn about X
(``(x, y, z) → (x, -y, -z)``, a rotation, so handedness is kept) and a scale of 1/1000, so a
viewer's default view is camera 0's, upright. The inverse (``rig_from_gltf``, a 4×4 in row
order) sits in the scene's, node's and mesh's extras, and :func:`mesh_from_glb` applies it to
give back the rig-frame mesh in mm (older files without it were written in rig axes, metres).
The extras (glTF's place for application data) also carry the fragment id (= track id), the
experiment id, the method that made the mesh and any caller-given keys. Nodes and meshes are
named ``<experiment_id>/fragment-<track_id>``.

:func:`scene_to_glb` places every fragment of an experiment at its position at one reference
frame and adds an animation with one translation channel per fragment along its track, played
at :data:`PLAYBACK_FPS` recorded frames per second (slow motion: a recording lasts milliseconds).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from fragtrack import __version__
from fragtrack.errors import InputError
from fragtrack.io.atomic import write_bytes_atomic
from fragtrack.io.glb import (
    ARRAY_BUFFER,
    ELEMENT_ARRAY_BUFFER,
    GlbBuilder,
    accessor_array,
    read_glb,
)

GLB_UNITS = "m"
SCALE_FROM_MM = 1e-3
PLAYBACK_FPS = 30.0
"""Recorded frames shown per second of the scene's animation."""
ROTATION_GLTF_FROM_RIG = np.diag([1.0, -1.0, -1.0])
"""Rig axes (Y down, Z away from camera 0) to glTF's (Y up, Z towards the viewer)."""
GLTF_FRAME = (
    "glTF: metres, +Y up, right-handed; x_gltf = diag(1, -1, -1) x_rig / 1000, rig frame = "
    "camera 0's frame (X right, Y down, Z along its viewing direction, mm)"
)


def gltf_from_rig() -> np.ndarray:
    """The 4×4 that maps rig-frame millimetres to glTF metres."""
    matrix = np.eye(4)
    matrix[:3, :3] = ROTATION_GLTF_FROM_RIG * SCALE_FROM_MM
    return matrix


def rig_from_gltf() -> np.ndarray:
    """The 4×4 that maps glTF metres back to rig-frame millimetres."""
    return np.linalg.inv(gltf_from_rig())


def fragment_name(experiment_id: str, fragment_id: int) -> str:
    """The node and mesh name of a fragment, e.g. ``exp-001/fragment-3``."""
    return f"{experiment_id}/fragment-{int(fragment_id)}"


def _check_mesh(mesh: trimesh.Trimesh) -> None:
    if not isinstance(mesh, trimesh.Trimesh):
        raise InputError(f"is {type(mesh).__name__}", field="mesh", expected="a trimesh.Trimesh")
    if len(mesh.faces) == 0:
        raise InputError("has no faces", field="mesh", expected="a closed mesh")


def _check_experiment(experiment_id: str) -> None:
    if not experiment_id or not isinstance(experiment_id, str):
        raise InputError(f"is {experiment_id!r}", field="experiment_id", expected="a string")


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None  # JSON has no NaN
    return value


def _frame_extras() -> dict[str, Any]:
    return {
        "units": GLB_UNITS,
        "source_units": "mm",
        "scale_from_mm": SCALE_FROM_MM,
        "rig_from_gltf": rig_from_gltf().reshape(-1).tolist(),
        "frame_of_reference": GLTF_FRAME,
    }


def _to_gltf(points_mm: np.ndarray) -> np.ndarray:
    return np.asarray(points_mm, dtype=np.float64) @ (ROTATION_GLTF_FROM_RIG * SCALE_FROM_MM).T


def _add_mesh(
    builder: GlbBuilder,
    mesh_mm: trimesh.Trimesh,
    name: str,
    extras: dict,
    vertex_grey: np.ndarray | None = None,
) -> dict:
    """The glTF mesh of ``mesh_mm`` (object frame, mm) with its data in ``builder``; with
    ``vertex_grey`` ((N,) in [0, 1]) its vertices carry that grey as ``COLOR_0`` and the
    primitive uses material 0 (:data:`TEXTURED_MATERIAL`)."""
    positions = builder.add(_to_gltf(mesh_mm.vertices), "VEC3", target=ARRAY_BUFFER, bounds=True)
    indices = builder.add(
        np.asarray(mesh_mm.faces, dtype=np.int64).reshape(-1),
        "SCALAR",
        target=ELEMENT_ARRAY_BUFFER,
    )
    primitive: dict[str, Any] = {
        "attributes": {"POSITION": positions},
        "indices": indices,
        "mode": 4,
    }
    if vertex_grey is not None:
        grey = np.asarray(vertex_grey, dtype=np.float64)
        if grey.shape != (len(mesh_mm.vertices),) or not np.all((grey >= 0) & (grey <= 1)):
            raise InputError(
                f"has shape {grey.shape}", field="vertex_grey", expected="(N,) values in [0, 1]"
            )
        colours = np.repeat(grey[:, None], 3, axis=1)
        primitive["attributes"]["COLOR_0"] = builder.add(colours, "VEC3", target=ARRAY_BUFFER)
        primitive["material"] = 0
    return {"name": name, "primitives": [primitive], "extras": extras}


TEXTURED_MATERIAL = {
    "name": "surface grey from the SfM images",
    "pbrMetallicRoughness": {
        "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
        "metallicFactor": 0.0,
        "roughnessFactor": 1.0,
    },
}
"""The material of a mesh with vertex colours: white, so the colours show as they are."""


def _asset(extras: Mapping[str, Any]) -> dict[str, Any]:
    return {"version": "2.0", "generator": f"fragtrack {__version__}", "extras": dict(extras)}


def mesh_to_glb(
    mesh_mm: trimesh.Trimesh,
    *,
    fragment_id: int,
    experiment_id: str,
    method: str,
    extras: Mapping[str, Any] | None = None,
    vertex_grey: np.ndarray | None = None,
) -> bytes:
    """GLB bytes of a mesh given in rig-frame millimetres (written in glTF's frame, metres).

    Parameters
    ----------
    mesh_mm : trimesh.Trimesh
        The mesh, vertices in mm, rig axes.
    fragment_id : int
        Track id of the fragment.
    experiment_id : str
    method : str
        How the mesh was made (e.g. ``"visual_hull_cones"``).
    extras : mapping, optional
        More JSON-serializable keys for the file's extras.
    vertex_grey : (N,) ndarray, optional
        Per-vertex grey in [0, 1] (the surface seen in the images), written as ``COLOR_0``.

    Returns
    -------
    bytes
    """
    _check_mesh(mesh_mm)
    _check_experiment(experiment_id)
    info: dict[str, Any] = {**_plain(dict(extras or {}))}
    info.update(
        fragment_id=int(fragment_id),
        experiment_id=experiment_id,
        method=str(method),
        **_frame_extras(),
    )
    name = fragment_name(experiment_id, fragment_id)
    builder = GlbBuilder()
    document = {
        "asset": _asset(_frame_extras()),
        "scene": 0,
        "scenes": [{"name": experiment_id, "nodes": [0], "extras": info}],
        "nodes": [{"name": name, "mesh": 0, "extras": info}],
        "meshes": [_add_mesh(builder, mesh_mm, name, info, vertex_grey)],
    }
    if vertex_grey is not None:
        document["materials"] = [TEXTURED_MATERIAL]
    return builder.to_bytes(document)


def mesh_from_glb(data: bytes) -> tuple[trimesh.Trimesh, dict[str, Any]]:
    """Read a fragtrack GLB: the mesh in rig-frame millimetres and the file's extras.

    Raises
    ------
    InputError
        If the bytes are not a GLB with one mesh, or lack fragtrack's unit extras.
    """
    document, binary = read_glb(data)
    meshes = document.get("meshes", [])
    if len(meshes) != 1:
        raise InputError(f"holds {len(meshes)} meshes", field="data", expected="one mesh")
    scenes = document.get("scenes") or [{}]
    extras = dict(scenes[int(document.get("scene", 0))].get("extras") or {})
    extras.pop("name", None)
    scale = extras.get("scale_from_mm")
    if extras.get("units") != GLB_UNITS or not scale:
        raise InputError(
            "lacks the fragtrack unit extras", field="data", expected="units 'm', scale_from_mm"
        )
    primitive = meshes[0]["primitives"][0]
    try:
        vertices = accessor_array(document, binary, primitive["attributes"]["POSITION"])
        faces = accessor_array(document, binary, primitive["indices"]).reshape(-1, 3)
    except (KeyError, IndexError, ValueError) as exc:
        raise InputError(f"is not a readable GLB: {exc}", field="data") from exc
    vertices = vertices.astype(np.float64)
    if "rig_from_gltf" in extras:
        matrix = np.asarray(extras["rig_from_gltf"], dtype=np.float64).reshape(4, 4)
        vertices = vertices @ matrix[:3, :3].T + matrix[:3, 3]
    else:  # written before the glTF frame: rig axes in metres
        vertices = vertices / float(scale)
    mesh_mm = trimesh.Trimesh(vertices=vertices, faces=faces.astype(np.int64), process=False)
    return mesh_mm, extras


@dataclass(frozen=True, eq=False)
class SceneFragment:
    """One fragment of a scene: its mesh in its object frame and where that frame goes.

    Parameters
    ----------
    fragment_id : int
        Track id.
    mesh_mm : trimesh.Trimesh
        The mesh in the object frame (mm): ``x_rig = x_object + position`` in each frame.
    frames : (n,) int array
        The frames of the track, increasing.
    positions_mm : (n, 3) array
        The object frame's origin in the rig frame at those frames (finite).
    """

    fragment_id: int
    mesh_mm: trimesh.Trimesh
    frames: np.ndarray
    positions_mm: np.ndarray

    def __post_init__(self) -> None:
        _check_mesh(self.mesh_mm)
        frames = np.asarray(self.frames, dtype=np.int64)
        positions = np.asarray(self.positions_mm, dtype=np.float64)
        if len(frames) == 0 or positions.shape != (len(frames), 3):
            raise InputError(
                f"has {len(frames)} frames and positions of shape {positions.shape}",
                field=f"fragment {self.fragment_id}",
                expected="one finite position per frame, at least one frame",
            )
        if np.any(np.diff(frames) <= 0) or not np.all(np.isfinite(positions)):
            raise InputError(
                "has frames out of order or positions not finite",
                field=f"fragment {self.fragment_id}",
                expected="increasing frames, finite positions",
            )
        object.__setattr__(self, "frames", frames)
        object.__setattr__(self, "positions_mm", positions)

    def position_at(self, frame: int) -> np.ndarray:
        """The position at ``frame``, or at the nearest tracked frame."""
        return self.positions_mm[int(np.argmin(np.abs(self.frames - frame)))]


def scene_reference_frame(fragments: Sequence[SceneFragment]) -> int:
    """The earliest frame at which the most fragments are tracked."""
    frames, counts = np.unique(np.concatenate([f.frames for f in fragments]), return_counts=True)
    return int(frames[int(np.argmax(counts))])


def scene_to_glb(
    fragments: Sequence[SceneFragment],
    *,
    experiment_id: str,
    fps: float,
    reference_frame: int | None = None,
    extras: Mapping[str, Any] | None = None,
) -> bytes:
    """GLB of an experiment's fragments at ``reference_frame``, animated along their tracks.

    Parameters
    ----------
    fragments : sequence of SceneFragment
        At least one.
    experiment_id : str
    fps : float
        The recording's frame rate (the extras give each key's recorded time).
    reference_frame : int, optional
        Where the nodes stand without animation; by default :func:`scene_reference_frame`.
    extras : mapping, optional
        More keys for the scene's extras.
    """
    _check_experiment(experiment_id)
    if not fragments:
        raise InputError("is empty", field="fragments", expected="at least one fragment")
    reference = scene_reference_frame(fragments) if reference_frame is None else reference_frame
    first = int(min(int(f.frames[0]) for f in fragments))
    builder = GlbBuilder()
    nodes, meshes, channels, samplers = [], [], [], []
    for index, fragment in enumerate(fragments):
        name = fragment_name(experiment_id, fragment.fragment_id)
        info = {"fragment_id": int(fragment.fragment_id), "experiment_id": experiment_id}
        meshes.append(_add_mesh(builder, fragment.mesh_mm, name, info))
        node_info = {
            **info,
            **_frame_extras(),
            "rig_position_mm": fragment.position_at(reference).tolist(),
        }
        nodes.append(
            {
                "name": name,
                "mesh": index,
                "translation": _to_gltf(fragment.position_at(reference)).tolist(),
                "extras": node_info,
            }
        )
        times = (fragment.frames - first) / PLAYBACK_FPS
        if len(times) == 1:  # a sampler needs an increasing input: hold the one position
            times = np.array([times[0], times[0] + 1.0 / PLAYBACK_FPS])
            positions = np.repeat(fragment.positions_mm, 2, axis=0)
        else:
            positions = fragment.positions_mm
        samplers.append(
            {
                "input": builder.add(times, "SCALAR", bounds=True),
                "output": builder.add(_to_gltf(positions), "VEC3"),
                "interpolation": "LINEAR",
            }
        )
        channels.append({"sampler": index, "target": {"node": index, "path": "translation"}})
    scene_info = {
        **_plain(dict(extras or {})),
        "experiment_id": experiment_id,
        "reference_frame": int(reference),
        "first_frame": first,
        "fps": float(fps),
        "animation_frames_per_second": PLAYBACK_FPS,
        "animation_time": "(frame - first_frame) / animation_frames_per_second; recorded time "
        "t_s = frame / fps",
        **_frame_extras(),
    }
    document = {
        "asset": _asset(_frame_extras()),
        "scene": 0,
        "scenes": [{"name": experiment_id, "nodes": list(range(len(nodes))), "extras": scene_info}],
        "nodes": nodes,
        "meshes": meshes,
        "animations": [
            {"name": f"{experiment_id}/tracks", "channels": channels, "samplers": samplers}
        ],
    }
    return builder.to_bytes(document)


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
