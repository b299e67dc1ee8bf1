"""Parquet tables with the schema version in the file metadata, written atomically.

The encoding lives in :func:`table_to_bytes` and :func:`table_from_bytes`, so that the local
functions here and the artifact store (:mod:`fragtrack.io.store`, any fsspec URL) share one
convention: the conformed columns, plus ``{"table": name, "schema_version": n}`` under the
``fragtrack`` key of the Parquet key-value metadata.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from fragtrack.errors import SchemaError
from fragtrack.io.atomic import write_bytes_atomic
from fragtrack.schema import ALL_SCHEMAS, TableSchema, conform

METADATA_KEY = b"fragtrack"


def table_to_bytes(frame: pd.DataFrame, schema: TableSchema) -> bytes:
    """Conform ``frame`` to ``schema`` and encode it as Parquet bytes with the schema version."""
    table = pa.Table.from_pandas(conform(frame, schema), preserve_index=False)
    metadata = dict(table.schema.metadata or {})
    metadata[METADATA_KEY] = json.dumps(
        {"table": schema.name, "schema_version": schema.version}
    ).encode()
    table = table.replace_schema_metadata(metadata)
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


def write_table(path: str | os.PathLike[str], frame: pd.DataFrame, schema: TableSchema) -> Path:
    """Conform ``frame`` to ``schema`` and write it as Parquet at ``path`` (atomic)."""
    write_bytes_atomic(path, table_to_bytes(frame, schema))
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
