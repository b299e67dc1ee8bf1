"""``fragtrack synth``: the command writes an archive the reader accepts."""

from __future__ import annotations

from pathlib import Path

import pytest

from fragtrack.cli import main
from fragtrack.io.archive import open_archive


def test_synth_command_writes_an_archive(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "archive"
    status = main(
        [
            "synth",
            str(out),
            "--experiments",
            "2",
            "--fragments",
            "2",
            "--frames",
            "3",
            "--size",
            "160",
            "--cameras",
            "1",
            "--scenario",
            "rotating",
            "--seed",
            "5",
            "--quiet",
        ]
    )
    assert status == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(out / "exp-000"), str(out / "exp-001")]
    entries = open_archive(out)
    assert [entry.ok for entry in entries] == [True, True]
    experiments = [entry.experiment for entry in entries]
    assert [e.id for e in experiments] == ["exp-000", "exp-001"]
    assert all(e.camera_ids == ("cam0",) for e in experiments)
    assert all(len(e.frame_numbers) == 3 for e in experiments)
    # two experiments of one archive differ (derived seeds)
    assert experiments[0].density_g_cm3 != experiments[1].density_g_cm3


def test_synth_command_rejects_bad_counts(tmp_path: Path) -> None:
    assert main(["synth", str(tmp_path / "x"), "--frames", "0", "--quiet"]) == 2
