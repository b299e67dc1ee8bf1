"""Fragment meshes as OBJ, PLY or STL (trimesh's writers), in the rig frame, millimetres.

These formats carry no units or frame of reference: a mesh file holds the vertices exactly as
fragtrack has them (rig axes, mm, the fragment's object frame whose origin is the track's
position at the fragment's reference frame). PLY is binary, STL binary, OBJ text.
"""

from __future__ import annotations

import trimesh

from fragtrack.errors import InputError

MESH_FORMATS = ("obj", "ply", "stl")


def mesh_file(mesh_mm: trimesh.Trimesh, file_format: str) -> bytes:
    """The bytes of ``mesh_mm`` in ``file_format`` (one of :data:`MESH_FORMATS`)."""
    if file_format not in MESH_FORMATS:
        raise InputError(f"is {file_format!r}", field="format", expected=str(list(MESH_FORMATS)))
    data = mesh_mm.export(file_type=file_format)
    return data.encode("utf-8") if isinstance(data, str) else bytes(data)
