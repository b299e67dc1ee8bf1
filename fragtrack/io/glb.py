"""The binary glTF 2.0 container (GLB): accessors into one buffer, a JSON document, the bytes.

:class:`GlbBuilder` knows the container only (chunks, alignment, buffer views, accessors with
their bounds); what the nodes, meshes and animations mean is :mod:`fragtrack.io.meshes`' job.
The layout follows the glTF 2.0 specification: a 12-byte header (``glTF``, version 2, length),
a JSON chunk padded with spaces and a BIN chunk padded with zeros, both to 4 bytes.
"""

from __future__ import annotations

import json
import struct
from typing import Any, Literal

import numpy as np

from fragtrack.errors import InputError

GLB_MAGIC = b"glTF"
GLB_VERSION = 2
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
FLOAT = 5126
UNSIGNED_INT = 5125
ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963
_COMPONENTS = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}
AccessorType = Literal["SCALAR", "VEC3", "VEC4"]


def _pad(data: bytes, fill: bytes) -> bytes:
    return data + fill * (-len(data) % 4)


class GlbBuilder:
    """Collects typed arrays into one binary buffer and writes the GLB around a document."""

    def __init__(self) -> None:
        self._binary = bytearray()
        self._views: list[dict[str, Any]] = []
        self._accessors: list[dict[str, Any]] = []

    def add(
        self,
        values: np.ndarray,
        kind: AccessorType,
        *,
        target: int | None = None,
        bounds: bool = False,
    ) -> int:
        """Append ``values`` (float32, or uint32 indices) as a buffer view and an accessor.

        Parameters
        ----------
        values : ndarray
            ``(n,)`` for SCALAR, ``(n, 3)`` for VEC3; floats are stored as float32, integers
            as uint32.
        kind : {"SCALAR", "VEC3", "VEC4"}
        target : int, optional
            The buffer view's target (:data:`ARRAY_BUFFER` for vertex data,
            :data:`ELEMENT_ARRAY_BUFFER` for indices); None for animation data.
        bounds : bool
            Record ``min`` and ``max`` (required for positions and animation inputs).

        Returns
        -------
        int
            The accessor's index.
        """
        array = np.asarray(values)
        width = _COMPONENTS[kind]
        if array.ndim != (1 if width == 1 else 2) or (width > 1 and array.shape[1] != width):
            raise InputError(f"has shape {array.shape}", field="values", expected=kind)
        if len(array) == 0:
            raise InputError("is empty", field="values", expected="at least one element")
        if np.issubdtype(array.dtype, np.integer):
            stored, component = array.astype("<u4"), UNSIGNED_INT
        else:
            stored, component = array.astype("<f4"), FLOAT
            if not np.all(np.isfinite(stored)):
                raise InputError("holds NaN or infinity", field="values", expected="finite")
        view: dict[str, Any] = {
            "buffer": 0,
            "byteOffset": len(self._binary),
            "byteLength": stored.nbytes,
        }
        if target is not None:
            view["target"] = target
        self._binary += _pad(stored.tobytes(), b"\0")
        self._views.append(view)
        accessor: dict[str, Any] = {
            "bufferView": len(self._views) - 1,
            "componentType": component,
            "count": len(stored),
            "type": kind,
        }
        if bounds:
            flat = stored.reshape(len(stored), width)
            accessor["min"] = [_number(v) for v in flat.min(axis=0)]
            accessor["max"] = [_number(v) for v in flat.max(axis=0)]
        self._accessors.append(accessor)
        return len(self._accessors) - 1

    def to_bytes(self, document: dict[str, Any]) -> bytes:
        """The GLB of ``document`` (asset, scenes, nodes, meshes, ...) with this buffer."""
        tree = dict(document)
        tree["accessors"] = self._accessors
        tree["bufferViews"] = self._views
        tree["buffers"] = [{"byteLength": len(self._binary)}]
        text = json.dumps(tree, separators=(",", ":"), allow_nan=False).encode("utf-8")
        body = _pad(text, b" ")
        binary = bytes(self._binary)
        length = 12 + 8 + len(body) + 8 + len(binary)
        return b"".join(
            (
                struct.pack("<4sII", GLB_MAGIC, GLB_VERSION, length),
                struct.pack("<II", len(body), CHUNK_JSON),
                body,
                struct.pack("<II", len(binary), CHUNK_BIN),
                binary,
            )
        )


def _number(value: np.generic) -> float | int:
    return int(value) if np.issubdtype(type(value), np.integer) else float(value)


def read_glb(data: bytes) -> tuple[dict[str, Any], bytes]:
    """The JSON document and the BIN chunk of GLB bytes.

    Raises
    ------
    InputError
        If the bytes are not a GLB 2.0 container.
    """
    data = bytes(data)
    if len(data) < 20 or data[:4] != GLB_MAGIC:
        raise InputError("is not a readable GLB: no glTF header", field="data")
    _, version, length = struct.unpack("<4sII", data[:12])
    if version != GLB_VERSION or length > len(data):
        raise InputError(f"is not a readable GLB: version {version}, length {length}", field="data")
    size, kind = struct.unpack("<II", data[12:20])
    if kind != CHUNK_JSON:
        raise InputError("is not a readable GLB: no JSON chunk", field="data")
    try:
        document = json.loads(data[20 : 20 + size])
    except ValueError as exc:
        raise InputError(f"is not a readable GLB: {exc}", field="data") from exc
    offset = 20 + size
    binary = b""
    if offset + 8 <= length:
        bin_size, bin_kind = struct.unpack("<II", data[offset : offset + 8])
        if bin_kind == CHUNK_BIN:
            binary = data[offset + 8 : offset + 8 + bin_size]
    return document, binary


def accessor_array(document: dict[str, Any], binary: bytes, index: int) -> np.ndarray:
    """The values of accessor ``index`` (float32 or unsigned integers, tightly packed)."""
    accessor = document["accessors"][index]
    view = document["bufferViews"][accessor["bufferView"]]
    dtypes = {FLOAT: "<f4", UNSIGNED_INT: "<u4", 5123: "<u2", 5121: "u1"}
    dtype = np.dtype(dtypes[accessor["componentType"]])
    width = _COMPONENTS.get(accessor["type"], 1)
    start = int(view.get("byteOffset", 0)) + int(accessor.get("byteOffset", 0))
    stride = int(view.get("byteStride", 0))
    count = int(accessor["count"])
    if stride and stride != dtype.itemsize * width:
        raise InputError("has interleaved vertex data", field="data", expected="packed arrays")
    values = np.frombuffer(binary, dtype=dtype, count=count * width, offset=start)
    return values.reshape(count, width) if width > 1 else values
