"""Self-describing Parquet tables with the schema version in the file metadata, written atomically.

The encoding lives in :func:`table_to_bytes` and :func:`table_from_bytes`, so that the local
functions here and the artifact store (:mod:`fragtrack.io.store`, any fsspec URL) share one
convention: the conformed columns, plus ``{"table": name, "schema_version": n, ...}`` under the
``fragtrack`` key of the Parquet key-value metadata. A reader without fragtrack (DuckDB, pandas,
R's arrow) finds what each column holds in its Arrow field metadata (``description`` and, where
the column has one, ``unit``, both from :mod:`fragtrack.schema`), and in the table's metadata the
frame rate (when the rows carry ``frame`` and ``t_s``, or the caller gives it) and the frames of
reference of the coordinates (:data:`RIG_FRAME`, :data:`PIXEL_CONVENTION`). The descriptions
and units are also under ``columns`` of the ``fragtrack`` key, for readers that drop Arrow's field
metadata (DuckDB: ``parquet_kv_metadata``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from fragtrack.errors import SchemaError
from fragtrack.io.atomic import write_bytes_atomic
from fragtrack.schema import ALL_SCHEMAS, Column, TableSchema, conform

METADATA_KEY = b"fragtrack"
RIG_FRAME = (
    "rig frame: camera 0's frame unless the calibration names another; right-handed, X right, "
    "Y down, Z along camera 0's viewing direction; millimetres"
)
PIXEL_CONVENTION = "OpenCV: (0, 0) at the centre of the top-left pixel, u right, v down"
_FPS_RTOL = 1e-6
_UNIT_SUFFIXES = (
    ("_g_cm3", "g/cm3"),
    ("_mm_s2", "mm/s2"),
    ("_mm_s", "mm/s"),
    ("_rad_s", "rad/s"),
    ("_mm3", "mm3"),
    ("_mm2", "mm2"),
    ("_mm", "mm"),
    ("_px", "px"),
    ("_deg", "deg"),
    ("_s", "s"),
    ("_g", "g"),
    ("_j", "J"),
)
_UNIT_OF = {"t_s": "s", "mean_intensity": "DN", "contrast": "DN"}


def column_unit(column: Column) -> str:
    """The unit of a column as its name says it (``x_mm`` → ``mm``; ``""`` when it has none).

    Names carry their units by the project's convention; pixel boxes (``bbox_*``) and recorded
    values (``DN``) are the exceptions that say theirs in the description only.
    """
    if column.name in _UNIT_OF:
        return _UNIT_OF[column.name]
    if column.name.startswith("bbox_"):
        return "px"
    for suffix, unit in _UNIT_SUFFIXES:
        if column.name.endswith(suffix):
            return unit
    return ""


def column_description(schema: TableSchema, name: str) -> str:
    """What column ``name`` of ``schema`` holds; a column listed without one (the y and z of
    an x) is described by the nearest column before it that has one."""
    index = schema.names.index(name)
    for column in reversed(schema.columns[: index + 1]):
        if column.description:
            if column.name == name:
                return column.description
            return f"as {column.name}: {column.description}"
    return ""


def _fps_of(frame: pd.DataFrame) -> float | None:
    """The frame rate the rows' ``frame`` and ``t_s`` agree on (None: no rows say, or they
    disagree)."""
    if "frame" not in frame.columns or "t_s" not in frame.columns:
        return None
    frames = frame["frame"].to_numpy(dtype=float)
    times = frame["t_s"].to_numpy(dtype=float)
    useful = np.isfinite(times) & (times != 0.0) & (frames != 0.0)
    if not useful.any():
        return None
    rates = frames[useful] / times[useful]
    fps = float(np.median(rates))
    if fps <= 0.0 or not np.allclose(rates, fps, rtol=_FPS_RTOL):
        return None
    return fps


def _column_info(schema: TableSchema) -> dict[str, dict[str, str]]:
    """Per column its description and (where it has one) its unit."""
    info = {}
    for column in schema.columns:
        entry = {"description": column_description(schema, column.name)}
        unit = column_unit(column)
        if unit:
            entry["unit"] = unit
        info[column.name] = entry
    return info


def table_to_bytes(frame: pd.DataFrame, schema: TableSchema, *, fps: float | None = None) -> bytes:
    """Conform ``frame`` to ``schema`` and encode it as self-describing Parquet bytes.

    Parameters
    ----------
    frame : DataFrame
        The rows.
    schema : TableSchema
        Their columns; each column's description and unit go into its field metadata.
    fps : float, optional
        The recording's frame rate; by default the one the rows' ``frame`` and ``t_s`` give.
    """
    conformed = conform(frame, schema)
    table = pa.Table.from_pandas(conformed, preserve_index=False)
    info: dict[str, object] = {"table": schema.name, "schema_version": schema.version}
    rate = fps if fps is not None else _fps_of(conformed)
    if rate is not None:
        info["fps"] = float(rate)
    if any(name.endswith("_mm") for name in schema.names):
        info["frame_of_reference"] = RIG_FRAME
    if any(name.endswith("_px") for name in schema.names):
        info["pixel_convention"] = PIXEL_CONVENTION
    columns = _column_info(schema)
    info["columns"] = columns
    metadata = dict(table.schema.metadata or {})
    metadata[METADATA_KEY] = json.dumps(info).encode()
    fields = [
        field.with_metadata(
            {key.encode(): value.encode() for key, value in columns[field.name].items()}
        )
        for field in table.schema
    ]
    described = pa.schema(fields, metadata=metadata)
    table = pa.Table.from_arrays(table.columns, schema=described)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


def table_from_bytes(
    data: bytes, schema: TableSchema | None = None, *, source: str = "<bytes>"
) -> pd.DataFrame:
    """Decode Parquet bytes written by :func:`table_to_bytes` and check them against the schema.

    Parameters
    ----------
    data : bytes
        The Parquet file's content.
    schema : TableSchema, optional
        The expected schema; by default the one named in the file's metadata.
    source : str
        Where the bytes came from (a path or store URL), named in error messages.
    """
    try:
        table = pq.read_table(pa.BufferReader(data))
    except (pa.ArrowInvalid, OSError) as exc:
        raise SchemaError(f"is not a readable Parquet file: {exc}", path=source) from exc
    info = json.loads((table.schema.metadata or {}).get(METADATA_KEY, b"{}"))
    if schema is None:
        name = info.get("table")
        if name not in ALL_SCHEMAS:
            raise SchemaError(
                f"names no known table ({name!r})", path=source, field="metadata.fragtrack.table"
            )
        schema = ALL_SCHEMAS[name]
    version = info.get("schema_version")
    if version is not None and version != schema.version:
        raise SchemaError(
            f"has schema version {version}",
            path=source,
            field="metadata.fragtrack.schema_version",
            expected=str(schema.version),
        )
    return conform(table.to_pandas(), schema, source=source)


def write_table(
    path: str | os.PathLike[str],
    frame: pd.DataFrame,
    schema: TableSchema,
    *,
    fps: float | None = None,
) -> Path:
    """Conform ``frame`` to ``schema`` and write it as Parquet at ``path`` (atomic); ``fps``
    as in :func:`table_to_bytes`."""
    write_bytes_atomic(path, table_to_bytes(frame, schema, fps=fps))
    return Path(path)


def read_table(path: str | os.PathLike[str], schema: TableSchema | None = None) -> pd.DataFrame:
    """Read a Parquet table written by :func:`write_table` and check it against its schema.

    Parameters
    ----------
    path : path
        The Parquet file.
    schema : TableSchema, optional
        The expected schema; by default the one named in the file's metadata.
    """
    path = Path(path)
    if not path.is_file():
        raise SchemaError("file not found", path=path)
    return table_from_bytes(path.read_bytes(), schema, source=str(path))
