from __future__ import annotations

import dataclasses

import pandas as pd
import pyarrow.parquet as pq
import pytest

from fragtrack.errors import SchemaError
from fragtrack.io.tables import read_table, write_table
from fragtrack.schema import GT_FRAGMENTS, TRACKS, conform, empty


def _fragments() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "experiment_id": ["e1", "e1"],
            "fragment_id": [1, 2],
            "shape_kind": ["rock", "voronoi_cell"],
            "volume_mm3": [1200.0, 350.5],
            "surface_area_mm2": [600.0, 260.0],
            "density_g_cm3": [2.6, 2.4],
            "mass_g": [3.12, 0.8412],
            "equivalent_diameter_mm": [13.2, 8.7],
            "spin_rad_s": [0.0, 3.0],
            "mesh_file": ["meshes/fragment_1.ply", "meshes/fragment_2.ply"],
        }
    )


def test_parquet_round_trip_keeps_schema_version(tmp_path):
    path = write_table(tmp_path / "fragments.parquet", _fragments(), GT_FRAGMENTS)
    metadata = pq.read_schema(path).metadata[b"fragtrack"]
    assert b'"schema_version": 1' in metadata
    back = read_table(path)  # the schema is found from the file's metadata
    pd.testing.assert_frame_equal(back, conform(_fragments(), GT_FRAGMENTS))


def test_schema_errors_name_table_and_column(tmp_path):
    with pytest.raises(SchemaError, match=r"missing columns \['mesh_file'\]"):
        conform(_fragments().drop(columns="mesh_file"), GT_FRAGMENTS)
    bad = _fragments().assign(volume_mm3=["a lot", "1"])
    with pytest.raises(SchemaError, match="volume_mm3"):
        conform(bad, GT_FRAGMENTS, source="fragments.parquet")
    with pytest.raises(SchemaError, match="unexpected columns"):
        conform(_fragments().assign(colour="grey"), GT_FRAGMENTS)


def test_empty_table_has_the_columns(tmp_path):
    frame = empty(GT_FRAGMENTS)
    assert list(frame.columns) == GT_FRAGMENTS.names
    path = write_table(tmp_path / "empty.parquet", frame, GT_FRAGMENTS)
    assert len(read_table(path, GT_FRAGMENTS)) == 0


def test_unreadable_parquet(tmp_path):
    path = tmp_path / "broken.parquet"
    path.write_bytes(b"not parquet")
    with pytest.raises(SchemaError, match=r"broken\.parquet"):
        read_table(path, GT_FRAGMENTS)


def test_a_file_of_an_older_table_version_is_refused_by_name(tmp_path):
    old_tracks = dataclasses.replace(TRACKS, version=TRACKS.version - 1)
    path = write_table(tmp_path / "tracks.parquet", empty(TRACKS), old_tracks)
    with pytest.raises(SchemaError, match=f"schema version {TRACKS.version - 1}") as info:
        read_table(path, TRACKS)
    assert "tracks.parquet" in str(info.value) and "schema_version" in str(info.value)
