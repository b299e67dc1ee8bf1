"""Writes that survive power loss and races: the file and then its folder are flushed around
the rename; temporaries a killed writer left are removed by the next run; one writer per
experiment (a second run is refused, naming the first; a dead run's lock is broken); two runs
at once on one store leave manifests whose digests match the stored files."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fragtrack.io.store import ArtifactStore
from fragtrack.io.writer_lock import LOCK_NAME, ExperimentLockedError, experiment_lock
from tests.reliability.processes import fragtrack_env, small_archive, start_fragtrack


@pytest.mark.skipif(shutil.which("strace") is None, reason="strace is not installed")
def test_the_file_is_flushed_before_the_rename_and_the_folder_after(tmp_path):
    trace = tmp_path / "trace.txt"
    script = (
        "from fragtrack.io.store import ArtifactStore;"
        f"ArtifactStore({str(tmp_path / 'store')!r}).write_text('exp/report.md', 'x' * 1000)"
    )
    strace = ["strace", "-f", "-e", "trace=openat,fsync,rename", "-o", str(trace)]
    subprocess.run(
        [*strace, sys.executable, "-c", script],
        check=True,
        timeout=120,
    )
    calls = [line.split(None, 1)[1] for line in trace.read_text().splitlines() if " " in line]
    rename = next(i for i, c in enumerate(calls) if c.startswith("rename(") and "report.md" in c)
    fds, flushed = {}, []
    for index, call in enumerate(calls):
        opened = re.match(r'openat\(AT_FDCWD, "([^"]+)", ([^)]*)\) = (\d+)', call)
        if opened:
            fds[opened.group(3)] = (opened.group(1), opened.group(2))
        synced = re.match(r"fsync\((\d+)\)", call)
        if synced:
            flushed.append((*fds[synced.group(1)], index))
    temp = [v for v in flushed if ".report.md." in v[0] and ".tmp" in v[0]]
    folder = [v for v in flushed if v[0].endswith("/store/exp") and "O_DIRECTORY" in v[1]]
    assert temp and temp[0][2] < rename, "the temporary file is not flushed before the rename"
    assert folder and folder[0][2] > rename, "the folder is not flushed after the rename"


def test_a_killed_writers_temporaries_are_removed_by_the_next_run(tmp_path):
    store = ArtifactStore(tmp_path / "store")
    store.write_text("exp-1/report.md", "kept")
    folder = tmp_path / "store" / "exp-1"
    writer = subprocess.Popen(
        [sys.executable, "-c", _SLOW_WRITER, str(folder / "meshes" / "3.glb")],
        stdout=subprocess.PIPE,
    )
    assert writer.stdout.readline().strip() == b"half written"
    writer.send_signal(signal.SIGKILL)  # killed during a large write
    writer.wait(timeout=30)
    (left,) = [p for p in (folder / "meshes").iterdir()]
    assert left.name.startswith(".3.glb.") and ".tmp" in left.name  # nothing removed it
    time.sleep(0.05)
    with experiment_lock(store, "exp-1"):  # what the next run of exp-1 does first
        assert not left.exists()
        newer = folder / ".tracks.parquet.wr1t1ng.tmp.parquet"  # a write of this run
        newer.write_bytes(b"being written")
    assert newer.exists() and store.read_text("exp-1/report.md") == "kept"
    assert not (folder / "meshes" / "3.glb").exists()


_SLOW_WRITER = """
import sys, time
from fragtrack.io.atomic import atomic_path
with atomic_path(sys.argv[1]) as tmp, tmp.open("wb") as file:
    file.write(b"x" * 4_000_000)
    file.flush()
    print("half written", flush=True)
    time.sleep(120)
"""


def test_a_second_writer_is_refused_naming_the_first(tmp_path):
    store = ArtifactStore(tmp_path / "store")
    with experiment_lock(store, "exp-1"):
        held = json.loads((tmp_path / "store" / "exp-1" / LOCK_NAME).read_text())
        assert held["pid"] == os.getpid() and held["host"] == socket.gethostname()
        refused = pytest.raises(ExperimentLockedError, match=rf"another run: pid {os.getpid()} on")
        with refused, experiment_lock(store, "exp-1"):
            pass
        with experiment_lock(store, "exp-2"):  # other experiments are free
            pass
    assert not (tmp_path / "store" / "exp-1" / LOCK_NAME).exists()


def test_the_lock_of_a_dead_run_on_this_host_is_broken(tmp_path):
    store = ArtifactStore(tmp_path / "store")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock = tmp_path / "store" / "exp-1" / LOCK_NAME
    lock.parent.mkdir(parents=True)
    lock.write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname()}))
    with experiment_lock(store, "exp-1"):
        assert json.loads(lock.read_text())["pid"] == os.getpid()
    lock.write_text(json.dumps({"pid": dead.pid, "host": "another-host"}))
    refused = pytest.raises(ExperimentLockedError, match="another-host")  # cannot tell: refused
    with refused, experiment_lock(store, "exp-1"):
        pass


def _digests_match(store: Path) -> list[str]:
    """Every output digest of every manifest entry and snapshot that differs from the file."""
    wrong = []
    for manifest in [*store.glob("*/manifest/**/*.json"), *store.glob("*/manifest.json")]:
        data = json.loads(manifest.read_text())
        entries = [data] if "outputs" in data else []
        entries += list(data.get("stages", {}).values())
        for fragment in data.get("fragments", {}).values():
            entries += list(fragment.values()) if "outputs" not in fragment else [fragment]
        for entry in entries:
            if not isinstance(entry, dict) or entry.get("status") != "completed":
                continue
            for key, digest in entry.get("outputs", {}).items():
                path = store / key
                if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != digest:
                    wrong.append(f"{manifest.relative_to(store)}: {key}")
    return wrong


@pytest.mark.slow
def test_two_runs_at_once_on_one_store_leave_true_manifests(tmp_path):
    archive = small_archive(tmp_path / "archive", experiments=2, seed=11)
    store = tmp_path / "store"
    env = fragtrack_env(tmp_path / "home")
    args = ["run", str(archive), "--store", str(store), "--in-process", "--quiet"]
    runs = [start_fragtrack(args, env, tmp_path / f"run{i}") for i in range(2)]
    codes = [run.wait(timeout=600) for run in runs]
    outs = [(tmp_path / f"run{i}.out").read_text() for i in range(2)]
    for experiment_id in ("exp-000", "exp-001"):
        lines = [
            line for out in outs for line in out.splitlines() if line.startswith(experiment_id)
        ]
        assert any("completed" in line for line in lines), lines
        for line in lines:  # each run completed it or was refused with the other run named
            assert "completed" in line or "being written by another run: pid" in line, line
    assert set(codes) <= {0, 1}
    assert not _digests_match(store)
    assert not list(store.glob("*/" + LOCK_NAME))
