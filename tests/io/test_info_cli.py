"""``fragtrack info``: real Photron recordings, image folders, experiments, archives and stores."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from fragtrack import cli
from fragtrack.io.archive import write_frame
from tests.io.test_archive import make_experiment


@pytest.fixture
def main(monkeypatch: pytest.MonkeyPatch):
    """``fragtrack.cli.main`` with the info command only.

    The dispatcher imports every listed command module; this keeps the test about ``info``
    whatever state the other commands are in. ``info`` must stay listed (checked below).
    """
    assert "fragtrack.commands.info" in cli.COMMAND_MODULES
    monkeypatch.setattr(cli, "COMMAND_MODULES", ("fragtrack.commands.info",))
    return cli.main


def _json(main, capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict]:
    code = main(["info", *args, "--json"])
    return code, json.loads(capsys.readouterr().out)


@pytest.mark.parametrize(
    ("name", "frames", "width", "height", "bits", "stored", "fps"),
    [
        ("ball_12bit.cihx", 15, 384, 384, 12, 12, 30000.0),
        ("beam.cihx", 4, 1024, 80, 12, 16, 50000.0),
        ("beam.mraw", 4, 1024, 80, 12, 16, 50000.0),
    ],
)
def test_info_json_on_real_mraw(
    main,
    capsys: pytest.CaptureFixture[str],
    shared_data: Path,
    name: str,
    frames: int,
    width: int,
    height: int,
    bits: int,
    stored: int,
    fps: float,
) -> None:
    code, summary = _json(main, capsys, str(shared_data / "photron_mraw" / name))
    assert code == 0
    assert summary["kind"] == "mraw"
    assert (summary["frames"], summary["width"], summary["height"]) == (frames, width, height)
    assert (summary["bit_depth"], summary["stored_bit_depth"], summary["fps"]) == (
        bits,
        stored,
        fps,
    )
    assert summary["header"].endswith(name.replace(".mraw", ".cihx"))


def test_info_table_on_real_mraw(
    main, capsys: pytest.CaptureFixture[str], shared_data: Path
) -> None:
    assert main(["info", str(shared_data / "photron_mraw" / "ball_12bit.cihx")]) == 0
    lines = dict(line.split(":", 1) for line in capsys.readouterr().out.splitlines())
    assert lines["frames"].strip() == "15"
    assert lines["width"].strip() == "384" and lines["height"].strip() == "384"
    assert lines["bit_depth"].strip() == "12" and lines["fps"].strip() == "30000"


def test_info_image_folder(main, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    for frame in range(3):
        write_frame(tmp_path / f"img_{frame + 5:04d}.tif", np.zeros((11, 17), np.uint8))
    code, summary = _json(main, capsys, str(tmp_path))
    assert code == 0
    assert summary["kind"] == "images"
    assert (summary["frames"], summary["width"], summary["height"]) == (3, 17, 11)
    assert (summary["first_frame"], summary["last_frame"], summary["bit_depth"]) == (5, 7, 8)
    assert summary["fps"] is None


def test_info_experiment(main, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    folder = make_experiment(tmp_path)
    code, summary = _json(main, capsys, str(folder))
    assert code == 0
    assert summary["kind"] == "experiment" and summary["id"] == "exp-a"
    assert summary["fps"] == 12500.0 and summary["frame_range"] == [11, 14]
    assert summary["calibrated"] is True
    assert [camera["id"] for camera in summary["cameras"]] == ["cam0", "cam1"]
    assert [(c["frames"], c["width"], c["height"]) for c in summary["cameras"]] == [
        (6, 40, 30),
        (6, 36, 28),
    ]
    assert all(camera["bit_depth"] == 12 for camera in summary["cameras"])
    (folder / "rig.yaml").unlink()  # info still describes an uncalibrated experiment
    code, summary = _json(main, capsys, str(folder / "experiment.yaml"))
    assert code == 0 and summary["calibrated"] is False
    assert main(["info", str(folder)]) == 0
    text = capsys.readouterr().out
    assert "experiment exp-a" in text and "calibrated: no" in text and "cam1" in text


def test_info_archive_lists_broken_experiments(
    main, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    make_experiment(tmp_path, "good")
    broken = make_experiment(tmp_path, "bad")
    (broken / "cameras/cam1/frames/frame_000015.png").unlink()
    data = yaml.safe_load((broken / "experiment.yaml").read_text())
    del data["frame_range"]  # without it, the cameras must hold the same frames
    (broken / "experiment.yaml").write_text(yaml.safe_dump(data))
    code, summary = _json(main, capsys, str(tmp_path))
    assert code == 2
    assert summary["kind"] == "archive"
    good, bad = sorted(summary["experiments"], key=lambda e: e["path"], reverse=True)
    assert good["id"] == "good" and "error" not in good
    assert "holds 5 frames (frames 10 … 14) but camera 0" in bad["error"]
    assert main(["info", str(tmp_path)]) == 2
    assert "ERROR" in capsys.readouterr().out


def test_info_errors_are_messages(main, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["info", str(tmp_path / "missing.mraw")]) == cli.EXIT_INPUT_ERROR
    assert "missing.mraw: MRAW file not found" in capsys.readouterr().err
    assert main(["info", str(tmp_path)]) == cli.EXIT_INPUT_ERROR
    assert "holds no experiment" in capsys.readouterr().err


def _mark(folder: Path, entry: str, experiment_id: str, status: str) -> None:
    path = folder / "manifest" / entry
    data = json.loads(path.read_text())
    data.update(experiment_id=experiment_id, status=status, error="planted failure")
    path.write_text(json.dumps(data))


def _rename(folder: Path, experiment_id: str) -> None:
    for path in (folder / "manifest").rglob("*.json"):
        _mark(folder, str(path.relative_to(folder / "manifest")), experiment_id, "completed")


@pytest.fixture(scope="module")
def three_experiment_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real store (one run experiment) plus two copies: one whose fragment 1 failed
    (partial), one whose track stage failed (failed)."""
    from tests.exports.small_store import EXPERIMENT, make_small_store

    store = make_small_store(tmp_path_factory.mktemp("info-store"))
    for experiment_id in ("exp-partial", "exp-failed"):
        shutil.copytree(store / EXPERIMENT, store / experiment_id)
        _rename(store / experiment_id, experiment_id)
    _mark(store / "exp-partial", "shape/fragment-1.json", "exp-partial", "failed")
    _mark(store / "exp-failed", "track.json", "exp-failed", "failed")
    return store


def test_info_store_json_summarises_each_experiment(
    main, capsys: pytest.CaptureFixture[str], three_experiment_store: Path
) -> None:
    store = three_experiment_store
    code, summary = _json(main, capsys, str(store))
    assert code == 0 and summary["kind"] == "store"
    by_id = {e["id"]: e for e in summary["experiments"]}
    assert sorted(by_id) == ["exp-000", "exp-failed", "exp-partial"]
    assert [by_id[i]["status"] for i in ("exp-000", "exp-partial", "exp-failed")] == [
        "completed",
        "partial",
        "failed",
    ]
    done = by_id["exp-000"]
    fragments = pd.read_parquet(store / "exp-000" / "fragments.parquet")
    assert done["fragments"] == len(fragments) == 2
    assert done["fragments_by_status"] == {"ok": 2}
    assert done["total_mass_g"] == pytest.approx(fragments["mass_g"].sum())
    assert done["total_mass_g"] > 0
    assert {"fragments.parquet", "tracks.parquet", "scene.glb", "report.md"} <= set(done["files"])
    assert done["meshes"] == 2
    run = json.loads((store / "exp-000" / "manifest" / "run.json").read_text())
    assert done["started_at"] == run["started_at"] and done["duration_s"] == run["duration_s"]
    assert by_id["exp-partial"]["failed_units"] == ["exp-partial/manifest/shape/fragment-1.json"]
    assert by_id["exp-failed"]["failed_units"] == ["exp-failed/manifest/track.json"]


def test_info_store_table(main, capsys: pytest.CaptureFixture[str], three_experiment_store):
    assert main(["info", str(three_experiment_store)]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"store {three_experiment_store}: 3 experiment(s)")
    assert "experiment exp-000  completed  2 fragment(s) (2 ok), total mass" in text
    assert "experiment exp-partial  partial" in text
    assert "failed: exp-failed/manifest/track.json" in text
    assert "scene.glb" in text and "2 mesh(es) in meshes/" in text
