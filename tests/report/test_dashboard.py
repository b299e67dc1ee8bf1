"""The dashboard on a real Prefect server: an archive run is named after its archive and date
and links its HTML report; an experiment's run links its report and shows its key plots."""

from __future__ import annotations

import base64
import re
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest
from prefect import flow
from prefect.artifacts import Artifact
from prefect.client.orchestration import get_client

from flows.archive import archive_flow
from flows.rerun import rerun_flow
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.experiment import ExperimentResult
from tasks.artifacts import publish_experiment
from tests.flows.tiny_archive import write_experiment

pytestmark = pytest.mark.xdist_group("prefect")

LINK = re.compile(r"\[(?P<text>[^\]]*)\]\((?P<url>[^)]*)\)")
IMAGE = re.compile(r"!\[[^\]]*\]\(data:image/png;base64,(?P<data>[A-Za-z0-9+/=]+)\)")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _linked_file(key: str) -> Path:
    artifact = Artifact.get(key=key)
    assert artifact is not None, key  # Prefect files a link artifact as markdown
    match = LINK.search(str(artifact.data))
    assert match is not None, artifact.data
    url = urlparse(match.group("url"))
    assert url.scheme == "file"
    return Path(unquote(url.path))


def _run_name(state) -> str:
    with get_client(sync_client=True) as client:
        return client.read_flow_run(state.state_details.flow_run_id).name


def test_archive_run_is_named_by_archive_and_date_and_links_its_report(prefect_server, tmp_path):
    archive = tmp_path / "shots-2026"
    write_experiment(archive / "exp-a", "exp-a")
    store = tmp_path / "store"
    state = archive_flow(archive_url=str(archive), store_url=str(store), return_state=True)
    assert state.is_completed()
    assert re.fullmatch(r"archive-shots-2026-\d{4}-\d\d-\d\dT\d\d-\d\d-\d\dZ", _run_name(state))
    report = _linked_file("archive-report")
    assert report == (store / "_archive" / "shots-2026" / "report.html").resolve()
    assert "exp-a" in report.read_text()
    # the experiment (no fragment in noise frames) still has its report, linked
    assert _linked_file("report-exp-a") == (store / "exp-a" / "report.html").resolve()
    rerun = rerun_flow(store_url=str(store), failed_only=False, return_state=True)
    assert re.fullmatch(r"rerun-store-\d{4}-\d\d-\d\dT\d\d-\d\d-\d\dZ", _run_name(rerun))


def test_experiment_artifacts_link_the_report_and_show_the_key_plots(prefect_server, report_run):
    store = ArtifactStore(str(report_run.store))
    result = ExperimentResult(
        "exp-000", str(report_run.archive / "exp-000"), "completed", exported=True
    )

    @flow
    def publish() -> dict:
        return publish_experiment(store, result)

    published = publish()
    assert {"summary", "fragments", "report", "plots"} <= set(published)
    assert _linked_file("report-exp-000") == (report_run.store / "exp-000/report.html").resolve()
    plots = Artifact.get(key="plots-exp-000")
    images = IMAGE.findall(str(plots.data))
    assert len(images) == 2
    assert all(base64.b64decode(data).startswith(PNG_MAGIC) for data in images)
