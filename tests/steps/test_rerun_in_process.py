"""Reruns give exactly a clean run's results (in-process executor, through the command line):
a fragment whose mesh cannot be written fails alone and makes its experiment ``partial``; after
the fault is gone ``fragtrack rerun`` reruns that fragment and the export only. Deleting any
output makes the next run redo exactly the unit that wrote it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest

from fragtrack import cli
from fragtrack.commands.outcome import EXIT_FAILED, EXIT_OK, EXIT_PARTIAL
from fragtrack.config import PipelineConfig
from fragtrack.io.manifest import read_manifest
from fragtrack.io.store import ArtifactStore
from fragtrack.schema import FRAGMENTS, TRACKS
from fragtrack.steps.archive import run_archive_in_process
from fragtrack.synth.archive import synthesize_archive
from tests.synth_small import small_synth

EXPERIMENT = "exp-000"


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    synth = small_synth(fragments=3, frames=30, size_px=320, seed=5)
    root = tmp_path_factory.mktemp("rerun") / "archive"
    synthesize_archive(root, synth)
    return root


@pytest.fixture(scope="module")
def clean(archive: Path, tmp_path_factory) -> ArtifactStore:
    """A clean run's store: what every rerun must reproduce."""
    store = ArtifactStore(tmp_path_factory.mktemp("clean") / "store")
    (result,) = run_archive_in_process(archive, store, PipelineConfig())
    assert result.status == "completed", result
    return store


def _ended(store: ArtifactStore) -> dict[tuple[str, int | None], str]:
    return {
        (e.stage, e.fragment_id): str(e.ended_at) for e in read_manifest(store, EXPERIMENT).entries
    }


def _same_results(store: ArtifactStore, clean: ArtifactStore) -> None:
    """Fragments, tracks and meshes equal the clean run's: same ids, values, no duplicates."""
    keys = store.experiment(EXPERIMENT)
    for key, schema in ((keys.fragments, FRAGMENTS), (keys.tracks, TRACKS)):
        pd.testing.assert_frame_equal(
            store.read_table(key, schema), clean.read_table(key, schema), obj=key
        )
    meshes = [k for k in clean.list(f"{EXPERIMENT}/meshes")]
    assert meshes and [k for k in store.list(f"{EXPERIMENT}/meshes")] == meshes
    for key in meshes:
        assert store.read_bytes(key) == clean.read_bytes(key), key


def test_failed_fragment_is_partial_and_a_rerun_makes_the_clean_results(
    archive: Path, clean: ArtifactStore, tmp_path: Path, capsys
) -> None:
    fragments = clean.read_table(clean.experiment(EXPERIMENT).fragments, FRAGMENTS)
    with_mesh = fragments[fragments.mesh_file != ""].track_id.tolist()
    assert len(fragments) >= 2 and with_mesh
    broken = int(with_mesh[-1])
    store_dir = tmp_path / "store"
    blocker = store_dir / EXPERIMENT / "meshes" / f"{broken}.glb"
    blocker.mkdir(parents=True)  # a real storage failure: the atomic rename onto it fails

    code = cli.main(["run", str(archive), "--store", str(store_dir), "--in-process", "--quiet"])
    out = capsys.readouterr().out
    assert code == EXIT_PARTIAL, out
    assert f"{EXPERIMENT}: partial" in out and "1 partial" in out
    store = ArtifactStore(store_dir)
    table = store.read_table(store.experiment(EXPERIMENT).fragments, FRAGMENTS)
    table = table.set_index("track_id")
    assert (
        table.loc[broken, "status"] == "failed" and "Is a directory" in table.loc[broken, "error"]
    )
    assert (table.drop(index=broken).status != "failed").all()
    manifest = read_manifest(store, EXPERIMENT)
    assert manifest.status == "partial"
    assert store.read_json(store.experiment(EXPERIMENT).manifest)["status"] == "partial"
    report = store.read_text(store.experiment(EXPERIMENT).report)
    assert "status: **partial**" in report and f"fragment {broken} failed" in report
    # what the stages worked around is in the manifest and the report, on either executor
    assert manifest.problems and all(line in report for line in manifest.problems)
    before = _ended(store)

    shutil.rmtree(blocker)
    code = cli.main(["rerun", str(store_dir), "--in-process", "--quiet"])
    out = capsys.readouterr().out
    assert code == EXIT_OK, out
    assert f"{EXPERIMENT}: completed" in out
    _same_results(store, clean)
    rerun = {unit for unit, ended in _ended(store).items() if before.get(unit) != ended}
    assert rerun == {("shape", broken), ("export", None), ("run", None)}
    # nothing left: a run of the finished archive starts nothing
    code = cli.main(["run", str(archive), "--store", str(store_dir), "--in-process", "--quiet"])
    assert code == EXIT_OK and f"{EXPERIMENT}: completed (cached)" in capsys.readouterr().out


def _producers(store: ArtifactStore) -> dict[str, tuple[str, int | None]]:
    """Every output key → the unit whose entry recorded it (the run's own entry aside)."""
    return {
        key: (entry.stage, entry.fragment_id)
        for entry in read_manifest(store, EXPERIMENT).entries
        if entry.stage != "run"
        for key in entry.outputs
    }


def test_deleting_any_output_reruns_exactly_its_unit(
    archive: Path, clean: ArtifactStore, tmp_path: Path
) -> None:
    store_dir = tmp_path / "store"
    shutil.copytree(clean.root, store_dir)
    store = ArtifactStore(store_dir)
    producers = _producers(store)
    kinds = {}  # one output of each kind: the key with its numbers taken out
    for key in sorted(producers):
        kinds.setdefault("".join(c for c in key if not c.isdigit()), key)
    assert len(kinds) == 16, sorted(kinds)  # every kind of output a run writes
    for key in kinds.values():
        before = _ended(store)
        store.delete(key)
        (result,) = run_archive_in_process(archive, store, PipelineConfig())
        assert result.status == "completed" and not result.cached, key
        assert store.exists(key), key
        rerun = {unit for unit, ended in _ended(store).items() if before.get(unit) != ended}
        assert rerun == {producers[key], ("run", None)}, key
    _same_results(store, clean)


def test_bad_paths_are_refused_and_nothing_is_created(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "no-such-store"
    assert cli.main(["rerun", str(missing), "--in-process"]) == EXIT_FAILED
    assert "does not exist" in capsys.readouterr().err and not missing.exists()
    (tmp_path / "empty-store").mkdir()
    assert cli.main(["rerun", str(tmp_path / "empty-store"), "--in-process"]) == EXIT_FAILED
    assert "is not a fragtrack store" in capsys.readouterr().err
    (tmp_path / "empty-archive").mkdir()
    code = cli.main(["run", str(tmp_path / "empty-archive"), "--store", str(tmp_path / "s")])
    assert code == 2 and "holds no experiment" in capsys.readouterr().err


@pytest.mark.parametrize("bad_id", ["x" * 300, "exp-nl\n"])
def test_an_id_that_cannot_name_a_folder_fails_its_experiment_alone(
    archive: Path, tmp_path: Path, capsys, bad_id: str
) -> None:
    """A 300-character id (``File name too long``) or one ending in a newline: refused with
    the reason, recorded under the folder's name; the other experiment completes."""
    import json

    from fragtrack.errors import StoreError
    from fragtrack.io.store import check_experiment_id

    with pytest.raises(StoreError, match="at most 100 characters"):
        check_experiment_id(bad_id)
    root = tmp_path / "archive"
    shutil.copytree(archive / EXPERIMENT, root / EXPERIMENT)
    bad = root / "bad-one"
    shutil.copytree(archive / EXPERIMENT, bad)
    spec = (bad / "experiment.yaml").read_text()
    (bad / "experiment.yaml").write_text(
        spec.replace(f"id: {EXPERIMENT}", f"id: {json.dumps(bad_id)}")
    )
    store = tmp_path / "store"
    code = cli.main(["run", str(root), "--store", str(store), "--in-process", "--quiet"])
    out = capsys.readouterr().out
    assert code == EXIT_FAILED, out
    assert f"{EXPERIMENT}: completed" in out
    assert "bad-one: failed" in out and "field 'id'" in out
    assert sorted(p.name for p in store.iterdir() if not p.name.startswith(".")) == [
        "_archive",  # the archive's report
        "_assets",  # the reports' plotly script
        "bad-one",
        EXPERIMENT,
    ]
