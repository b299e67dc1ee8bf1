"""Manifest entries, digests and cache keys."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fragtrack import __version__
from fragtrack.errors import StoreError
from fragtrack.io import manifest as mf
from fragtrack.io.manifest import (
    ManifestEntry,
    cache_key,
    code_version,
    digest_frame_source,
    digest_path,
    digest_table,
    experiments_in_store,
    fresh_entry,
    mark_entry,
    read_entry,
    read_manifest,
    record_stage,
    stage_code_version,
    write_manifest_snapshot,
)
from fragtrack.io.store import ArtifactStore


@pytest.fixture(params=["local", "memory"])
def store(request, tmp_path) -> ArtifactStore:
    if request.param == "local":
        return ArtifactStore(tmp_path / "store")
    return ArtifactStore(f"memory://manifest-{os.getpid()}-{id(request)}")


def _failing_stage() -> None:
    raise ValueError("camera cam1 has no frames")


def test_record_stage_completed_and_failed(store):
    with record_stage(
        store,
        "exp-1",
        "validate",
        config={"frames": (0, 9)},
        input_digests={"experiment": "stat:abc"},
        cache_key="k1",
        source="/archive/exp-1",
    ) as rec:
        running = read_entry(store, "exp-1", "validate")
        assert running is not None and running.status == "running"
        digest = store.write_json("exp-1/experiment.json", {"id": "exp-1"})
        rec.output("exp-1/experiment.json", digest)
    done = read_entry(store, "exp-1", "validate")
    assert done is not None
    assert done.status == "completed"
    assert done.outputs == {"exp-1/experiment.json": store.digest("exp-1/experiment.json")}
    assert done.config == {"frames": [0, 9]}
    assert done.input_digests == {"experiment": "stat:abc"}
    assert done.code_version.startswith(__version__)
    assert done.duration_s is not None and done.duration_s >= 0
    assert done.started_at is not None and done.ended_at is not None
    assert done.started_at <= done.ended_at
    assert done.error is None and done.traceback is None

    with (
        pytest.raises(ValueError, match="no frames"),
        record_stage(store, "exp-1", "segment", fragment_id=None),
    ):
        _failing_stage()
    failed = read_entry(store, "exp-1", "segment")
    assert failed is not None and failed.status == "failed"
    assert failed.error == "ValueError: camera cam1 has no frames"
    assert "_failing_stage" in (failed.traceback or "")

    manifest = read_manifest(store, "exp-1")
    assert [e.stage for e in manifest.stages] == ["validate", "segment"]
    assert manifest.status == "failed"
    assert [e.stage for e in manifest.failed()] == ["segment"]
    assert manifest.source == "/archive/exp-1"
    snapshot = write_manifest_snapshot(store, "exp-1")
    on_disk = store.read_json("exp-1/manifest.json")
    assert on_disk == snapshot.to_dict()
    assert on_disk["stages"]["segment"]["status"] == "failed"
    assert experiments_in_store(store) == ["exp-1"]


def test_per_fragment_entries_merge(store):
    for fragment in (3, 1, 2):
        with record_stage(store, "exp-2", "reconstruct", fragment_id=fragment):
            pass
    mark_entry(store, "exp-2", "reconstruct", "skipped", fragment_id=4, error="too small")
    manifest = read_manifest(store, "exp-2")
    assert sorted(e.fragment_id for e in manifest.fragments("reconstruct")) == [1, 2, 3, 4]
    assert manifest.entry("reconstruct", 4).status == "skipped"
    assert manifest.status == "completed"  # skipped fragments do not fail an experiment
    assert manifest.to_dict()["fragments"]["reconstruct"]["4"]["error"] == "too small"
    assert store.exists("exp-2/manifest/reconstruct/fragment-3.json")


def test_fresh_entry_needs_same_key_and_outputs(store):
    with record_stage(store, "exp-3", "track", cache_key="k") as rec:
        rec.output("exp-3/tracks.parquet", store.write_bytes("exp-3/tracks.parquet", b"t"))
    assert fresh_entry(store, "exp-3", "track", None, "k") is not None
    assert fresh_entry(store, "exp-3", "track", None, "other") is None
    assert fresh_entry(store, "exp-3", "match", None, "k") is None
    store.delete("exp-3/tracks.parquet")
    assert fresh_entry(store, "exp-3", "track", None, "k") is None


def test_fresh_entry_with_many_outputs_lists_once(store):
    keys = [f"exp-4/meshes/{i}.glb" for i in range(12)]
    with record_stage(store, "exp-4", "reconstruct", cache_key="k") as rec:
        for key in keys:
            rec.output(key, store.write_bytes(key, key.encode()))
    assert fresh_entry(store, "exp-4", "reconstruct", None, "k") is not None
    store.delete(keys[7])
    assert fresh_entry(store, "exp-4", "reconstruct", None, "k") is None


def test_entries_are_checked():
    with pytest.raises(StoreError, match="status"):
        ManifestEntry("e", "s", status="done")  # type: ignore[arg-type]
    with pytest.raises(StoreError, match="stage name"):
        ManifestEntry("e", "s/1")
    with pytest.raises(StoreError, match="fragment id"):
        ManifestEntry("e", "s", fragment_id=-1)
    with pytest.raises(StoreError, match="unknown keys"):
        ManifestEntry.from_dict({"experiment_id": "e", "stage": "s", "colour": 1})
    entry = ManifestEntry("e", "s", fragment_id=2, config={"a": (1, 2)})
    assert ManifestEntry.from_dict(entry.to_dict()) == ManifestEntry(
        "e", "s", fragment_id=2, config={"a": [1, 2]}
    )


def test_cache_key_depends_on_each_part_only():
    base = cache_key("track", "0.1+src.a", {"gate_mm": 5.0, "max_gap": 3}, {"points": "d1"})
    same = cache_key("track", "0.1+src.a", {"max_gap": 3, "gate_mm": 5.0}, {"points": "d1"})
    assert base == same  # key order does not matter
    variants = [
        cache_key("match", "0.1+src.a", {"gate_mm": 5.0, "max_gap": 3}, {"points": "d1"}),
        cache_key("track", "0.1+src.b", {"gate_mm": 5.0, "max_gap": 3}, {"points": "d1"}),
        cache_key("track", "0.1+src.a", {"gate_mm": 5.5, "max_gap": 3}, {"points": "d1"}),
        cache_key("track", "0.1+src.a", {"gate_mm": 5.0, "max_gap": 3}, {"points": "d2"}),
    ]
    assert len({base, *variants}) == 5
    assert cache_key("s", "v", {"a": np.float64(1.0)}, {}) == cache_key("s", "v", {"a": 1.0}, {})
    with pytest.raises(StoreError, match="cannot put"):
        cache_key("s", "v", {"a": object()}, {})


def test_stage_code_version_follows_the_module_source():
    version = stage_code_version(_failing_stage)
    assert version.startswith(f"{__version__}+src.")
    assert version == stage_code_version(test_entries_are_checked)  # same module
    assert version != stage_code_version(mf.cache_key)  # another module
    assert code_version().startswith(__version__)


def test_digest_table_is_about_content():
    frame = pd.DataFrame({"track_id": [1, 2, 3], "x_mm": [0.5, 1.5, 2.5]})
    assert digest_table(frame) == digest_table(frame.copy())
    assert digest_table(frame) == digest_table(frame.set_index(pd.Index([7, 8, 9])))
    changed = frame.copy()
    changed.loc[1, "x_mm"] = 1.5000001
    assert digest_table(changed) != digest_table(frame)
    assert digest_table(frame.astype({"track_id": "int32"})) != digest_table(frame)
    assert digest_table(frame.rename(columns={"x_mm": "y_mm"})) != digest_table(frame)
    assert digest_table(frame.iloc[::-1]) != digest_table(frame)  # row order is content


def test_digest_path_modes(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for index in range(3):
        (frames / f"frame_{index:04d}.png").write_bytes(bytes([index]) * 100_000)
    stat = digest_path(frames)
    head = digest_path(frames, mode="head")
    content = digest_path(frames, mode="content")
    assert stat.startswith("stat:") and head.startswith("head:") and content.startswith("content:")
    target = frames / "frame_0001.png"
    info = target.stat()
    # a byte past the first 64 KiB, same size, same mtime: only the content mode sees it
    data = bytearray(target.read_bytes())
    data[90_000] ^= 0xFF
    target.write_bytes(bytes(data))
    os.utime(target, ns=(info.st_atime_ns, info.st_mtime_ns))
    assert digest_path(frames) == stat
    assert digest_path(frames, mode="head") == head
    assert digest_path(frames, mode="content") != content
    # a new mtime (a rewrite, a copy without -p): the stat mode reruns, the head mode does not
    os.utime(target, ns=(info.st_atime_ns, info.st_mtime_ns + 10**9))
    assert digest_path(frames) != stat
    assert digest_path(frames, mode="head") == head
    # a renamed frame changes every mode
    target.rename(frames / "frame_0009.png")
    assert digest_path(frames, mode="head") != head
    with pytest.raises(StoreError, match="does not exist"):
        digest_path(tmp_path / "missing")


def test_mraw_digest_reads_its_header(tmp_path):
    mraw = tmp_path / "rec.mraw"
    mraw.write_bytes(b"\x00" * 1000)
    cihx = tmp_path / "rec.cihx"
    cihx.write_text("<cih><recordRate>12500</recordRate></cih>")
    before = digest_frame_source(mraw)
    info = cihx.stat()
    cihx.write_text("<cih><recordRate>25000</recordRate></cih>")  # same length
    os.utime(cihx, ns=(info.st_atime_ns, info.st_mtime_ns))
    assert digest_frame_source(mraw) != before
    assert digest_frame_source(Path(mraw)) == digest_frame_source(str(mraw))
