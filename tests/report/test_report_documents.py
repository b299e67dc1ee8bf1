"""The report documents from tables alone: a failed fragment is a marked row with empty
values, not an error; the archive report compares every experiment's distribution."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd

from fragtrack.io.archive import open_experiment
from fragtrack.report.archive_html import ArchiveExperiment, archive_html
from fragtrack.report.experiment_html import ExperimentReport, experiment_html
from fragtrack.schema import DETECTIONS, FRAGMENTS, TRACKS, empty, from_records
from fragtrack.shape.reconstruct import failed_row
from fragtrack.shape.uncertainty import uncertainty_columns
from tests.flows.tiny_archive import write_experiment


def _fragments(
    experiment_id: str, masses: list[float], failed: tuple[int, ...] = ()
) -> pd.DataFrame:
    rows = []
    for index, mass in enumerate(masses, start=1):
        row = failed_row(experiment_id, index, 2.65, "GeometryError: no hull", "cones")
        if index not in failed:
            volume = mass / 2.65 * 1000.0
            row.update(
                status="ok",
                error="",
                volume_bound_mm3=1.3 * volume,
                volume_mm3=volume,
                volume_lo_mm3=0.9 * volume,
                volume_hi_mm3=1.1 * volume,
                mass_g=mass,
                equivalent_diameter_mm=(6.0 * volume / np.pi) ** (1 / 3),
                vx_launch_mm_s=2000.0 * index,
                vy_launch_mm_s=-500.0,
                vz_launch_mm_s=300.0,
                vx_launch_sigma_mm_s=20.0,
                vy_launch_sigma_mm_s=20.0,
                vz_launch_sigma_mm_s=20.0,
                speed_launch_mm_s=float(np.linalg.norm([2000.0 * index, -500.0, 300.0])),
                speed_launch_sigma_mm_s=20.0,
            )
        row.update(uncertainty_columns(row))
        rows.append(row)
    return from_records(rows, FRAGMENTS)


def _figure_names(document: str, div_id: str) -> list[str]:
    """Trace names of the figure ``div_id`` from its ``Plotly.newPlot`` call."""
    start = document.index(f'"{div_id}",') + len(f'"{div_id}",')
    data, _ = json.JSONDecoder().raw_decode(document[start:].lstrip())
    return [trace.get("name", "") for trace in data]


def test_a_failed_fragment_is_a_marked_row_and_the_rest_is_shown(tmp_path):
    experiment = open_experiment(write_experiment(tmp_path / "exp-a", "exp-a"))
    fragments = _fragments("exp-a", [1.0, 2.5, 0.7, 4.0], failed=(3,))
    report = ExperimentReport(
        experiment=experiment,
        fragments=fragments,
        tracks=empty(TRACKS),
        detections=empty(DETECTIONS),
        meshes={},
        frames={},
        cameras={},
        problems=["fragment 3 failed: GeometryError: no hull"],
    )
    document = experiment_html(report, "../_assets/plotly.min.js")
    rows = re.findall(r"<tr( class='failed')?><td class='text'>fragment (\d)</td>", document)
    assert rows == [("", "1"), ("", "2"), (" class='failed'", "3"), ("", "4")]
    assert (
        "GeometryError: no hull" in document
        and "<script src='../_assets/plotly.min.js'>" in document
    )
    assert "https://" not in document and "http://" not in document
    budget = _figure_names(document, "energy-budget")
    assert budget == ["fragment 1", "fragment 2", "fragment 3", "fragment 4", "total of 3"]
    assert "Weibull" in " ".join(_figure_names(document, "cumulative-mass"))


def test_the_archive_report_compares_every_experiment():
    items = [
        ArchiveExperiment("exp-a", "completed", "", _fragments("exp-a", [1.0, 2.0, 5.0]), "../a"),
        ArchiveExperiment("exp-b", "partial", "", _fragments("exp-b", [0.3, 0.9], (2,)), "../b"),
        ArchiveExperiment("exp-c", "failed", "ArchiveError: no frames", None, ""),
    ]
    document = archive_html("shots", items, "../../_assets/plotly.min.js")
    rows = re.findall(r"<tr( class='failed')?><td class='text'>(exp-\w)</td>", document)
    assert rows == [("", "exp-a"), ("", "exp-b"), (" class='failed'", "exp-c")]
    assert "ArchiveError: no frames" in document and "<a href='../a'>" in document
    for div_id in ("archive-mass", "archive-size", "archive-speed"):
        assert _figure_names(document, div_id) == ["exp-a", "exp-b"]
