"""Parquet tables with the schema version in the file metadata, written atomically."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from fragtrack.errors import SchemaError
from fragtrack.io.atomic import atomic_path
from fragtrack.schema import ALL_SCHEMAS, TableSchema, conform

METADATA_KEY = b"fragtrack"


def write_table(path: str | os.PathLike[str], frame: pd.DataFrame, schema: TableSchema) -> Path:
    """Conform ``frame`` to ``schema`` and write it as Parquet at ``path`` (atomic)."""
    table = pa.Table.from_pandas(conform(frame, schema), preserve_index=False)
    metadata = dict(table.schema.metadata or {})
    metadata[METADATA_KEY] = json.dumps(
        {"table": schema.name, "schema_version": schema.version}
    ).encode()
    table = table.replace_schema_metadata(metadata)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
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
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise SchemaError(f"is not a readable Parquet file: {exc}", path=path) from exc
    info = json.loads((table.schema.metadata or {}).get(METADATA_KEY, b"{}"))
    if schema is None:
        name = info.get("table")
        if name not in ALL_SCHEMAS:
            raise SchemaError(
                f"names no known table ({name!r})", path=path, field="metadata.fragtrack.table"
            )
        schema = ALL_SCHEMAS[name]
    version = info.get("schema_version")
    if version is not None and version != schema.version:
        raise SchemaError(
            f"has schema version {version}",
            path=path,
            field="metadata.fragtrack.schema_version",
            expected=str(schema.version),
        )
    return conform(table.to_pandas(), schema, source=str(path))
