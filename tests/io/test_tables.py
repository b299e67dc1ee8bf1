from __future__ import annotations

import dataclasses
import json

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


def _tracks(fps: float) -> pd.DataFrame:
    frames = [3, 4, 5]
    rows = {name: [0.0] * 3 for name in TRACKS.names}
    rows.update(
        experiment_id=["e1"] * 3,
        track_id=[1] * 3,
        frame=frames,
        t_s=[f / fps for f in frames],
        status=["measured"] * 3,
        centre_source=["silhouette"] * 3,
        detection_id_a=[0] * 3,
        detection_id_b=[0] * 3,
        x_mm=[1.0, 2.0, 3.5],
    )
    return pd.DataFrame(rows)


def test_duckdb_reads_each_columns_unit_and_description_and_the_fps(tmp_path):
    duckdb = pytest.importorskip("duckdb")
    path = write_table(tmp_path / "tracks.parquet", _tracks(12_500.0), TRACKS)
    rows = duckdb.sql(f"select frame, x_mm from read_parquet('{path}') order by frame").fetchall()
    assert rows == [(3, 1.0), (4, 2.0), (5, 3.5)]
    kv = dict(
        duckdb.sql(
            f"select decode(key), decode(value) from parquet_kv_metadata('{path}')"
        ).fetchall()
    )
    info = json.loads(kv["fragtrack"])
    assert info["table"] == "tracks" and info["schema_version"] == TRACKS.version
    assert info["fps"] == pytest.approx(12_500.0, rel=1e-12)
    assert "Y down" in info["frame_of_reference"]
    names = {
        name for (name,) in duckdb.sql(f"select name from parquet_schema('{path}')").fetchall()
    }
    assert set(TRACKS.names) <= names
    # field metadata as every Arrow reader sees it (DuckDB 1.5 keeps it in the Arrow schema)
    schema = pq.read_schema(path)
    vy = schema.field("vy_smooth_mm_s").metadata
    assert vy[b"unit"] == b"mm/s"
    assert vy[b"description"].startswith(b"as vx_smooth_mm_s: smoothed velocity")
    assert schema.field("t_s").metadata[b"unit"] == b"s"
    assert schema.field("ax_smooth_mm_s2").metadata[b"unit"] == b"mm/s2"
    assert b"unit" not in schema.field("status").metadata
    # DuckDB drops Arrow's field metadata: the same descriptions are in the key-value metadata
    units = dict(
        duckdb.sql(
            f"""select s.name,
              json_extract_string(decode(m.value), '$.columns.' || s.name || '.unit')
            from parquet_schema('{path}') s, parquet_kv_metadata('{path}') m
            where decode(m.key) = 'fragtrack' and s.name != 'schema'"""
        ).fetchall()
    )
    assert units["x_mm"] == "mm" and units["vz_flight_mm_s"] == "mm/s"
    assert units["track_id"] is None
    assert info["columns"]["y_mm"]["description"].startswith("as x_mm: Kalman-filtered")


def test_every_schema_column_gets_a_description_and_units_follow_the_names():
    from fragtrack.io.tables import column_description, column_unit
    from fragtrack.schema import ALL_SCHEMAS, FRAGMENTS

    for schema in ALL_SCHEMAS.values():
        for column in schema.columns:
            assert column_description(schema, column.name), (schema.name, column.name)
    units = {c.name: column_unit(c) for c in FRAGMENTS.columns}
    assert units["density_g_cm3"] == "g/cm3" and units["volume_mm3"] == "mm3"
    assert units["kinetic_energy_j"] == "J" and units["launch_t_s"] == "s"
    assert units["spin_rad_s"] == "rad/s" and units["mass_lo_g"] == "g"
    assert units["status"] == "" and units["track_id"] == ""


def test_fps_is_left_out_when_the_rows_disagree_and_taken_when_given(tmp_path):
    rows = _tracks(1000.0)
    rows.loc[2, "t_s"] = 1.0  # frame 5 at 1 s: no single rate
    path = write_table(tmp_path / "t.parquet", rows, TRACKS)
    assert "fps" not in json.loads(pq.read_schema(path).metadata[b"fragtrack"])
    path = write_table(tmp_path / "g.parquet", _fragments(), GT_FRAGMENTS, fps=500.0)
    assert json.loads(pq.read_schema(path).metadata[b"fragtrack"])["fps"] == 500.0
