"""Messages, not tracebacks: an archive with several bad experiments and a failing fragment
prints one line per failed experiment and per failed fragment (in the summary), on Prefect as
in this process; the traceback is in the store's manifest, not on the terminal."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from tests.reliability.processes import fragtrack_env, small_archive, start_fragtrack

pytestmark = pytest.mark.slow

BREAKS = {
    "bad1": {"fps": "fast"},
    "bad2": {"density_g_cm3": 1e308},
    "bad3": {"calibration": "missing-rig.yaml"},
}


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    """A good experiment and three broken copies of it."""
    root = small_archive(tmp_path_factory.mktemp("messages") / "archive", experiments=1, seed=9)
    for experiment_id, changes in BREAKS.items():
        folder = root / experiment_id
        shutil.copytree(root / "exp-000", folder, ignore=shutil.ignore_patterns("ground_truth"))
        data = yaml.safe_load((folder / "experiment.yaml").read_text())
        data.update(id=experiment_id, **changes)
        (folder / "experiment.yaml").write_text(yaml.safe_dump(data))
    return root


def _run_and_check(archive: Path, tmp_path: Path, env: dict[str, str], *args: str) -> None:
    store = tmp_path / "store"
    (store / "exp-000" / "meshes" / "1.glb").mkdir(parents=True)  # fragment 1's mesh fails
    command = ["run", str(archive), "--store", str(store), "--quiet", *args]
    process = start_fragtrack(command, env, tmp_path / "run")
    assert process.wait(timeout=600) == 1
    out = (tmp_path / "run.out").read_text()
    err = (tmp_path / "run.err").read_text()
    assert "Traceback" not in out + err
    assert "exp-000: partial: 1 fragment(s) failed" in out
    lines = [x for x in (out + err).splitlines() if "Is a directory" in x]
    assert len(lines) == 1 and lines[0].startswith("  fragment 1 failed (shape): "), lines
    for experiment_id in BREAKS:
        lines = [x for x in (out + err).splitlines() if experiment_id in x]
        assert len(lines) == 1 and lines[0].startswith(f"{experiment_id}: failed: "), lines
        manifest = json.loads((store / experiment_id / "manifest.json").read_text())
        assert "Traceback (most recent call last)" in manifest["stages"]["validate"]["traceback"]
    noise = [x for x in err.splitlines() if "ERROR" in x or "failed" in x.lower()]
    assert not noise, noise


def test_in_process_one_line_per_failed_experiment(archive, tmp_path):
    _run_and_check(archive, tmp_path, fragtrack_env(tmp_path / "home"), "--in-process")


@pytest.mark.xdist_group("prefect")
def test_on_prefect_one_line_per_failed_experiment(archive, tmp_path, prefect_server):
    _run_and_check(archive, tmp_path, fragtrack_env(tmp_path / "home", api_url=prefect_server))
