"""The artifact store on a local folder, on fsspec's in-memory filesystem and on a real S3 API
(a moto server started here), including atomicity under a killed writer and concurrent
manifest writers on several processes."""

from __future__ import annotations

import hashlib
import json
import pickle
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from concurrent.futures import ProcessPoolExecutor

import pandas as pd
import pyarrow.parquet as pq
import pytest

from fragtrack.errors import SchemaError, StoreError
from fragtrack.io.manifest import read_manifest, record_stage
from fragtrack.io.store import ENDPOINT_ENV, ArtifactNotFoundError, ArtifactStore
from fragtrack.io.tables import read_table, write_table
from fragtrack.schema import GT_FRAGMENTS, conform


def _fragments() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "experiment_id": ["e1", "e1", "e1"],
            "fragment_id": [1, 2, 3],
            "shape_kind": ["rock", "voronoi_cell", "sphere"],
            "volume_mm3": [1200.0, 350.5, 4188.79],
            "surface_area_mm2": [600.0, 260.0, 1256.6],
            "density_g_cm3": [2.6, 2.4, 2.65],
            "mass_g": [3.12, 0.8412, 11.1],
            "equivalent_diameter_mm": [13.2, 8.7, 20.0],
            "spin_rad_s": [0.0, 3.0, 1.5],
            "mesh_file": ["meshes/1.glb", "meshes/2.glb", "meshes/3.glb"],
        }
    )


@pytest.fixture(params=["local", "file-url", "memory", "s3"])
def store(request, tmp_path) -> ArtifactStore:
    if request.param == "local":
        return ArtifactStore(str(tmp_path / "store"))
    if request.param == "file-url":
        return ArtifactStore(f"file://{tmp_path}/store")
    if request.param == "memory":
        return ArtifactStore(f"memory://fragtrack-{uuid.uuid4().hex[:8]}")
    endpoint = request.getfixturevalue("s3_endpoint")
    bucket = request.getfixturevalue("s3_bucket")
    return ArtifactStore(f"s3://{bucket}/runs", storage_options={"endpoint_url": endpoint})


def test_bytes_text_json_round_trip_and_listing(store):
    digest = store.write_bytes("exp-1/meshes/3.glb", b"\x00glb\xff")
    assert digest == hashlib.sha256(b"\x00glb\xff").hexdigest()
    assert store.read_bytes("exp-1/meshes/3.glb") == b"\x00glb\xff"
    assert store.digest("exp-1/meshes/3.glb") == digest
    store.write_text("exp-1/report.md", "# exp-1\n")
    store.write_json("exp-2/manifest/validate.json", {"b": 1, "a": [1.5, None]})
    assert store.read_text("exp-1/report.md") == "# exp-1\n"
    assert store.read_json("exp-2/manifest/validate.json") == {"a": [1.5, None], "b": 1}
    assert store.list() == [
        "exp-1/meshes/3.glb",
        "exp-1/report.md",
        "exp-2/manifest/validate.json",
    ]
    assert store.list("exp-1/meshes") == ["exp-1/meshes/3.glb"]
    assert store.list("exp-9") == []
    assert store.exists("exp-1/report.md")
    assert not store.exists("exp-1")  # a folder is not an artifact
    assert not store.exists("exp-1/detections.parquet")
    # overwriting replaces the whole object
    store.write_bytes("exp-1/meshes/3.glb", b"second")
    assert store.read_bytes("exp-1/meshes/3.glb") == b"second"
    store.delete("exp-1/meshes/3.glb")
    store.delete("exp-1/meshes/3.glb")  # absent: no error
    assert not store.exists("exp-1/meshes/3.glb")
    with pytest.raises(ArtifactNotFoundError, match=r"exp-1/meshes/3\.glb"):
        store.read_bytes("exp-1/meshes/3.glb")
    # a worker process gets the store as URL and options
    clone = pickle.loads(pickle.dumps(store))
    assert clone.read_text("exp-1/report.md") == "# exp-1\n"


def test_tables_keep_the_parquet_schema_convention(store, tmp_path):
    key = store.experiment("e1").fragments
    assert key == "e1/fragments.parquet"
    store.write_table(key, _fragments(), GT_FRAGMENTS)
    back = store.read_table(key)  # the schema is found from the file's metadata
    pd.testing.assert_frame_equal(back, conform(_fragments(), GT_FRAGMENTS))
    # the bytes are exactly what fragtrack.io.tables writes locally: one convention
    local = write_table(tmp_path / "f.parquet", _fragments(), GT_FRAGMENTS)
    assert store.read_bytes(key) == local.read_bytes()
    metadata = pq.read_schema(local).metadata[b"fragtrack"]
    info = json.loads(metadata)
    assert (info["table"], info["schema_version"]) == ("gt_fragments", 1)
    pd.testing.assert_frame_equal(read_table(local), back)
    store.write_bytes("e1/tracks.parquet", b"not parquet")
    with pytest.raises(SchemaError, match="not a readable Parquet"):
        store.read_table("e1/tracks.parquet")


@pytest.mark.parametrize("key", ["", "/abs", "a//b", "a/../b", "a/.hidden", ".tmp", "a\\b", "a/b/"])
def test_bad_keys_are_refused(tmp_path, key):
    store = ArtifactStore(tmp_path)
    with pytest.raises(StoreError, match="key"):
        store.write_bytes(key, b"x")


def test_layout_keys():
    keys = ArtifactStore("memory://layout").experiment("exp-007")
    assert [keys.detections, keys.matches, keys.points, keys.tracks] == [
        "exp-007/detections.parquet",
        "exp-007/matches.parquet",
        "exp-007/points.parquet",
        "exp-007/tracks.parquet",
    ]
    assert keys.mesh(12) == "exp-007/meshes/12.glb"
    assert (keys.manifest, keys.report) == ("exp-007/manifest.json", "exp-007/report.md")
    with pytest.raises(StoreError, match="experiment id"):
        ArtifactStore("memory://layout").experiment("../etc")
    with pytest.raises(StoreError, match="track id"):
        keys.mesh(-1)


def test_s3_endpoint_from_environment(s3_endpoint, s3_bucket, monkeypatch):
    monkeypatch.setenv(ENDPOINT_ENV, s3_endpoint)
    store = ArtifactStore(f"s3://{s3_bucket}/env")
    store.write_text("e/report.md", "via env")
    assert store.url_of("e/report.md") == f"s3://{s3_bucket}/env/e/report.md"
    import s3fs

    raw = s3fs.S3FileSystem(endpoint_url=s3_endpoint, skip_instance_cache=True)
    assert raw.cat_file(f"{s3_bucket}/env/e/report.md") == b"via env"


_KILLED_WRITER = textwrap.dedent(
    """
    import sys
    from fragtrack.io.store import ArtifactStore
    store = ArtifactStore(sys.argv[1])
    size = int(sys.argv[2])
    payloads = [b"A" * size, b"B" * size]
    print("ready", flush=True)
    i = 0
    while True:
        store.write_bytes("e1/points.parquet", payloads[i % 2])
        i += 1
    """
)


def test_killed_writer_never_leaves_a_partial_file(tmp_path):
    """SIGKILL a process that rewrites a 32 MiB artifact in a loop: the key always holds one
    whole payload, and the temporary it may leave is hidden from list()."""
    root = tmp_path / "store"
    size = 32 * 1024 * 1024
    ArtifactStore(root).write_bytes("e1/points.parquet", b"A" * size)
    process = subprocess.Popen(
        [sys.executable, "-c", _KILLED_WRITER, str(root), str(size)], stdout=subprocess.PIPE
    )
    assert process.stdout is not None and process.stdout.readline().strip() == b"ready"
    time.sleep(0.7)  # several writes in flight; where the kill lands does not matter
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=10)
    data = (root / "e1" / "points.parquet").read_bytes()
    assert len(data) == size
    assert data in (b"A" * size, b"B" * size)
    assert ArtifactStore(root).list() == ["e1/points.parquet"]


def _record_fragments(spec: dict, worker: int, count: int) -> int:
    store = ArtifactStore(spec["url"], storage_options=spec["storage_options"])
    for index in range(count):
        fragment = worker * count + index
        with record_stage(store, "exp-1", "reconstruct", fragment_id=fragment) as rec:
            rec.output(
                store.experiment("exp-1").mesh(fragment),
                store.write_bytes(store.experiment("exp-1").mesh(fragment), b"m%d" % fragment),
            )
    return count


@pytest.mark.parametrize("backend", ["local", "s3"])
def test_concurrent_fragment_writers_lose_no_entry(request, tmp_path, backend):
    """Two processes record 2 × 25 fragments of one experiment at once: the merged manifest
    holds all 50, each completed with its own output (no lost update, no lock)."""
    if backend == "local":
        store = ArtifactStore(tmp_path / "store")
    else:
        endpoint = request.getfixturevalue("s3_endpoint")
        bucket = request.getfixturevalue("s3_bucket")
        store = ArtifactStore(f"s3://{bucket}/c", storage_options={"endpoint_url": endpoint})
    count = 25
    with ProcessPoolExecutor(max_workers=2) as pool:
        done = list(pool.map(_record_fragments, [store.spec] * 2, [0, 1], [count] * 2))
    assert done == [count, count]
    manifest = read_manifest(store, "exp-1")
    fragments = manifest.fragments("reconstruct")
    assert sorted(e.fragment_id for e in fragments) == list(range(2 * count))
    assert {e.status for e in fragments} == {"completed"}
    for entry in fragments:
        assert list(entry.outputs) == [f"exp-1/meshes/{entry.fragment_id}.glb"]
    assert len({e.worker for e in fragments}) == 2
    assert manifest.status == "completed"


def test_local_store_is_created_and_bad_urls_are_store_errors(tmp_path):
    ArtifactStore(tmp_path / "a" / "b")
    assert (tmp_path / "a" / "b").is_dir()
    with pytest.raises(StoreError, match="store url"):
        ArtifactStore("  ")
    with pytest.raises(StoreError, match="cannot open store"):
        ArtifactStore("nosuchprotocol-xyz://bucket")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(StoreError, match="cannot create"):
        ArtifactStore(blocker / "sub")
    shutil.rmtree(tmp_path / "a")
