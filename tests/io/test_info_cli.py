"""``fragtrack info``: real Photron recordings, image folders, experiments and archives."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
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
