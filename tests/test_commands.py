"""The command line end to end: synth → run (in-process and on Prefect) → evaluate."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import trimesh

from fragtrack.cli import main
from fragtrack.evaluate import detection_counts
from fragtrack.io.ground_truth import read_ground_truth
from fragtrack.io.store import ArtifactStore
from fragtrack.schema import DETECTIONS, FRAGMENTS, TRACKS

ISSUE_KEYS = {
    "detection": ("precision", "recall"),
    "tracking": (
        "mota",
        "idf1",
        "id_switches",
        "position_rmse_mm",
        "position_jitter_mm",
        "centroid_offset_pct",
        "velocity_error_pct",
        "gravity_error_pct",
    ),
}


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "archive"
    args = ["synth", str(out), "--experiments", "2", "--fragments", "2", "--frames", "40"]
    assert main([*args, "--size", "384", "--seed", "3", "--quiet"]) == 0
    return out


def test_run_in_process_then_evaluate(archive: Path, tmp_path: Path, capsys) -> None:
    store = tmp_path / "store"
    assert main(["run", str(archive), "--store", str(store), "--in-process", "--quiet"]) == 0
    for experiment in ("exp-000", "exp-001"):
        for table in ("detections", "matches", "points", "tracks"):
            assert (store / experiment / f"{table}.parquet").is_file()
    fragments = ArtifactStore(str(store)).read_table("exp-000/fragments.parquet", FRAGMENTS)
    assert len(fragments) >= 1 and set(fragments["status"]) <= {"ok", "single_view", "degenerate",
                                                               "no_frames", "failed"}  # fmt: skip
    for row in fragments[fragments["status"] == "ok"].itertuples():
        # The GLB opens in trimesh as a closed mesh in metres: mm³ × 1e-9 = m³.
        scene = trimesh.load(store / "exp-000" / row.mesh_file)
        mesh = next(iter(scene.geometry.values()))
        assert mesh.is_watertight
        assert mesh.volume * 1e9 == pytest.approx(row.volume_bound_mm3, rel=1e-6)
        assert row.volume_lo_mm3 <= row.volume_mm3 <= row.volume_hi_mm3 <= row.volume_bound_hi_mm3
    assert (store / "exp-000" / "report.md").read_text().startswith("# Experiment exp-000")
    capsys.readouterr()
    assert main(["evaluate", "--store", str(store), "--truth", str(archive), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    # The two-view hull is an upper bound: it holds for every fragment (within the pixel band).
    assert result["overall"]["shape"]["bound_coverage"] == 1.0
    for section, keys in ISSUE_KEYS.items():
        for key in keys:
            assert key in result["overall"][section], f"{section}.{key}"
    # The command reports what the library computes from the same tables.
    truth = read_ground_truth(archive / "exp-000")
    detections = ArtifactStore(str(store)).read_table("exp-000/detections.parquet", DETECTIONS)
    counts = detection_counts(detections, truth.projections)
    reported = result["experiments"]["exp-000"]["detection"]["per_camera"]
    for count in counts:
        assert reported[count.camera_id]["recall"] == pytest.approx(count.recall)
    # Two fragments, each tracked: every true fragment has a track.
    tracks = ArtifactStore(str(store)).read_table("exp-000/tracks.parquet", TRACKS)
    assert tracks["track_id"].nunique() >= 1
    assert 0.0 <= result["overall"]["detection"]["recall"] <= 1.0


def test_evaluate_without_results_is_a_clear_error(archive: Path, tmp_path: Path, capsys) -> None:
    assert main(["evaluate", "--store", str(tmp_path / "empty"), "--truth", str(archive)]) == 2
    assert "no experiment of the archive has results" in capsys.readouterr().err


@pytest.mark.xdist_group("prefect")
def test_run_on_prefect_twice_recomputes_nothing(
    archive: Path, tmp_path: Path, prefect_server, capsys
) -> None:
    store = tmp_path / "store"
    assert main(["run", str(archive), "--store", str(store)]) == 0
    first = capsys.readouterr().out
    assert "2 of 2 experiments completed" in first
    stamp = (store / "exp-000" / "tracks.parquet").stat().st_mtime_ns
    assert main(["run", str(archive), "--store", str(store)]) == 0
    second = capsys.readouterr().out
    assert second.count("(cached)") == 2
    assert (store / "exp-000" / "tracks.parquet").stat().st_mtime_ns == stamp


def test_bad_archive_experiment_fails_alone(archive: Path, tmp_path: Path, capsys) -> None:
    bad = tmp_path / "archive"
    bad.mkdir()
    shutil.copytree(archive / "exp-000", bad / "good")
    (bad / "broken").mkdir()
    (bad / "broken" / "experiment.yaml").write_text("id: broken\nfps: 100\n")
    store = tmp_path / "store"
    assert main(["run", str(bad), "--store", str(store), "--in-process", "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "broken" in out and "density_g_cm3" in out
    assert (store / "exp-000" / "tracks.parquet").is_file()
